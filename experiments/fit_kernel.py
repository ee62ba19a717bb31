"""Fit a GP kernel by marginal likelihood on a finished run's data, and print it as the
``[model]`` table of a config that keeps it fixed (theory/README.md choice 66).

A fixed kernel is what the theory assumes (f in the RKHS of a known kernel, one
confidence set for the whole run), but a guessed one can be far from the data: on
CartPole one lengthscale of 1 for all inputs makes the posterior mean 10-30 times less
accurate than the marginal-likelihood kernel (docs/experiments/cartpole.md). This script
takes the transitions of a pilot run (its ``checkpoint.pt``; the first
``--transitions`` of them), refits the run's kernel family with ``model.hyper =
"fitted"`` (one start of botorch's ``fit_gpytorch_mll``, from the run's own
hyperparameters), and prints lengthscales [p][d], outputscales [p] and noise variances [p]
with the data they came from. A learner's seeds should not include the pilot's seed.
``--kernel rbf_angles --angles I ...`` fits the kernel periodic in those inputs of z
instead of the run's family (theory/README.md choice 68); the fit starts from the run's
hyperparameters.

Run: ``python experiments/fit_kernel.py RUN_FOLDER [--transitions N] [--kernel NAME]
[--angles I ...]``
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import torch

from gp_rhc.config import read_run_config, with_model
from gp_rhc.models.base import build_model
from gp_rhc.models.exact import ExactGPModel
from gp_rhc.runner import load_ended_run


def fit_kernel(
    folder: Path, transitions: int | None = None, kernel: str | None = None, angles=None
) -> tuple[dict, int]:
    """The marginal-likelihood kernel on the run's first ``transitions`` transitions.

    Args:
        folder: a finished (or stopped) run with an exact GP.
        transitions: the first n transitions (None: all).
        kernel: the family to fit (None: the run's ``model.kernel``).
        angles: ``rbf_angles``: the angle inputs of z (None: the run's ``model.angles``,
            else the task's).

    Returns:
        ({"kernel": name, "lengthscale": [p][d] ([p][d + k] with k angles: the
        embedding's), "outputscale": [p], "noise": [p]}, plus "angles" where given;
        transitions used).

    Raises:
        ValueError: the run's model is not an exact GP, it holds fewer transitions, the
            kernel or angles are not valid for the task, or the fit failed.
    """
    algo, cfg = load_ended_run(folder)
    model, m = algo.model, cfg.model
    if not isinstance(model, ExactGPModel):
        raise ValueError(f"{folder}: model.kind = {m.kind!r}; the fit needs an exact GP")
    n = model.n if transitions is None else transitions
    if not 0 < n <= model.n:
        raise ValueError(f"--transitions {n}: {folder} holds {model.n} transitions")
    family = {"kernel": m.kernel if kernel is None else kernel}
    if angles is not None:
        family["angles"] = list(angles)
    try:  # checked as a config: the kernel's name, the angles and the start's shapes
        m = with_model(cfg, cfg.to_dict()["model"] | family).model
    except ValueError as err:
        raise ValueError(f"--kernel/--angles: {err}") from None
    fitted = build_model(algo.task, dataclasses.replace(m, hyper="fitted"), 0)  # empty
    from botorch.exceptions.errors import ModelFittingError

    try:
        fitted.set_data(model.Z[:n], model.Y[:n])
    except ModelFittingError as err:
        raise ValueError(
            f"{folder}: the marginal-likelihood fit failed on its first {n} transitions "
            f"({err}); try other --transitions, or start from another kernel in the run's "
            "[model]"
        ) from None
    d = fitted.diagnostics()
    return family | {key: d[key] for key in ("lengthscale", "outputscale", "noise")}, n


def as_toml(kernel: dict, folder: Path, n: int, seconds: float) -> str:
    """The fitted kernel as a ``[model]`` table, with its provenance as comments."""
    cfg = read_run_config(folder)

    def fmt(value) -> str:
        if isinstance(value, list):
            return "[" + ", ".join(fmt(v) for v in value) + "]"
        return f'"{value}"' if isinstance(value, str) else f"{value:.4g}"

    lines = [
        f"# fitted by marginal likelihood (experiments/fit_kernel.py, {seconds:.0f} s) on the",
        f"# first {n} transitions of {folder.name} ({cfg.task}, {cfg.algorithm}, seed {cfg.seed})",
        "[model]",
        'kind = "exact"\nhyper = "fixed"',
    ]
    lines += [f"{key} = {fmt(value)}" for key, value in kernel.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="a finished (or stopped) run folder")
    parser.add_argument("--transitions", type=int, default=None, help="default: all")
    parser.add_argument("--kernel", default=None, help="the family to fit (default: the run's)")
    parser.add_argument(
        "--angles", type=int, nargs="+", default=None, help="rbf_angles: angle inputs of z"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    try:
        kernel, n = fit_kernel(args.folder, args.transitions, args.kernel, args.angles)
    except ValueError as err:
        raise SystemExit(str(err)) from None
    print(as_toml(kernel, args.folder, n, time.perf_counter() - t0))


if __name__ == "__main__":
    main()
