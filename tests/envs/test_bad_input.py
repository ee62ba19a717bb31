"""Bad input raises errors that name the argument and what was expected."""

import math

import pytest
import torch

from gp_rhc.envs import make


@pytest.fixture
def pend():
    return make("pendulum")


def ok(task):
    return (
        torch.zeros(task.state_dim),
        torch.zeros(task.action_dim),
        torch.zeros(task.adversary_dim),
    )


def test_wrong_state_shape(pend):
    _, a, abar = ok(pend)
    with pytest.raises(ValueError, match=r"pendulum.dynamics: `s` must have shape \[\.\.\., 2\]"):
        pend.dynamics(torch.zeros(3), a, abar)


def test_wrong_action_shape(pend):
    s, _, abar = ok(pend)
    with pytest.raises(ValueError, match=r"`a` must have shape \[\.\.\., 1\], got \(2,\)"):
        pend.reward(s, torch.zeros(2), abar)


def test_batch_shapes_that_do_not_broadcast(pend):
    with pytest.raises(ValueError, match="batch shapes do not broadcast"):
        pend.dynamics(torch.zeros(4, 2), torch.zeros(3, 1), torch.zeros(4, 2))


def test_batch_shapes_broadcast(pend):
    out = pend.dynamics(torch.zeros(4, 5, 2), torch.zeros(5, 1), torch.zeros(1, 2))
    assert out.shape == (4, 5, 2)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_state(pend, bad):
    _, a, abar = ok(pend)
    with pytest.raises(ValueError, match=r"`s` has 1 non-finite entries"):
        pend.utility(torch.tensor([0.0, bad]), a, abar)


def test_non_finite_adversary(pend):
    s, a, _ = ok(pend)
    with pytest.raises(ValueError, match=r"`abar` has 2 non-finite"):
        pend.dynamics(s, a, torch.tensor([math.nan, math.nan]))


def test_action_outside_box_is_rejected_not_clipped(pend):
    s, _, abar = ok(pend)
    with pytest.raises(ValueError, match=r"`a` leaves its box \[\[-2\], \[2\]\] by 0.5"):
        pend.dynamics(s, torch.tensor([2.5]), abar)
    with pytest.raises(ValueError, match=r"`abar` leaves its box"):
        pend.dynamics(s, torch.tensor([0.0]), torch.tensor([0.0, -1.2]))


def test_policy_leaving_box_in_rollout(pend):
    with pytest.raises(ValueError, match=r"pendulum.rollout: `a` leaves its box"):
        pend.rollout(
            lambda s: torch.full((*s.shape[:-1], 1), 3.0), lambda s: torch.zeros(*s.shape[:-1], 2)
        )


def test_non_tensor_and_integer_inputs(pend):
    _, a, abar = ok(pend)
    with pytest.raises(TypeError, match="`s` must be a torch.Tensor, got list"):
        pend.dynamics([0.0, 0.0], a, abar)
    with pytest.raises(TypeError, match="`s` must be a floating tensor"):
        pend.dynamics(torch.zeros(2, dtype=torch.int64), a, abar)


def test_unknown_task_name():
    with pytest.raises(ValueError, match=r"unknown task 'pendulm'; expected one of \['cartpole'"):
        make("pendulm")


def test_unknown_override():
    with pytest.raises(TypeError, match=r"task 'cartpole' has no parameter\(s\) \['horizn'\]"):
        make("cartpole", horizn=5)


@pytest.mark.parametrize(
    ("name", "kw", "message"),
    [
        ("pendulum", {"variant": "paper"}, "`variant` must be one of"),
        ("pendulum", {"horizon": 0}, "`horizon` must be an integer >= 1, got 0"),
        ("cartpole", {"noise_std": -0.1}, "`noise_std` must be a finite number in"),
        ("linear", {"noise_std": math.nan}, "`noise_std` must be a finite number"),
        ("linear", {"b": 31.0}, r"`b` must be a finite number in \[0.0, 30.0\]"),
        ("rkhs", {"B": 0.0}, r"`B` must be a finite number in \(0.0"),
        ("rkhs", {"state_dim": 3}, "`state_dim` must be 1 or 2"),
        ("linear", {"s0": (0.0,)}, "`s0` must have 2 entries"),
        ("linear", {"B": ((1.0,),)}, r"`B` must have shape \(2, 1\)"),
        ("lane_merge", {"v_max": -1.0}, "`v_max` must be a finite number"),
    ],
)
def test_bad_overrides(name, kw, message):
    with pytest.raises(ValueError, match=message):
        make(name, **kw)


@pytest.mark.parametrize(("kw", "got"), [({"horizon": 2.5}, "2.5"), ({"horizon": "5"}, "'5'")])
def test_override_types_are_checked_before_use(kw, got):
    # a string horizon used to reach `0.5 * horizon`: "can't multiply sequence by non-int"
    with pytest.raises(TypeError, match=f"task 'linear' option `horizon` must be int, got {got}"):
        make("linear", **kw)


def test_empty_batches_are_fine(pend):
    out = pend.dynamics(torch.zeros(0, 2), torch.zeros(0, 1), torch.zeros(0, 2))
    assert out.shape == (0, 2)


def test_a_task_built_directly_checks_its_flags():
    # make() checks option types against the signature; the class checks again when built
    # without it, with the ValueError its other options raise (it was a TypeError)
    from gp_rhc.envs.pendulum import PendulumTask

    with pytest.raises(ValueError, match="`smooth_cost` must be true or false, got 1"):
        PendulumTask(variant="paper_code", smooth_cost=1)
