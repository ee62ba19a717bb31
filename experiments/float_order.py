"""How far the order of floating-point operations moves one plan (issue 15).

Gradient play (``solvers.play_round``) takes every player's gradients of J_r and J_u from
one backward pass of J_r + J_u through per-half parameter views of the players
(``hallucination.HalfSplit``), or from one backward pass per objective through the
players themselves. Both are exact: they differ only in the order of the floating-point
operations, and their values agree to about 1e-15 where a solve starts. This script
makes the first plan of a run config (the plan after the warm-up, on the run's own
warm-up data and generators) on each path and prints how the difference between the
two grows over the plan's gradient-play evaluations, and where the two planned pairs end
up on the true f.

A difference that grows from rounding to the size of the objective within one plan says
that the planned pair is not a function of the data to better than that: which seed of
an experiment succeeds is then one draw of the code's float order, and a rerun at other
code (or on another CPU) reads the count of successes, not which seeds.

Run: ``python experiments/float_order.py CONFIG [--seed S] [--rounds R] [--starts N]``
(``--rounds``: the ES planner's rounds of that first plan, ``planner.options.first_rounds``;
default the config's).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
from dataclasses import dataclass, field

import torch

from gp_rhc import solvers
from gp_rhc.algorithms.rhc_ucrl import make_algorithm
from gp_rhc.config import load_config
from gp_rhc.envs import make
from gp_rhc.hallucination import CommonNoise, true_J
from gp_rhc.planners.base import PlanResult
from gp_rhc.runner import warmup_data
from gp_rhc.seeding import INIT_STREAM, generator

TOLS = (1e-12, 1e-6, 1e-2)  # the sizes of difference whose first evaluation is reported


@dataclass
class Trace:
    """Every gradient-play evaluation of one plan, in order.

    Attributes:
        solve: the index of the solve (one call of ``objectives_of``) of each evaluation.
        values: (J_r, J_u) of each evaluation.
        one_pass: whether each evaluation declared the one-pass split (``solvers.SPLIT``).
    """

    solve: list[int] = field(default_factory=list)
    values: list[tuple[float, float]] = field(default_factory=list)
    one_pass: list[bool] = field(default_factory=list)


@contextlib.contextmanager
def traced(one_pass: bool):
    """Gradient play on the one-pass path (``one_pass``) or on one pass per objective,
    every evaluation recorded in the yielded `Trace`."""
    trace, original, solves = Trace(), solvers.objectives_of, [0]

    def objectives_of(evaluate, program):
        path = dataclasses.replace(program, one_pass=program.one_pass and one_pass)
        inner, index = original(evaluate, path), solves[0]
        solves[0] += 1

        def objectives() -> dict:
            vals = inner()
            trace.solve.append(index)
            trace.values.append((float(vals["J_r"].detach()), float(vals["J_u"].detach())))
            trace.one_pass.append(solvers.SPLIT in vals)
            return vals

        return objectives

    solvers.objectives_of = objectives_of
    try:
        yield trace
    finally:
        solvers.objectives_of = original


def first_plan(cfg, one_pass: bool) -> tuple[Trace, PlanResult]:
    """The plan after ``cfg``'s warm-up (the run's warm-up data, initial players and
    generators: ``runner.warmup_data``) on one gradient path, and its trace."""
    if not cfg.warmup_episodes:
        raise ValueError("warmup_episodes: the config has no warm-up; set it to 1 or more")
    task = make(cfg.task, **cfg.task_options)
    algo = make_algorithm(task, cfg, cfg.b, generator(cfg.seed, INIT_STREAM))
    traj, gen = warmup_data(task, cfg)
    with traced(one_pass) as trace:
        plan = algo.warm_up(traj, gen)
    return trace, plan


def relative_differences(a: Trace, b: Trace) -> list[float]:
    """Per evaluation, max over J_r and J_u of |a - b| / max(|b|, 1e-12), over the
    evaluations both traces hold (they hold the same number where both plans made the
    same solves)."""
    out = []
    for va, vb in zip(a.values, b.values, strict=False):
        out.append(max(abs(x - y) / max(abs(y), 1e-12) for x, y in zip(va, vb, strict=True)))
    return out


def first_above(diffs: list[float], tol: float) -> int | None:
    """The index (from 0) of the first difference above ``tol``, or None."""
    return next((k for k, d in enumerate(diffs) if d > tol), None)


def solve_rows(trace: Trace, diffs: list[float]) -> list[tuple[int, int, float, float, float]]:
    """Per solve of ``trace``: (solve, evaluations, its first, last and largest
    difference), over the evaluations ``diffs`` covers."""
    rows = []
    for s in sorted(set(trace.solve)):
        part = [d for d, sk in zip(diffs, trace.solve, strict=False) if sk == s]
        if part:
            rows.append((s, len(part), part[0], part[-1], max(part)))
    return rows


def pair_value(task, plan: PlanResult, starts: int) -> tuple[float, float]:
    """(J_r, J_u) of the planned pair on the true f over ``starts`` common draws."""
    noise = CommonNoise.draw(task, starts, torch.Generator().manual_seed(0))
    with torch.no_grad():
        J_r, J_u = true_J(task, plan.policy, plan.adversary, noise)
    return float(J_r.value), float(J_u.value)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("--seed", type=int, default=None, help="the run's seed")
    parser.add_argument("--rounds", type=int, default=None, help="ES rounds of the plan")
    parser.add_argument("--starts", type=int, default=200, help="true-f starts per pair")
    args = parser.parse_args(argv)
    overrides = {"seed": args.seed}
    if args.rounds is not None:
        overrides["planner"] = {"options": {"first_rounds": args.rounds}}
    cfg = load_config(args.config, **overrides)
    if args.rounds is not None and cfg.planner.kind != "evolution":
        raise SystemExit("--rounds: only the evolution planner has rounds; leave it out")
    torch.set_num_threads(1)
    traces, plans = {}, {}
    for name, one_pass in (("one pass", True), ("per objective", False)):
        traces[name], plans[name] = first_plan(cfg, one_pass)
    a, b = traces["one pass"], traces["per objective"]
    if not any(a.one_pass):
        raise SystemExit(
            f"{args.config}: its plan makes no gradient-play evaluation with the one-pass "
            "split (no gradient play, or one eta for J_r and J_u): both paths are the same"
        )
    diffs = relative_differences(a, b)
    print(f"{args.config}, seed {cfg.seed}: the first plan on both gradient paths")
    counts = f"{len(a.values)} (one pass), {len(b.values)} (per objective)"
    print(f"gradient-play evaluations: {counts}\n")
    print("| solve | evaluations | relative difference, first | last | largest |")
    print("|---|---|---|---|---|")
    rows = solve_rows(a, diffs)
    shown = next((k + 1 for k, r in enumerate(rows) if r[4] > TOLS[-1]), len(rows))
    for s, n, first, last, largest in rows[:shown]:
        print(f"| {s} | {n} | {first:.1e} | {last:.1e} | {largest:.1e} |")
    if rows[shown:]:
        rest = sorted(r[4] for r in rows[shown:])
        print(
            f"| {rows[shown][0]}-{rows[-1][0]} | {sum(r[1] for r in rows[shown:])} | | | "
            f"median {rest[len(rest) // 2]:.1e}, most {rest[-1]:.1e} |"
        )
    print()
    for tol in TOLS:
        k = first_above(diffs, tol)
        where = "never" if k is None else f"evaluation {k} (solve {a.solve[k]})"
        print(f"first difference above {tol:.0e}: {where}")
    task = make(cfg.task, **cfg.task_options)
    print(f"\n| path | line9_L | line10_L | true J_r | true J_u ({args.starts} starts) |")
    print("|---|---|---|---|---|")
    for name, plan in plans.items():
        d = plan.diagnostics
        J_r, J_u = pair_value(task, plan, args.starts)
        print(
            f"| {name} | {d.get('line9_L', math.nan):.6g} | {d.get('line10_L', math.nan):.6g} "
            f"| {J_r:.6g} | {J_u:.6g} |"
        )
    pa, pb = plans["one pass"], plans["per objective"]
    gap_pi = (pa.policy.vector() - pb.policy.vector()).abs().max().item()
    gap_adv = (pa.adversary.vector() - pb.adversary.vector()).abs().max().item()
    print(f"\nlargest parameter difference: agent {gap_pi:.3g}, adversary {gap_adv:.3g}")


if __name__ == "__main__":
    main()
