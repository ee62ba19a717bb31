"""The environment demo: every task under fixed agent and adversary policies, on the true f.

Writes ``summary.csv`` (J_r, J_u with standard errors per task and policy pair),
``config.json`` and ``figures/demo_trajectories.png`` to the output folder.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import torch

from gp_rhc.envs import TASKS, make

AGENTS = {"zero": 0.0, "half": 0.5}
ADVERSARIES = {"low": -1.0, "zero": 0.0, "high": 1.0}


def _constant(low: torch.Tensor, high: torch.Tensor, level: float):
    """A constant policy at ``level`` in [-1, 1] of the way from the box's centre to its edge."""
    value = (low + high) / 2 + level * (high - low) / 2

    def policy(s: torch.Tensor) -> torch.Tensor:
        return value.to(s).expand(*s.shape[:-1], value.numel())

    return policy


def run_demo(out: Path, n: int = 32, seed: int = 0) -> list[dict]:
    """Roll out each task under each (agent, adversary) pair; write and return the rows."""
    out = Path(out)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    rows, curves = [], {}
    for name in TASKS:
        task = make(name)
        for agent_name, agent_level in AGENTS.items():
            agent = _constant(task.action_low, task.action_high, agent_level)
            for adv_name, adv_level in ADVERSARIES.items():
                adversary = _constant(task.adversary_low, task.adversary_high, adv_level)
                gen = torch.Generator().manual_seed(seed)
                traj = task.rollout(agent, adversary, n=n, generator=gen)
                se = n**-0.5
                rows.append(
                    {
                        "task": name,
                        "agent": agent_name,
                        "adversary": adv_name,
                        "J_r": float(traj.J_r.mean()),
                        "J_r_se": float(traj.J_r.std() * se),
                        "J_u": float(traj.J_u.mean()),
                        "J_u_se": float(traj.J_u.std() * se),
                        "b": task.b,
                        "H": task.horizon,
                    }
                )
                if agent_name == "half":
                    curves[(name, adv_name)] = traj.states[..., 0].mean(0)
    with open(out / "summary.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    config = {"n": n, "seed": seed, "tasks": {k: make(k).describe() for k in TASKS}}
    (out / "config.json").write_text(json.dumps(config, indent=2))
    _plot(curves, out / "figures" / "demo_trajectories.png", n)
    return rows


def _plot(curves: dict, path: Path, n: int) -> None:
    import math

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = sorted({name for name, _ in curves})  # every task the demo ran, any number
    cols = 3
    rows = math.ceil(len(names) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(12, 3 * rows), constrained_layout=True)
    for ax in axes.flat[len(names) :]:
        ax.set_visible(False)
    for ax, name in zip(axes.flat, names, strict=False):
        for adv in ADVERSARIES:
            ax.plot(curves[(name, adv)].numpy(), label=f"adversary {adv}")
        ax.set_title(f"{name}: agent 'half'")
        ax.set_xlabel("step h")
        ax.set_ylabel("mean first state component s[0]")
    axes.flat[0].legend(fontsize=8)
    fig.suptitle(f"True dynamics under constant agent and adversary policies ({n} episodes each)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
