"""Information gain, Gamma_T, the variance-sum inequalities, greedy gamma_T, rates."""

import itertools
import math

import pytest
import torch

from gp_rhc.information import (
    gamma_rate,
    greedy_information_gain,
    information_gain_direct,
    variance_sum_bound,
)
from gp_rhc.models import ExactGPModel
from gp_rhc.models.kernels import kernel_bound

D, P = 3, 2


def episodes(T, H, clustered, seed):
    g = torch.Generator().manual_seed(seed)
    for _ in range(T):
        if clustered:  # the episodic worst case: one point repeated H times
            z = torch.rand(1, D, generator=g, dtype=torch.float64).expand(H, D)
        else:
            z = torch.rand(H, D, generator=g, dtype=torch.float64)
        yield z


@pytest.mark.parametrize("H", [1, 5, 20])
@pytest.mark.parametrize("clustered", [False, True])
@pytest.mark.parametrize("lam", [1e-2, 1.0])
def test_variance_sum_inequality_holds(H, clustered, lam):
    """sum_t sum_h sigma_{t-1}^2(z_{h,t}) <= 2 H kappa / log(1 + H kappa / lam) * I_{TH}."""
    model = ExactGPModel(D, P, lengthscale=0.4, outputscale=[1.0, 2.0], noise=lam)
    total = torch.zeros(P, dtype=torch.float64)
    for z in episodes(30, H, clustered, seed=H):
        _, std = model.predict(z)  # the model is frozen during the episode
        total += std.pow(2).sum(0)
        model.add_data(z, torch.zeros(H, P, dtype=torch.float64))
    bound = variance_sum_bound(model.information_gain, kernel_bound(model.kernel), lam, H)
    assert (total <= bound).all(), f"sum {total} exceeds bound {bound}"
    print(f"H={H} clustered={clustered} lam={lam}: sum/bound = {(total / bound).tolist()}")
    if clustered:  # near the worst case the bound is within a small factor
        assert (total > 0.25 * bound).all()


def test_greedy_interval_contains_the_brute_force_optimum():
    g = torch.Generator().manual_seed(0)
    cand = torch.rand(9, D, generator=g, dtype=torch.float64)

    def factory():
        return ExactGPModel(D, P, lengthscale=0.3, noise=0.1)

    low, high, picked = greedy_information_gain(factory, cand, T=3)
    K = factory().kernel.forward(cand, cand)
    best = max(
        float(information_gain_direct(K[:, list(s)][:, :, list(s)], torch.tensor(0.1)).sum())
        for s in itertools.combinations(range(9), 3)
    )
    assert low <= best + 1e-12 <= high
    assert len(set(picked.tolist())) == 3


def test_rates_have_their_shapes():
    T = torch.tensor([10.0, 100.0])
    assert torch.allclose(gamma_rate("linear", T, d=3), 3 * torch.log(T))
    assert torch.allclose(gamma_rate("rbf", T, d=2), torch.log(T) ** 3)
    assert torch.allclose(gamma_rate("rbf_angles", T, d=3), torch.log(T) ** 4)  # embedded d
    nu, d = 2.5, 3
    expected = T ** (d / (2 * nu + d)) * torch.log(T) ** (2 * nu / (2 * nu + d))
    assert torch.allclose(gamma_rate("matern52", T, d=d), expected)
    with pytest.raises(ValueError, match="`kernel` must be"):
        gamma_rate("cosine", T, d=1)
    assert math.isfinite(float(gamma_rate("matern32", 1.0, d=1)))
