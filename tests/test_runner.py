"""The run loop, the ledger's invariants, configs, and resume after a SIGKILL."""

import csv
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from gp_rhc.algorithms import ALGORITHMS
from gp_rhc.config import config_from_dict, load_config
from gp_rhc.metrics import WALL_CLOCK_COLUMNS
from gp_rhc.runner import run

TINY = Path(__file__).parent / "fixtures" / "tiny.toml"
SUMMARIZE = Path(__file__).parents[1] / "experiments" / "summarize.py"


def summarize_module():
    """experiments/summarize.py (a script, not a package module), imported."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("summarize", SUMMARIZE)
    summarize = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(summarize)
    return summarize


def test_summarize_refuses_a_missing_folder_with_its_usage(tmp_path):
    """The script's command line: a folder that does not exist is a usage error (exit 2)
    naming it, not a traceback."""
    missing = tmp_path / "no_such_results"
    done = subprocess.run(
        [sys.executable, str(SUMMARIZE), str(missing)], capture_output=True, text=True
    )
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert f"{missing} is not a folder" in done.stderr and "usage: summarize.py" in done.stderr


def rows(out):
    with open(Path(out) / "episodes.csv") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_ledger_invariants(tmp_path, algorithm):
    cfg = load_config(TINY, algorithm=algorithm)
    summary = run(cfg, tmp_path)
    r = rows(tmp_path)
    assert len(r) == cfg.episodes == summary["episodes"]
    R = V = G = 0.0
    for row in r:
        R += float(row["regret"])
        assert float(row["R_T"]) == pytest.approx(R)  # R_T is the sum of its increments
        assert float(row["violation"]) >= 0 and float(row["V_T"]) >= V
        V = float(row["V_T"])
        assert float(row["Gamma"]) >= G
        G = float(row["Gamma"])
        assert row["regret_negative"] == str(float(row["regret"]) < 0)
        cov = float(row["coverage"])
        assert (0.0 <= cov <= 1.0) if algorithm != "greedy" else math.isnan(cov)
        assert float(row["robust_J_r"]) <= float(row["J_r"]) + 4 * float(row["J_r_se"]) + 1e-9
    assert json.loads((tmp_path / "summary.json").read_text())["V_T"] == pytest.approx(V)
    assert (tmp_path / "oracle.pt").exists() and (tmp_path / "checkpoint.pt").exists()


def test_resume_after_sigkill_equals_an_uninterrupted_run(tmp_path):
    cfg_path = tmp_path / "run.toml"
    cfg_path.write_text(TINY.read_text().replace("episodes = 3", "episodes = 6"))
    full, killed = tmp_path / "full", tmp_path / "killed"
    run(load_config(cfg_path), full)
    cli = [sys.executable, "-m", "gp_rhc.cli", "run"]
    proc = subprocess.Popen(
        [*cli, str(cfg_path), "--out", str(killed)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 120
    while time.time() < deadline:  # wait for two finished episodes, then kill mid-episode
        if (killed / "episodes.csv").exists() and len(rows(killed)) >= 2:
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 2 <= len(rows(killed)) < 6
    subprocess.run([*cli, "--resume", str(killed)], check=True, stdout=subprocess.DEVNULL)
    a, b = rows(full), rows(killed)
    assert len(a) == len(b) == 6
    for ra, rb in zip(a, b, strict=True):
        for key in ra:
            if key not in WALL_CLOCK_COLUMNS:
                assert ra[key] == rb[key], (key, ra[key], rb[key])


def test_resume_refuses_a_different_config(tmp_path):
    run(load_config(TINY), tmp_path)
    with pytest.raises(ValueError, match="config.json differs"):
        run(load_config(TINY, seed=5), tmp_path, resume=True)


def base():
    return {"task": "rkhs", "algorithm": "rhc_ucrl", "episodes": 2}


@pytest.mark.parametrize(
    ("change", "err", "message"),
    [
        ({"episdes": 3}, ValueError, r"unknown config key\(s\) \['episdes'\]"),
        ({"model": {"kind": "exact", "lenghtscale": 1.0}}, ValueError, r"in \[model\]"),
        ({"episodes": "3"}, TypeError, "config key `episodes` must be int"),
        ({"lam": True}, TypeError, "config key `lam` must be float"),
        ({"algorithm": "ppo"}, ValueError, "config key `algorithm`: 'ppo' is not one of"),
        ({"model": {"kind": "dense"}}, ValueError, r"config key `model.kind`: 'dense'"),
        ({"beta": {"schedule": "ucb"}}, ValueError, r"config key `beta.schedule`"),
        ({"task": "pendulm"}, ValueError, "config key `task`: unknown task"),
        ({"episodes": 0}, ValueError, r"config key `episodes` must be an integer in \[1, "),
        ({"lam": -1.0}, ValueError, r"config key `lam` must be a finite number in \[0, "),
        ({"lam": 1e308}, ValueError, r"config key `lam` must be a finite number in \[0, 1e\+06\]"),
        ({"lam": math.nan}, ValueError, r"config key `lam` must be a finite number"),
        ({"planner": {"dual_lr": math.nan}}, ValueError, r"`planner.dual_lr` must be a finite"),
        ({"planner": {"dual_lr": -0.5}}, ValueError, r"`planner.dual_lr` must be a finite"),
        ({"planner": {"lr": math.inf}}, ValueError, r"`planner.lr` must be a finite number"),
        ({"planner": {"lr": 0.0}}, ValueError, r"`planner.lr` must be a finite number in \(0"),
        ({"planner": {"iters": 0}}, ValueError, r"`planner.iters` must be an integer in \[1"),
        ({"planner": {"particles": 0}}, ValueError, r"`planner.particles` must be an integer"),
        ({"model": {"outputscale": math.inf}}, ValueError, r"`model.outputscale` must be"),
        ({"model": {"kernel": "rbff"}}, ValueError, r"`model.kernel`: 'rbff' is not one of"),
        ({"beta": {"delta": 1.0}}, ValueError, r"`beta.delta` must be a finite number in \(0, 1\)"),
        ({"ledger": {"eval_particles": 1}}, ValueError, r"`ledger.eval_particles` must be an"),
        ({"seed": -1}, ValueError, r"config key `seed` must be an integer in \[0, "),
        ({"b": 11.0}, ValueError, r"config key `b` must be a finite number in \[0, H = 10\]"),
        ({"task_options": {"horizon": "5"}}, ValueError, r"task_options.*`horizon` must be int"),
        ({"task_options": {"horizn": 5}}, ValueError, r"`task_options`: task 'rkhs' has no"),
        ({"planner": 3}, TypeError, r"config section `planner` must be a table"),
        ({"model": {"lengthscale": [0.5, 0.5]}}, ValueError, r"lengthscale` is shape \[2\]; task"),
        ({"model": {"lengthscale": [[0.5] * 3, [0.5]]}}, ValueError, r"lengthscale` is a ragged"),
        (
            {"model": {"lengthscale": [0.5, -1.0, 0.5]}},
            ValueError,
            r"must be finite numbers in \(0",
        ),
        ({"model": {"noise": [True]}}, TypeError, r"`model.noise`: every entry must be a number"),
        ({"model": {"outputscale": []}}, TypeError, r"`model.outputscale` must not be an empty"),
        ({"model": {"outputscale": [1.0, 1.0]}}, ValueError, r"takes a number or \[1\]$"),
    ],
)
def test_config_validation_names_the_key(change, err, message):
    with pytest.raises(err, match=message):
        config_from_dict(base() | change)


def test_per_input_hyperparameters_reach_the_model_and_a_number_keeps_its_hash():
    """model.lengthscale [d] and [p][d], outputscale and noise [p] are what the built GP
    holds; a number is written to config.json as the number, so every run folder written
    before lists were allowed keeps its hash."""
    from gp_rhc.envs import make
    from gp_rhc.models.base import build_model

    task = make("rkhs")
    for lengthscale in ([0.5, 2.0, 3.0], [[0.5, 2.0, 3.0]]):
        m = {"lengthscale": lengthscale, "outputscale": [0.7], "noise": [2e-4]}
        model = build_model(task, config_from_dict(base() | {"model": m}).model, 0)
        got = model.diagnostics()
        assert got["lengthscale"][0] == pytest.approx([0.5, 2.0, 3.0])
        assert got["outputscale"] == pytest.approx([0.7]) and got["noise"] == pytest.approx([2e-4])
    plain = config_from_dict(base() | {"model": {"lengthscale": 2}}).to_dict()["model"]
    assert plain["lengthscale"] == 2.0 and type(plain["lengthscale"]) is float


def test_missing_keys_and_bad_toml(tmp_path):
    with pytest.raises(ValueError, match=r"missing required key\(s\) \['episodes'\]"):
        config_from_dict({"task": "rkhs", "algorithm": "rhc_ucrl"})
    bad = tmp_path / "bad.toml"
    bad.write_text("task = \n")
    with pytest.raises(ValueError, match="is not valid TOML"):
        load_config(bad)
    cfg = config_from_dict(base() | {"lam": 3})  # an int where a float is expected is fine
    assert cfg.lam == 3.0 and math.isfinite(cfg.lam)


def test_a_base_config_is_the_parent_with_the_childs_keys_over_it(tmp_path):
    (tmp_path / "parent.toml").write_text(TINY.read_text() + "\n[planner.options]\ntie_break = 2\n")
    (tmp_path / "runs").mkdir()
    # A child in a subfolder (its base is relative to it) changes a top-level key and one
    # key of two tables; a grandchild changes one more key.
    (tmp_path / "runs" / "child.toml").write_text(
        'base = "../parent.toml"\nalgorithm = "rh_ucrl"\n[model]\nlengthscale = 2.0\n'
        "[planner.options]\ntie_break_iters = 3\n"
    )
    (tmp_path / "runs" / "grandchild.toml").write_text('base = "child.toml"\nepisodes = 2\n')
    # The same run written out in full by hand.
    full = TINY.read_text().replace('algorithm = "rhc_ucrl"', 'algorithm = "rh_ucrl"')
    full = full.replace("episodes = 3", "episodes = 2").replace(
        "lengthscale = 0.5", "lengthscale = 2.0"
    )
    (tmp_path / "full.toml").write_text(
        full + "\n[planner.options]\ntie_break = 2\ntie_break_iters = 3\n"
    )
    got = load_config(tmp_path / "runs" / "grandchild.toml")
    assert got == load_config(tmp_path / "full.toml")
    assert got.model.outputscale == 1.0 and got.planner.options == {
        "tie_break": 2,
        "tie_break_iters": 3,
    }


def test_a_bad_base_is_named(tmp_path):
    (tmp_path / "a.toml").write_text('base = "b.toml"\nepisodes = 1\n')
    (tmp_path / "b.toml").write_text('base = "a.toml"\n')
    with pytest.raises(ValueError, match="returns to a file already in the chain"):
        load_config(tmp_path / "a.toml")
    (tmp_path / "c.toml").write_text('base = "missing.toml"\n')
    with pytest.raises(FileNotFoundError, match=r"base of c.toml: .*missing.toml does not exist"):
        load_config(tmp_path / "c.toml")
    (tmp_path / "d.toml").write_text("base = 3\n")
    with pytest.raises(TypeError, match="base must be a path string"):
        load_config(tmp_path / "d.toml")


def test_primal_dual_multiplier_follows_the_observed_violation():
    from gp_rhc.algorithms import make_algorithm
    from gp_rhc.envs import make
    from gp_rhc.seeding import generator

    cfg = load_config(TINY, algorithm="primal_dual", b=4.0)
    task = make(cfg.task, **cfg.task_options)
    algo = make_algorithm(task, cfg, cfg.b)
    traj = task.rollout(algo.policy, algo.adversary, n=1, generator=generator(0, 0))
    algo.observe(traj)
    expected = max(0.0, cfg.planner.dual_lr * (4.0 - float(traj.J_u)))
    assert algo.nu == pytest.approx(expected) and algo.nu > 0
    res = algo.plan(generator(0, 1))
    assert res.diagnostics["line9_iters"] == cfg.planner.iters


def test_progress_line_draws_the_bar():
    from gp_rhc.runner import progress_line

    row = {"episode": 3, "R_T": 1.5, "V_T": 0.25, "beta": 2.0, "seconds": 1.23}
    assert progress_line(row, 6, width=10) == (
        "[#####-----] 3/6  R_T=1.500  V_T=0.250  beta=2.000  (1.2 s)"
    )


def test_ensemble_and_recalibrated_beta_run_through_the_loop(tmp_path):
    cfg = load_config(
        TINY,
        model={"kind": "ensemble", "members": 3, "epochs": 20},
        beta={"schedule": "recalibrated", "target": 0.9},
    )
    run(cfg, tmp_path)
    r = rows(tmp_path)
    assert len(r) == cfg.episodes
    assert all(math.isnan(float(x["info_gain"])) for x in r)  # no kernel: unknown
    betas = [float(x["beta"]) for x in r]
    assert betas[0] == 1.0 and betas[1] != 1.0  # refitted on each episode's held-out data
    assert all(0.0 <= float(x["coverage"]) <= 1.0 for x in r)


def test_regret_scores_a_best_response_not_the_played_adversary():
    """The played adversary is planted to help the agent; the ledger's robust J_r (and so
    the regret) must be the minimum over adversaries, checked against an exhaustive
    33 x 33 grid of affine adversaries on the true f with the same noise."""
    from gp_rhc.algorithms import make_algorithm
    from gp_rhc.envs import make
    from gp_rhc.hallucination import CommonNoise
    from gp_rhc.oracles import grid_solution, parameter_grid
    from gp_rhc.runner import Comparator, evaluate_episode
    from gp_rhc.seeding import generator

    cfg = load_config(TINY)
    task = make(cfg.task, **cfg.task_options)
    algo = make_algorithm(task, cfg, cfg.b)
    values = torch.linspace(-4, 4, 33, dtype=torch.float64)
    gen = generator(0, 0)
    noise = CommonNoise.draw(task, cfg.ledger.eval_particles, generator(0, 0))
    grid = grid_solution(
        task,
        algo.policy,
        algo.adversary,
        algo.policy.vector()[None],
        parameter_grid(algo.adversary, values),
        noise,
    )
    helpful = int(grid.J_r[0].argmax())  # the adversary that helps the agent most
    algo.adversary.set_vector(grid.adversary_thetas[helpful])
    traj = task.rollout(algo.policy, algo.adversary, n=1, generator=generator(9, 9))
    row = evaluate_episode(task, algo, traj, cfg.b, Comparator(algo.policy, "self"), cfg, gen)
    grid_min = float(grid.J_r[0].min())
    assert row["J_r"] == pytest.approx(float(grid.J_r[0].max()))  # the played pair
    assert row["robust_J_r"] <= grid_min + 1e-6 < row["J_r"] - 0.1
    assert row["robust_J_r"] >= grid_min - 0.05
    # the comparator is the same policy, scored by the same protocol: regret exactly 0
    assert row["regret"] == 0.0 and row["oracle_J_r"] == row["robust_J_r"]


def test_an_infeasible_oracle_is_flagged_from_config_to_figure(tmp_path, capsys):
    """b = H = 5 asks for u = 1 at every step against the worst adversary: no policy
    reaches it. `gp-rhc check` says so, and so do the ledger, summary.json, the RESULTS
    table and the bounds figure."""

    from gp_rhc.cli import main

    cfg = tmp_path / "run.toml"
    cfg.write_text(TINY.read_text().replace("b = 2.0", "b = 5.0"))
    assert main(["check", str(cfg)]) == 1
    assert "feasible: NO" in capsys.readouterr().out
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        f'base = "{cfg}"\nout = "{tmp_path / "out"}"\nseeds = [0]\nalgorithms = ["rhc_ucrl"]\n'
        "audit = {particles = 2, minmax_iters = 5, lsigma_points = 50}\n"
    )
    assert main(["sweep", str(sweep)]) == 0
    (cell,) = (tmp_path / "out").glob("rkhs_*")
    summary = json.loads((cell / "summary.json").read_text())
    assert summary["oracle_feasible"] is False and summary["oracle_robust_utility"] < 5.0
    assert all(r["oracle_feasible"] == "False" for r in rows(cell))
    summarize = summarize_module()
    assert "0/1 **(regret against the least-infeasible)**" in summarize.summarize(tmp_path / "out")
    bounds = (tmp_path / "out" / "figures" / "bounds.csv").read_text()
    assert "[oracle infeasible in 100% of episodes]" in bounds


def test_a_run_without_an_oracle_reports_its_oracle_as_unknown():
    """``ledger.oracle = false``: the RESULTS table's oracle cells say unknown, never
    "0/N feasible (regret against the least-infeasible)"."""
    summarize = summarize_module()
    summaries = [{"b": 2.0, "oracle_robust_reward": None, "oracle_feasible": None}] * 2
    cells = summarize.oracle_cells(summaries, [])
    assert "unknown (no oracle)" in cells and "least-infeasible" not in cells


def test_the_results_table_says_where_pi_star_came_from():
    """One pi* shared by three runs (best of 5 solves), another by one run (one solve)."""
    summarize = summarize_module()
    shared = {"oracle_feasible": True, "oracle_seed": 0, "oracle_solves": 5}
    shared["oracle_source"] = "gradient, seed 3"
    own = {"oracle_feasible": False, "oracle_seed": 7, "oracle_source": "grid"}  # no key: 1
    text = summarize.oracle_provenance([shared] * 3 + [own])
    assert text == (
        "pi*: best of 5 solves (seeds 0-4): gradient, seed 3 (3 runs); "
        "one solve (seed 7): grid (1 run)."
    )


def test_seeds_share_one_oracle_through_a_shared_folder(tmp_path, monkeypatch):
    """With ``ledger.oracle_seed`` the runs of other seeds take pi* from the shared
    folder instead of solving it again, and the pi* they take is the one the oracle
    seed's own run solves; without it each seed solves its own; a shared file of other
    inputs is refused."""
    import gp_rhc.runner as runner
    from gp_rhc.integrity import IntegrityError

    solves = []
    solve = runner.solve_oracle
    monkeypatch.setattr(runner, "solve_oracle", lambda *a: solves.append(1) or solve(*a))
    shared = tmp_path / "oracles"

    def oracle_of(name, seed, **ledger):
        cfg = load_config(TINY, seed=seed, episodes=1, ledger=ledger or None)
        summary = run(cfg, tmp_path / name, shared_oracles=shared if ledger else None)
        return summary, torch.load(tmp_path / name / "oracle.pt", weights_only=False)

    _, reference = oracle_of("seed3", 3)  # the oracle seed's own run, nothing shared
    summaries, records = zip(
        *(oracle_of(f"s{seed}", seed, oracle_seed=3) for seed in (0, 1)), strict=True
    )
    assert len(solves) == 2  # the reference and seed 0 solved; seed 1 took seed 0's
    for summary, record in zip(summaries, records, strict=True):
        assert summary["oracle_seed"] == 3
        assert record["robust_reward"] == reference["robust_reward"]
        for key, value in reference["policy"].items():
            assert torch.equal(record["policy"][key], value)
    own, _ = oracle_of("s1_own", 1, oracle_seed=1)  # other inputs: solved again
    assert len(solves) == 3 and own["oracle_seed"] == 1
    (pooled,) = [p for p in shared.iterdir() if p.name == f"oracle_{records[0]['oracle_key']}.pt"]
    torch.save({**torch.load(pooled, weights_only=False), "config_hash": "other"}, pooled)
    with pytest.raises(IntegrityError, match="shared oracle"):
        oracle_of("s2", 2, oracle_seed=3)


def test_pi_star_is_the_best_of_ledger_oracle_solves(tmp_path):
    """``ledger.oracle_solves = 3``: three solves, of seeds oracle_seed, +1 and +2, each the
    solve a run of that seed makes alone (seed 3's values and answer agree with its own
    solve), and pi* is the answer best on the fresh selection noise: seed 3's, not seed
    4's, whose value on its own noise is the largest (3.03 against 2.93; a hand-checked
    outcome of these seeds). A planner over a finite class refuses the key."""
    from gp_rhc.envs import make
    from gp_rhc.runner import oracle_summary, solve_oracle

    weak = {"grid_points": 0, "oracle_iters": 2, "oracle_restarts": 1}  # solves that differ

    def solve(seed, solves):
        cfg = load_config(
            TINY, b=1.8, ledger={**weak, "oracle_seed": seed, "oracle_solves": solves}
        )
        return solve_oracle(make(cfg.task, **cfg.task_options), cfg, 1.8)

    best, alone = solve(2, 3), solve(3, 1)
    assert [v[0] for v in best["solve_values"]] == [2, 3, 4]
    assert best["solve_values"][1] == alone["solve_values"][0]
    assert len({v[1] for v in best["solve_values"]}) == 3  # the solves found different answers
    assert max(best["solve_values"], key=lambda v: v[1])[0] == 4
    assert best["source"] == "gradient, seed 3" and best["solves"] == 3
    assert oracle_summary(best)["oracle_solves"] == 3
    for key, value in alone["policy"].items():
        assert torch.equal(best["policy"][key], value)
    with pytest.raises(ValueError, match="`ledger.oracle_solves` = 2: planner 'exact'"):
        load_config(TINY, planner={"kind": "exact"}, ledger={"oracle_solves": 2})


def test_ledger_oracle_polish_refines_pi_star_by_the_ledgers_protocol(tmp_path):
    """``ledger.oracle_polish = 6`` after a weak solve (2 steps, 1 start): pi* is the
    polished agent (its source says so, and it scored the searched agents too), it is at
    least as good as the unpolished pi* when both are scored together on fresh noise
    (an independent scoring, not the polish's own), and the key enters pi*'s inputs only
    when set (the runs written before it existed keep their hash)."""
    from gp_rhc.envs import make
    from gp_rhc.hallucination import CommonNoise
    from gp_rhc.oracles import score_candidates
    from gp_rhc.policies import adversary_policy, agent_policy
    from gp_rhc.runner import oracle_inputs, solve_oracle

    weak = {"grid_points": 0, "oracle_iters": 2, "oracle_restarts": 1, "oracle_seed": 0}
    plain = load_config(TINY, b=1.8, ledger=weak)
    polish = load_config(TINY, b=1.8, ledger={**weak, "oracle_polish": 6})
    task = make(plain.task, **plain.task_options)
    before, after = solve_oracle(task, plain, 1.8), solve_oracle(task, polish, 1.8)
    assert after["source"] == "gradient, polished" and before["source"] == "gradient"
    assert before["candidates"] < after["candidates"] <= before["candidates"] + 6 * 16
    policies = []
    for record in (before, after):
        policies.append(agent_policy(task))
        policies[-1].load_state_dict(record["policy"])
    noise = CommonNoise.draw(task, 32, torch.Generator().manual_seed(99))
    scored = [
        score_candidates(task, [p], adversary_policy(task), 1.8, noise, None, 4, torch.Generator())
        for p in policies
    ]
    print([(float(o.robust_reward.value), float(o.robust_utility.value)) for o in scored])
    assert float(scored[1].robust_reward.value) >= float(scored[0].robust_reward.value) - 1e-9
    assert "oracle_polish" not in plain.to_dict()["ledger"]
    assert oracle_inputs(plain, 1.8) != oracle_inputs(polish, 1.8)
    with pytest.raises(ValueError, match="`ledger.oracle_polish` = 3: planner 'exact'"):
        load_config(TINY, planner={"kind": "exact"}, ledger={"oracle_polish": 3})


def test_ledger_oracle_polish_margin_reaches_the_polish_and_needs_it(monkeypatch):
    """``ledger.oracle_polish_margin`` is handed to the polish, enters pi*'s inputs only
    when set, and without ``ledger.oracle_polish`` it is refused, naming both keys."""
    from gp_rhc.envs import make
    from gp_rhc.runner import oracle_inputs, solve_pi_star

    seen = []
    monkeypatch.setattr(
        "gp_rhc.runner.polish_pi_star", lambda *a, **kw: seen.append(kw["margin"]) or a[1]
    )
    weak = {"grid_points": 0, "oracle_iters": 1, "oracle_restarts": 1, "oracle_polish": 1}
    plain = load_config(TINY, b=1.8, ledger=weak)
    margin = load_config(TINY, b=1.8, ledger={**weak, "oracle_polish_margin": 2.0})
    task = make(plain.task, **plain.task_options)
    for cfg in (plain, margin):
        solve_pi_star(task, cfg, 1.8, 0)
    assert seen == [0.0, 2.0]
    assert "oracle_polish_margin" not in plain.to_dict()["ledger"]
    assert oracle_inputs(plain, 1.8) != oracle_inputs(margin, 1.8)
    with pytest.raises(ValueError, match="`ledger.oracle_polish_margin` = 2.0 has no effect"):
        load_config(TINY, ledger={"oracle_polish_margin": 2.0})


def best_and_worst_of_random_agents(task, b: float, k: int = 6):
    """Of k random agents N(0, 4 I), the best and the worst by robust J_r, each scored
    alone (best responses, 4 starts) on 64 noise sequences of seed 77: ((agent, value),
    (agent, value))."""
    from gp_rhc.hallucination import CommonNoise
    from gp_rhc.oracles import score_candidates
    from gp_rhc.policies import adversary_policy, agent_policy

    gen = torch.Generator().manual_seed(5)
    noise = CommonNoise.draw(task, 64, torch.Generator().manual_seed(77))
    scored = []
    for _ in range(k):
        agent = agent_policy(task)
        agent.set_vector(2 * torch.randn(agent.vector().numel(), generator=gen))
        o = score_candidates(task, [agent], adversary_policy(task), b, noise, None, 4, gen)
        scored.append((agent, float(o.robust_reward.value)))
    scored.sort(key=lambda x: x[1])
    return scored[-1], scored[0]


def test_a_switch_of_comparator_is_confirmed_on_a_larger_common_draw():
    """With ``ledger.switch_particles`` set, a played policy that beat the comparator on
    its episode's draw replaces it only if it beats it on a fresh common draw too. A copy
    of the comparator ties it there exactly (same noise, same starts), so it is refused
    and the cause says so; without the key it is taken. Of two agents 0.3 apart in robust
    J_r on an independent scoring (other noise and starts), the better one is confirmed
    against the worse and not the other way round."""
    import copy
    from types import SimpleNamespace

    from gp_rhc.envs import make
    from gp_rhc.runner import Comparator, make_algorithm, switch_comparator

    b = 0.0  # u >= 0: every agent is robustly feasible, the rule is about J_r
    cfg = load_config(TINY, ledger={"switch_particles": 32})
    task = make(cfg.task, **cfg.task_options)
    algo = make_algorithm(task, cfg, b)

    def episode(policy):
        return SimpleNamespace(episode=3, policy=policy, adversary=algo.adversary)

    start = Comparator(algo.policy, "oracle (planted)")
    row = {"regret": -0.1, "regret_cause": "oracle beaten"}
    twin = copy.deepcopy(algo.policy)
    kept, note = switch_comparator(task, row, episode(twin), start, b, cfg)
    assert kept is start and row["regret_cause"] == "beaten on its draw only"
    assert "not confirmed" in note
    plain = load_config(TINY)
    row = {"regret": -0.1, "regret_cause": "oracle beaten"}
    taken, _ = switch_comparator(task, row, episode(twin), start, b, plain)
    assert taken.policy is twin and taken.source == "played, episode 3"
    assert row["regret_cause"] == "oracle beaten"

    (best, high), (worst, low) = best_and_worst_of_random_agents(task, b)
    assert high - low > 0.3
    row = {"regret": -0.1, "regret_cause": "oracle beaten"}
    taken, _ = switch_comparator(task, row, episode(best), Comparator(worst, "w"), b, cfg)
    assert taken.policy is best and row["regret_cause"] == "oracle beaten"
    kept, _ = switch_comparator(task, row, episode(worst), Comparator(best, "b"), b, cfg)
    assert kept.policy is best and row["regret_cause"] == "beaten on its draw only"
    assert "switch_particles" not in plain.to_dict()["ledger"]  # old runs keep their hash


def test_the_run_loop_switches_only_where_the_larger_draw_confirms(tmp_path, monkeypatch):
    """pi* planted as the worst of six random agents, so the learner beats it (episodes 1,
    2 and 4 unpatched), and the confirmation of episode 2 turned down: an "oracle beaten"
    row hands the comparator to its episode's policy, the turned-down row says "beaten on
    its draw only" and leaves it, and summary.json lists the refused episodes."""
    import gp_rhc.runner as runner
    from gp_rhc.envs import make

    b = 0.0
    cfg = load_config(TINY, b=b, episodes=4, ledger={"switch_particles": 16})
    task = make(cfg.task, **cfg.task_options)
    _, (worst, _) = best_and_worst_of_random_agents(task, b)
    solve = runner.solve_oracle
    monkeypatch.setattr(
        runner, "solve_oracle", lambda *a: {**solve(*a), "policy": worst.state_dict()}
    )
    confirm = runner.confirm_switch

    def turn_down_episode_2(task, record, *a):
        return {**confirm(task, record, *a)} | ({"confirmed": False} if record.episode == 2 else {})

    monkeypatch.setattr(runner, "confirm_switch", turn_down_episode_2)
    run(cfg, tmp_path / "run")
    ledger = rows(tmp_path / "run")
    causes = [r["regret_cause"] for r in ledger]
    assert causes[:2] == ["oracle beaten", "beaten on its draw only"], causes
    for row, after in zip(ledger, ledger[1:], strict=False):
        if row["regret_cause"] == "oracle beaten":
            assert after["comparator"] == f"played, episode {row['episode']}"
        else:
            assert after["comparator"] == row["comparator"]
    refused = [int(r["episode"]) for r in ledger if r["regret_cause"] == "beaten on its draw only"]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["episodes_beaten_on_draw_only"] == refused


def test_a_given_pi_star_is_scored_not_solved_and_checked_at_load(tmp_path, monkeypatch):
    """``ledger.oracle_policy`` = the run's own first agent pi_1: nothing is solved, the
    ledger's comparator is that agent, so episode 1's regret is exactly 0 (one policy, one
    protocol); its summary says "given" and leaves the binding gap unknown. A vector of
    the wrong length, booleans, or a solve's keys beside it are refused naming the key."""
    import gp_rhc.runner as runner
    from gp_rhc.envs import make
    from gp_rhc.runner import make_algorithm
    from gp_rhc.seeding import INIT_STREAM, generator

    cfg = load_config(TINY)
    task = make(cfg.task, **cfg.task_options)
    first = make_algorithm(task, cfg, cfg.b, generator(cfg.seed, INIT_STREAM)).policy.vector()
    given = load_config(TINY, episodes=2, ledger={"oracle_policy": first.tolist()})
    monkeypatch.setattr(runner, "solve_pi_star", lambda *a: pytest.fail("pi* was solved"))
    summary = run(given, tmp_path / "run")
    ledger = rows(tmp_path / "run")
    assert float(ledger[0]["regret"]) == 0.0
    assert ledger[0]["oracle_J_r"] == ledger[0]["robust_J_r"]
    assert summary["oracle_source"] == "given (ledger.oracle_policy)"
    assert math.isnan(summary["binding_gap"])
    table = summarize_module().summarize(tmp_path)
    assert "pi*: not solved, scored on the oracle stream of seed 0: given" in table
    assert "| unknown | 0 |" in table  # the binding gap, then no episode of pi* beaten
    assert "oracle_policy" not in cfg.to_dict()["ledger"]
    n = first.numel()
    for ledger_table, message in (
        ({"oracle_policy": [0.1] * (n + 1)}, f"must be {n} finite numbers"),
        ({"oracle_policy": [True] * n}, f"must be {n} finite numbers"),
        ({"oracle_policy": [0.1] * n, "oracle_solves": 2}, "`ledger.oracle_solves` = 2"),
        ({"oracle_policy": [0.1] * n, "oracle": False}, "`ledger.oracle` = False"),
    ):
        with pytest.raises(ValueError, match=re.escape(message)):
            load_config(TINY, ledger=ledger_table)
