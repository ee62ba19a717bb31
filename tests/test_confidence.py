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


def test_rkhs_beta_covers_a_linear_world_with_known_norm():
    """An independent reference: with the linear kernel k(x, y) = x . y the GP is ridge
    regression, f(x) = theta . x has ||f||_k = ||theta||, and the self-normalised bound of
    Abbasi-Yadkori et al. (2011, Thm 2) gives |f(x) - mu(x)| <= sigma(x) (B + R / sqrt(lam)
    sqrt(2 log(det(V)^(1/2) det(lam I)^(-1/2) / delta))), V = lam I + X^T X, computed here
    with numpy. The RKHS beta must be at least that (one output: ln(p / delta) = ln(1 /
    delta)), and over 300 draws of the noise the band must hold at every test point in at
    least 1 - delta of them."""
    import numpy as np

    rng = np.random.default_rng(0)
    d, n, lam, R, delta = 3, 40, 0.05, 0.1, 0.1
    theta = rng.normal(size=d)
    B = float(np.linalg.norm(theta))
    X = rng.uniform(-1, 1, size=(n, d))
    X_test = torch.tensor(rng.uniform(-1, 1, size=(200, d)))
    _, logdet = np.linalg.slogdet(np.eye(d) + X.T @ X / lam)
    beta_ay = B + R / math.sqrt(lam) * math.sqrt(logdet + 2 * math.log(1 / delta))
    schedule = RKHSBeta(B=B, R=R, delta=delta)
    failures = 0
    for trial in range(300):
        y = X @ theta + R * rng.normal(size=n)
        m = ExactGPModel(d, 1, kernel="linear", outputscale=1.0, noise=lam)
        m.set_data(torch.tensor(X), torch.tensor(y)[:, None])
        beta = schedule(m)
        if trial == 0:
            assert beta >= beta_ay - 1e-9 and beta <= 1.5 * beta_ay
        mu, sigma = m.predict(X_test)
        f = X_test @ torch.tensor(theta)
        failures += bool(((f - mu[:, 0]).abs() > beta * sigma[:, 0]).any())
    assert failures <= delta * 300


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


def test_igp_ucb_is_above_the_self_normalised_bound_and_guards_its_regulariser():
    """IGP-UCB at regulariser lam = 1 + 2/T is at least the self-normalised bound of the
    same ridge regression (B + R / sqrt(lam) sqrt(log det(V / lam) + 2 log(1 / delta)),
    computed with numpy on a linear world): its sqrt(2 (gamma + 1 + ...)) adds the 1 and
    drops the 1 / sqrt(lam) <= 1."""
    import numpy as np

    T, d, n, R, delta = 50, 3, 40, 0.5, 0.1
    lam = igp_ucb_regulariser(T)
    rng = np.random.default_rng(1)
    X = rng.uniform(-1, 1, size=(n, d))
    theta = rng.normal(size=d)
    m = ExactGPModel(d, 1, kernel="linear", outputscale=1.0, noise=lam)
    m.set_data(torch.tensor(X), torch.tensor(X @ theta)[:, None])
    _, logdet = np.linalg.slogdet(np.eye(d) + X.T @ X / lam)
    B = float(np.linalg.norm(theta))
    ay = B + R / math.sqrt(lam) * math.sqrt(logdet + 2 * math.log(1 / delta))
    beta = IGPUCBBeta(B=B, R=R, T=T, delta=delta)(m)
    assert ay <= beta <= ay + R * math.sqrt(2) + 1e-9
    with pytest.raises(ValueError, match=r"IGP-UCB needs .* 1 \+ 2/T = 1.04"):
        IGPUCBBeta(B=1.0, R=0.5, T=T, delta=0.1)(model_with_data(0.01))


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


def test_beta_scale_multiplies_the_schedule_and_is_validated():
    from gp_rhc.algorithms.rhc_ucrl import build_schedule
    from gp_rhc.config import config_from_dict
    from gp_rhc.envs import make
    from gp_rhc.models import ExactGPModel

    data = {"task": "rkhs", "algorithm": "rhc_ucrl", "episodes": 2}
    task = make("rkhs")
    model = ExactGPModel(3, 1)
    plain = build_schedule(task, config_from_dict({**data, "beta": {"value": 2.0}}))
    scaled = build_schedule(task, config_from_dict({**data, "beta": {"value": 2.0, "scale": 0.1}}))
    assert plain(model) == 2.0 and scaled(model) == pytest.approx(0.2)
    with pytest.raises(ValueError, match="scale"):
        config_from_dict({**data, "beta": {"scale": 0.0}})
