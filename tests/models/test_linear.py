"""The weight-space linear GP against the function-space exact GP with the linear kernel
(itself checked against gpytorch in test_exact.py): the same posterior, gradient and
information gain, built incrementally or at once."""

import pickle

import pytest
import torch

from gp_rhc.config import load_config
from gp_rhc.envs import make
from gp_rhc.models import ExactGPModel, LinearGPModel
from gp_rhc.models.base import build_model


def mean_fn(z):
    return torch.stack([0.3 * z[..., 0], -0.2 * z[..., 1] ** 2], -1)


def pair(n=40, seed=0):
    g = torch.Generator().manual_seed(seed)
    Z = torch.randn(n, 3, generator=g, dtype=torch.float64)
    theta = torch.tensor([[0.5, -1.0, 0.2], [0.1, 0.3, -0.4]], dtype=torch.float64)
    Y = Z @ theta.T + mean_fn(Z) + 0.05 * torch.randn(n, 2, generator=g, dtype=torch.float64)
    kw = dict(kernel="linear", outputscale=torch.tensor([2.0, 0.5]), noise=[1e-2, 4e-3])
    ref = ExactGPModel(3, 2, mean=mean_fn, **kw)
    ours = LinearGPModel(3, 2, mean=mean_fn, **kw)
    return Z, Y, ref, ours


def test_prior_and_posterior_equal_the_function_space_gp():
    Z, Y, ref, ours = pair()
    zq = torch.randn(7, 5, 3, dtype=torch.float64)
    mu_r, sd_r = ref.predict(zq)  # the prior: no data yet
    mu_o, sd_o = ours.predict(zq)
    assert torch.allclose(mu_o, mu_r, atol=1e-12) and torch.allclose(sd_o, sd_r, atol=1e-12)
    ref.set_data(Z[:25], Y[:25])
    ours.add_data(Z[:10], Y[:10])  # incrementally: 10, then 15 more
    ours.add_data(Z[10:25], Y[10:25])
    zq.requires_grad_(True)
    mu_r, sd_r = ref.predict(zq)
    g_r = torch.autograd.grad((mu_r.sum() + sd_r.sum()), zq)[0]
    mu_o, sd_o = ours.predict(zq)
    g_o = torch.autograd.grad((mu_o.sum() + sd_o.sum()), zq)[0]
    assert mu_o.shape == (7, 5, 2) and sd_o.shape == (7, 5, 2)
    assert torch.allclose(mu_o, mu_r, atol=1e-10)
    assert torch.allclose(sd_o, sd_r, atol=1e-10)
    assert torch.allclose(g_o, g_r, atol=1e-9)
    assert torch.allclose(ours.information_gain, ref.information_gain, atol=1e-10)
    assert float(ours.information_gain.min()) > 0.5  # 25 points: not a trivial agreement


def test_checkpoint_roundtrip_and_no_n_by_n_factor():
    Z, Y, _, ours = pair(n=30)
    ours.set_data(Z, Y)
    back = pickle.loads(pickle.dumps(ours))
    assert back.L is None  # nothing of size n x n is kept
    zq = torch.randn(4, 3, dtype=torch.float64)
    assert torch.equal(back.predict(zq)[0], ours.predict(zq)[0])
    with pytest.raises(ValueError, match="linear"):
        LinearGPModel(3, 2, kernel="rbf")


def test_a_linear_kernel_config_builds_the_weight_space_model():
    from pathlib import Path

    cfg = load_config(Path(__file__).parents[2] / "experiments" / "rates" / "linear.toml")
    task = make(cfg.task, **cfg.task_options)
    assert type(build_model(task, cfg.model, 0)) is LinearGPModel
    rbf = load_config(Path(__file__).parents[2] / "experiments" / "rates" / "rkhs.toml")
    assert type(build_model(make(rbf.task, **rbf.task_options), rbf.model, 0)) is ExactGPModel
