"""Theorem 1's constants: hand-computed values, and log space equal to direct computation."""

import math

import pytest

from gp_rhc.bounds import (
    C_constant,
    L_rlu,
    lam_schedule,
    log10_alpha,
    log10_regret_bound,
    log10_regret_episode,
    log10_violation_bound,
    log10_violation_episode,
    log10_violation_lam_term,
    log10_violation_sqrt_term,
)


def test_constants_by_hand():
    assert L_rlu(0.5, 2.0, 10.0) == 20.5
    assert lam_schedule(100, 0.25) == pytest.approx(100**0.25)
    assert C_constant(1.0, 0.5, 1.0, 2.0) == pytest.approx(3.0 * math.sqrt(6.0))
    with pytest.raises(ValueError, match="`kappa` must be in"):
        lam_schedule(10, 0.5)


def test_bounds_on_hand_solved_cases():
    """Numbers worked out by hand (powers of 2), not the formulas typed again."""
    # lem:opt_pes_rew_util: 4 L beta^H C^H H sum||sigma|| = 4 * 0.5 * 2^2 * 1 * 2 * 0.25 = 4
    assert 10 ** log10_regret_episode(0.5, 2.0, 1.0, 2, 0.25) == pytest.approx(4.0)
    # beta < 1 counts as 1 (the lemma chain needs beta >= 1): 4 * 0.5 * 1 * 2 * 0.25 = 1
    assert 10 ** log10_regret_episode(0.5, 0.5, 1.0, 2, 0.25) == pytest.approx(1.0)
    # thm:1: 4 L beta^H C^H H^1.5 sqrt(T Gamma) = 4 * 2^4 * 4^1.5 * sqrt(9 * 4) = 3072
    assert 10 ** log10_regret_bound(1.0, 1.0, 2.0, 4, 9, 4.0) == pytest.approx(3072.0)
    # alpha = c R_max / (lam 2 L_u H beta^H C^H s) = 8 / (8 * 2 * 0.5 * 4 * 0.5) = 1/2, and
    # lem:robust_viol_bound's 2 L_u H beta^H C^H (1 + alpha) s = 2 * 0.5 * 4 * 1.5 * 0.5 = 3
    assert 10 ** log10_alpha(2.0, 4.0, 8.0, 0.5, 4, 1.0, 1.0, 0.5) == pytest.approx(0.5)
    assert 10 ** log10_violation_episode(0.5, 1.0, 1.0, 4, 0.5, 2.0, 4.0, 8.0) == pytest.approx(3.0)
    # V_T: 2 L_u beta^H C^H H^1.5 sqrt(T Gamma) + T c R_max / lam = 2*0.5*8*6 + 9*2*4/8 = 57
    V = log10_violation_bound(0.5, 1.0, 1.0, 4, 9, 4.0, 2.0, 4.0, 8.0)
    assert pytest.approx(57.0) == 10**V
    assert 10 ** log10_violation_sqrt_term(0.5, 1.0, 1.0, 4, 9, 4.0) == pytest.approx(48.0)
    assert 10 ** log10_violation_lam_term(9, 2.0, 4.0, 8.0) == pytest.approx(9.0)


def test_log_space_survives_where_direct_overflows():
    beta, C, H = 30.0, 50.0, 200  # beta^H C^H = 10^635: no float64 holds it
    with pytest.raises(OverflowError):
        _ = float(beta) ** H * C**H
    value = log10_regret_episode(1.0, beta, C, H, 0.1)
    assert value == pytest.approx(math.log10(4 * 200 * 0.1) + 200 * math.log10(1500.0))


def test_L_sigma_estimate_bounds_finite_difference_slopes():
    import torch

    from gp_rhc.bounds import estimate_L_sigma
    from gp_rhc.models import ExactGPModel

    g = torch.Generator().manual_seed(0)
    model = ExactGPModel(2, 2, lengthscale=0.4, noise=1e-3)
    model.set_data(
        torch.rand(30, 2, generator=g, dtype=torch.float64), torch.zeros(30, 2, dtype=torch.float64)
    )
    dense = torch.rand(4000, 2, generator=g, dtype=torch.float64) * 1.4 - 0.2
    L = estimate_L_sigma(model, torch.cat([dense, model.Z]))
    x = torch.rand(2000, 2, generator=g, dtype=torch.float64)
    y = x + 1e-4 * torch.randn(2000, 2, generator=g, dtype=torch.float64)
    slopes = (model.predict(x)[1] - model.predict(y)[1]).norm(dim=-1) / (x - y).norm(dim=-1)
    assert 0.5 * L < float(slopes.max()) <= 1.05 * L
