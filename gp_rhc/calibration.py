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
    """Fraction of points with |F - mu| <= beta sigma: per output [p] and jointly.

    Also the number of uncovered points and the tightness max |F - mu| / (beta sigma)
    (at most 1 exactly when every point is covered).
    """
    if not (math.isfinite(beta) and beta > 0):
        raise ValueError(f"`beta` must be a finite positive number, got {beta!r}")
    for name, x in (("F", F), ("mu", mu), ("sigma", sigma)):
        if not torch.isfinite(x).all():
            raise ValueError(f"`{name}` has non-finite entries; coverage needs finite values")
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


def uniform_calibration_run(
    task, model, schedule, episodes: int, H: int, n_test: int, seed: int
) -> dict:
    """Check the calibration event of Assumption assume2 along a run, on true f.

    Each episode adds H transitions at uniform inputs of the task's operating box (noisy
    state differences); before each addition (t = 1..episodes+1) it checks
    |f - mu_{t-1}| <= beta_t sigma_{t-1} on ``n_test`` fixed held-out inputs and on every
    visited input. Returns the number of uncovered (point, t) pairs, the tightness
    max |f - mu| / (beta sigma) over all of them, and the beta_t sequence.
    """
    g = torch.Generator().manual_seed(seed)
    low, high = task.input_low, task.input_high

    def draw(n: int) -> torch.Tensor:
        return low + torch.rand(n, low.numel(), generator=g, dtype=torch.float64) * (high - low)

    def true_difference(Z: torch.Tensor) -> torch.Tensor:
        return task.dynamics(*task.split(Z)) - Z[:, : task.state_dim]

    Z_test = draw(n_test)
    F_test = true_difference(Z_test)
    violations, tightness, betas = 0, 0.0, []
    for t in range(episodes + 1):
        beta = schedule(model)
        betas.append(beta)
        Z_check = torch.cat([Z_test, model.Z])
        F_check = torch.cat([F_test, true_difference(model.Z)])
        with torch.no_grad():
            mu, sigma = model.predict(Z_check)
        c = coverage(F_check, mu, sigma, beta)
        violations += c["violations"]
        tightness = max(tightness, c["tightness"])
        if t < episodes:
            Z = draw(H)
            noise = task.noise_std * torch.randn(
                H, task.state_dim, generator=g, dtype=torch.float64
            )
            model.add_data(Z, true_difference(Z) + noise)
    return {"violations": violations, "tightness": tightness, "betas": betas}
