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
