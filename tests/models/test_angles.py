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


def cartpole_angles(**model):
    return load_config(
        "experiments/cartpole/run.toml",
        model={"kernel": "rbf_angles", "angles": [2]} | model,
        episodes=1,
    )


def test_model_angles_makes_cartpole_periodic_in_theta_by_the_chord_formula():
    """CartPole declares no angles (its reward is not periodic in theta), but its f - s
    is: ``model.angles = [2]`` embeds theta alone. Reference: the RBF with theta's
    squared distance replaced by the chord's, 4 sin^2((th - th') / 2), written out here."""
    from gp_rhc.models.kernels import evaluate

    task = make("cartpole", horizon=50)
    ls = torch.tensor([0.7, 1.3, 0.9, 2.0, 1.1, 0.6, 1.7], dtype=torch.float64)
    cfg = cartpole_angles(lengthscale=ls.tolist(), outputscale=0.3)
    assert cfg.model.angles == [2] and cfg.to_dict()["model"]["angles"] == [2]
    assert "angles" not in load_config("experiments/cartpole/run.toml").to_dict()["model"]
    kernel = build_model(task, cfg.model, 0).kernel
    g = torch.Generator().manual_seed(3)
    z1 = torch.randn(9, 7, generator=g, dtype=torch.float64) * 3
    z2 = torch.randn(11, 7, generator=g, dtype=torch.float64) * 3
    diff = z1[:, None, :] - z2[None, :, :]
    sq = (diff / ls) ** 2
    sq[..., 2] = 4 * torch.sin(diff[..., 2] / 2) ** 2 / ls[2] ** 2
    want = 0.3 * torch.exp(-0.5 * sq.sum(-1))
    got = evaluate(kernel, z1, z2)
    assert got.shape == (4, 9, 11)
    assert torch.allclose(got, want.expand(4, 9, 11), atol=1e-12)
    turn = torch.zeros(7, dtype=torch.float64)
    turn[2] = 2 * torch.pi
    assert torch.allclose(evaluate(kernel, z1 + turn, z2), got, atol=1e-12)
    assert (evaluate(kernel, z1 + turn.roll(-2), z2) - got).abs().max() > 1e-3  # x is not


def test_model_angles_and_the_embedded_lengthscale_are_checked_at_load():
    """The embedding's own lengthscale [p][d + k] (a fit's) is taken as given; wrong
    angles, angles without the kernel, and an angle kernel on a task without angles are
    refused at load time, naming the key."""
    rows = [[0.5 + 0.1 * i + j for i in range(8)] for j in range(4)]  # d + 1 = 8 per output
    model = build_model(make("cartpole", horizon=50), cartpole_angles(lengthscale=rows).model, 0)
    assert torch.allclose(
        torch.tensor(model.diagnostics()["lengthscale"], dtype=torch.float64),
        torch.tensor(rows, dtype=torch.float64),
    )
    with pytest.raises(ValueError, match=r"model.lengthscale.*\[4, 8\]"):
        cartpole_angles(lengthscale=[r + [1.0] for r in rows])
    for angles, match in (([7], "indices 0 to d - 1"), ([2, 2], "distinct"), ([], "distinct")):
        with pytest.raises(ValueError, match=rf"model.angles.*{match}"):
            cartpole_angles(angles=angles)
    with pytest.raises(ValueError, match='model.angles.*"rbf_angles" only'):
        cartpole_angles(kernel="rbf")
    with pytest.raises(ValueError, match="model.kernel.*declares no angles"):
        load_config("experiments/cartpole/run.toml", model={"kernel": "rbf_angles"}, episodes=1)


def test_the_sparse_gp_with_every_point_inducing_is_the_exact_angle_gp():
    """``model.kind = "sparse"`` with ``rbf_angles``: with an inducing point at every
    datum the VFE posterior is the exact one (Titsias 2009), so the sparse model built by
    the config must predict what the exact model does (40 data, 64 inducing points by
    default), periodic in theta included."""
    task = make("cartpole", horizon=50)
    cfg = cartpole_angles(lengthscale=1.5, noise=1e-3)
    sparse_cfg = cartpole_angles(kind="sparse", lengthscale=1.5, noise=1e-3)  # 64 inducing
    exact, sparse = build_model(task, cfg.model, 0), build_model(task, sparse_cfg.model, 0)
    g = torch.Generator().manual_seed(3)
    Z = torch.randn(40, task.input_dim, generator=g, dtype=torch.float64)
    Y = torch.sin(Z[:, :4]) * 0.1
    exact.set_data(Z, Y)
    sparse.set_data(Z, Y)
    z = torch.randn(25, task.input_dim, generator=g, dtype=torch.float64)
    turn = torch.zeros(task.input_dim, dtype=torch.float64)
    turn[2] = 2 * torch.pi
    for a, b in zip(exact.predict(z), sparse.predict(z), strict=True):
        assert torch.allclose(a, b, atol=1e-5), (a - b).abs().max()
    for a, b in zip(sparse.predict(z), sparse.predict(z + turn), strict=True):
        assert torch.allclose(a, b, atol=1e-8)


def test_the_embedding_puts_cos_and_sin_at_each_angles_place():
    """Two angles, given out of order, among five inputs of a [2, 3, 5] batch: written out
    by hand, each angle th at its own position becomes (cos th, sin th), the rest kept,
    bit for bit (the kernel's rows, cached on embedded data, depend on this order)."""
    import gpytorch

    from gp_rhc.models.kernels import AngleEmbedding

    emb = AngleEmbedding(gpytorch.kernels.RBFKernel(ard_num_dims=7), angles=(3, 1))
    x = torch.randn(2, 3, 5, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    c, s = torch.cos, torch.sin
    want = torch.stack(
        [x[..., 0], c(x[..., 1]), s(x[..., 1]), x[..., 2], c(x[..., 3]), s(x[..., 3]), x[..., 4]],
        -1,
    )
    assert torch.equal(emb.embed(x), want)
    assert torch.equal(emb.embed(x[0, :, :4]), want[0, :, :6])  # another width: a new order


def test_an_embedding_pickled_by_older_code_embeds_as_a_new_one():
    """A checkpoint written before the angles' index joined the embedding's cache holds
    an embedding whose cache is the gather's order alone (``_order_d``, ``_order``):
    loaded by today's code it must embed as a new embedding does, not fail on the part
    its cache lacks (as replanning a run of 2026-12-23 did)."""
    import pickle

    import gpytorch

    from gp_rhc.models.kernels import AngleEmbedding

    new = AngleEmbedding(gpytorch.kernels.RBFKernel(ard_num_dims=6), angles=(0, 2))
    x = torch.randn(4, 4, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    old = pickle.loads(pickle.dumps(AngleEmbedding(new.base, angles=(0, 2))))
    for key in list(old.__dict__):
        if key.startswith("_gather"):
            del old.__dict__[key]
    old.__dict__.update(_order_d=4, _order=torch.tensor([4, 6, 1, 5, 7, 3]))  # older cache
    assert torch.equal(old.embed(x), new.embed(x))
