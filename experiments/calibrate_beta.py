"""A fixed beta that makes a kernel's confidence sets hold on a pilot run's held-out data
(theory/README.md choice 67), printed as the ``[beta]`` table of a config.

Assumption 2 (calibration) asks |f(z) - s - mu_{t-1}(z)| <= beta sigma_{t-1}(z) along the
run. A kernel fitted by marginal likelihood (``experiments/fit_kernel.py``) can have a
small sigma, so beta = 1 can be far from calibrated (docs/experiments/cartpole.md). This
script replays the pilot's episodes one step ahead: the GP with the given kernel holds
the pilot's first k episodes, and episode k + 1's transitions, not yet in it, are scored
against the **noiseless** change f(z) - s (known in this testbed; the ``recalibrated``
schedule scores the noisy targets instead, so its widths also absorb the noise). beta is
the smallest width whose joint coverage of all scored transitions reaches ``--target``
(``calibration.recalibrate_beta``). Scoring starts after the transitions the kernel was
fitted on (``--start``), so the kernel's hyperparameters have not seen them either.

Run: ``python experiments/calibrate_beta.py PILOT_FOLDER KERNEL.toml [--start 500]
[--target 0.99]``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from gp_rhc.calibration import coverage, recalibrate_beta
from gp_rhc.config import read_toml, with_model
from gp_rhc.models.base import build_model
from gp_rhc.runner import load_ended_run


def held_out_ratios(folder: Path, kernel: dict, start: int) -> tuple[torch.Tensor, int]:
    """|f - s - mu| / sigma of each pilot transition after ``start``, one step ahead.

    The GP (the run's config with ``kernel`` as its ``[model]``) holds the first
    ``start`` transitions; each later episode (``task.horizon`` transitions) is scored on
    the GP before it joins it.

    Returns:
        (ratios [m, p] over the m scored transitions, the episode length H).

    Raises:
        ValueError: ``start`` is not a whole number of episodes, or leaves nothing to score.
    """
    algo, cfg = load_ended_run(folder)
    m = with_model(cfg, kernel).model
    task, Z, Y = algo.task, algo.model.Z, algo.model.Y
    H = task.horizon
    if start % H or not 0 < start < Z.shape[0]:
        raise ValueError(
            f"--start {start}: must be a multiple of the episode length {H} between {H} and "
            f"{Z.shape[0] - H} ({folder} holds {Z.shape[0]} transitions)"
        )
    model = build_model(task, m, cfg.seed)
    model.set_data(Z[:start], Y[:start])
    ratios = []
    for lo in range(start, Z.shape[0], H):
        z = Z[lo : lo + H]
        with torch.no_grad():
            mu, sigma = model.predict(z)
        ratios.append((task.true_difference(z) - mu).abs() / sigma)
        model.add_data(z, Y[lo : lo + H])
    return torch.cat(ratios), H


def calibrated_beta(ratios: torch.Tensor, target: float) -> float:
    """The smallest beta covering ``target`` of the rows of ``ratios`` [m, p] jointly."""
    zero = torch.zeros_like(ratios)
    return recalibrate_beta(ratios, zero, torch.ones_like(ratios), target)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="the pilot run's folder")
    parser.add_argument("kernel", type=Path, help="a TOML file with a [model] table")
    parser.add_argument("--start", type=int, default=500, help="transitions held first")
    parser.add_argument("--target", type=float, default=0.99, help="joint coverage")
    args = parser.parse_args(argv)
    if not 0 < args.target <= 1:
        raise SystemExit(f"--target {args.target}: must be in (0, 1]")
    torch.set_num_threads(1)
    table = read_toml(args.kernel, "kernel file")
    if "model" not in table:
        raise SystemExit(f"{args.kernel}: no [model] table")
    ratios, H = held_out_ratios(args.folder, table["model"], args.start)
    beta = calibrated_beta(ratios, args.target)
    q = torch.quantile(ratios, torch.tensor([0.5, 0.9, 0.99], dtype=ratios.dtype), dim=0)
    worst = ratios.amax(-1).reshape(-1, H).amax(-1)
    print(f"# calibrated on {ratios.shape[0]} held-out transitions of {args.folder.name}")
    print(f"# (experiments/calibrate_beta.py, --start {args.start}, kernel {args.kernel.name})")
    for name, row in zip(("median", "90%", "99%"), q, strict=True):
        print(f"# {name} of |f - s - mu| / sigma per output: " + ", ".join(f"{x:.2f}" for x in row))
    print("# largest per scored episode: " + ", ".join(f"{x:.2f}" for x in worst))
    at_one = coverage(ratios, torch.zeros_like(ratios), torch.ones_like(ratios), 1.0)["joint"]
    print(f"# joint coverage at beta = 1: {at_one:.3f}")
    print(f'[beta]\nschedule = "constant"\nvalue = {beta:.4g}  # joint coverage {args.target:g}')


if __name__ == "__main__":
    main()
