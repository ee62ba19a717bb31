"""Gradient play's backward passes: one pass of J_r + J_u against one pass per objective.

J_r (with eta_r) and J_u (with eta_u) are the two halves of one batched rollout
(``HallucinatedModel.J_pair``). Gradient play used to take one backward pass per
objective, each through the whole batched graph; with per-half views of the shared
players' parameters (``hallucination.HalfSplit``) one pass of J_r + J_u gives every
player's gradient of both. Both paths play the same iterations from the same players;
the table gives the seconds per iteration, the ratio, and the largest difference between
the two paths' final parameters (the same steps, up to rounding).

Rows: the 200-step paper-code Pendulum with the GP of ``benchmarks/planning_time.py``
(n = 2,000 random-action transitions, the subset posterior of 256 points, an RBF agent:
the evolution planner's inner solve and line 10), and CartPole at H = 50 with the exact GP
of ``experiments/cartpole/run.toml`` on 600 random-action transitions (affine players),
lines 9 and 10 of gradient play, 8 particles. Run: ``python benchmarks/gradient_play.py
[iters]`` (default 10; about 4 minutes on one core).
"""

from __future__ import annotations

import copy
import dataclasses
import sys
import time

import torch
from planning_time import transitions

from gp_rhc.envs import make
from gp_rhc.hallucination import CommonNoise, HallucinatedModel
from gp_rhc.models import ExactGPModel
from gp_rhc.models.planning import SubsetPosterior
from gp_rhc.policies import adversary_policy, agent_policy, eta_policy
from gp_rhc.solvers import evaluator, gradient_play, line9, line10, objectives_of, players_of


def play(hm, program, players0, iters: int, halves: bool) -> tuple[float, list[torch.Tensor]]:
    """Seconds per iteration of ``iters`` gradient-play rounds from copies of ``players0``
    (pi, adversary, etas), and the final parameters."""
    pi, adv, etas = copy.deepcopy(players0)
    program = dataclasses.replace(program, one_pass=halves)
    players = players_of(program, pi, adv, etas, 0.05)
    objectives = objectives_of(evaluator(hm, pi, adv, etas, program), program)
    t0 = time.perf_counter()
    gradient_play(players, objectives, "L", iters, tol=0.0)
    seconds = (time.perf_counter() - t0) / iters
    return seconds, [p.detach().clone() for pl in players for p in pl.policy.parameters()]


def problems():
    """(label, hallucinated model, agent kind, lam, b) of each row's task."""
    pendulum = make("pendulum", variant="paper_code", smooth_cost=True)
    Z, Y = transitions(pendulum, 10, seed=0)
    gp = ExactGPModel(5, 2, lengthscale=1.0, outputscale=0.25, noise=1e-4)
    gp.set_data(Z, Y)
    noise = CommonNoise.draw(pendulum, 8, torch.Generator().manual_seed(1))
    view = SubsetPosterior(gp, 256, 1e-3)
    yield (
        "Pendulum, H = 200, n = 2000",
        HallucinatedModel(pendulum, view, 1.0, noise),
        "rbf",
        50.0,
        140.0,
    )
    cartpole = make("cartpole", horizon=50)
    g = torch.Generator().manual_seed(0)
    low, high = cartpole.input_low, cartpole.input_high
    Zc = low + torch.rand(600, low.numel(), generator=g, dtype=torch.float64) * (high - low)
    s, a, abar = cartpole.split(Zc)
    gp = ExactGPModel(low.numel(), cartpole.state_dim, lengthscale=1.0, outputscale=0.1, noise=1e-4)
    gp.set_data(Zc, cartpole.dynamics(s, a, abar) - s)
    noise = CommonNoise.draw(cartpole, 8, torch.Generator().manual_seed(1))
    yield (
        "CartPole, H = 50, n = 600",
        HallucinatedModel(cartpole, gp, 1.0, noise),
        "affine",
        30.0,
        47.0,
    )


def main(iters: int) -> None:
    torch.set_num_threads(1)
    print(f"{iters} gradient-play iterations per path, one torch thread\n")
    print("| task | line | per objective, s/iter | one pass, s/iter | ratio | max param diff |")
    print("|---|---|---|---|---|---|")
    ratios = []
    for label, hm, kind, lam, b in problems():
        task, g = hm.task, torch.Generator().manual_seed(2)
        start = (
            agent_policy(task, kind).randomize(g, 0.3),
            adversary_policy(task).randomize(g, 0.3),
            {
                "eta_r": eta_policy(task).randomize(g, 0.3),
                "eta_u": eta_policy(task).randomize(g, 0.3),
            },
        )
        for line, program in ((9, line9(lam, b)), (10, line10(lam, b))):
            old, p_old = play(hm, program, start, iters, halves=False)
            new, p_new = play(hm, program, start, iters, halves=True)
            diff = max(float((a - c).abs().max()) for a, c in zip(p_old, p_new, strict=True))
            ratios.append(old / new)
            print(f"| {label} | {line} | {old:.3f} | {new:.3f} | {old / new:.2f} | {diff:.1e} |")
    print(f"\none_pass_vs_per_objective_min={min(ratios):.2f} max={max(ratios):.2f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 10)
