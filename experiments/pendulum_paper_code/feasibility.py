"""Is b = 140 robustly feasible on the paper-code Pendulum? Value iteration says.

The experiment's threshold b = 140 (a cost of at most 60 steps with |th| > 0.5 in 200)
has never been certified: the oracle found by ES on the true f reaches a robust utility
of 47.8 (docs/experiments/pendulum_paper_code.md), which says only that *it* is
infeasible. This script computes, by value iteration over a grid of (angle, speed)
(``gp_rhc.value_iteration``), on the true f of the state-push variant, averaged over the
start distribution (th ~ U[-pi, pi], thdot ~ U[-1, 1]):

- the **game value** of J_u (and J_r): max_pi min_pibar over all Markov policies of both
  players; b above it is infeasible against an unrestricted state-feedback adversary, for
  every agent class;
- the **fixed-adversary value** against one affine adversary of the speed alone,
  abar = -tanh(k thdot) on both components (it pushes against the motion): max over all
  agent policies, an upper bound on the robust value against the affine adversary class
  the ledger's best responses search (that adversary is a member of it);

each at several grid sizes, so the change under refinement is visible. Both read the
utility the ledger scores (the sigmoid of ``smooth_cost = true``) and, in the last rows,
the indicator of the logged cost.

Run: ``python experiments/pendulum_paper_code/feasibility.py [--quick]`` (about 15
minutes on one core; ``--quick`` runs the two smallest grids only, about a minute).
"""

from __future__ import annotations

import argparse
import time

import torch

from gp_rhc.envs import make
from gp_rhc.policies import adversary_policy
from gp_rhc.value_iteration import fixed_adversary_value, game_value

B = 140.0


def against_the_motion(task, k: float = 10.0):
    """abar = -tanh(k thdot) on both components: an affine adversary of the speed."""
    adv = adversary_policy(task, features=[1])
    with torch.no_grad():
        adv.W.fill_(-k)
    return adv


def main(quick: bool) -> None:
    torch.set_num_threads(1)
    smooth = make("pendulum", variant="paper_code", smooth_cost=True)
    indicator = make("pendulum", variant="paper_code")
    grids = [(64, 3), (128, 3)] if quick else [(64, 3), (128, 3), (256, 3), (512, 3), (128, 5)]
    print("| value | utility | grid (angle x speed) | adversary levels | mean over starts | s |")
    print("|---|---|---|---|---|---|")
    rows = []
    for task, name in ((smooth, "sigmoid"), (indicator, "indicator")):
        for points, levels in grids if name == "sigmoid" else grids[:2]:
            t0 = time.perf_counter()
            v = game_value(task, "J_u", points, points, adversary_levels=levels)
            rows.append(
                ("game, J_u", name, points, levels, v.expected(task), time.perf_counter() - t0)
            )
        for points, _ in grids[:4]:
            if name == "indicator":
                break
            t0 = time.perf_counter()
            v = fixed_adversary_value(task, against_the_motion(task), "J_u", points, points)
            seconds = time.perf_counter() - t0
            rows.append(("-tanh(10 thdot), J_u", name, points, "-", v.expected(task), seconds))
        for label, utility, points, levels, value, seconds in rows:
            print(
                f"| {label} | {utility} | {points} x {points} | {levels} | {value:.1f} | "
                f"{seconds:.0f} |"
            )
        rows = []
    t0 = time.perf_counter()
    v = game_value(smooth, "J_r", 128, 128)
    seconds = time.perf_counter() - t0
    print(f"| game, J_r | - | 128 x 128 | 3 | {v.expected(smooth):.1f} | {seconds:.0f} |")
    print(f"\nb = {B:g}; game value of J_u minus b at the finest grid is the margin.")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the two smallest grids only")
    main(parser.parse_args().quick)
