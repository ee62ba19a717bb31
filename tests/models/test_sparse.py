"""The sparse (SGPR) model: same interface, documented variance, measured coverage."""

import math

import pytest
import torch

from gp_rhc.calibration import uniform_calibration_run
from gp_rhc.confidence import ConstantBeta, RKHSBeta
from gp_rhc.envs import make
from gp_rhc.models import ExactGPModel, SparseGPModel


def data(n, d=3, p=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    Z = torch.rand(n, d, generator=g, dtype=torch.float64)
    return Z, torch.sin(3 * Z[:, :p]) + 0.01 * torch.randn(n, p, generator=g, dtype=torch.float64)


def test_all_points_inducing_matches_the_exact_mean():
    Z, Y = data(100)
    kw = dict(lengthscale=0.5, noise=1e-2)
    exact, sparse = ExactGPModel(3, 2, **kw), SparseGPModel(3, 2, n_inducing=100, **kw)
    exact.set_data(Z, Y)
    sparse.set_data(Z, Y)
    zq = torch.rand(20, 3, dtype=torch.float64)
    (m1, s1), (m2, s2) = exact.predict(zq), sparse.predict(zq)
    assert torch.allclose(m1, m2, atol=1e-6)
    assert torch.allclose(s1, s2, rtol=0.05)


def test_vfe_variance_returns_to_the_prior_far_away_and_is_differentiable():
    Z, Y = data(200)
    sparse = SparseGPModel(3, 2, n_inducing=10, lengthscale=0.3, noise=1e-2)
    sparse.set_data(Z, Y)
    far = torch.full((1, 3), 5.0, dtype=torch.float64)  # far from every inducing point
    _, std = sparse.predict(far)
    assert torch.allclose(std, torch.ones_like(std), atol=1e-6)  # back to the prior
    zq = torch.rand(4, 3, dtype=torch.float64, requires_grad=True)
    sparse.predict(zq)[1].sum().backward()
    assert torch.isfinite(zq.grad).all()
    assert torch.isnan(sparse.information_gain).all()  # unknown, not guessed


@pytest.mark.parametrize("hyper", ["fixed", "fitted"])
def test_sparse_coverage_on_the_rkhs_world_is_measured(hyper):
    task = make("rkhs", seed=0, B=1.0, noise_std=0.01)
    model = SparseGPModel(
        task.input_dim,
        task.state_dim,
        n_inducing=16,
        hyper=hyper,
        lengthscale=task.lengthscale,
        noise=1e-2,
        mean=task.mean_function,
    )
    with pytest.raises(ValueError, match="unknown for SparseGPModel"):
        RKHSBeta(1.0, 0.01, 0.1)(model)
    run = uniform_calibration_run(task, model, ConstantBeta(2.0), 10, 10, 200, seed=0)
    pairs = 11 * 200 + 10 * sum(range(11))  # held-out and visited points, t = 1..11
    print(
        f"sparse ({hyper}, 16 inducing, beta = 2): {run['violations']}/{pairs} (point, t) "
        f"pairs uncovered, tightness {run['tightness']:.2f}"
    )
    assert 0 <= run["violations"] <= pairs and math.isfinite(run["tightness"])
    assert model.diagnostics()["n_inducing"] == 16
