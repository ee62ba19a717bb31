"""How good is a run's GP kernel? The run's data under its own kernel and under another
(a ``[model]`` table, say one printed by ``experiments/fit_kernel.py``), side by side.

For each kernel, the GP is conditioned on all of the run's transitions (its
``checkpoint.pt``) and scored two ways:

- **one-step error on pi*'s path**: at the states of ``--episodes`` true episodes of the
  run's pi* (``oracle.pt``) against a uniformly random adversary, from the task's starts,
  the mean |mu(z) - (f(z) - s)| per output (f noiseless) and the largest
  |mu - (f - s)| / sigma (calibration at beta = 1 needs at most 1);
- **pi*'s robust values on the mean**: min over pibar of J_r and J_u by the ledger's
  protocol (``runner.robust_values``), with the GP's posterior mean as the world
  (``oracles.mean_model_task``), beside the same on the true f. A mean far below the
  true f on J_u cannot certify b for an agent that meets it.

Run: ``python experiments/kernel_check.py RUN_FOLDER KERNEL.toml [--episodes 64]``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from gp_rhc.config import read_toml, with_model
from gp_rhc.envs.base import uniform_policy
from gp_rhc.hallucination import CommonNoise
from gp_rhc.models.base import build_model
from gp_rhc.oracles import mean_model_task
from gp_rhc.runner import load_ended_run, load_pi_star, robust_values
from gp_rhc.seeding import generator

PATH_STREAM, EVAL_STREAM = 11, 7  # pi*'s held-out path; the robust values' one draw


def one_step_errors(task, model, policy, episodes: int, gen: torch.Generator) -> dict:
    """Mean |mu - (f - s)| per output [p] and the largest |mu - (f - s)| / sigma (f - s the
    noiseless change), at the states of ``episodes`` true episodes of ``policy`` against a
    uniformly random adversary."""
    adversary = uniform_policy(task.adversary_low, task.adversary_high, gen)
    with torch.no_grad():
        traj = task.rollout(policy, adversary, n=episodes, generator=gen)
        z = traj.inputs.reshape(-1, task.input_dim)
        y = task.true_difference(z)  # the noiseless change: what mu estimates
        mu, sigma = model.predict(z)
    err = (mu - y).abs()
    return {
        "mean_abs_error": err.mean(0).tolist(),
        "max_error_over_sigma": float((err / sigma).max()),
    }


def check(folder: Path, kernel: dict, episodes: int = 64) -> dict:
    """The run's kernel and ``kernel`` (a ``[model]`` table) scored on the run's data.

    Returns:
        {"run": ..., "n": transitions, "true": (J_r, J_u) of pi* on f, and per kernel
        ("run kernel", "given kernel"): one-step errors and "on_mean": (J_r, J_u)}.
    """
    algo, cfg = load_ended_run(folder)
    given = with_model(cfg, kernel).model
    task = algo.task
    star = load_pi_star(folder, task, cfg)
    gen = generator(cfg.seed, EVAL_STREAM)
    noise = CommonNoise.draw(task, cfg.ledger.eval_particles, gen)
    state = gen.get_state()

    def robust(world) -> tuple[float, float]:
        ((J_r, J_u),) = robust_values(world, [star], algo.adversary, noise, cfg, state)
        return float(J_r.value), float(J_u.value)

    out = {"run": folder.name, "n": algo.model.n, "b": algo.b, "true": robust(task)}
    for name, m in (("run kernel", cfg.model), ("given kernel", given)):
        model = build_model(task, m, cfg.seed)
        model.set_data(algo.model.Z, algo.model.Y)
        out[name] = one_step_errors(task, model, star, episodes, generator(cfg.seed, PATH_STREAM))
        out[name]["on_mean"] = robust(mean_model_task(task, model))
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="a finished (or stopped) run folder")
    parser.add_argument("kernel", type=Path, help="a TOML file with a [model] table")
    parser.add_argument("--episodes", type=int, default=64, help="pi*'s held-out episodes")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    table = read_toml(args.kernel, "kernel file")
    if "model" not in table:
        raise SystemExit(f"{args.kernel}: no [model] table")
    r = check(args.folder, table["model"], args.episodes)
    print(
        f"{r['run']}: n = {r['n']}, b = {r['b']:g}; pi* on the true f: "
        f"robust J_r {r['true'][0]:.2f}, J_u {r['true'][1]:.2f}"
    )
    print(
        "| kernel | mean one-step error per output | max error / sigma | pi* on mean: J_r / J_u |"
    )
    print("|---|---|---|---|")
    for name in ("run kernel", "given kernel"):
        e = r[name]
        errs = ", ".join(f"{x:.2e}" for x in e["mean_abs_error"])
        print(
            f"| {name} | {errs} | {e['max_error_over_sigma']:.2f} | "
            f"{e['on_mean'][0]:.2f} / {e['on_mean'][1]:.2f} |"
        )


if __name__ == "__main__":
    main()
