"""Each played policy of a paper-code Pendulum run, over many random starts.

A logged episode is one start state drawn as Gymnasium draws it (th ~ U[-pi, pi], thdot ~
U[-1, 1]): the same policy can swing up from one start and not from another, so one
episode's logged reward and cost say little about the policy. This script replays each
episode's pair (pi_t, pibar_t, from the run's ``played/`` records) on the true f from
``--starts`` fresh starts and prints, per episode, the mean logged reward and logged cost
(the published code's units) with their standard errors, and the share of starts that meet
the target (logged reward >= -100 and cost <= 60). The published curves are rolling means
over episodes, each of one start, so the mean over starts is the like-for-like reading.
A last row, "next", replays the pair the run planned after its last episode (from
``checkpoint.pt``: the learner's policy on all its data, e.g. 2,000 transitions).

A second table tells the model's error from the planner's: the "next" pair replayed from
the same starts and noise on the true f and on the final GP's mean (no hallucination),
and the share of starts where the two agree on reaching the target. Where they agree, a
pair that misses the target misses it on the model too: line 9 did not find a better
agent, the data did not mislead it.

A third table gives line 9's own value L^(o) = J_r^(o) - lam [b - J_u^(o)]_+ at each plan
(`line9_values`): on the paper-code Pendulum J_r <= H = 200, so L > 0 says the planned
agent's optimistic utility is within 200 / lam of b, and L far below 0 that line 9 found
no agent near feasible even on the optimistic model.

Run: ``python experiments/pendulum_paper_code/over_starts.py FOLDER [FOLDER ...]
[--starts N]`` (N = 200 by default; a few seconds a run).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import torch

from gp_rhc.audit import ledger_episodes
from gp_rhc.config import read_run_config
from gp_rhc.envs import make
from gp_rhc.hallucination import CommonNoise, HallucinatedModel, rollout_path, true_step
from gp_rhc.integrity import config_hash
from gp_rhc.records import read_records
from gp_rhc.runner import load_ended_run

TARGET_REWARD, TARGET_COST = -100.0, 60.0


def meets_target(reward, cost):
    """Whether a logged reward and cost (numbers, or tensors of one shape, elementwise)
    meet the target: reward >= -100 and cost <= 60."""
    return (reward >= TARGET_REWARD) & (cost <= TARGET_COST)


def at_target(task, traj) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The logged reward [n] and cost [n] of ``traj``'s episodes, and which meet the target."""
    reward, cost = task.logged_reward(traj), task.logged_cost(traj)
    return reward, cost, meets_target(reward, cost)


def final_algorithm(folder: Path):
    """The algorithm in the run's ``checkpoint.pt`` (its model, the pair planned after the
    last episode), checked against the run's ``config.json`` (``load_ended_run``), or
    None without one."""
    return load_ended_run(folder)[0] if (folder / "checkpoint.pt").exists() else None


def model_against_truth(algo, starts: int, seed: int = 11) -> dict:
    """The pair ``algo`` planned after the run's last episode (``final_algorithm``) from
    ``starts`` starts on common noise, on the true f and on the final GP's mean: the mean
    logged reward and cost of each, and the share of starts where both agree on the
    target."""
    task = algo.task
    noise = CommonNoise.draw(task, starts, torch.Generator().manual_seed(seed))
    mean_model = HallucinatedModel(task, algo.model, 1.0, noise, mean_only=True)
    steps = {"true": true_step(task, noise), "model": mean_model.step(lambda z: 0.0)}
    row, hits = {}, []
    for name, step in steps.items():
        with torch.no_grad():
            traj = rollout_path(task, algo.policy, algo.adversary, step, noise)
        reward, cost, hit = at_target(task, traj)
        row |= {f"{name}_reward": float(reward.mean()), f"{name}_cost": float(cost.mean())}
        hits.append(hit)
    return row | {"agree": float((hits[0] == hits[1]).double().mean())}


def line9_values(folder: Path) -> list[float]:
    """Line 9's value L^(o) (``line9_L``) of each plan of the run in ``folder``, in order:
    the plan of pair 1 (the warm-up's, from episode 1's record; left out without a
    warm-up, whose pair 1 is not planned), then the plan after each episode (the ledger's
    rows: row t holds the plan of pair t + 1)."""
    cfg = read_run_config(folder)
    rows = ledger_episodes(folder)
    records = read_records(folder, min(1, len(rows)), config_hash(cfg.to_dict()))
    first = [records[0].diagnostics["line9_L"]] if records and cfg.warmup_episodes else []
    return [float(v) for v in first] + [float(rows[t]["line9_L"]) for t in sorted(rows)]


def over_starts(
    folder: Path, starts: int, seed: int = 11, algo=None, with_next: bool = True
) -> list[dict]:
    """Per episode of the run in ``folder``: the mean and standard error of the logged
    reward and cost of its played pair over ``starts`` true episodes, and the share of
    them at the target, and (``with_next``) a last row, "next", for the pair of ``algo``
    (by default the run's ``final_algorithm``, where it has one)."""
    cfg = read_run_config(folder)
    task = make(cfg.task, **cfg.task_options)
    if not hasattr(task, "logged_reward"):
        raise ValueError(f"{folder}: task {cfg.task!r} has no logged reward and cost")
    records = read_records(folder, len(ledger_episodes(folder)), config_hash(cfg.to_dict()))
    pairs = [(r.episode, r.policy, r.adversary) for r in records]
    algo = final_algorithm(folder) if algo is None and with_next else algo
    if with_next and algo is not None:
        pairs.append(("next", algo.policy, algo.adversary))
    rows = []
    for episode, policy, adversary in pairs:
        g = torch.Generator().manual_seed(seed)  # the same starts for every episode
        with torch.no_grad():
            traj = task.rollout(policy, adversary, starts, g)
        reward, cost, hit = at_target(task, traj)
        root_n = math.sqrt(starts)
        rows.append(
            {
                "episode": episode,
                "reward": float(reward.mean()),
                "reward_se": float(reward.std()) / root_n,
                "cost": float(cost.mean()),
                "cost_se": float(cost.std()) / root_n,
                "at_target": float(hit.double().mean()),
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folders", nargs="+", type=Path)
    parser.add_argument("--starts", type=int, default=200)
    args = parser.parse_args()
    if args.starts < 2:
        parser.error(f"--starts must be at least 2 (a standard error), got {args.starts}")
    for folder in args.folders:  # before any checkpoint is loaded
        missing = [n for n in ("config.json", "episodes.csv") if not (folder / n).is_file()]
        if missing:
            parser.error(f"{folder} is not a results folder with episodes: no {', '.join(missing)}")
    torch.set_num_threads(1)
    print("| run | episode | logged reward | logged cost | share of starts at the target |")
    print("|---|---|---|---|---|")
    algos = {folder: final_algorithm(folder) for folder in args.folders}  # loaded once
    for folder in args.folders:
        for row in over_starts(folder, args.starts, algo=algos[folder]):
            print(
                f"| {folder.name} | {row['episode']} | {row['reward']:.0f} ± "
                f"{row['reward_se']:.0f} | {row['cost']:.0f} ± {row['cost_se']:.0f} | "
                f"{row['at_target']:.2f} |"
            )
    print()
    print("| run | next pair on the true f | on the GP mean | starts where both agree |")
    print("|---|---|---|---|")
    for folder, algo in algos.items():
        if algo is not None:
            m = model_against_truth(algo, args.starts)
            print(
                f"| {folder.name} | {m['true_reward']:.0f} / {m['true_cost']:.0f} | "
                f"{m['model_reward']:.0f} / {m['model_cost']:.0f} | {m['agree']:.2f} |"
            )
    print("\n| run | line 9's L at each plan (pair 1, 2, ...) |")
    print("|---|---|")
    for folder in args.folders:
        values = ", ".join(f"{v:.0f}" for v in line9_values(folder))
        print(f"| {folder.name} | {values} |")


if __name__ == "__main__":
    main()
