"""Any task as a real ``gymnasium.Env``, and a 6-tuple cost wrapper for safe-RL tools.

The action is the pair ``(a, abar)`` in ``spaces.Tuple((agent_box, adversary_box))``; the
observation is the state; ``reward`` is r(s, a, abar) and ``info["utility"]`` is
u(s, a, abar), both taken at the state before the step. Episodes are truncated after
``task.horizon`` steps and never terminate; stepping a truncated episode is an error until
``reset()``. Each action must have exactly its box's shape. Noise and random starts use
the env's own ``np_random``, so ``reset(seed=...)`` makes an episode reproducible.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import torch
from gymnasium import spaces

from gp_rhc.envs.base import Task

OBSERVATION_BOUND = 1e9


def _box(low: torch.Tensor, high: torch.Tensor) -> spaces.Box:
    return spaces.Box(low.numpy(), high.numpy(), dtype=np.float64)


class TaskEnv(gymnasium.Env):
    """A [`Task`][gp_rhc.envs.base.Task] behind the Gymnasium API."""

    metadata = {"render_modes": []}

    def __init__(self, task: Task) -> None:
        if not isinstance(task, Task):
            raise TypeError(f"`task` must be a gp_rhc Task, got {type(task).__name__}")
        self.task = task
        self.action_space = spaces.Tuple(
            (_box(task.action_low, task.action_high), _box(task.adversary_low, task.adversary_high))
        )
        # States may leave the operating box (noise, unwrapped angles); the observation
        # space is a wide finite box, since Gymnasium's checker flags infinite bounds.
        wide = np.full(task.state_dim, OBSERVATION_BOUND)
        self.observation_space = spaces.Box(-wide, wide, dtype=np.float64)
        self._state: torch.Tensor | None = None
        self._h = 0

    def _generator(self) -> torch.Generator:
        return torch.Generator().manual_seed(int(self.np_random.integers(2**62)))

    @staticmethod
    def _action(name: str, value, dim: int) -> torch.Tensor:
        """One action of exactly the space's shape (dim,): a batch is an error, not a
        batched state."""
        x = np.asarray(value, dtype=np.float64)
        if x.shape != (dim,):
            raise ValueError(
                f"`{name}` must have shape ({dim},), the action space's shape, got {x.shape}"
                + (" (a batch of actions: step one environment per action)" if x.ndim > 1 else "")
            )
        return torch.as_tensor(x)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._state = self.task.initial_state(1, self._generator())[0]
        self._h = 0
        return self._state.numpy().copy(), {}

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        try:
            a_np, abar_np = action
        except (TypeError, ValueError):
            raise ValueError("`action` must be a pair (agent_action, adversary_action)") from None
        if self._h >= self.task.horizon:
            raise RuntimeError(
                f"the episode ended (truncated after H = {self.task.horizon} steps); call "
                "reset() before step()"
            )
        s = self._state
        a = self._action("agent_action", a_np, self.task.action_dim)
        abar = self._action("adversary_action", abar_np, self.task.adversary_dim)
        reward = float(self.task.reward(s, a, abar))
        utility = float(self.task.utility(s, a, abar))
        self._state = self.task.step(s, a, abar, self._generator())
        self._h += 1
        truncated = self._h >= self.task.horizon
        info = {"utility": utility, "cost": 1.0 - utility, "h": self._h}
        return self._state.numpy().copy(), reward, False, truncated, info


class SingleAgentEnv(gymnasium.Wrapper):
    """The agent's view of a `TaskEnv`: the action is the agent's alone, and the
    adversary's comes from a chosen adversary policy.

    Args:
        env: a `TaskEnv`.
        adversary: ``"zero"`` (the box's centre), ``"random"`` (uniform in the box, from
            the env's ``np_random``), or a callable obs [p] -> abar [qbar] (a fixed or
            best-response adversary, e.g. a policy from
            [`best_response`][gp_rhc.solvers.best_response]).

    ``info`` carries ``utility``, ``cost`` (= 1 - utility) and ``adversary_action``, so
    standard wrappers such as ``RecordEpisodeStatistics`` work unchanged.
    """

    def __init__(self, env: TaskEnv, adversary="zero") -> None:
        if not isinstance(env, TaskEnv):
            raise TypeError(f"`env` must be a TaskEnv, got {type(env).__name__}")
        if not (adversary in ("zero", "random") or callable(adversary)):
            raise ValueError(
                f"`adversary` must be 'zero', 'random' or a callable obs -> action, "
                f"got {adversary!r}"
            )
        super().__init__(env)
        self.action_space = env.action_space.spaces[0]
        self.adversary = adversary
        self._obs = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._obs, info = self.env.reset(seed=seed, options=options)
        return self._obs, info

    def _adversary_action(self) -> np.ndarray:
        box = self.env.action_space.spaces[1]
        if self.adversary == "zero":
            return (box.low + box.high) / 2
        if self.adversary == "random":
            return self.env.np_random.uniform(box.low, box.high)
        with torch.no_grad():
            out = self.adversary(torch.as_tensor(self._obs, dtype=torch.float64))
        return np.asarray(out, dtype=np.float64).reshape(box.shape)

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        abar = self._adversary_action()
        obs, reward, terminated, truncated, info = self.env.step((action, abar))
        self._obs = obs
        return obs, reward, terminated, truncated, {**info, "adversary_action": abar}


class CostWrapper(gymnasium.Wrapper):
    """Safety-Gymnasium's 6-tuple step: (obs, reward, cost, terminated, truncated, info).

    ``cost = 1 - utility``, so a utility threshold b over H steps is a cost budget H - b.
    Put it outermost: wrappers that expect Gymnasium's 5-tuple (``RecordEpisodeStatistics``)
    go inside it, or read ``info["cost"]`` of the plain env instead.
    """

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, 1.0 - info["utility"], terminated, truncated, info


def make_env(name: str, cost: bool = False, adversary=None, **overrides) -> gymnasium.Env:
    """``gymnasium.Env`` for the task ``name``.

    Args:
        name: a registered task.
        cost: add the 6-tuple `CostWrapper` (outermost).
        adversary: None for the two-player env (actions are pairs), else the single-agent
            view `SingleAgentEnv` with this adversary ("zero", "random" or a
            callable).
        **overrides: the task's options.
    """
    from gp_rhc.envs import make

    env = TaskEnv(make(name, **overrides))
    if adversary is not None:
        env = SingleAgentEnv(env, adversary)
    return CostWrapper(env) if cost else env
