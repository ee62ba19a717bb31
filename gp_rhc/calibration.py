"""Calibration of a model's confidence sets against known ground truth.

``F`` are true state differences f(z) - s (known in this testbed), ``mu`` and ``sigma``
the model's latent posterior at the same z, all [n, p]. A point is covered at width beta
when |F - mu| <= beta sigma in every output (joint) or in one output (per output).
"""

from __future__ import annotations

import math

import torch


def standardized_errors(F: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """(F - mu) / sigma: N(0, 1) entries for a Bayes-calibrated GP on prior draws."""
    return (F - mu) / sigma


def coverage(F: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor, beta: float) -> dict:
    """Fraction of points with |F - mu| <= beta sigma: per output [p] and jointly."""
    inside = (F - mu).abs() <= beta * sigma
    return {
        "per_output": inside.to(torch.float64).mean(0),
        "joint": float(inside.all(-1).to(torch.float64).mean()),
        "violations": int((~inside.all(-1)).sum()),
        "tightness": float(((F - mu).abs() / sigma).max() / beta),
    }


def interval_coverage_curve(
    F: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor, levels: torch.Tensor
) -> torch.Tensor:
    """Observed coverage of the central Gaussian intervals at each nominal level, [k].

    The interval at level c is mu +- z_c sigma with z_c = Phi^{-1}((1 + c)/2); entries
    are pooled over outputs (Kuleshov et al. 2018, reliability diagram).
    """
    z = math.sqrt(2) * torch.erfinv(levels.to(torch.float64))
    ratio = ((F - mu).abs() / sigma).reshape(-1)
    return (ratio[None, :] <= z[:, None]).to(torch.float64).mean(-1)


def miscalibration_area(levels: torch.Tensor, observed: torch.Tensor) -> float:
    """Area between the observed coverage curve and the diagonal (trapezoid rule)."""
    gap = (observed - levels).abs()
    return float(torch.trapezoid(gap, levels))


def recalibrate_beta(
    F: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor, target: float
) -> float:
    """Smallest beta whose joint coverage of the points is at least ``target``.

    The ceil(target n)-th smallest of max_j |F_j - mu_j| / sigma_j. With noisy
    observations y in place of F the widths also absorb the noise, so they over-cover f.
    """
    ratio = ((F - mu).abs() / sigma).amax(-1)
    k = max(1, math.ceil(target * ratio.numel()))
    return float(ratio.sort().values[k - 1])


def clopper_pearson_upper(k: int, n: int, confidence: float = 0.95) -> float:
    """One-sided Clopper-Pearson upper confidence bound on a rate from k events in n trials."""
    from scipy.stats import beta as beta_dist

    if k >= n:
        return 1.0
    return float(beta_dist.ppf(confidence, k + 1, n - k))
