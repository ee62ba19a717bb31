"""Calibration checks with known ground truth (fixed seeds; deterministic).

The RKHS checks count seeds with any uncovered (point, t) pair. The theory promises a
rate of at most delta; we require the one-sided 95% Clopper-Pearson upper bound of the
observed rate to stay below delta + 0.05. Were the true rate delta, that would fail with
probability about 0.9 at 60 seeds; the negative controls must push the lower bound above
delta. Seeds are fixed, so each outcome is reproducible.
"""

import math

import pytest
import torch
from scipy import stats

from gp_rhc.calibration import (
    clopper_pearson_upper,
    coverage,
    interval_coverage_curve,
    miscalibration_area,
    recalibrate_beta,
    uniform_calibration_run,
)
from gp_rhc.confidence import RKHSBeta
from gp_rhc.envs import make
from gp_rhc.models import ExactGPModel

DELTA = 0.1
R = 0.01


def rkhs_runs(n_seeds, B=1.0, lam=100 * R**2, B_model=None, beta_scale=1.0, ls_scale=1.0):
    rows = []
    for seed in range(n_seeds):
        task = make("rkhs", seed=seed, B=B, noise_std=R)
        model = ExactGPModel(
            task.input_dim,
            task.state_dim,
            lengthscale=task.lengthscale * ls_scale,
            outputscale=task.outputscale,
            noise=lam,
            mean=task.mean_function,
        )
        rkhs = RKHSBeta(B if B_model is None else B_model, R, delta=DELTA)

        def schedule(m, rkhs=rkhs):
            return beta_scale * rkhs(m)

        rows.append(uniform_calibration_run(task, model, schedule, 10, 10, 300, seed=1000 + seed))
    violated = sum(r["violations"] > 0 for r in rows)
    return violated, max(r["tightness"] for r in rows), rows


@pytest.mark.parametrize("lam", [100 * R**2, R**2], ids=["lam=100R^2", "lam=R^2"])
def test_rkhs_beta_is_calibrated_on_the_rkhs_world(lam):
    violated, tightness, rows = rkhs_runs(60, lam=lam)
    upper = clopper_pearson_upper(violated, 60)
    print(
        f"seeds violated {violated}/60, CP upper {upper:.3f}, tightness {tightness:.3f}, "
        f"beta_1 {rows[0]['betas'][0]:.3f}, beta_11 {rows[0]['betas'][-1]:.3f}"
    )
    assert upper < DELTA + 0.05
    assert 0.05 < tightness <= 1.0  # and the bound is not vacuous by orders of magnitude


@pytest.mark.parametrize(
    "control",
    [dict(beta_scale=0.1), dict(ls_scale=3.0), dict(B=3.0, B_model=0.3)],
    ids=["beta-too-small", "lengthscale-wrong", "norm-understated"],
)
def test_negative_controls_break_calibration(control):
    violated, tightness, _ = rkhs_runs(20, **control)
    lower = 1 - clopper_pearson_upper(20 - violated, 20)  # one-sided CP lower bound
    print(
        f"{control}: seeds violated {violated}/20, CP lower {lower:.3f}, tightness {tightness:.2f}"
    )
    assert lower > DELTA and tightness > 1.0


def prior_draw_errors(model_ls=0.5, n_draws=400, seed=0):
    """Whitened errors at one held-out point per draw, for f drawn from the GP prior."""
    g = torch.Generator().manual_seed(seed)
    d, p, n, lam = 3, 2, 30, 1e-2
    truth = ExactGPModel(d, p, lengthscale=0.5, outputscale=1.0, noise=lam)
    errors = []
    for _ in range(n_draws):
        X = torch.rand(n + 1, d, generator=g, dtype=torch.float64)
        K = truth.kernel.forward(X, X) + 1e-10 * torch.eye(n + 1)
        f = torch.linalg.cholesky(K) @ torch.randn(p, n + 1, 1, generator=g, dtype=torch.float64)
        f = f.squeeze(-1).T  # [n + 1, p]
        y = f[:n] + math.sqrt(lam) * torch.randn(n, p, generator=g, dtype=torch.float64)
        model = ExactGPModel(d, p, lengthscale=model_ls, outputscale=1.0, noise=lam)
        model.set_data(X[:n], y)
        mu, sigma = model.predict(X[n:])
        errors.append(((f[n:] - mu) / sigma).reshape(-1))
    return torch.cat(errors)


def test_prior_draws_give_standard_normal_errors_and_nominal_coverage():
    e = prior_draw_errors()
    ks = stats.kstest(e.numpy(), "norm")
    levels = torch.tensor([0.5, 0.8, 0.9, 0.95, 0.99])
    observed = interval_coverage_curve(
        e[:, None], torch.zeros(len(e), 1), torch.ones(len(e), 1), levels
    )
    print(f"KS p = {ks.pvalue:.3f}; coverage {observed.tolist()}")
    assert ks.pvalue > 1e-3  # false-failure rate 0.1%
    tol = 3.3 * torch.sqrt(levels * (1 - levels) / len(e))  # 99.9% binomial band
    assert ((observed - levels).abs() <= tol).all()


def test_prior_draws_with_wrong_lengthscale_fail_the_same_checks():
    e = prior_draw_errors(model_ls=1.5)
    ks = stats.kstest(e.numpy(), "norm")
    print(f"KS p with the wrong lengthscale = {ks.pvalue:.2e}")
    assert ks.pvalue < 1e-3


def test_coverage_curve_and_miscalibration_area():
    g = torch.Generator().manual_seed(0)
    F = torch.randn(20000, 2, generator=g, dtype=torch.float64)
    mu, ones = torch.zeros_like(F), torch.ones_like(F)
    levels = torch.linspace(0.0, 1.0, 21)
    good = miscalibration_area(levels, interval_coverage_curve(F, mu, ones, levels))
    bad = miscalibration_area(levels, interval_coverage_curve(F, mu, 0.3 * ones, levels))
    assert good < 0.01 and bad > 0.2


def test_recalibrated_beta_is_the_smallest_reaching_target():
    g = torch.Generator().manual_seed(1)
    F = torch.randn(1000, 3, generator=g, dtype=torch.float64)
    mu, sigma = torch.zeros_like(F), torch.ones_like(F)
    beta = recalibrate_beta(F, mu, sigma, 0.9)
    assert coverage(F, mu, sigma, beta)["joint"] >= 0.9
    assert coverage(F, mu, sigma, beta * (1 - 1e-9))["joint"] < 0.9
    # joint 90% coverage of 3 independent N(0, 1): per-output level 0.9^(1/3)
    assert beta == pytest.approx(stats.norm.ppf((1 + 0.9 ** (1 / 3)) / 2), rel=0.05)
