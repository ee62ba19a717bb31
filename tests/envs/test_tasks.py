"""Task properties: ranges, Lipschitz constants, gradients, RKHS norms, misalignment."""

import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from gp_rhc.envs import TASKS, make

from .helpers import constant, random_inputs

VARIANTS = [(name, {}) for name in TASKS] + [
    ("pendulum", {"variant": "paper_code"}),
    ("pendulum", {"variant": "paper_code", "smooth_cost": True}),
]
IDS = [n + "".join(f"-{v}" for v in kw.values()) for n, kw in VARIANTS]


def test_every_registered_task_builds_with_its_defaults():
    """Derived from the registry: a new task needs no edit here (the built-ins must be in it)."""
    assert {"rkhs", "linear", "pendulum", "cartpole", "lane_merge", "misaligned"} <= set(TASKS)
    for name in TASKS:
        t = make(name)
        for attr in ("state_dim", "action_dim", "adversary_dim", "horizon", "s0"):
            assert hasattr(t, attr)
        assert t.s0.shape == (t.state_dim,)


@pytest.mark.parametrize(("name", "kw"), VARIANTS, ids=IDS)
@given(data=st.data())
def test_reward_and_utility_in_unit_interval(name, kw, data):
    """Any finite state (far outside the operating box too) and any in-box actions."""
    task = make(name, **kw)
    big = st.floats(-1e4, 1e4, allow_nan=False)
    s = torch.tensor(data.draw(st.lists(big, min_size=task.state_dim, max_size=task.state_dim)))

    def in_box(low, high):
        unit = data.draw(st.lists(st.floats(0, 1), min_size=low.numel(), max_size=low.numel()))
        return low + torch.tensor(unit) * (high - low)

    a = in_box(task.action_low, task.action_high)
    abar = in_box(task.adversary_low, task.adversary_high)
    for fn in (task.reward, task.utility):
        v = float(fn(s, a, abar))
        assert 0.0 <= v <= 1.0


@pytest.mark.parametrize(("name", "kw"), VARIANTS, ids=IDS)
@pytest.mark.parametrize("which", ["f", "r", "u"])
def test_stated_lipschitz_constants_not_exceeded(name, kw, which):
    """Finite-difference slopes on random pairs, far and near, stay below the stated L."""
    task = make(name, **kw)
    L = task.lipschitz[which].value
    if L is None:
        pytest.skip(f"{name}: {task.lipschitz[which].method}")
    fn = {"f": task.dynamics, "r": task.reward, "u": task.utility}[which]
    n = 4000
    s1, a1, b1 = random_inputs(task, n, seed=1)
    s2, a2, b2 = random_inputs(task, n, seed=2)
    # near pairs: a small step from the first points, kept inside the action boxes
    t = 1e-3
    s3, a3, b3 = s1 + t * (s2 - s1), a1 + t * (a2 - a1), b1 + t * (b2 - b1)
    z1 = torch.cat([s1, a1, b1], -1)
    worst = 0.0
    for s, a, b in ((s2, a2, b2), (s3, a3, b3)):
        dz = (torch.cat([s, a, b], -1) - z1).norm(dim=-1)
        dout = (fn(s, a, b) - fn(s1, a1, b1)).reshape(n, -1).norm(dim=-1)
        worst = max(worst, float((dout / dz).max()))
    assert worst <= L * (1 + 1e-9), f"slope {worst} exceeds L_{which} = {L}"
    assert worst > 0.05 * L, f"L_{which} = {L} is suspiciously loose (largest slope {worst})"


def test_an_estimated_lipschitz_constant_is_computed_on_first_use_only(monkeypatch):
    """Building a task (as validating a config does) estimates nothing; the first read of
    ``lipschitz`` estimates L_f once, a second read reuses it; a task pickled with its
    constants in its ``__dict__`` (before they were lazy) keeps them."""
    import gp_rhc.envs.base as base

    calls = []
    real = base.max_jacobian_norm
    monkeypatch.setattr(
        base, "max_jacobian_norm", lambda fn, z: calls.append(len(z)) or real(fn, z)
    )
    task = make("cartpole")
    assert calls == []
    L = task.L_f
    assert calls == [20000]
    assert task.lipschitz["f"].value == L and task.L_f == L
    assert calls == [20000]
    older = make("cartpole")
    older.__dict__["lipschitz"] = {"f": base.Lipschitz(7.0, "stored")}
    assert older.L_f == 7.0 and calls == [20000]


def test_a_task_without_lipschitz_constants_says_what_to_define():
    from gp_rhc.envs.base import Task

    class Bare(Task):
        pass

    with pytest.raises(NotImplementedError, match=r"Bare defines no lipschitz_constants\(\)"):
        _ = Bare().L_f


@pytest.mark.parametrize(("name", "kw"), VARIANTS, ids=IDS)
def test_unbatched_and_batched_inputs_agree(name, kw):
    task = make(name, **kw)
    s, a, abar = random_inputs(task, 4, seed=9)
    for fn in (task.dynamics, task.reward, task.utility):
        batched = fn(s, a, abar)
        single = torch.stack([fn(s[i], a[i], abar[i]) for i in range(4)])
        assert single.shape == batched.shape
        assert torch.allclose(single, batched, atol=1e-12)
    assert task.dynamics(s[0], a[0], abar[0]).shape == (task.state_dim,)


@pytest.mark.parametrize(("name", "kw"), VARIANTS, ids=IDS)
def test_dynamics_gradients_match_finite_differences(name, kw):
    task = make(name, **kw)
    s, a, abar = random_inputs(task, 3, seed=5)
    # keep the actions strictly inside the box so the central differences stay valid
    a = a.clamp(task.action_low * 0.99, task.action_high * 0.99)
    abar = abar.clamp(task.adversary_low * 0.99, task.adversary_high * 0.99)
    args = tuple(x.clone().requires_grad_(True) for x in (s, a, abar))
    assert torch.autograd.gradcheck(task.dynamics, args, eps=1e-6, atol=1e-5)


@pytest.mark.parametrize("state_dim", [1, 2])
def test_rkhs_norm_equals_direct_recomputation(state_dim):
    task = make("rkhs", seed=7, B=0.4, state_dim=state_dim)
    kern = task.gpytorch_kernel()
    K = kern(task.centers, task.centers).to_dense()  # [p, m, m], gpytorch's own evaluation
    for j in range(state_dim):
        alpha = task.alpha[:, j]
        direct = sum(
            alpha[i] * alpha[k] * K[j, i, k] for i in range(len(alpha)) for k in range(len(alpha))
        )
        assert math.sqrt(float(direct)) == pytest.approx(0.4, rel=1e-10)
        assert float(task.rkhs_norms[j]) == pytest.approx(math.sqrt(float(direct)), rel=1e-10)


def test_rkhs_difference_is_the_kernel_expansion():
    task = make("rkhs", seed=3, state_dim=2, mean_decay=0.1)
    s, a, abar = random_inputs(task, 50, seed=0)
    z = torch.cat([s, a, abar], -1)
    K = task.gpytorch_kernel()(z, task.centers).to_dense()  # [p, n, m]
    expected = s - 0.1 * s + torch.einsum("jnm,mj->nj", K, task.alpha)
    assert torch.allclose(task.dynamics(s, a, abar), expected, atol=1e-12)


def test_rkhs_world_is_determined_by_its_seed():
    a, b, c = make("rkhs", seed=1), make("rkhs", seed=1), make("rkhs", seed=2)
    assert torch.equal(a.alpha, b.alpha) and torch.equal(a.centers, b.centers)
    assert not torch.equal(a.alpha, c.alpha)


def test_misaligned_reward_and_utility_worst_adversaries_differ():
    """Against a fixed agent, the J_r-minimising and J_u-minimising adversaries are opposite."""
    task = make("misaligned", noise_std=0.0)
    agent = constant([1.0], 1)  # full push towards progress
    levels = torch.linspace(-1, 1, 21)
    J_r, J_u = [], []
    for level in levels:
        traj = task.rollout(agent, constant([float(level)], 1), n=1)
        J_r.append(float(traj.J_r))
        J_u.append(float(traj.J_u))
    worst_r = float(levels[torch.tensor(J_r).argmin()])
    worst_u = float(levels[torch.tensor(J_u).argmin()])
    assert worst_r == -1.0 and worst_u == 1.0
    # and neither adversary is near-worst for the other objective
    assert J_u[0] - min(J_u) > 1.0 and J_r[-1] - min(J_r) > 1.0


@pytest.mark.parametrize(("name", "kw"), VARIANTS, ids=IDS)
def test_rollout_shapes_sums_and_seeding(name, kw):
    task = make(name, **kw)
    agent = constant((task.action_low + task.action_high) / 2, task.action_dim)
    adv = constant(task.adversary_high, task.adversary_dim)
    t1 = task.rollout(agent, adv, n=3, generator=torch.Generator().manual_seed(4))
    t2 = task.rollout(agent, adv, n=3, generator=torch.Generator().manual_seed(4))
    H, p = task.horizon, task.state_dim
    assert t1.states.shape == (3, H + 1, p)
    assert t1.actions.shape == (3, H, task.action_dim)
    assert t1.adversary_actions.shape == (3, H, task.adversary_dim)
    assert t1.inputs.shape == (3, H, p + task.action_dim + task.adversary_dim)
    assert torch.equal(t1.states, t2.states)
    assert torch.allclose(t1.J_r, t1.rewards.sum(-1)) and t1.J_u.shape == (3,)
    mean = task.dynamics(t1.states[:, :-1], t1.actions, t1.adversary_actions)
    resid = t1.states[:, 1:] - mean
    if task.noise_std == 0:
        assert resid.abs().max() == 0
    else:  # the residuals are the N(0, noise_std^2) draws
        assert resid.std() == pytest.approx(task.noise_std, rel=0.25)


def test_fixed_start_and_random_start():
    swing = make("pendulum")
    assert torch.equal(swing.initial_state(4), swing.s0.expand(4, 2))
    assert torch.allclose(swing.s0, torch.tensor([math.pi, 0.0]))
    paper = make("pendulum", variant="paper_code")
    s = paper.initial_state(2000, torch.Generator().manual_seed(0))
    assert s[:, 0].min() >= -math.pi and s[:, 0].max() <= math.pi
    assert s[:, 1].abs().max() <= 1.0 and s[:, 1].std() > 0.5


def test_the_height_cost_pendulum_can_start_as_the_paper_code_does():
    """random_start draws th ~ U[-pi, pi], thdot ~ U[-1, 1] on the swing-up variant (its
    moments against the uniform's: mean 0, std pi / sqrt(3) and 1 / sqrt(3)), keeps the
    height utility, and turns the paper code's start off; a non-boolean is refused."""
    task = make("pendulum", random_start=True)
    s = task.initial_state(20000, torch.Generator().manual_seed(1))
    assert s[:, 0].abs().max() <= math.pi and s[:, 1].abs().max() <= 1.0
    assert s.mean(0).abs().max() < 0.05
    assert s[:, 0].std() == pytest.approx(math.pi / math.sqrt(3), rel=0.02)
    assert s[:, 1].std() == pytest.approx(1 / math.sqrt(3), rel=0.02)
    upright = torch.zeros(1, 2)
    assert task.u(upright, torch.zeros(1, 1), torch.zeros(1, 2)).item() > 0.99  # height utility
    assert task.describe()["random_start"] is True
    fixed = make("pendulum", variant="paper_code", random_start=False)
    assert torch.equal(fixed.initial_state(3), torch.zeros(3, 2))
    with pytest.raises(TypeError, match="random_start"):
        make("pendulum", random_start="yes")


def test_rollout_is_differentiable_in_policy_parameters():
    task = make("linear")
    k = torch.tensor([0.3], requires_grad=True)

    def agent(s):
        return torch.tanh(k * (1.0 - s[..., :1]))

    traj = task.rollout(agent, constant([0.0], 1), n=2, generator=torch.Generator().manual_seed(0))
    traj.J_r.sum().backward()
    assert k.grad is not None and torch.isfinite(k.grad).all() and k.grad.abs() > 0


@pytest.mark.parametrize("name", list(TASKS))
def test_default_threshold_scales_with_the_horizon(name):
    """A shorter horizon keeps the default b inside [0, H] (it is a fraction of H)."""
    long, short = make(name), make(name, horizon=5)
    assert 0 < short.b <= 5 and short.b / 5 == pytest.approx(long.b / long.horizon)
