"""Is the swing-up in the model? ES from a random agent on the true f and on runs' GP means.

Where a paper-code Pendulum run fails, is it line 9's optimiser or the GP it plans on?
This script takes line 9's agent problem apart from everything else Algorithm 1 adds
(optimism, the adversary's steps, the etas, warm starts): maximise J_r - lam [b - J_u]_+
over the run's agent class (an RBF policy on the observation) with the adversary held at
the centre of its box, by the run's own ES settings (``planner.options`` pairs, sigma,
es_lr; ``planner.particles`` start states, drawn afresh each round as ``fresh_noise``
does; ``first_rounds`` rounds), from an agent drawn as a run's first one. Three readings:

1. ``--draws`` such searches on the **true** f: how often ES reaches the target from
   scratch when the model is exact (the count, with its 95% Clopper-Pearson interval).
2. For each run folder, the best of them (by mean logged reward) scored on the true f
   and on the run's final **GP mean** (``checkpoint.pt``: all the run's data):
   does the model credit a swing-up that works?
3. ``--model-draws`` searches on each run's GP mean (no hallucination), each scored on the
   true f and on that mean: does ES find on the model what it finds on f?

With ``--kernel FILE`` (a TOML file with a ``[model]`` table, e.g. one printed by
``experiments/held_out_kernel.py``) each run's data are conditioned on under that kernel
instead of the run's own: would another kernel have credited the swing-up on the same data?

Scores are the published code's units over ``--starts`` held-out starts (mean logged
reward / cost, and the share of starts at the target: logged reward >= -100, cost <= 60).
The mean is the exact posterior mean over all n points; its variance, unused, is a
64-point subset's (cheaper, ``SubsetPosterior``). How it could be wrong: one adversary
(the centre, not a best response); the runs' kernels as configured; few draws.

Run: ``python experiments/pendulum_paper_code/model_credit.py FOLDER [FOLDER ...]
[--draws K] [--model-draws M] [--starts N] [--kernel FILE]`` (on one core about 30 s a
draw on the true f and 3-8 minutes a draw on a GP mean at n = 2,000).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

import torch

from gp_rhc.algorithms.rhc_ucrl import initial_agent
from gp_rhc.config import read_toml, with_model
from gp_rhc.evolution import ESAscent, rectified_objective
from gp_rhc.hallucination import CommonNoise, HallucinatedModel, rollout_path, true_step
from gp_rhc.models.base import build_model
from gp_rhc.models.planning import SubsetPosterior
from gp_rhc.policies import adversary_policy, agent_policy
from gp_rhc.runner import load_ended_run

try:  # run as a script, this folder is on the path
    from over_starts import at_target, meets_target
    from to_target import rate_interval
except ImportError:  # imported as experiments.pendulum_paper_code.model_credit
    from experiments.pendulum_paper_code.over_starts import at_target, meets_target
    from experiments.pendulum_paper_code.to_target import rate_interval

StepOf = Callable[[CommonNoise], Callable]  # common noise -> the transition on it


def mean_step_of(task, model) -> StepOf:
    """The transition s' = s + mu(z) + noise of ``model``'s mean (no hallucination), for
    any common noise."""
    return lambda noise: HallucinatedModel(task, model, 1.0, noise, mean_only=True).step(
        lambda z: 0.0, noise
    )


def true_step_of(task) -> StepOf:
    """The true f's transition, for any common noise."""
    return lambda noise: true_step(task, noise)


def es_from_scratch(algo, cfg, step_of: StepOf, seed: int) -> torch.Tensor:
    """The agent [P] after the first plan's ES rounds (``first_rounds``, else ``rounds``)
    on J_r - lam [b - J_u]_+ (eqn:surrogate) under ``step_of``, from the agent a run of
    seed ``seed`` starts from, against the adversary at the centre of its box: ``algo``'s
    evolution planner's pairs, sigma and Adam step, each round on ``particles`` new start
    states and noise."""
    task, planner = algo.task, algo.planner
    generator = torch.Generator().manual_seed(seed)
    policy, adversary = initial_agent(task, cfg, generator), adversary_policy(task)
    es = ESAscent(policy.vector(), generator, planner.pairs, planner.sigma, planner.es_lr)
    for _ in range(planner.first_rounds or planner.rounds):
        noise = CommonNoise.draw(task, planner.config.particles, generator)
        es.step(rectified_objective(task, policy, adversary, step_of, noise, cfg.lam, cfg.b))
    return es.theta


def scored(task, cfg, theta: torch.Tensor, step_of: StepOf, starts: int) -> tuple:
    """(mean logged reward, mean logged cost, share at the target) of the agent ``theta``
    against the centre adversary under ``step_of``, over ``starts`` held-out starts."""
    policy, adversary = agent_policy(task, cfg.planner.policy), adversary_policy(task)
    policy.set_vector(theta)
    noise = CommonNoise.draw(task, starts, torch.Generator().manual_seed(99))
    with torch.no_grad():
        traj = rollout_path(task, policy, adversary, step_of(noise), noise)
    reward, cost, hit = at_target(task, traj)
    return float(reward.mean()), float(cost.mean()), float(hit.double().mean())


def cell(score: tuple) -> str:
    """A score as 'reward / cost (share)'."""
    return f"{score[0]:.0f} / {score[1]:.0f} ({score[2]:.2f})"


def data_model(run, cfg, kernel: dict | None):
    """The run's final GP, or (``kernel``: a ``[model]`` table, its keys over the run's
    own) a GP of that kernel on the same data."""
    if kernel is None:
        return run.model
    table = cfg.to_dict()["model"] | kernel
    model = build_model(run.task, with_model(cfg, table).model, cfg.seed)
    model.set_data(run.model.Z, run.model.Y)
    return model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folders", type=Path, nargs="+")
    parser.add_argument("--draws", type=int, default=8, help="ES searches on the true f")
    parser.add_argument("--model-draws", type=int, default=1, help="ES searches per GP mean")
    parser.add_argument("--starts", type=int, default=64)
    parser.add_argument("--kernel", type=Path, help="a TOML file with a [model] table")
    args = parser.parse_args()
    if args.draws < 1 or args.model_draws < 0 or args.starts < 1:
        parser.error("--draws and --starts take at least 1, --model-draws at least 0")
    kernel = None
    if args.kernel is not None:
        kernel = read_toml(args.kernel, "kernel file").get("model")
        if kernel is None:
            parser.error(f"--kernel {args.kernel}: no [model] table")
    torch.set_num_threads(1)
    runs = [load_ended_run(folder) for folder in args.folders]  # all checked first
    (algo, cfg), settings = runs[0], {(c.task, str(c.task_options)) for _, c in runs}
    if len(settings) > 1:
        parser.error(f"the folders' tasks differ ({sorted(settings)}); give runs of one task")
    task, f = algo.task, true_step_of(algo.task)
    rounds = algo.planner.first_rounds or algo.planner.rounds
    print(f"ES from a run's first agent, {rounds} rounds, centre adversary, {args.starts} starts")
    truth, t0 = [], time.perf_counter()
    for seed in range(args.draws):
        theta = es_from_scratch(algo, cfg, f, seed)
        truth.append((theta, scored(task, cfg, theta, f, args.starts)))
        print(f"  true f, draw {seed}: {cell(truth[-1][1])}", flush=True)
    k, n = sum(meets_target(*score[:2]) for _, score in truth), len(truth)
    low, high = rate_interval(k, n)
    seconds = time.perf_counter() - t0
    print(f"true f: {k} of {n} reach the target, 95% [{low:.2f}, {high:.2f}]; {seconds:.0f} s")
    best, best_on_f = max(truth, key=lambda row: row[1][0])  # by mean logged reward
    print(
        "\n| run | f's swing-up on f | on the run's GP mean | draw "
        "| ES on the GP mean: on f | on the mean | seconds |"
    )
    print("|---|---|---|---|---|---|---|")
    for folder, (run, run_cfg) in zip(args.folders, runs, strict=True):
        model = data_model(run, run_cfg, kernel)
        mean = mean_step_of(task, SubsetPosterior(model, 64))
        credit = [cell(best_on_f), cell(scored(task, cfg, best, mean, args.starts))]
        if not args.model_draws:
            print("| " + " | ".join([folder.name, *credit, "-", "-", "-", "-"]) + " |")
        for seed in range(args.model_draws):
            t0 = time.perf_counter()
            theta = es_from_scratch(run, run_cfg, mean, seed)
            scores = [cell(scored(task, cfg, theta, step, args.starts)) for step in (f, mean)]
            cells = [folder.name, *credit, seed, *scores, f"{time.perf_counter() - t0:.0f}"]
            print("| " + " | ".join(map(str, cells)) + " |", flush=True)


if __name__ == "__main__":
    main()
