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
    """A :class:`~gp_rhc.envs.base.Task` behind the Gymnasium API."""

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
        info = {"utility": utility, "h": self._h}
        return self._state.numpy().copy(), reward, False, truncated, info


class CostWrapper(gymnasium.Wrapper):
    """Safety-Gymnasium's 6-tuple step: (obs, reward, cost, terminated, truncated, info).

    ``cost = 1 - utility``, so a utility threshold b over H steps is a cost budget H - b.
    """

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, 1.0 - info["utility"], terminated, truncated, info


def make_env(name: str, cost: bool = False, **overrides) -> gymnasium.Env:
    """``gymnasium.Env`` for the task ``name``; ``cost=True`` adds the 6-tuple wrapper."""
    from gp_rhc.envs import make

    env = TaskEnv(make(name, **overrides))
    return CostWrapper(env) if cost else env
