"""Is it the model or the planner that keeps a run from pi*? A probe of finished runs.

A run's regret can stay linear for two reasons: its data do not yet pin f down (the
model), or lines 9 and 10 do not find what the model already knows (the planner). This
probe separates them. From each ended run's ``checkpoint.pt`` (the GP on all the run's
data) it solves the oracle's problem eqn:opt, with the oracle's own method and scoring
(``runner.solve_pi_star``: gradient play from many restarts, best responses with
restarts), on the GP's **posterior mean** in place of the true f: the best agent of the
class if the mean were the world. Then three agents are scored on the **true** f by the
ledger's protocol (``runner.robust_values``: one batched best response per objective, on
one fresh draw of ``ledger.eval_particles`` noise sequences): the run's final played agent,
this mean-model optimum, and pi* (the run's ``oracle.pt``).

- mean-model optimum near pi* (robust J_r and J_u >= b): the data already suffice; the
  planner, not the model, keeps the run from pi*.
- mean-model optimum near the played agent, or infeasible: the model is what falls short
  (more data, or a better prior, before a planner can help).

The mean-model solve is a local search like the oracle's (``--restarts``, ``--iters``;
the ledger's by default), so "near the played agent" can also be that search failing:
its own value on the mean model is printed beside it.

Run: ``python experiments/model_or_planner.py FOLDER [FOLDER ...] [--restarts R]
[--iters I]`` (a run folder, or a sweep's ``out``: each ended run in it).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import torch

from gp_rhc.hallucination import CommonNoise
from gp_rhc.oracles import mean_model_task
from gp_rhc.plotting import load_runs
from gp_rhc.runner import load_ended_run, load_pi_star, oracle_seed, robust_values, solve_pi_star
from gp_rhc.seeding import generator

EVAL_STREAM = 7  # the fresh noise of the true-f scoring (one draw, every agent alike)


def probe(folder: Path, restarts: int | None, iters: int | None) -> dict:
    """The three agents' robust values on the true f for the run in ``folder``."""
    algo, cfg = load_ended_run(folder)
    star = load_pi_star(folder, algo.task, cfg)  # the run's own config, before the budget
    ledger = dataclasses.replace(
        cfg.ledger,
        oracle_restarts=restarts or cfg.ledger.oracle_restarts,
        oracle_iters=iters or cfg.ledger.oracle_iters,
    )
    cfg = dataclasses.replace(cfg, ledger=ledger)
    task, b = algo.task, algo.b
    found = solve_pi_star(mean_model_task(task, algo.model), cfg, b, oracle_seed(cfg))
    gen = generator(cfg.seed, EVAL_STREAM)
    noise = CommonNoise.draw(task, cfg.ledger.eval_particles, gen)
    agents = [algo.policy, found.policy, star]
    values = robust_values(task, agents, algo.adversary, noise, cfg, gen.get_state())
    names = ("played", "mean_optimum", "pi_star")
    out = {"run": folder.name, "n": algo.model.n, "b": b}
    for name, (J_r, J_u) in zip(names, values, strict=True):
        out[name] = (float(J_r.value), float(J_u.value))
    out["mean_optimum_on_mean"] = (
        float(found.robust_reward.value),
        float(found.robust_utility.value),
    )
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path)
    parser.add_argument("--restarts", type=int, default=None, help="the ledger's by default")
    parser.add_argument("--iters", type=int, default=None, help="the ledger's by default")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print(
        "| run | n | played: robust J_r / J_u | mean-model optimum: on the mean | "
        "on the true f | pi*: robust J_r / J_u | b |"
    )
    print("|---|---|---|---|---|---|---|")
    for folder in args.folders:
        for run in load_runs(folder):
            if not run.ended:
                print(f"(skipped: {run.progress}, not ended)")
                continue
            p = probe(run.folder, args.restarts, args.iters)
            cells = [
                f"{p[k][0]:.2f} / {p[k][1]:.2f}"
                for k in ("played", "mean_optimum_on_mean", "mean_optimum", "pi_star")
            ]
            print(
                f"| {p['run']} | {p['n']} | " + " | ".join(cells) + f" | {p['b']:g} |", flush=True
            )


if __name__ == "__main__":
    main()
