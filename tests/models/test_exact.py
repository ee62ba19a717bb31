"""The exact GP: agreement with gpytorch, exact gradients, incremental updates, errors."""

import pytest
import torch

from gp_rhc.information import information_gain_direct
from gp_rhc.models import ExactGPModel, NotPSDError
from gp_rhc.models.cholesky import JitterLog, robust_cholesky
from gp_rhc.models.exact import exact_settings

D, P = 4, 3


def data(n, seed=0, freq=2.0):
    g = torch.Generator().manual_seed(seed)
    Z = torch.rand(n, D, generator=g, dtype=torch.float64) * 2 - 1
    W = torch.randn(D, P, generator=g, dtype=torch.float64)
    return Z, torch.sin(freq * Z @ W) + 0.05 * torch.randn(n, P, generator=g, dtype=torch.float64)


def mean_fn(z):
    return -0.1 * z[..., :P]


@pytest.mark.parametrize("kernel", ["rbf", "matern52", "matern12", "linear"])
def test_matches_gpytorch_exact_prediction(kernel):
    Z, Y = data(120)
    model = ExactGPModel(
        D,
        P,
        kernel=kernel,
        lengthscale=[0.5, 0.7, 0.9, 1.1],
        outputscale=[0.5, 1.0, 2.0],
        noise=[1e-3, 1e-2, 1e-1],
        mean=mean_fn,
    )
    model.set_data(Z, Y)
    zq = torch.rand(9, D, dtype=torch.float64)
    mu, sd = model.predict(zq)
    gp, _ = model.to_gpytorch()
    with exact_settings(model.n), torch.no_grad():
        post = gp(zq.expand(P, 9, D))
    assert torch.allclose(mu, post.mean.T + mean_fn(zq), atol=1e-10)
    assert torch.allclose(sd, post.variance.clamp_min(0).sqrt().T, atol=1e-8)
    batched = model.posterior_mean(zq.reshape(3, 3, D))  # the mean alone, any batch shape
    assert torch.allclose(batched.reshape(9, P), post.mean.T + mean_fn(zq), atol=1e-10)


@pytest.mark.parametrize(
    "noise, factor_shared", [(1e-2, True), ([1e-3, 1e-2, 1e-1], False)], ids=["same", "own"]
)
def test_one_kernel_for_every_output_matches_gpytorch(noise, factor_shared):
    # one lengthscale and outputscale for all outputs: the kernel rows are computed once
    # for all p outputs, and with one noise the triangular solves too; the posterior and
    # its gradient must still be gpytorch's, output by output
    Z, Y = data(120)
    model = ExactGPModel(D, P, lengthscale=0.7, outputscale=0.5, noise=noise, mean=mean_fn)
    model.set_data(Z, Y)
    assert model._data.cross.shared and model._data.shared is factor_shared
    zq = (torch.rand(9, D, dtype=torch.float64) * 2 - 1).requires_grad_(True)
    mu, sd = model.predict(zq)
    assert model._data.cross.rows(zq).shape[0] == 1
    gp, _ = model.to_gpytorch()
    with exact_settings(model.n):
        post = gp(zq.expand(P, 9, D))
        g_ref = torch.autograd.grad((post.mean.T + post.variance.sqrt().T).sum(), zq)[0]
    assert torch.allclose(mu, post.mean.T.detach() + mean_fn(zq), atol=1e-10)
    assert torch.allclose(sd, post.variance.detach().clamp_min(0).sqrt().T, atol=1e-8)
    g_ours = torch.autograd.grad((mu - mean_fn(zq) + sd).sum(), zq)[0]
    assert torch.allclose(g_ours, g_ref, atol=1e-8)


def test_gradients_of_mean_and_std_are_exact():
    Z, Y = data(80)
    model = ExactGPModel(D, P, lengthscale=0.6, noise=1e-2)
    model.set_data(Z, Y)
    zq = (torch.rand(5, D, dtype=torch.float64) * 2 - 1).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda z: model.predict(z)[0], (zq,), eps=1e-6, atol=1e-6)
    assert torch.autograd.gradcheck(lambda z: model.predict(z)[1], (zq,), eps=1e-6, atol=1e-6)
    # and they equal autograd through gpytorch's own exact posterior
    gp, _ = model.to_gpytorch()
    with exact_settings(model.n):
        post = gp(zq.expand(P, 5, D))
        g_ref = torch.autograd.grad(post.variance.sqrt().sum(), zq)[0]
    g_ours = torch.autograd.grad(model.predict(zq)[1].sum(), zq)[0]
    assert torch.allclose(g_ours, g_ref, atol=1e-8)


def test_incremental_update_equals_refit():
    Z, Y = data(260)
    inc = ExactGPModel(D, P, lengthscale=0.5, noise=1e-3, mean=mean_fn)
    inc.set_data(Z[:100], Y[:100])
    for start in range(100, 260, 40):  # episodes of 40 transitions
        inc.add_data(Z[start : start + 40], Y[start : start + 40])
    ref = ExactGPModel(D, P, lengthscale=0.5, noise=1e-3, mean=mean_fn)
    ref.set_data(Z, Y)
    assert torch.allclose(inc.L, ref.L, atol=1e-8)
    zq = torch.rand(50, D, dtype=torch.float64)
    for a, b in zip(inc.predict(zq), ref.predict(zq), strict=True):
        assert torch.allclose(a, b, atol=1e-8)
    assert torch.allclose(inc.information_gain, ref.information_gain, atol=1e-8)


def test_information_gain_equals_direct_log_det():
    Z, Y = data(150)
    model = ExactGPModel(D, P, lengthscale=[0.3, 0.5, 1.0, 2.0], noise=[1e-3, 1e-2, 0.3])
    model.add_data(Z[:70], Y[:70])
    model.add_data(Z[70:], Y[70:])
    direct = information_gain_direct(model.kernel.forward(Z, Z), model.noise)
    assert torch.allclose(model.information_gain, direct, rtol=1e-10)


@pytest.mark.parametrize("kernel", ["rbf", "matern12", "matern32", "matern52", "linear", "angles"])
def test_prior_variance_is_gpytorchs_diagonal_bit_for_bit(kernel):
    """Independent reference: gpytorch's own k(z, z) (``diag=True``), which the shortcut
    for stationary kernels (the outputscale, no kernel evaluated) must equal exactly, so
    planning rollouts that use it give the same numbers as before it."""
    from gp_rhc.models.kernels import evaluate, make_kernel, prior_variance

    name, angles = ("rbf_angles", (1,)) if kernel == "angles" else (kernel, ())
    k = make_kernel(name, D, P, [0.5, 0.7, 0.9, 1.1], [0.5, 1.0, 2.0], angles=angles)
    z = torch.randn(7, D, generator=torch.Generator().manual_seed(3), dtype=torch.float64) * 3
    z.requires_grad_(True)
    ours, ref = prior_variance(k, z), evaluate(k, z, z, diag=True)
    assert ours.shape == ref.shape == (P, 7) and torch.equal(ours, ref)
    if kernel != "linear":  # k(z, z) does not move with z
        assert torch.equal(ours, k.outputscale.detach()[:, None].expand(P, 7))
        (grad,) = torch.autograd.grad(ours.sum(), z, allow_unused=True)
        assert grad is None or not grad.any()


def test_empty_model_predicts_the_prior():
    model = ExactGPModel(D, P, outputscale=2.0, mean=mean_fn)
    zq = torch.rand(3, D, dtype=torch.float64)
    mu, sd = model.predict(zq)
    assert torch.allclose(mu, mean_fn(zq)) and torch.allclose(sd, torch.full_like(sd, 2**0.5))
    assert torch.allclose(model.posterior_mean(zq), mean_fn(zq))
    assert (model.information_gain == 0).all()


def test_fitted_mode_recovers_the_noise_and_refits_on_new_data():
    Z, Y = data(200, freq=1.0)
    model = ExactGPModel(D, P, hyper="fitted", noise=0.1, lengthscale=1.0)
    model.set_data(Z[:150], Y[:150])
    assert torch.allclose(model.noise, torch.full((P,), 0.05**2), rtol=0.6)
    first = model.diagnostics()["lengthscale"]
    model.add_data(Z[150:], Y[150:])
    assert model.n == 200 and model.diagnostics()["lengthscale"] != first
    ref = ExactGPModel(
        D,
        P,
        lengthscale=torch.tensor(model.diagnostics()["lengthscale"]),
        outputscale=model.kernel.outputscale,
        noise=model.noise,
    )
    ref.set_data(Z, Y)
    zq = torch.rand(7, D, dtype=torch.float64)
    assert torch.allclose(model.predict(zq)[1], ref.predict(zq)[1], atol=1e-8)


def test_jitter_is_recorded_not_silent():
    Z, Y = data(30)
    Z = torch.cat([Z, Z])  # duplicated inputs
    model = ExactGPModel(D, P, kernel="linear", noise=1e-300)
    model.set_data(Z, torch.cat([Y, Y]))
    diag = model.diagnostics()
    assert diag["jitter_events"] > 0 and diag["max_jitter"] > 0
    assert all(e[0] == 60 for e in model.jitter.events)


def test_not_psd_after_escalation_names_size_and_jitter():
    A = torch.tensor([[1.0, 2.0], [2.0, 1.0]], dtype=torch.float64)[None]
    with pytest.raises(NotPSDError, match=r"not positive definite with 7 data points.*1e-06"):
        robust_cholesky(A, JitterLog(), n_data=7)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        (dict(hyper="learned"), "`hyper` must be one of"),
        (dict(noise=-1.0), "`noise` .* must be positive"),
        (dict(kernel="cosine"), "`kernel` must be one of"),
        (dict(lengthscale=[1.0, 2.0]), "`lengthscale` must be positive"),
        (dict(outputscale=0.0), "`outputscale` must be positive"),
    ],
)
def test_bad_construction(kw, message):
    with pytest.raises(ValueError, match=message):
        ExactGPModel(D, P, **kw)


def test_bad_data_and_queries():
    model = ExactGPModel(D, P)
    Z, Y = data(10)
    bad = Z.clone()
    bad[3, 1] = float("nan")
    with pytest.raises(ValueError, match="`Z` has 1 non-finite entries"):
        model.add_data(bad, Y)
    with pytest.raises(ValueError, match=r"`Y` must be a tensor of shape \[n, 3\]"):
        model.add_data(Z, Y[:, :2])
    with pytest.raises(ValueError, match="`Z` has 10 rows but `Y` has 9"):
        model.add_data(Z, Y[:9])
    with pytest.raises(ValueError, match=r"`z` must have shape \[\.\.\., 4\]"):
        model.predict(torch.zeros(3, 5))


def test_a_graph_held_across_updates_keeps_its_factor():
    """add_data reuses old factor memory only when nothing refers to it (graphs included)."""
    Z, Y = data(260)
    model = ExactGPModel(D, P, lengthscale=0.5, noise=1e-3)
    model.set_data(Z[:200], Y[:200])
    model.add_data(Z[200:210], Y[200:210])  # this factor lives in reusable memory
    zq = torch.rand(6, D, dtype=torch.float64, requires_grad=True)
    _, sd = model.predict(zq)
    expected = torch.autograd.grad(sd.sum(), zq, retain_graph=True)[0]
    for start in range(210, 260, 10):  # updates that would recycle that memory
        model.add_data(Z[start : start + 10], Y[start : start + 10])
    assert torch.equal(torch.autograd.grad(sd.sum(), zq)[0], expected)
