"""The published Pendulum setting exactly: the adversary shifts what the agent sees.

In the paper's published code, Gymnasium's Pendulum-v1 evolves untouched; after each
step the adversary's (0.05 fx, 0.05 fy) is added to the *returned observation*'s angle
and angular velocity; the agent acts on that observation, the reward -(th^2 + 0.1 thdot^2
+ 0.001 a^2) / 50 and the cost 1[|th| > 0.5] are computed on the shifted values, and the
next step starts from the true state. The shift does not accumulate (the theorem's
adversary, inside f, is the state-push ``PendulumTask``; theory/README.md).

As a two-player task, the state carries both: s = (o_th, o_thdot, th, thdot), the
observation the agent sees and the true pendulum state. One step:

    (th', thdot') = Gymnasium's step of (th, thdot) under the torque a,
    (o_th', o_thdot') = (th', thdot') + adversary_scale * (fx, fy),   abar = (fx, fy),

so f is known in form, and the GP learns all four state differences. The agent's policy
reads (o_th, o_thdot) only (``agent_features``); the adversary sees the whole state. The
reward and the utility of step h are computed on the observation o_h the agent acted on
(o_0 is the true start: no shift before the first step). The episode is the published
one: 200 steps, a random start th ~ U[-pi, pi], thdot ~ U[-1, 1], no process noise, the
indicator cost with budget 60 (b = 140; 30% of the steps for another horizon).
"""

from __future__ import annotations

import math

import torch

from gp_rhc.envs.base import Lipschitz
from gp_rhc.envs.pendulum import (
    MAX_SPEED,
    MAX_TORQUE,
    PendulumTask,
    gymnasium_step,
    reward_lipschitz,
    utility_lipschitz,
)


class PendulumObservationTask(PendulumTask):
    """Pendulum-v1 against an adversary that shifts the agent's observation (the
    published code's setting; see the module docstring). The reward, the indicator
    utility and the logged reward and cost are ``PendulumTask``'s (variant
    ``paper_code``), read on the observation components."""

    name = "pendulum_observation"
    agent_features = (0, 1)
    angles = (0, 2)

    def __init__(
        self,
        horizon: int = 200,
        noise_std: float = 0.0,
        b: float | None = None,
        adversary_scale: float = 0.05,
        cost_angle: float = 0.5,
        smooth_cost: bool = False,
        utility_temperature: float = 0.05,
    ) -> None:
        self.variant = "paper_code"
        self._set_options(adversary_scale, utility_temperature, cost_angle, smooth_cost)
        speed = MAX_SPEED + self.adversary_scale
        self.c_max = math.pi**2 + 0.1 * speed**2 + 0.001 * MAX_TORQUE**2
        k = self.adversary_scale
        self._setup(
            state_low=[-2 * math.pi - k, -speed, -2 * math.pi, -MAX_SPEED],
            state_high=[2 * math.pi + k, speed, 2 * math.pi, MAX_SPEED],
            action_low=[-MAX_TORQUE],
            action_high=[MAX_TORQUE],
            adversary_low=[-1.0, -1.0],
            adversary_high=[1.0, 1.0],
            s0=[0.0, 0.0, 0.0, 0.0],
            init_low=[-math.pi, -1.0, -math.pi, -1.0],
            init_high=[math.pi, 1.0, math.pi, 1.0],
            horizon=horizon,
            noise_std=noise_std,
            b=0.7 * horizon if b is None else b,  # a cost budget of 30% of the steps: 60 of 200
        )

    def lipschitz_constants(self) -> dict[str, Lipschitz]:
        return {
            "f": self.estimate_lipschitz("f"),
            "r": reward_lipschitz(self.c_max),
            "u": utility_lipschitz(self.smooth_cost, self.utility_temperature, "|wrap o_th|"),
        }

    def initial_state(self, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """n random starts as Gymnasium draws them; the first observation is the true state."""
        th = (2 * torch.rand(n, generator=generator, dtype=torch.float64) - 1) * math.pi
        thdot = 2 * torch.rand(n, generator=generator, dtype=torch.float64) - 1
        return torch.stack([th, thdot, th, thdot], -1)

    def f(self, s, a, abar):
        th, thdot = gymnasium_step(s[..., 2], s[..., 3], a[..., 0])
        shift = self.adversary_scale * abar
        return torch.stack([th + shift[..., 0], thdot + shift[..., 1], th, thdot], -1)
