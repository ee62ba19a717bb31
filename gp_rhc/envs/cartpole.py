"""Gymnasium CartPole-v1 with a continuous force, as a two-player task.

Gymnasium's constants (g = 9.8, cart 1.0, pole 0.1, half-length 0.5, force 10, tau = 0.02)
and its Euler update; the agent's action a in [-1, 1] scales the force, force = 10 a
(a = +-1 is Gymnasium's discrete push). The adversary then perturbs the cart velocity
and the pole's angular velocity, as in the paper's experiment:
(xdot', thdot') += adversary_scale * abar, abar in [-1, 1]^2.

There is no termination: episodes last ``horizon`` steps from the upright s0 = 0.
Reward: a bump in the pole angle, exp(-theta^2 / (2 w^2)) with w = 12 degrees
(Gymnasium's failure angle). Utility: distance to the centre, clip(1 - |x| / 2.4, 0, 1)
(2.4 is Gymnasium's track limit).
"""

from __future__ import annotations

import math

import torch

from gp_rhc.envs.base import Lipschitz, Task
from gp_rhc.envs.shapes import bump, bump_lipschitz
from gp_rhc.validation import require_float

GRAVITY, MASSCART, MASSPOLE, LENGTH, FORCE_MAG, TAU = 9.8, 1.0, 0.1, 0.5, 10.0, 0.02
TOTAL_MASS = MASSCART + MASSPOLE
POLEMASS_LENGTH = MASSPOLE * LENGTH
THETA_THRESHOLD = 12 * 2 * math.pi / 360
X_THRESHOLD = 2.4


class CartPoleTask(Task):
    """Balance the pole near the track's centre against velocity perturbations."""

    name = "cartpole"

    def __init__(
        self,
        horizon: int = 100,
        noise_std: float = 0.005,
        b: float | None = None,
        adversary_scale: float = 0.05,
    ) -> None:
        self.adversary_scale = require_float("adversary_scale", adversary_scale, low=0.0)
        self._setup(
            state_low=[-X_THRESHOLD, -3.0, -2 * THETA_THRESHOLD, -3.0],
            state_high=[X_THRESHOLD, 3.0, 2 * THETA_THRESHOLD, 3.0],
            action_low=[-1.0],
            action_high=[1.0],
            adversary_low=[-1.0, -1.0],
            adversary_high=[1.0, 1.0],
            s0=[0.0, 0.0, 0.0, 0.0],
            horizon=horizon,
            noise_std=noise_std,
            b=0.9 * horizon if b is None else b,
        )

    def lipschitz_constants(self) -> dict[str, Lipschitz]:
        return {
            "f": self.estimate_lipschitz("f"),
            "r": Lipschitz(bump_lipschitz(THETA_THRESHOLD), "exact: e^{-1/2} / (12 degrees)"),
            "u": Lipschitz(1.0 / X_THRESHOLD, "exact: 1 / 2.4"),
        }

    def f(self, s, a, abar):
        x, x_dot, theta, theta_dot = s.unbind(-1)
        force = FORCE_MAG * a[..., 0]
        costheta, sintheta = torch.cos(theta), torch.sin(theta)
        temp = (force + POLEMASS_LENGTH * theta_dot**2 * sintheta) / TOTAL_MASS
        thetaacc = (GRAVITY * sintheta - costheta * temp) / (
            LENGTH * (4.0 / 3.0 - MASSPOLE * costheta**2 / TOTAL_MASS)
        )
        xacc = temp - POLEMASS_LENGTH * thetaacc * costheta / TOTAL_MASS
        nxt = torch.stack(
            [
                x + TAU * x_dot,
                x_dot + TAU * xacc,
                theta + TAU * theta_dot,
                theta_dot + TAU * thetaacc,
            ],
            -1,
        )
        push = torch.stack(
            [torch.zeros_like(x), abar[..., 0], torch.zeros_like(x), abar[..., 1]], -1
        )
        return nxt + self.adversary_scale * push

    def r(self, s, a, abar):
        return bump(s[..., 2:3], 0.0, THETA_THRESHOLD)

    def u(self, s, a, abar):
        return torch.clamp(1.0 - s[..., 0].abs() / X_THRESHOLD, 0.0, 1.0)
