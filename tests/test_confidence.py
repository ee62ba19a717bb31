"""beta_t schedules: hand-computed values, guards, and the factory."""

import math

import pytest
import torch

from gp_rhc.confidence import (
    ConstantBeta,
    IGPUCBBeta,
    RecalibratedBeta,
    RKHSBeta,
    igp_ucb_regulariser,
    make_schedule,
)
from gp_rhc.models import ExactGPModel


def model_with_data(noise):
    g = torch.Generator().manual_seed(0)
    m = ExactGPModel(2, 2, lengthscale=0.5, noise=noise)
    Z = torch.rand(20, 2, generator=g, dtype=torch.float64)
    m.set_data(Z, torch.sin(3 * Z))
    return m


def test_rkhs_beta_by_hand():
    m = model_with_data([1e-2, 4e-2])
    I = m.information_gain
    beta = RKHSBeta(B=[1.0, 2.0], R=[0.1, 0.1], delta=0.05)
    expected = torch.tensor(
        [
            1.0 + 0.1 / 0.1 * math.sqrt(2 * I[0] + 2 * math.log(2 / 0.05)),
            2.0 + 0.1 / 0.2 * math.sqrt(2 * I[1] + 2 * math.log(2 / 0.05)),
        ],
        dtype=torch.float64,
    )
    assert torch.allclose(beta.per_output(m), expected)
    assert beta(m) == pytest.approx(float(expected.max()))


def test_rkhs_beta_grows_with_data():
    m = ExactGPModel(1, 1, lengthscale=0.3, noise=1e-2)
    s = RKHSBeta(B=1.0, R=0.1, delta=0.1)
    betas = []
    for k in range(4):
        betas.append(s(m))
        m.add_data(
            torch.full((5, 1), 0.2 * k, dtype=torch.float64)
            + torch.rand(5, 1, dtype=torch.float64),
            torch.zeros(5, 1, dtype=torch.float64),
        )
    assert betas[0] == pytest.approx(1.0 + math.sqrt(2 * math.log(10)))
    assert all(b2 > b1 for b1, b2 in zip(betas, betas[1:], strict=False))


def test_igp_ucb_by_hand_and_its_regulariser_guard():
    T = 50
    m = model_with_data(igp_ucb_regulariser(T))
    s = IGPUCBBeta(B=1.0, R=0.5, T=T, delta=0.1)
    gamma = m.information_gain
    expected = 1.0 + 0.5 * torch.sqrt(2 * (gamma + 1 + math.log(2 / 0.1)))
    assert torch.allclose(s.per_output(m), expected)
    with pytest.raises(ValueError, match=r"IGP-UCB needs .* 1 \+ 2/T = 1.04"):
        s(model_with_data(0.01))


def test_constant_and_recalibrated():
    m = model_with_data(1e-2)
    assert ConstantBeta(2.0)(m) == 2.0
    r = RecalibratedBeta(target=0.9)
    assert r(m) == 1.0
    g = torch.Generator().manual_seed(5)
    Z = torch.rand(200, 2, generator=g, dtype=torch.float64)
    value = r.fit(m, Z, torch.sin(3 * Z))
    mu, sd = m.predict(Z)
    inside = ((torch.sin(3 * Z) - mu).abs() <= value * sd).all(-1).double().mean()
    assert inside >= 0.9 and r(m) == value


@pytest.mark.parametrize(
    ("name", "kw", "err", "message"),
    [
        ("ucb", {}, ValueError, "unknown beta schedule 'ucb'"),
        ("constant", {"value": 0.0}, ValueError, r"`value` must be a finite number in \(0.0"),
        ("rkhs", {"B": 1.0, "R": 0.1, "delta": 1.5}, ValueError, "`delta` must be"),
        ("rkhs", {"B": -1.0, "R": 0.1}, ValueError, "`B` must be finite and >= 0"),
        ("rkhs", {"B": 1.0}, TypeError, "beta schedule 'rkhs'"),
        ("igp_ucb", {"B": 1.0, "R": 0.1, "T": 0}, ValueError, "`T` must be an integer"),
    ],
)
def test_factory_errors(name, kw, err, message):
    with pytest.raises(err, match=message):
        make_schedule(name, **kw)
