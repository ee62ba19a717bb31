"""The exact planner against gradient play: one whole episode of the RKHS world (play,
ledger, line 8, lines 9 and 10) at several model sizes, and gradient play's line-9 solve
error measured by the exact DP on the same model.

Both algorithms run the same world and problem (H = 10, b = 6, lam = 5, the RKHS beta,
the ledger exact within the grid classes): the exact planner with the rates
experiment's settings (``experiments/rates/rkhs.toml``: 41 values per action, its
certificate, the second solve at half resolution, included), gradient play with the
theory experiment's budget (30 steps, 2 restarts, 8 particles), on an exact GP that
already holds n true transitions drawn uniformly on the operating box, with the
planner's previous solve done at that n (as in a run, where the episode before left its
grid posterior in place). The episode is
[`play_episode`][gp_rhc.runner.play_episode], the runner's own, with a comparator in the
ledger. Run: ``python benchmarks/exact_planner.py`` (about two minutes, one thread).
"""

from __future__ import annotations

import time

import torch

from gp_rhc.algorithms import make_algorithm
from gp_rhc.config import load_config
from gp_rhc.envs import make
from gp_rhc.planners import PlanningProblem
from gp_rhc.policies import agent_policy
from gp_rhc.runner import Comparator, play_episode

SIZES = (0, 250, 1000, 2000)
# the same RKHS world, b, lam, model and beta in both; the ledger exact within the grid
# classes in both (experiments/rates/rkhs.toml), gradient play with the theory budget
CONFIGS = {
    "exact": ("experiments/rates/rkhs.toml", {}),
    "gradient": (
        "experiments/theory_rkhs/run.toml",
        {"ledger": {"br_iters": 0, "br_restarts": 1, "grid_points": 9}},
    ),
}


def episode(kind: str, n: int):
    """(seconds of one episode, seconds of its planning, the algorithm after it)."""
    path, overrides = CONFIGS[kind]
    cfg = load_config(path, **overrides)
    task = make(cfg.task, **cfg.task_options)
    algo = make_algorithm(task, cfg, cfg.b, torch.Generator().manual_seed(0))
    if n:
        Z = task.sample_box(n, torch.Generator().manual_seed(n))
        noise = torch.randn(n, 1, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
        algo.model.add_data(Z, task.true_difference(Z) + task.noise_std * noise)
    algo.plan(torch.Generator().manual_seed(2))  # the solve of the episode before
    comparator = Comparator(agent_policy(task), "benchmark")
    plan = algo.plan
    spent = []

    def timed_plan(gen):
        t0 = time.perf_counter()
        out = plan(gen)
        spent.append(time.perf_counter() - t0)
        return out

    algo.plan = timed_plan
    t0 = time.perf_counter()
    play_episode(task, algo, 0, cfg.b, comparator, cfg, "benchmark")
    total = time.perf_counter() - t0
    algo.plan = plan
    return total, spent[0], algo


def main() -> None:
    torch.set_num_threads(1)
    episode("exact", 0)  # warm-up: one-off imports and caches stay out of the table
    print(
        f"{'n':>6} {'exact episode s':>16} {'(planning)':>11} {'gradient episode s':>19} "
        f"{'(planning)':>11} {'ratio':>7} {'line9 solve error':>18} {'resolution gap':>15}"
    )
    for n in SIZES:
        t_exact, p_exact, exact = episode("exact", n)
        t_grad, p_grad, grad = episode("gradient", n)
        # gradient play's choice scored by the exact DP on the same model and beta
        d = exact.last_plan.diagnostics
        error = d["line9_L"] - exact.planner.line9_score(problem_of(exact), grad.last_plan.policy)
        print(
            f"{n:>6} {t_exact:>16.3f} {p_exact:>11.3f} {t_grad:>19.2f} {p_grad:>11.2f} "
            f"{t_grad / t_exact:>7.1f} {error:>18.4f} {d['resolution_gap']:>15.4f}"
        )
    print("ratio = gradient play's episode time / the exact planner's")


def problem_of(algo) -> PlanningProblem:
    """The planning problem of the algorithm's last solve (its model, beta, weight)."""
    return PlanningProblem(
        algo.task, algo.model, algo.beta, algo.weight, algo.b, algo.variant, torch.Generator()
    )


if __name__ == "__main__":
    main()
