"""Choose a fixed GP kernel on a pilot run's data by held-out predictive loss.

A fixed kernel is what the theory assumes (f in the RKHS of a known kernel; one
confidence set for the whole run), so it has to be chosen before the learner runs. Where
a marginal-likelihood fit (``experiments/fit_kernel.py``) is slow or fails (on the paper-
code Pendulum's 7 inputs and noiseless data botorch's fit did not finish on 1,000
transitions in 20 minutes and failed on 400), this is the plain alternative: hold out a
share of a pilot run's transitions (a seeded permutation), condition the GP of the run's
kernel family on the rest at each (lengthscale, outputscale) of a grid, and score the
held-out state differences:

- the root mean squared error of the posterior mean per output;
- the mean negative log predictive density (NLPD) of a Gaussian with the posterior mean
  and variance (the predictive variance adds the kernel's noise), per point and output.

The pair with the lowest NLPD is printed as a ``[model]`` table. A learner's seeds should
not include the pilot's seed.

Run: ``python experiments/held_out_kernel.py RUN_FOLDER [--lengthscales 1 2 4 ...]
[--outputscales 0.25 1 ...] [--test-share 0.25]`` (about 10 s a grid point at n = 2,000
on one core).
"""

from __future__ import annotations

import argparse
import itertools
import math
from collections.abc import Callable
from pathlib import Path

import torch

from gp_rhc.config import with_model
from gp_rhc.models.base import build_model
from gp_rhc.runner import load_ended_run


def nlpd(mean: torch.Tensor, variance: torch.Tensor, y: torch.Tensor) -> float:
    """The mean negative log density of ``y`` [n, p] under independent Gaussians
    N(mean, variance) (each [n, p])."""
    return float(
        (0.5 * (y - mean).pow(2) / variance + 0.5 * torch.log(2 * math.pi * variance)).mean()
    )


def held_out_scores(
    model_of: Callable[[float, float], object],
    Z: torch.Tensor,
    Y: torch.Tensor,
    test: torch.Tensor,
    grid: list[tuple[float, float]],
) -> list[dict]:
    """For each (lengthscale, outputscale) of ``grid``, the GP ``model_of(l, o)``
    conditioned on the rows of Z [n, d], Y [n, p] outside ``test`` (a bool mask [n]) and
    scored on the rows in it: {"lengthscale", "outputscale", "rmse" [p], "nlpd"}. The
    predictive variance is the posterior's plus the model's noise variance."""
    rows = []
    for lengthscale, outputscale in grid:
        model = model_of(lengthscale, outputscale)
        model.set_data(Z[~test], Y[~test])
        with torch.no_grad():
            mean, std = model.predict(Z[test])
        variance = std.pow(2) + model.noise.to(std.dtype)
        rmse = (mean - Y[test]).pow(2).mean(0).sqrt()
        rows.append(
            {
                "lengthscale": lengthscale,
                "outputscale": outputscale,
                "rmse": rmse.tolist(),
                "nlpd": nlpd(mean, variance, Y[test]),
            }
        )
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="a finished (or stopped) pilot run")
    parser.add_argument("--lengthscales", type=float, nargs="+", default=[0.5, 1, 2, 3, 4, 6])
    parser.add_argument("--outputscales", type=float, nargs="+", default=[0.25, 1.0])
    parser.add_argument("--test-share", type=float, default=0.25)
    parser.add_argument("--seed", type=int, default=0, help="the split's permutation")
    args = parser.parse_args(argv)
    if not 0 < args.test_share < 1:
        parser.error(f"--test-share {args.test_share}: give a share in (0, 1)")
    if min(args.lengthscales + args.outputscales) <= 0:
        parser.error("--lengthscales and --outputscales take positive numbers")
    torch.set_num_threads(1)
    algo, cfg = load_ended_run(args.folder)
    Z, Y = algo.model.Z, algo.model.Y
    n = len(Z)
    order = torch.randperm(n, generator=torch.Generator().manual_seed(args.seed))
    test = torch.zeros(n, dtype=torch.bool)
    test[order[: round(args.test_share * n)]] = True
    family = cfg.to_dict()["model"]

    def model_of(lengthscale: float, outputscale: float):
        table = family | {"hyper": "fixed", "lengthscale": lengthscale, "outputscale": outputscale}
        return build_model(algo.task, with_model(cfg, table).model, cfg.seed)

    grid = list(itertools.product(args.lengthscales, args.outputscales))
    rows = held_out_scores(model_of, Z, Y, test, grid)
    print(
        f"{args.folder.name}: {cfg.model.kernel}, conditioned on {n - int(test.sum())} "
        f"transitions, {int(test.sum())} held out"
    )
    print("| lengthscale | outputscale | held-out RMSE per output | NLPD |")
    print("|---|---|---|---|")
    for row in rows:
        rmse = ", ".join(f"{x:.4f}" for x in row["rmse"])
        print(f"| {row['lengthscale']:g} | {row['outputscale']:g} | {rmse} | {row['nlpd']:.3f} |")
    best = min(rows, key=lambda row: row["nlpd"])
    print(f"\n# lowest held-out NLPD on {args.folder.name} (experiments/held_out_kernel.py)")
    print(f"[model]\nlengthscale = {best['lengthscale']:g}\noutputscale = {best['outputscale']:g}")


if __name__ == "__main__":
    main()
