"""The planning posterior: exact mean, the variance of a greedy data subset."""

import pytest
import torch

from gp_rhc.models import ExactGPModel
from gp_rhc.models.linear import LinearGPModel
from gp_rhc.models.planning import SubsetPosterior, greedy_subset, subset_mean_weights


def model(n=300, seed=0):
    g = torch.Generator().manual_seed(seed)
    Z = torch.rand(n, 3, generator=g, dtype=torch.float64) * 4 - 2
    Y = torch.stack([torch.sin(Z[:, 0]) * Z[:, 1], torch.cos(Z.sum(-1))], -1)
    m = ExactGPModel(3, 2, lengthscale=[0.7, 1.0, 1.3], outputscale=[0.5, 1.0], noise=1e-3)
    m.set_data(Z, Y)
    return m


def test_subset_std_is_never_below_the_exact_and_the_mean_is_exact():
    m = model()
    z = torch.rand(500, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64) * 6 - 3
    mu, sd = m.predict(z)
    for size in (5, 40, 150):
        sub = SubsetPosterior(m, size=size, tol=0.0)
        assert len(sub.subset) == size
        mu_s, sd_s = sub.predict(z)
        assert torch.equal(mu_s, mu)
        assert (sd_s >= sd * (1 - 1e-9)).all()
        # brute force: the std is that of the exact GP given the subset's data alone
        alone = ExactGPModel(3, 2, lengthscale=[0.7, 1.0, 1.3], outputscale=[0.5, 1.0], noise=1e-3)
        alone.set_data(m.Z[sub.subset], m.Y[sub.subset])
        assert torch.allclose(sd_s, alone.predict(z)[1], rtol=1e-7, atol=1e-10)
    # more points, tighter: the std of the 150-point subset is below the 5-point one's
    assert (
        SubsetPosterior(m, 150, 0.0).predict(z)[1]
        <= SubsetPosterior(m, 5, 0.0).predict(z)[1] + 1e-12
    ).all()


def test_the_whole_data_as_subset_is_the_exact_posterior():
    m = model(n=80)
    z = torch.randn(50, 3, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    sub = SubsetPosterior(m, size=1000, tol=0.0)
    assert sorted(sub.subset.tolist()) == list(range(80))
    # what is left at the data is then the exact posterior's own variance there
    exact_left = (m.predict(m.Z)[1].pow(2) / torch.tensor([0.5, 1.0])).amax()
    assert abs(sub.variance_left - float(exact_left)) < 1e-8
    assert torch.allclose(sub.predict(z)[1], m.predict(z)[1], rtol=1e-6, atol=1e-9)


def test_greedy_stops_at_the_tolerance_and_says_what_is_left():
    """Brute force: the relative variance left at every data point, from the exact GP on
    the subset, is at most tol, and equals what greedy_subset reports."""
    m = model()
    idx, left = greedy_subset(m, size=300, tol=1e-2)
    assert len(idx) < 300 and len(set(idx.tolist())) == len(idx)
    sub_model = ExactGPModel(3, 2, lengthscale=[0.7, 1.0, 1.3], outputscale=[0.5, 1.0], noise=1e-3)
    sub_model.set_data(m.Z[idx], m.Y[idx])
    _, sd = sub_model.predict(m.Z)
    rel = (sd.pow(2) / torch.tensor([0.5, 1.0])).amax(-1)
    assert float(rel.max()) <= 1e-2 + 1e-9
    assert abs(float(rel.max()) - left) < 1e-8


def test_the_subset_posterior_needs_the_function_space_exact_gp():
    lin = LinearGPModel(3, 2, kernel="linear")
    with pytest.raises(TypeError, match="exact GP"):
        SubsetPosterior(lin)
    from gp_rhc.models.sparse import SparseGPModel

    with pytest.raises(TypeError, match="exact GP"):  # its predict is the VFE one, not exact
        SubsetPosterior(SparseGPModel(3, 2))
    with pytest.raises(ValueError, match="subset_size"):
        SubsetPosterior(model(n=10), size=0)


def test_the_subset_mean_is_within_its_certified_bound_and_keeps_the_confidence_set():
    """|mu_S - mu| <= c_j sigma_S,j at every z, near the data and far from it; with
    beta > 0 the widened set {mu_S +- beta sigma_S (1 + c / beta)} contains the exact
    set {mu +- beta sigma} (what line 9's optimism and line 10's pessimism need)."""
    m = model()
    g = torch.Generator().manual_seed(3)
    z = torch.cat(
        [
            m.Z + 0.05 * torch.randn(300, 3, generator=g, dtype=torch.float64),
            torch.rand(3000, 3, generator=g, dtype=torch.float64) * 8 - 4,
        ]
    )
    mu, sd = m.predict(z)
    bounds = []
    for size in (5, 40, 150):
        sub = SubsetPosterior(m, size=size, tol=0.0)
        w, c = subset_mean_weights(m, sub.subset, sub._variance_of[1])
        plain = SubsetPosterior(m, size=size, tol=0.0, mean=True)  # beta = 0: std unscaled
        mu_s, sd_s = plain.predict(z)
        assert torch.equal(sd_s, sub.predict(z)[1])
        assert ((mu_s - mu).abs() <= c * sd_s + 1e-12).all()
        assert (mu_s - mu).abs().max() > 1e-3  # an approximation: the test has teeth
        assert plain.mean_bound == float(c.max())
        bounds.append(float(c.max()))
        for beta in (0.5, 2.0):
            wide_mu, wide_sd = SubsetPosterior(m, size, 0.0, mean=True, beta=beta).predict(z)
            assert (wide_mu + beta * wide_sd >= mu + beta * sd - 1e-12).all()
            assert (wide_mu - beta * wide_sd <= mu - beta * sd + 1e-12).all()
    # nested subsets represent more of the mean: the bound shrinks
    assert bounds[0] > bounds[1] > bounds[2]


def test_the_subset_mean_of_all_the_data_is_the_exact_mean():
    m = model(n=80)
    z = torch.randn(50, 3, generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    sub = SubsetPosterior(m, size=1000, tol=0.0, mean=True, beta=1.0)
    assert torch.allclose(sub.predict(z)[0], m.predict(z)[0], rtol=0, atol=1e-8)
    assert sub.mean_bound < 1e-4
    assert sub.diagnostics()["planning_mean_bound"] == sub.mean_bound
