"""The exact planner against gradient play: one episode's planning (lines 9 and 10) on the
theory experiment's RKHS world, at several model sizes, and gradient play's line-9 solve
error measured by the exact DP on the same model.

Both planners solve the same problem (the theory config: H = 10, b = 6, lam = 5, the
RKHS beta of the model) on an exact GP holding n true transitions drawn uniformly on the
operating box. The exact planner's time includes its certificate (the second solve at
half resolution). Run: ``python benchmarks/exact_planner.py`` (about two minutes).
"""

from __future__ import annotations

import time

import torch

from gp_rhc.algorithms.rhc_ucrl import build_schedule
from gp_rhc.algorithms.variants import variant
from gp_rhc.config import load_config
from gp_rhc.envs import make
from gp_rhc.models.base import build_model
from gp_rhc.planners import PlanningProblem, make_planner
from gp_rhc.policies import adversary_policy, agent_policy

SIZES = (0, 250, 1000)


def main() -> None:
    torch.set_num_threads(1)
    base = load_config("experiments/theory_rkhs/run.toml")
    task = make(base.task, **base.task_options)
    exact_cfg = load_config("experiments/theory_rkhs/run.toml", planner={"kind": "exact"})
    print(
        f"{'n':>6} {'exact s':>9} {'gradient s':>11} {'ratio':>7} {'line9 solve error':>18} "
        f"{'resolution gap':>15} {'grid exit':>10}"
    )
    for n in SIZES:
        model = build_model(task, base.model, 0)
        if n:
            Z = task.sample_box(n, torch.Generator().manual_seed(n))
            model.add_data(
                Z,
                task.true_difference(Z)
                + task.noise_std
                * torch.randn(
                    n, 1, generator=torch.Generator().manual_seed(1), dtype=torch.float64
                ),
            )
        beta = build_schedule(task, base)(model)
        problem = PlanningProblem(
            task,
            model,
            beta,
            base.lam,
            base.b,
            variant("rhc_ucrl"),
            torch.Generator().manual_seed(0),
        )
        times = {}
        results = {}
        for name, cfg in (("exact", exact_cfg), ("gradient", base)):
            planner = make_planner(task, cfg.planner, torch.Generator().manual_seed(0))
            pi, pibar = agent_policy(task), adversary_policy(task)
            pi.randomize(torch.Generator().manual_seed(2), 0.1)
            t0 = time.perf_counter()
            results[name] = planner.plan(problem, pi, pibar)
            times[name] = time.perf_counter() - t0
            if name == "exact":
                exact = planner
        best = results["exact"].diagnostics["line9_L"]
        error = best - exact.line9_score(problem, results["gradient"].policy)
        d = results["exact"].diagnostics
        print(
            f"{n:>6} {times['exact']:>9.2f} {times['gradient']:>11.2f} "
            f"{times['gradient'] / times['exact']:>7.2f} {error:>18.4f} "
            f"{d['resolution_gap']:>15.4f} {d['grid_exit']:>10.2f}"
        )
    print("ratio = gradient play's time / the exact planner's (above 1: the exact one is faster)")


if __name__ == "__main__":
    main()
