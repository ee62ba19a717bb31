"""Hallucinated rollouts through ftilde = mu + beta eta sigma, with common random numbers."""

import pytest
import torch

from gp_rhc.envs import make
from gp_rhc.hallucination import CommonNoise, HallucinatedModel, true_J
from gp_rhc.policies import adversary_policy, agent_policy, eta_policy
from gp_rhc.solvers import hallucinated_value

from .planning_helpers import hallucinated, trained_model


@pytest.fixture
def linear():
    return make("linear")


def test_first_step_is_mu_plus_beta_eta_sigma(linear):
    hm = hallucinated(linear, beta=2.0, n=1)
    pi, adv = agent_policy(linear), adversary_policy(linear)
    eta = eta_policy(linear)
    with torch.no_grad():
        eta.c.fill_(10.0)  # eta ~ +1 everywhere
    s0 = hm.noise.s0
    z = torch.cat([s0, pi(s0), adv(s0)], -1)
    mu, sigma = hm.model.predict(z)
    step = hm.step(eta)(s0, pi(s0), adv(s0), 0)
    expected = s0 + mu + 2.0 * torch.tanh(torch.tensor(10.0)) * sigma
    expected = expected + linear.noise_std * hm.noise.steps[:, 0]
    assert torch.allclose(step, expected, atol=1e-12)


def test_common_random_numbers_make_estimates_repeatable(linear):
    hm = hallucinated(linear, n=16)
    pi, adv, eta = agent_policy(linear), adversary_policy(linear), eta_policy(linear)
    a, b = hm.J(pi, adv, eta), hm.J(pi, adv, eta)
    assert float(a[0].value) == float(b[0].value) and a[1].se == b[1].se > 0


def test_a_well_trained_mean_model_reproduces_the_true_J(linear):
    hm = hallucinated(linear, n_data=600, beta=1e-9, n=32)
    pi = agent_policy(linear)  # a = tanh(2 (1 - x) - 2 v): to the goal, inside the data's box
    pi.set_vector(torch.tensor([-2.0, -2.0, 2.0]))
    adv = adversary_policy(linear)
    model_J = hm.J(pi, adv, eta_policy(linear))
    true = true_J(linear, pi, adv, hm.noise)
    assert float(model_J[0].value) == pytest.approx(float(true[0].value), rel=0.03)
    assert float(model_J[1].value) == pytest.approx(float(true[1].value), rel=0.03)


@pytest.mark.parametrize("objective", ["J_r", "J_u"])
def test_optimistic_above_mean_above_pessimistic(linear, objective):
    hm = hallucinated(linear, n_data=60, beta=2.0)
    pi = agent_policy(linear).randomize(torch.Generator().manual_seed(2))
    adv = adversary_policy(linear)
    k = 0 if objective == "J_r" else 1
    mean = float(hm.J(pi, adv, eta_policy(linear))[k].value)  # eta = 0
    opt, _ = hallucinated_value(hm, pi, adv, objective, "optimistic", iters=60)
    pes, _ = hallucinated_value(hm, pi, adv, objective, "pessimistic", iters=60)
    print(
        f"{objective}: pessimistic {float(pes.value):.3f} <= mean {mean:.3f} <= "
        f"optimistic {float(opt.value):.3f}"
    )
    assert float(pes.value) < mean < float(opt.value)


def test_bad_beta_and_mismatched_model(linear):
    noise = CommonNoise.draw(linear, 2, torch.Generator().manual_seed(0))
    model = trained_model(linear, 20)
    with pytest.raises(ValueError, match=r"`beta` must be a finite number in \(0.0"):
        HallucinatedModel(linear, model, 0.0, noise)
    with pytest.raises(ValueError, match="model maps 4 -> 2 but task 'pendulum' needs"):
        HallucinatedModel(make("pendulum"), model, 1.0, noise)


class _LeavesBoxAt:
    """An agent that is inside its box until step ``h`` of the rollout, then outside."""

    def __init__(self, h: int, high: float, dim: int = 1):
        self.calls, self.h, self.high, self.dim = 0, h, high, dim

    def __call__(self, s):
        self.calls += 1
        level = 2 * self.high if self.calls > self.h else 0.0
        return torch.full((*s.shape[:-1], self.dim), level, dtype=torch.float64)


def test_a_rollout_checks_every_step_not_only_the_first():
    """A state that turns NaN at step 3, or an action that leaves its box at step 2, must
    raise the full check's message there (the per-step check falls back to it), not pass
    into the sums (an indicator cost reads NaN as 0)."""
    from gp_rhc.hallucination import rollout_sums, true_step

    task = make("pendulum")
    noise = CommonNoise.draw(task, 4, torch.Generator().manual_seed(0))
    adv = adversary_policy(task)
    clean = true_step(task, noise)

    def turns_nan(s, a, abar, h):
        out = clean(s, a, abar, h)
        return out * float("nan") if h == 2 else out  # s_3 is NaN

    still = _LeavesBoxAt(task.horizon, 1.0)  # a = 0 whatever s: only s carries the NaN
    still_adv = _LeavesBoxAt(task.horizon, 1.0, task.adversary_dim)
    with pytest.raises(ValueError, match=r"pendulum.rollout: `s` has 8 non-finite entries"):
        rollout_sums(task, still, still_adv, turns_nan, noise)
    high = float(task.action_high)
    with pytest.raises(ValueError, match=r"pendulum.rollout: `a` leaves its box"):
        rollout_sums(task, _LeavesBoxAt(2, high), adv, clean, noise)
    J_r, _ = rollout_sums(task, _LeavesBoxAt(task.horizon, high), adv, clean, noise)
    assert torch.isfinite(J_r).all()  # inside the box throughout: no error


def test_the_per_step_check_gives_the_rollout_of_the_full_check(monkeypatch):
    """The one-synchronisation check must not change a rollout: values and gradients of a
    batched hallucinated J_pair equal, bit for bit, those with ``Task.check_inputs`` at
    every step (the path it replaces)."""
    from gp_rhc.envs.base import Task

    task = make("pendulum")
    hm = hallucinated(task, n_data=40, beta=1.5, n=6)
    pi = agent_policy(task).randomize(torch.Generator().manual_seed(4))
    adv = adversary_policy(task).randomize(torch.Generator().manual_seed(5))
    eta_r, eta_u = (eta_policy(task).randomize(torch.Generator().manual_seed(k)) for k in (6, 7))

    def run():
        J_r, J_u = hm.J_pair(pi, adv, eta_r, eta_u)
        grads = torch.autograd.grad(J_r.value + J_u.value, [*pi.parameters(), *adv.parameters()])
        return [J_r.value, J_u.value, *grads]

    fast = run()
    monkeypatch.setattr(Task, "inputs_pass", lambda self, s, a, abar: False)
    full = run()
    assert all(torch.equal(x, y) for x, y in zip(fast, full, strict=True))
