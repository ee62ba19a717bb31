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

Run: ``python experiments/pendulum_paper_code/over_starts.py FOLDER [FOLDER ...]
[--starts N]`` (N = 200 by default; a few seconds a run).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import torch

from gp_rhc.audit import ledger_episodes
from gp_rhc.config import config_from_dict
from gp_rhc.envs import make
from gp_rhc.integrity import config_hash
from gp_rhc.records import read_records

TARGET_REWARD, TARGET_COST = -100.0, 60.0


def over_starts(folder: Path, starts: int, seed: int = 11) -> list[dict]:
    """Per episode of the run in ``folder``: the mean and standard error of the logged
    reward and cost of its played pair over ``starts`` true episodes, and the share of
    them at the target."""
    cfg = config_from_dict(json.loads((folder / "config.json").read_text()))
    task = make(cfg.task, **cfg.task_options)
    if not hasattr(task, "logged_reward"):
        raise ValueError(f"{folder}: task {cfg.task!r} has no logged reward and cost")
    records = read_records(folder, len(ledger_episodes(folder)), config_hash(cfg.to_dict()))
    pairs = [(r.episode, r.policy, r.adversary) for r in records]
    if (folder / "checkpoint.pt").exists():
        algo = torch.load(folder / "checkpoint.pt", weights_only=False)["algorithm"]
        pairs.append(("next", algo.policy, algo.adversary))
    rows = []
    for episode, policy, adversary in pairs:
        g = torch.Generator().manual_seed(seed)  # the same starts for every episode
        with torch.no_grad():
            traj = task.rollout(policy, adversary, starts, g)
        reward, cost = task.logged_reward(traj), task.logged_cost(traj)
        hit = (reward >= TARGET_REWARD) & (cost <= TARGET_COST)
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
    torch.set_num_threads(1)
    print("| run | episode | logged reward | logged cost | share of starts at the target |")
    print("|---|---|---|---|---|")
    for folder in args.folders:
        for row in over_starts(folder, args.starts):
            print(
                f"| {folder.name} | {row['episode']} | {row['reward']:.0f} ± "
                f"{row['reward_se']:.0f} | {row['cost']:.0f} ± {row['cost_se']:.0f} | "
                f"{row['at_target']:.2f} |"
            )


if __name__ == "__main__":
    main()
