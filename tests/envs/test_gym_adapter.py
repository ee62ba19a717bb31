"""The Gymnasium adapter is a real gymnasium.Env that passes Gymnasium's own checker."""

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from gp_rhc.envs import TASKS
from gp_rhc.envs.gym_adapter import TaskEnv, make_env


@pytest.mark.parametrize("name", list(TASKS))
def test_check_env_passes(name):
    env = make_env(name)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    # Pendulum's torque box is Gymnasium's own [-2, 2], which its checker flags as a tip.
    tips = ("render", "symmetric and normalized")
    relevant = [str(w.message) for w in caught if not any(t in str(w.message) for t in tips)]
    assert relevant == []


def test_step_reports_reward_and_utility_of_the_task():
    env = make_env("pendulum")
    obs, _ = env.reset(seed=0)
    assert np.allclose(obs, [np.pi, 0.0])
    action = (np.array([1.0]), np.array([0.5, -0.5]))
    obs2, reward, terminated, truncated, info = env.step(action)
    task = env.task
    import torch

    s = torch.tensor(obs)
    a, abar = torch.tensor(action[0]), torch.tensor(action[1])
    assert reward == pytest.approx(float(task.reward(s, a, abar)))
    assert info["utility"] == pytest.approx(float(task.utility(s, a, abar)))
    mean = task.dynamics(s, a, abar).numpy()
    assert np.abs(obs2 - mean).max() < 6 * task.noise_std  # the noise, nothing else
    assert not terminated and not truncated


def test_truncates_after_horizon_and_reset_is_reproducible():
    env = make_env("misaligned")
    first = [env.reset(seed=3)[0]]
    for h in range(env.task.horizon):
        obs, _, _, truncated, info = env.step(env.action_space.sample())
        first.append(obs)
        assert truncated == (h == env.task.horizon - 1)
    env.action_space.seed(0)
    env.reset(seed=3)
    assert np.array_equal(env.reset(seed=3)[0], first[0])


def test_cost_wrapper_gives_six_tuple():
    env = make_env("lane_merge", cost=True)
    env.reset(seed=0)
    out = env.step((np.array([0.2]), np.array([-0.3])))
    assert len(out) == 6
    _, _, cost, _, _, info = out
    assert cost == pytest.approx(1.0 - info["utility"])


def test_bad_action_and_bad_task():
    env = make_env("linear")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="`action` must be a pair"):
        env.step(np.array([0.1]))
    with pytest.raises(ValueError, match="`a` leaves its box"):
        env.step((np.array([1.5]), np.array([0.0])))
    with pytest.raises(TypeError, match="`task` must be a gp_rhc Task"):
        TaskEnv("linear")


@pytest.mark.parametrize("adversary", ["zero", "random", "callable"])
def test_single_agent_view_passes_check_env_and_records_episode_statistics(adversary):
    import torch
    from gymnasium.wrappers import RecordEpisodeStatistics

    adv = (lambda s: torch.tanh(s[..., :2])) if adversary == "callable" else adversary
    env = make_env("pendulum", adversary=adv, horizon=5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env, skip_render_check=True)
    env = RecordEpisodeStatistics(make_env("pendulum", adversary=adv, horizon=5))
    obs, _ = env.reset(seed=0)
    total_cost, total_u = 0.0, 0.0
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(np.array([0.5]))
        total_cost += info["cost"]
        total_u += info["utility"]
        assert env.observation_space.contains(obs)
        assert info["cost"] == pytest.approx(1.0 - info["utility"])
        if adversary == "zero":
            assert np.allclose(info["adversary_action"], 0.0)
    assert truncated and info["episode"]["l"] == 5
    assert total_cost == pytest.approx(5 - total_u)
