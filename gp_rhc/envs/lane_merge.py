"""Lane merge: the paper's motivating example, longitudinal and one-dimensional.

The ego vehicle has merged just in front of another driver in the target lane. State
(p_e, v_e, p_o, v_o): positions along the lane [m] and speeds [m/s]. The agent chooses
the ego's acceleration, the adversary the other driver's, both ``a_max * [-1, 1]``
(m/s^2). Semi-implicit Euler with dt = 0.1 s, speeds clipped to [0, v_max]:

    v' = clip(v + dt * a_max * a, 0, v_max),   p' = p + dt * v'

Reward: speed and comfort, 0.8 clip(v_e, 0, v_max) / v_max + 0.2 (1 - a^2). Utility: a safe headway,
sigmoid((p_e - p_o - d_safe) / tau) with d_safe = 10 m, tau = 2 m. An aggressive driver
closes the gap from behind; the ego must trade speed against headway.
"""

from __future__ import annotations

import math

import torch

from gp_rhc.envs.base import Lipschitz, Task
from gp_rhc.envs.shapes import ramp, ramp_lipschitz
from gp_rhc.validation import require_float

DT = 0.1


class LaneMergeTask(Task):
    """Ego merging in front of an adversarial driver; utility from the headway."""

    name = "lane_merge"
    state_names = (
        "ego position p_e [m]",
        "ego speed v_e [m/s]",
        "other position p_o [m]",
        "other speed v_o [m/s]",
    )

    def __init__(
        self,
        horizon: int = 50,
        noise_std: float = 0.01,
        b: float | None = None,
        a_max: float = 3.0,
        v_max: float = 30.0,
        d_safe: float = 10.0,
        headway_temperature: float = 2.0,
        s0=(0.0, 20.0, -15.0, 25.0),
    ) -> None:
        self.a_max = require_float("a_max", a_max, low=0.0, low_open=True)
        self.v_max = require_float("v_max", v_max, low=0.0, low_open=True)
        self.d_safe = require_float("d_safe", d_safe, low=0.0)
        self.headway_temperature = require_float(
            "headway_temperature", headway_temperature, low=0.0, low_open=True
        )
        reach = self.v_max * DT * horizon if isinstance(horizon, int) else 0.0
        self._setup(
            state_low=[-20.0 - reach, 0.0, -40.0 - reach, 0.0],
            state_high=[20.0 + reach, self.v_max, 20.0 + reach, self.v_max],
            action_low=[-1.0],
            action_high=[1.0],
            adversary_low=[-1.0],
            adversary_high=[1.0],
            s0=s0,
            horizon=horizon,
            noise_std=noise_std,
            b=0.8 * horizon if b is None else b,
        )

    def lipschitz_constants(self) -> dict[str, Lipschitz]:
        # Per car: (p, v, acc) -> (p + dt c, c) with c = clip(v + dt a_max acc), and
        # |c - c'| <= |dv + dt a_max dacc|, so ||df|| <= ||[[1, dt], [0, 1]]||_2 *
        # ||[[1, 0, 0], [0, 1, dt a_max]]||_2 * ||dz||; the two cars are decoupled.
        shear = torch.tensor([[1.0, DT], [0.0, 1.0]], dtype=torch.float64)
        L_f = float(torch.linalg.matrix_norm(shear, ord=2)) * math.hypot(1.0, DT * self.a_max)
        return {
            "f": Lipschitz(L_f, "bound: ||[[1, dt], [0, 1]]||_2 sqrt(1 + (dt a_max)^2)"),
            "r": Lipschitz(math.hypot(0.8 / self.v_max, 0.4), "exact: ||(0.8 / v_max, 0.4)||"),
            "u": Lipschitz(
                math.sqrt(2) * ramp_lipschitz(self.headway_temperature),
                "exact: sqrt(2) / (4 headway_temperature)",
            ),
        }

    def f(self, s, a, abar):
        p_e, v_e, p_o, v_o = s.unbind(-1)
        v_e2 = torch.clamp(v_e + DT * self.a_max * a[..., 0], 0.0, self.v_max)
        v_o2 = torch.clamp(v_o + DT * self.a_max * abar[..., 0], 0.0, self.v_max)
        return torch.stack([p_e + DT * v_e2, v_e2, p_o + DT * v_o2, v_o2], -1)

    def r(self, s, a, abar):
        speed = torch.clamp(s[..., 1], 0.0, self.v_max)
        return 0.8 * speed / self.v_max + 0.2 * (1.0 - a[..., 0] ** 2)

    def u(self, s, a, abar):
        return ramp(s[..., 0] - s[..., 2], self.d_safe, self.headway_temperature)

    def headway(self, s: torch.Tensor) -> torch.Tensor:
        """Gap p_e - p_o [m] between the ego and the driver behind it."""
        return s[..., 0] - s[..., 2]
