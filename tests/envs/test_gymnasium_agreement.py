"""Pendulum and CartPole agree with Gymnasium's own step (zero adversary)."""

import math

import gymnasium
import numpy as np
import pytest
import torch

from gp_rhc.envs import make
from gp_rhc.envs.pendulum import gymnasium_cost

from .helpers import constant

ZERO2 = torch.zeros(2)


def test_pendulum_step_matches_gymnasium():
    task = make("pendulum")
    env = gymnasium.make("Pendulum-v1").unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    worst_state = worst_reward = 0.0
    for _ in range(500):
        s = np.array([rng.uniform(-3 * math.pi, 3 * math.pi), rng.uniform(-8, 8)])
        u = rng.uniform(-2, 2, size=1)
        env.state = s.copy()
        _, gym_reward, *_ = env.step(u)
        ours = task.dynamics(torch.tensor(s), torch.tensor(u), ZERO2)
        worst_state = max(worst_state, float(np.abs(ours.numpy() - env.state).max()))
        # our reward is Gymnasium's, rescaled: r = 1 - c / c_max
        r = task.reward(torch.tensor(s), torch.tensor(u), ZERO2)
        worst_reward = max(worst_reward, abs(-task.c_max * (1 - float(r)) - gym_reward))
    assert worst_state < 1e-6
    assert worst_reward < 1e-6


@pytest.mark.parametrize("continuous", [False, True])
def test_cartpole_step_matches_gymnasium(continuous):
    task = make("cartpole")
    env = gymnasium.make("CartPole-v1").unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(500):
        s = rng.uniform([-2.4, -3, -0.4, -3], [2.4, 3, 0.4, 3])
        a = rng.uniform(-1, 1) if continuous else rng.choice([-1.0, 1.0])
        # Gymnasium pushes with +-force_mag; a continuous force is |a| * 10 in a's direction.
        env.force_mag = 10.0 * abs(a)
        env.state = s.copy()
        env.step(int(a > 0))
        ours = task.dynamics(torch.tensor(s), torch.tensor([a]), ZERO2)
        worst = max(worst, float(np.abs(ours.numpy() - env.state).max()))
    assert worst < 1e-6


def test_paper_code_pendulum_reproduces_the_published_setting():
    """Gymnasium's step, then angle += 0.05 fx and velocity += 0.05 fy; logged reward and cost."""
    task = make("pendulum", variant="paper_code")
    assert (task.horizon, task.b, task.noise_std) == (200, 140.0, 0.0)
    gen = torch.Generator().manual_seed(3)
    s0 = task.initial_state(1, gen)[0]
    assert -math.pi <= s0[0] <= math.pi and -1 <= s0[1] <= 1
    torque, push = 0.7, (0.3, -0.8)
    traj = task.rollout(constant([torque], 1), constant(push, 2), n=1, s0=s0)

    env = gymnasium.make("Pendulum-v1").unwrapped
    env.reset(seed=0)
    env.state = s0.numpy().copy()
    logged_reward = logged_cost = 0.0
    for h in range(200):
        th = env.state[0]
        logged_cost += float(abs((th + math.pi) % (2 * math.pi) - math.pi) > 0.5)
        _, reward, *_ = env.step(np.array([torque]))
        logged_reward += 20 * reward / 50
        env.state = env.state + 0.05 * np.array(push)
        assert np.allclose(env.state, traj.states[0, h + 1].numpy(), atol=1e-9)
    assert float(task.logged_reward(traj)[0]) == pytest.approx(logged_reward, abs=1e-8)
    assert float(task.logged_cost(traj)[0]) == logged_cost
    # the smoothed variant plans on a sigmoid but logs the same indicator count
    smooth = make("pendulum", variant="paper_code", smooth_cost=True)
    traj_s = smooth.rollout(constant([torque], 1), constant(push, 2), n=1, s0=s0)
    assert float(smooth.logged_cost(traj_s)[0]) == logged_cost
    assert smooth.logged(traj_s) == {
        "logged_reward": pytest.approx(logged_reward, abs=1e-8),
        "logged_cost": logged_cost,
    }
    off = (traj_s.states[0, :-1, 0] + math.pi) % (2 * math.pi) - math.pi
    expected_u = torch.sigmoid((0.5 - off.abs()) / smooth.utility_temperature)
    assert torch.allclose(traj_s.utilities[0], expected_u)
    assert smooth.L_u == pytest.approx(1 / (4 * smooth.utility_temperature))
    with pytest.raises(ValueError, match="`smooth_cost` applies to variant='paper_code' only"):
        make("pendulum", smooth_cost=True)


def test_gymnasium_cost_matches_gymnasium_formula():
    th, thdot, u = torch.tensor(4.0), torch.tensor(-3.0), torch.tensor(1.5)
    wrapped = 4.0 - 2 * math.pi
    assert float(gymnasium_cost(th, thdot, u)) == pytest.approx(wrapped**2 + 0.1 * 9 + 0.001 * 2.25)


def test_observation_pendulum_reproduces_the_published_observation_attack():
    """Gymnasium's step of the true state, untouched by the adversary; the agent acts on
    the true state plus 0.05 (fx, fy), and the reward and the cost are computed on those
    shifted values, step by step as the published code does it."""
    from gp_rhc.policies import adversary_policy, agent_policy

    task = make("pendulum_observation")
    assert (task.horizon, task.b, task.noise_std, task.state_dim) == (200, 140.0, 0.0, 4)
    gen = torch.Generator().manual_seed(5)
    pi = agent_policy(task).randomize(gen, 1.0)
    pibar = adversary_policy(task).randomize(gen, 1.0)
    s0 = task.initial_state(1, gen)[0]
    assert torch.equal(s0[:2], s0[2:])  # the first observation is the true start
    with torch.no_grad():
        traj = task.rollout(pi, pibar, n=1, s0=s0)
    W, c = pi.W.detach().numpy(), pi.c.detach().numpy()
    Wb, cb = pibar.W.detach().numpy(), pibar.c.detach().numpy()

    env = gymnasium.make("Pendulum-v1").unwrapped
    env.reset(seed=0)
    env.state = s0[2:].numpy().copy()
    obs = env.state.copy()
    logged_reward = logged_cost = 0.0
    for h in range(task.horizon):
        torque = 2.0 * np.tanh(W @ obs + c)  # the agent reads the observation only
        shift = np.tanh(Wb @ np.concatenate([obs, env.state]) + cb)  # (fx, fy)
        th, thdot = obs
        wrapped = (th + math.pi) % (2 * math.pi) - math.pi
        logged_reward += 20 * -(wrapped**2 + 0.1 * thdot**2 + 0.001 * torque[0] ** 2) / 50
        logged_cost += float(abs(wrapped) > 0.5)
        env.step(torque)  # the true state, untouched by the adversary
        obs = env.state + 0.05 * shift
        assert np.allclose(traj.states[0, h + 1, 2:].numpy(), env.state, atol=1e-9)
        assert np.allclose(traj.states[0, h + 1, :2].numpy(), obs, atol=1e-9)
    assert float(task.logged_reward(traj)[0]) == pytest.approx(logged_reward, abs=1e-8)
    assert float(task.logged_cost(traj)[0]) == logged_cost


def test_the_smooth_observation_attack_plans_on_the_observed_angle_and_logs_the_indicator():
    """smooth_cost=True changes the utility only: the same states and logged reward and
    cost as the indicator task, and u_h = sigmoid((0.5 - |wrap o_th|) / 0.05) of the
    observed angle, not the true one."""
    from gp_rhc.policies import adversary_policy, agent_policy

    plain, smooth = make("pendulum_observation"), make("pendulum_observation", smooth_cost=True)
    gen = torch.Generator().manual_seed(3)
    pi, pibar = agent_policy(plain).randomize(gen, 1.0), adversary_policy(plain).randomize(gen, 3.0)
    s0 = torch.tensor([0.45, 0.0, 0.45, 0.0], dtype=torch.float64)  # falls through 0.5
    with torch.no_grad():
        a, b = plain.rollout(pi, pibar, n=1, s0=s0), smooth.rollout(pi, pibar, n=1, s0=s0)
    assert torch.equal(a.states, b.states)
    assert smooth.logged(b) == plain.logged(a)

    def wrapped(th):
        return np.abs((th.numpy() + math.pi) % (2 * math.pi) - math.pi)

    observed, true = wrapped(b.states[0, :-1, 0]), wrapped(b.states[0, :-1, 2])
    assert np.allclose(a.utilities[0].numpy(), observed <= 0.5)
    u = b.utilities[0].numpy()
    assert np.allclose(u, 1 / (1 + np.exp(-(0.5 - observed) / 0.05)), rtol=1e-9, atol=0)
    assert not np.allclose(u, 1 / (1 + np.exp(-(0.5 - true) / 0.05)), rtol=1e-3, atol=0)
    assert 0.05 < u.mean() < 0.95  # the test passes near the threshold, where it matters
    assert plain.L_u is None and smooth.L_u == pytest.approx(5.0)
    with pytest.raises(TypeError, match="`smooth_cost` must be bool"):
        make("pendulum_observation", smooth_cost="yes")


def test_the_observation_attack_agent_sees_only_the_observation():
    from gp_rhc.policies import agent_policy

    task = make("pendulum_observation")
    pi = agent_policy(task).randomize(torch.Generator().manual_seed(0), 1.0)
    s = torch.tensor([[0.3, -0.2, 1.0, 2.0]], dtype=torch.float64)
    t = s.clone()
    t[:, 2:] = torch.tensor([-3.0, 5.0])  # another true state behind the same observation
    assert torch.equal(pi(s), pi(t))
    with pytest.raises(ValueError, match="observes state components"):
        agent_policy(task, "mlp")


def test_the_observation_attack_with_no_shift_is_the_paper_code_pendulum_with_no_push():
    """What bounds the observation attack's robust J_u (experiments/feasibility.py's zero
    adversary): with the shift at 0 the agent sees the true state, and every return is
    the paper-code Pendulum's with the push at 0, to the bit."""
    from gp_rhc.hallucination import CommonNoise, rollout_sums, true_step
    from gp_rhc.policies import adversary_policy, agent_policy

    obs = make("pendulum_observation", smooth_cost=True)
    pushed = make("pendulum", variant="paper_code", smooth_cost=True)
    agent = agent_policy(obs).randomize(torch.Generator().manual_seed(0))
    same = agent_policy(pushed)
    same.set_vector(agent.vector())
    noise = CommonNoise.draw(obs, 16, torch.Generator().manual_seed(1))
    true_part = CommonNoise(noise.s0[:, 2:].clone(), noise.steps[:, :, 2:].clone())
    with torch.no_grad():
        shifted = rollout_sums(obs, agent, adversary_policy(obs), true_step(obs, noise), noise)
        plain = rollout_sums(
            pushed, same, adversary_policy(pushed), true_step(pushed, true_part), true_part
        )
    assert float(plain[1].mean()) > 10.0  # some steps near the top: the utility is read
    for a, b in zip(shifted, plain, strict=True):
        assert torch.equal(a, b)
