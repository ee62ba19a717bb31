"""The ``gp-rhc`` command."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from gp_rhc.envs import TASKS, make


def _fmt(value: float | None) -> str:
    return "unknown" if value is None else f"{value:.4g}"


def cmd_envs(args: argparse.Namespace) -> int:
    """List the registered tasks with their dimensions and constants."""
    header = f"{'task':<11} {'p':>2} {'q':>2} {'qbar':>4} {'H':>4} {'noise':>6} {'b':>6}"
    print(header + f" {'L_f':>8} {'L_r':>8} {'L_u':>8}")
    for name in TASKS:
        t = make(name)
        print(
            f"{name:<11} {t.state_dim:>2} {t.action_dim:>2} {t.adversary_dim:>4} "
            f"{t.horizon:>4} {t.noise_std:>6.3g} {t.b:>6.4g} "
            f"{_fmt(t.L_f):>8} {_fmt(t.L_r):>8} {_fmt(t.L_u):>8}"
        )
    if args.verbose:
        for name in TASKS:
            print(f"\n{name}:")
            for k, v in make(name).lipschitz.items():
                print(f"  L_{k} = {_fmt(v.value)}  ({v.method})")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """Run the environment demo and say where its results are."""
    from gp_rhc.demo import run_demo

    rows = run_demo(args.out, n=args.n, seed=args.seed)
    print(f"{'task':<11} {'agent':<5} {'adversary':<9} {'J_r':>16} {'J_u':>16} {'b':>6}")
    for r in rows:
        print(
            f"{r['task']:<11} {r['agent']:<5} {r['adversary']:<9} "
            f"{r['J_r']:>8.3f} +- {r['J_r_se']:<5.3f} {r['J_u']:>8.3f} +- {r['J_u_se']:<5.3f} "
            f"{r['b']:>6.4g}"
        )
    out = Path(args.out)
    print(f"\nresults: {out / 'summary.csv'}\nfigure:  {out / 'figures' / 'demo_trajectories.png'}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    """Run a config, or resume a results folder; print where the results are."""
    from gp_rhc.config import config_from_dict, load_config
    from gp_rhc.runner import read_run_config, run

    if args.resume:
        out = Path(args.resume)
        if args.config is not None or args.overwrite:
            raise SystemExit("gp-rhc run: --resume DIR takes no CONFIG and no --overwrite")
        if not out.is_dir():
            raise SystemExit(f"gp-rhc run --resume: {out} is not a results folder")
        cfg = config_from_dict(read_run_config(out))
    else:
        if args.config is None:
            raise SystemExit("gp-rhc run: give a CONFIG file, or --resume DIR")
        cfg = load_config(args.config, seed=args.seed)
        out = (
            Path(args.out)
            if args.out
            else Path("results") / f"{cfg.task}_{cfg.algorithm}_s{cfg.seed}"
        )
    summary = run(cfg, out, resume=bool(args.resume), progress=True, overwrite=args.overwrite)
    print(
        f"R_T = {summary['R_T']:.4g}, V_T = {summary['V_T']:.4g} after {summary['episodes']} "
        f"episodes\nresults: {out / 'episodes.csv'}\nsummary: {out / 'summary.json'}"
    )
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    """Solve a config's oracle and report its robust utility against b, before a long run.

    Exit status 0 when b is feasible for the oracle, 1 when it is not (``--grid`` adds
    value iteration's bracket on b and pi*'s distance to the game value; it does not
    change the status: a b that some found policy meets is feasible).
    """
    import time

    from gp_rhc.config import load_config
    from gp_rhc.runner import oracle_summary, solve_oracle
    from gp_rhc.validation import require_int
    from gp_rhc.value_iteration import check_pendulum

    cfg = load_config(args.config, seed=args.seed)
    task = make(cfg.task, **cfg.task_options)
    b = task.b if cfg.b is None else cfg.b
    if args.grid:  # refused before the oracle's solve, not after it
        grid_task = deterministic(task, cfg)
        try:
            check_pendulum(grid_task)
            require_int("--grid", args.grid, minimum=8)
        except ValueError as err:
            print(f"gp-rhc check --grid: {err}", file=sys.stderr)
            return 2
    if not cfg.ledger.oracle:  # the solve below can take long; say so before it starts
        print(
            f"gp-rhc check: {args.config} sets ledger.oracle = false, so its runs solve no "
            f"pi*; check solves one anyway ({cfg.ledger.oracle_solves} x "
            f"{cfg.ledger.oracle_restarts} starts x {cfg.ledger.oracle_iters} steps over "
            f"H = {task.horizon})",
            file=sys.stderr,
        )
    t0 = time.perf_counter()
    s = oracle_summary(solve_oracle(task, cfg, b))
    k = s["oracle_solves"]
    solves = (
        f" (best of {k} solves, seeds {s['oracle_seed']}-{s['oracle_seed'] + k - 1})"
        if k > 1
        else ""
    )
    print(
        f"{args.config}: task {cfg.task}, H = {task.horizon}, b = {b:.4g}, oracle seed "
        f"{s['oracle_seed']}{solves} "
        f"(oracle solved in {time.perf_counter() - t0:.1f} s, source: {s['oracle_source']})"
    )
    print(
        f"  pi*: robust reward {s['oracle_robust_reward']:.4g}, robust utility "
        f"{s['oracle_robust_utility']:.4g}; best robust utility of any candidate "
        f"{s['max_robust_utility']:.4g} (margin over b: {s['max_robust_utility'] - b:+.4g})"
    )
    if s["oracle_feasible"]:
        print(f"  feasible: yes (pi*'s robust utility - b = {s['oracle_margin']:+.4g})")
    else:
        print(
            "  feasible: NO - no candidate reaches b; regret would be measured against the "
            "least-infeasible policy. Lower b, or say in the claim that infeasibility is tested."
        )
    gap = s["binding_gap"]
    verdict = "binds" if gap >= 0.1 else "barely binds" if gap > 0.01 else "is slack"
    print(
        f"  the constraint {verdict}: pi*'s robust reward is {100 * gap:.1f}% below the best "
        f"unconstrained candidate's ({s['unconstrained_robust_reward']:.4g})"
    )
    if args.grid:
        ground_truth(grid_task, b, args.grid, s)
    return 0 if s["oracle_feasible"] else 1


def deterministic(task, cfg):
    """The task with its process noise off (value iteration needs deterministic f)."""
    if cfg.task == "pendulum" and task.noise_std:
        return make(cfg.task, **{**cfg.task_options, "noise_std": 0.0})
    return task


def ground_truth(task, b: float, points: int, s: dict) -> None:
    """Print what value iteration says about b and pi* (``check --grid``)."""
    from gp_rhc.value_iteration import feasibility_bracket

    v = feasibility_bracket(task, b, points)
    print(
        f"  value iteration ({points} x {points} grid, noise off, all Markov policies): game "
        f"value J_u {v['game_J_u']:.4g}, J_r {v['game_J_r']:.4g}; speed-only adversary "
        f"bound J_u {v['bound_J_u']:.4g}, J_r {v['bound_J_r']:.4g}"
    )
    print(f"  {v['verdict']}")
    gap = v["game_J_r"] - s["oracle_robust_reward"]
    print(
        f"  game value of J_r - pi*'s robust reward: {gap:+.4g} (the game value: what some "
        "agent of any class attains against every adversary)"
    )


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run a sweep's unfinished cells, then draw its curves; print where everything is."""
    from gp_rhc.plotting import plot_all
    from gp_rhc.sweep import anchors_of, read_sweep, run_sweep

    if args.timeout_min < 1:
        print(f"gp-rhc sweep: --timeout-min must be >= 1, got {args.timeout_min}", file=sys.stderr)
        return 2
    cells = run_sweep(
        args.sweep,
        backend=args.backend,
        workers=args.workers,
        cluster=args.cluster,
        keep_stale=args.keep_stale,
        timeout_min=args.timeout_min,
    )
    out = Path(cells[0].out).parent  # every cell lives in the sweep's out folder
    figures_dir = read_sweep(args.sweep).get("figures", out / "figures")
    figures = plot_all(out, figures_dir, anchors_of(args.sweep), folders=[c.out for c in cells])
    print(f"results: {out}/<cell>/episodes.csv ({len(cells)} cells)")
    print("figures: " + ", ".join(str(f) for f in figures))
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    """Draw every figure of a run folder or of the run folders under a sweep folder, from
    what is on disk (a run without ``audit/`` gets no bound, calibration or audit figure:
    ``gp-rhc audit RUN`` writes it)."""
    from gp_rhc.plotting import load_runs, plot_all

    unaudited = [r.folder for r in load_runs(args.path) if r.constants is None]
    for png in plot_all(args.path):
        print(f"figure:  {png}")
    for folder in unaudited:
        print(f"no audit in {folder}: its bound and audit figures need `gp-rhc audit {folder}`")
    return 0


def cmd_audit(args: argparse.Namespace) -> int:
    """Evaluate the appendix lemmas on a finished run and print one table."""
    from gp_rhc.audit import AuditOptions, audit_run, format_table, summarize

    opts = AuditOptions(particles=args.particles)
    rows, constants = audit_run(args.path, opts, force=args.force, progress=True)
    print(format_table(summarize(rows)))
    keys = ("L_f", "L_r", "L_u", "L_pi", "L_pibar", "L_sigma_max", "C", "beta_T", "H", "lam")
    print("\nconstants: " + ", ".join(f"{k} = {_fmt(constants[k])}" for k in keys))
    print(f"rows: {Path(args.path) / 'audit' / 'lemmas.csv'}")
    return 0


DESCRIPTION = """gp-rhc: a testbed that makes the theory of RHC-UCRL checkable.

Run Algorithm 1 (and its baselines) on two-player tasks with known dynamics, a GP model
of them and the ground-truth ledger (R_T, V_T against the oracle pi*), audit both sides
of the paper's lemmas, and draw the figures. Each subcommand has its own --help."""


def build_parser() -> argparse.ArgumentParser:
    """The ``gp-rhc`` argument parser: one subcommand per job, defaults shown in --help."""
    fmt = argparse.ArgumentDefaultsHelpFormatter
    parser = argparse.ArgumentParser(
        prog="gp-rhc", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, text: str, func):
        p = sub.add_parser(
            name, help=text, description=text[0].upper() + text[1:] + ".", formatter_class=fmt
        )
        p.set_defaults(func=func)
        p.add_argument(
            "--threads",
            type=int,
            default=1,
            help="torch's threads in this process (more threads than free cores slow a run "
            "down many times over: 12x measured with two 2-thread runs on 2 cores)",
        )
        return p

    p = command("envs", "list the tasks, their dimensions and Lipschitz constants", cmd_envs)
    p.add_argument("-v", "--verbose", action="store_true", help="say how each constant was found")
    p = command(
        "demo", "roll out every task under fixed policies; write a table and a figure", cmd_demo
    )
    p.add_argument("--out", type=Path, default=Path("results/demo"), help="results folder")
    p.add_argument("--n", type=int, default=32, help="episodes per policy pair")
    p.add_argument("--seed", type=int, default=0, help="seed of the rollouts")
    p = command("run", "run a TOML config into a results folder (or resume one)", cmd_run)
    p.add_argument("config", nargs="?", type=Path, help="TOML run configuration")
    p.add_argument("--seed", type=int, default=None, help="override the config's seed")
    p.add_argument(
        "--out", type=Path, default=None, help="results folder (results/<task>_<algorithm>_s<seed>)"
    )
    p.add_argument("--resume", type=Path, default=None, help="continue this results folder")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="clear the results folder first (a folder holding another run is refused without it)",
    )
    p = command(
        "check", "solve a config's oracle: is b feasible, and does the constraint bind?", cmd_check
    )
    p.add_argument("config", type=Path, help="TOML run configuration")
    p.add_argument("--seed", type=int, default=None, help="override the config's seed")
    p.add_argument(
        "--grid",
        type=int,
        default=0,
        help="Pendulum tasks: also bracket b by value iteration on a GRID x GRID grid "
        "(128: seconds for H = 20, minutes for H = 200); 0 off",
    )
    p = command(
        "sweep", "run a grid of configs (seeds x algorithms x tasks x lam), audit, plot", cmd_sweep
    )
    p.add_argument("sweep", type=Path, help="TOML sweep file")
    p.add_argument(
        "--backend", choices=("local", "submitit"), default="local", help="where cells run"
    )
    p.add_argument(
        "--workers", type=int, default=None, help="local processes (the file's `workers`)"
    )
    p.add_argument("--cluster", default=None, help="submitit cluster: slurm, or local")
    p.add_argument(
        "--timeout-min",
        type=int,
        default=24 * 60,
        help="each submitit job's time limit in minutes (a killed cell resumes on a rerun)",
    )
    p.add_argument(
        "--keep-stale",
        action="store_true",
        help="refuse to run if a cell's folder holds another config (default: clear and rerun it)",
    )
    p = command(
        "audit", "evaluate both sides of each lemma on a run (reuses a finished audit)", cmd_audit
    )
    p.add_argument("path", type=Path, help="a run folder")
    p.add_argument("--particles", type=int, default=16, help="noise sequences per episode")
    p.add_argument(
        "--force", action="store_true", help="recompute an audit that is already written"
    )
    p = command(
        "plot",
        "draw every figure of a run folder or of the runs under a sweep folder (read-only)",
        cmd_plot,
    )
    p.add_argument("path", type=Path, help="a run folder or a sweep's results folder")
    return parser


def main(argv: list[str] | None = None) -> int:
    """The ``gp-rhc`` command line: parse ``argv`` (sys.argv by default), run the command,
    return its exit status."""
    args = build_parser().parse_args(argv)
    if args.threads < 1:
        print(f"gp-rhc {args.command}: --threads must be >= 1, got {args.threads}", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    try:
        return args.func(args)
    except (OSError, ValueError, TypeError) as err:  # bad input: say it, no traceback
        detail = (
            f"{err.strerror}: {err.filename}" if isinstance(err, OSError) and err.filename else err
        )
        print(f"gp-rhc {args.command}: {detail}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
