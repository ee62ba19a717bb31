"""The RBF kernel periodic in a task's angles (``model.kernel = "rbf_angles"``)."""

import pytest
import torch

from gp_rhc.config import load_config
from gp_rhc.envs import make
from gp_rhc.models import ExactGPModel
from gp_rhc.models.base import build_model

LS = [0.8, 1.5, 1.0]


def data(n=60, seed=0):
    g = torch.Generator().manual_seed(seed)
    Z = torch.rand(n, 3, generator=g, dtype=torch.float64) * 6 - 3
    Y = torch.stack([torch.sin(Z[:, 0]) * Z[:, 1], torch.cos(Z[:, 0] + Z[:, 2])], -1)
    return Z, Y


def embed(z):
    return torch.stack([torch.cos(z[..., 0]), torch.sin(z[..., 0]), z[..., 1], z[..., 2]], -1)


def test_angle_kernel_is_the_rbf_on_the_circle_embedding():
    """Independent reference: the plain RBF GP on explicitly embedded inputs (cos th, sin th,
    rest) with th's lengthscale for both, its mean, std and their gradients in z."""
    Z, Y = data()
    ours = ExactGPModel(3, 2, kernel="rbf_angles", lengthscale=LS, noise=1e-3, angles=[0])
    ref = ExactGPModel(4, 2, kernel="rbf", lengthscale=[0.8, 0.8, 1.5, 1.0], noise=1e-3)
    ours.set_data(Z[:40], Y[:40])
    ours.add_data(Z[40:], Y[40:])  # the incremental path too
    ref.set_data(embed(Z), Y)
    z = torch.randn(30, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    z.requires_grad_(True)
    mu, sd = ours.predict(z)
    mu_r, sd_r = ref.predict(embed(z))
    assert torch.allclose(mu, mu_r, atol=1e-10) and torch.allclose(sd, sd_r, atol=1e-10)
    g = torch.autograd.grad((mu.sum() + sd.sum()), z, retain_graph=True)[0]
    g_r = torch.autograd.grad((mu_r.sum() + sd_r.sum()), z)[0]
    assert torch.allclose(g, g_r, atol=1e-9)
    assert torch.allclose(ours.information_gain, ref.information_gain, atol=1e-10)


def test_angle_kernel_posterior_is_periodic_in_the_angle_only():
    Z, Y = data()
    model = ExactGPModel(3, 2, kernel="rbf_angles", lengthscale=LS, noise=1e-3, angles=[0])
    model.set_data(Z, Y)
    z = torch.randn(20, 3, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    turn = torch.tensor([2 * torch.pi, 0.0, 0.0], dtype=torch.float64)
    for a, b in zip(model.predict(z), model.predict(z + turn), strict=True):
        assert torch.allclose(a, b, atol=1e-10)
    assert (model.predict(z + turn.roll(1))[0] - model.predict(z)[0]).abs().max() > 1e-3


def test_the_config_builds_the_task_angles_or_says_why_not():
    cfg = load_config(
        "experiments/pendulum_paper_code/run.toml", model={"kernel": "rbf_angles"}, episodes=1
    )
    model = build_model(make("pendulum", variant="paper_code"), cfg.model, 0)
    assert model.kernel.base_kernel.angles == (0,)
    with pytest.raises(ValueError, match="rbf_angles"):
        build_model(make("rkhs"), cfg.model, 0)
