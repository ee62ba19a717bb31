"""The tracked grid posterior against the model's own ``predict`` (the O(G n^2) path),
and the block update of ``ExactGPModel.posterior_change`` against a refit from scratch."""

from __future__ import annotations

import pytest
import torch

from gp_rhc.models import ExactGPModel
from gp_rhc.models.grid import TrackedPosterior
from gp_rhc.models.kernels import cross_times, evaluate


def data(n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    Z = torch.rand(n, 3, generator=g, dtype=torch.float64) * 2 - 1
    Y = torch.stack([torch.sin(2 * Z[:, 0]) + Z[:, 1], Z[:, 2] * Z[:, 0]], -1)
    return Z, Y + 0.05 * torch.randn(n, 2, generator=g, dtype=torch.float64)


AXES = tuple(torch.linspace(-1.2, 1.2, k, dtype=torch.float64) for k in (7, 5, 3))


@pytest.mark.parametrize("kernel", ["rbf", "linear", "matern52"])
def test_tracked_posterior_equals_predict_after_every_batch(kernel):
    model = ExactGPModel(3, 2, kernel=kernel, lengthscale=[0.4, 0.7, 1.1], noise=1e-3)
    tracked = TrackedPosterior(AXES)
    for step in range(6):  # the first call computes from scratch, the others update
        model.add_data(*data(10, step))
        mu, sigma = tracked(model)
        with torch.no_grad():
            mu_ref, sigma_ref = model.predict(tracked.z)
        assert mu.shape == (7 * 5 * 3, 2)
        assert torch.allclose(mu, mu_ref, atol=1e-10, rtol=0)
        assert torch.allclose(sigma, sigma_ref, atol=1e-8, rtol=0)
    assert tracked.data.shape[0] == 60


@pytest.mark.parametrize("kernel", ["rbf", "linear", "matern32"])
def test_grid_product_equals_the_dense_kernel_matrix(kernel):
    model = ExactGPModel(3, 2, kernel=kernel, lengthscale=[[0.4, 0.7, 1.1], [1.0, 0.3, 0.5]])
    model.kernel.outputscale = torch.tensor([1.0, 2.5], dtype=torch.float64)
    X, _ = data(40, 1)
    M = torch.randn(2, 40, 4, dtype=torch.float64)
    points = torch.stack(torch.meshgrid(*AXES, indexing="ij"), -1).reshape(-1, 3)
    dense = evaluate(model.kernel, points, X) @ M
    assert torch.allclose(cross_times(model.kernel, X, AXES, M), dense, atol=1e-12)
    assert torch.allclose(cross_times(model.kernel, X, points, M, chunk=16), dense, atol=1e-12)


def test_changed_hyperparameters_or_replaced_data_recompute_from_scratch():
    model = ExactGPModel(3, 2, kernel="rbf", lengthscale=0.5, noise=1e-3)
    model.add_data(*data(20, 0))
    tracked = TrackedPosterior(AXES)
    tracked(model)
    model.kernel.base_kernel.lengthscale = torch.full((2, 1, 3), 0.9, dtype=torch.float64)
    model.set_data(*data(30, 1))  # new hyperparameters and other data: not an append
    assert not tracked.current(model)
    mu, sigma = tracked(model)
    with torch.no_grad():
        mu_ref, sigma_ref = model.predict(tracked.z)
    assert torch.allclose(mu, mu_ref, atol=1e-12) and torch.allclose(sigma, sigma_ref, atol=1e-12)
    model.add_data(*data(5, 2))
    assert tracked.current(model)


def test_posterior_change_is_zero_without_new_data_and_checks_since():
    model = ExactGPModel(3, 2, noise=1e-2)
    model.add_data(*data(8, 0))
    dmu, dvar = model.posterior_change(AXES, 8)
    assert dmu.abs().max() == 0 and dvar.abs().max() == 0
    with pytest.raises(ValueError, match="since"):
        model.posterior_change(AXES, 9)
