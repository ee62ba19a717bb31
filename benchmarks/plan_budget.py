"""A later plan's time at n = 2,000 under the paper-code config's budget and a smaller one.

Issue 15's target is one episode's planning (lines 9 and 10) of the 200-step Pendulum in
at most 60 s on one core with n = 2,000 transitions. Two configs of the same algorithm
(RHC-UCRL on the published observation attack, the lengthscale-4 GP, beta = 0.1, the ES
planner with keep_best, fresh draws, the eta floor and the 256-point subset posterior):

- ``observation_lengthscale4_first100.toml``: later plans of 40 ES rounds, 2 inner
  gradient steps a round, keep_best's fresh best responses of 10 steps;
- ``observation_lengthscale4_fast.toml``: 8 rounds, 1 inner step, responses of 3 steps.

Each is given the same ten 200-step episodes of random play (n = 2,000) and makes one
later plan (warm, as after its first; ``plan_breakdown.prepared``), the two alternately,
``repeats`` times; the table shows each config's fastest plan (the ledger's
``plan_seconds``: lines 9 and 10) and its line 9 part. Line 9's L is each plan's own
estimate (a smaller rescoring reads it less pessimistically), not a common score: whether
the smaller budget still learns is measured by whole runs (docs/experiments/
pendulum_paper_code.md), not here. Closing lines: ``fast_plan_seconds`` and
``plan_ratio`` (the 40-round plan's time over the fast one's).

Run: ``python benchmarks/plan_budget.py [repeats]`` (default 2; about 10 minutes on one
core).
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch
from plan_breakdown import prepared

FOLDER = Path(__file__).parents[1] / "experiments/pendulum_paper_code"
CONFIGS = {
    "40 rounds (first100)": FOLDER / "observation_lengthscale4_first100.toml",
    "8 rounds (fast)": FOLDER / "observation_lengthscale4_fast.toml",
}
TARGET = 60.0  # seconds a plan


def one_plan(config: Path) -> dict:
    """The diagnostics of one later plan of ``config``'s algorithm (module docstring)."""
    algorithm = prepared(None, config)
    return algorithm.plan(torch.Generator().manual_seed(0)).diagnostics


def main(repeats: int) -> None:
    torch.set_num_threads(1)
    plans = {name: [] for name in CONFIGS}
    for _ in range(repeats):  # alternately, so a burst of load falls on both
        for name, config in CONFIGS.items():
            plans[name].append(one_plan(config))
    best = {name: min(v, key=lambda d: d["plan_seconds"]) for name, v in plans.items()}
    print(f"n = 2000, one later plan, one thread, {repeats} repeat(s), the fastest shown\n")
    print("| budget | plan (s) | line 9 (s) | line 9's L (own estimate) | ES rounds | <= 60 s |")
    print("|---|---|---|---|---|---|")
    for name, d in best.items():
        met = "yes" if d["plan_seconds"] <= TARGET else "no"
        print(
            f"| {name} | {d['plan_seconds']:.1f} | {d['line9_seconds']:.1f} | "
            f"{d['line9_L']:.1f} | {d['line9_rounds']:.0f} | {met} |"
        )
    slow, fast = (best[name]["plan_seconds"] for name in CONFIGS)
    spread = {n: [round(d["plan_seconds"], 1) for d in v] for n, v in plans.items()}
    print(f"\nevery repeat's plan seconds: {spread}")
    print(f"fast_plan_seconds={fast:.1f}")
    print(f"plan_ratio={slow / fast:.2f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 2)
