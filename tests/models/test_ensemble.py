"""The network ensemble: it learns, its sigma is the members' spread, gradients are exact."""

import math

import pytest
import torch

from gp_rhc.confidence import make_schedule
from gp_rhc.models import EnsembleModel


def data(n, gen):
    Z = 2 * torch.rand(n, 2, generator=gen, dtype=torch.float64) - 1
    Y = torch.stack([torch.sin(3 * Z[:, 0]), Z[:, 0] * Z[:, 1]], -1)
    return Z, Y + 0.01 * torch.randn(n, 2, generator=gen, dtype=torch.float64)


def test_ensemble_fits_and_its_sigma_shrinks_near_data():
    gen = torch.Generator().manual_seed(0)
    model = EnsembleModel(2, 2, members=5, epochs=600, seed=0)
    Z, Y = data(200, gen)
    model.add_data(Z, Y)
    Zt, Yt = data(200, gen)
    mu, sigma = model.predict(Zt)
    rmse = float((mu - Yt).pow(2).mean().sqrt())
    assert rmse < 0.1 * float(Yt.std())  # learned: error well below the signal's spread
    far = torch.full((1, 2), 4.0, dtype=torch.float64)  # far outside the data
    assert float(model.predict(far)[1].mean()) > 3 * float(sigma.mean())
    assert model.noise.shape == (2,) and (model.noise > 0).all()
    assert math.isnan(float(model.information_gain.sum()))


def test_sigma_is_the_spread_of_the_members_means():
    gen = torch.Generator().manual_seed(1)
    model = EnsembleModel(2, 2, members=4, epochs=50, seed=3)
    model.add_data(*data(50, gen))
    z = torch.zeros(3, 2, dtype=torch.float64)
    zm, zs, ym, ys = model._scale
    means, _ = model.net(((z - zm) / zs).expand(4, -1, -1))
    mu, sigma = model.predict(z)
    assert torch.allclose(mu, means.mean(0) * ys + ym)
    assert torch.allclose(sigma, means.std(0) * ys)


def test_gradients_match_finite_differences():
    gen = torch.Generator().manual_seed(2)
    model = EnsembleModel(2, 2, members=3, epochs=30, seed=0)
    model.add_data(*data(40, gen))
    z = torch.tensor([[0.2, -0.3]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: torch.cat(model.predict(x), -1), (z,))


def test_theory_schedules_refuse_the_ensemble():
    model = EnsembleModel(2, 2, epochs=5)
    model.add_data(*data(10, torch.Generator().manual_seed(0)))
    with pytest.raises(ValueError, match="unknown for EnsembleModel"):
        make_schedule("rkhs", B=1.0, R=0.01)(model)
    assert make_schedule("constant", value=2.0)(model) == 2.0
