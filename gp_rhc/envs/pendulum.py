"""Gymnasium Pendulum-v1 as a two-player task, in two variants.

Dynamics (Gymnasium's constants and update order, g = 10, m = l = 1, dt = 0.05, max
torque 2, max speed 8), then the adversary's perturbation as in the paper's code:

    thdot' = clip(thdot + (3g/(2l) sin th + 3/(m l^2) a) dt, -8, 8)
    th'    = th + thdot' dt
    (th', thdot') += adversary_scale * (fx, fy),   (fx, fy) = abar in [-1, 1]^2

The state is (theta, thetadot) with theta unwrapped (as Gymnasium keeps it), so f is
Lipschitz; theta = 0 is upright. Per-step reward is Gymnasium's cost rescaled to [0, 1]:
r = clip(1 - c / c_max, 0, 1), c = wrap(th)^2 + 0.1 thdot^2 + 0.001 a^2, with c_max the
largest cost a reachable state can have (|thdot| <= 8 + adversary_scale).

Variants:

- ``swingup`` (default, the theory's setting): fixed s0 = (pi, 0), hanging down (``s0``
  overrides it: (0, 0) is the balancing task), H = 100,
  utility = sigmoid((cos th - 0.7) / 0.05), the paper's "height above 0.7" made Lipschitz.
  ``random_start=True`` draws the start as the paper code does instead (th ~ U[-pi, pi],
  thdot ~ U[-1, 1]): a warm-up of random play then sees the top, which it almost never
  reaches from the hanging start.
- ``paper_code``: the setting of the paper's published code (see
  ``experiments/anchors/README.md``): random start as Gymnasium draws it
  (th ~ U[-pi, pi], thdot ~ U[-1, 1]), H = 200, no process noise, per-step cost
  1[|wrap(th)| > 0.5] (utility 1 - cost, not Lipschitz) with budget 60, so b = 140.
  Its logged reward 20 * sum(-c / 50) and cost are recovered by `logged_reward` and
  `logged_cost`. ``smooth_cost=True`` plans on u = sigmoid((0.5 - |wrap th|) /
  utility_temperature) instead (Lipschitz, with a gradient); the logged cost stays the
  indicator count. ``random_start=False`` starts it at ``s0`` (default (0, 0)) instead.
"""

from __future__ import annotations

import math

import torch

from gp_rhc.envs.base import Lipschitz, Task, Trajectory
from gp_rhc.envs.shapes import ramp, ramp_lipschitz
from gp_rhc.validation import require_bool, require_choice, require_float

G, M, L, DT, MAX_TORQUE, MAX_SPEED = 10.0, 1.0, 1.0, 0.05, 2.0, 8.0
VARIANTS = ("swingup", "paper_code")


def angle_normalize(x: torch.Tensor) -> torch.Tensor:
    """Wrap an angle into [-pi, pi), as Gymnasium's ``angle_normalize``."""
    return torch.remainder(x + math.pi, 2 * math.pi) - math.pi


def gymnasium_step(th: torch.Tensor, thdot: torch.Tensor, torque: torch.Tensor):
    """Gymnasium Pendulum-v1's update of (th, thdot) under a torque in [-2, 2]."""
    newthdot = thdot + (3 * G / (2 * L) * torch.sin(th) + 3.0 / (M * L**2) * torque) * DT
    newthdot = torch.clamp(newthdot, -MAX_SPEED, MAX_SPEED)
    return th + newthdot * DT, newthdot


def gymnasium_cost(th: torch.Tensor, thdot: torch.Tensor, torque: torch.Tensor) -> torch.Tensor:
    """Gymnasium Pendulum-v1's per-step cost (its reward is minus this)."""
    return angle_normalize(th) ** 2 + 0.1 * thdot**2 + 0.001 * torque**2


def reward_lipschitz(c_max: float) -> Lipschitz:
    """L_r of r = clip(1 - c / c_max, 0, 1): ||grad c||^2 = 4 A + 0.4 B + 0.004 C with
    A = wrap^2 <= pi^2, B = 0.1 thdot^2, C = 0.001 a^2 and A + B + C <= c_max where r > 0;
    the maximum puts A = pi^2."""
    grad_c = math.sqrt(4 * math.pi**2 + 0.4 * (c_max - math.pi**2))
    return Lipschitz(grad_c / c_max, "exact: max ||grad c|| on {c <= c_max} / c_max")


def utility_lipschitz(smooth: bool, temperature: float, angle: str) -> Lipschitz:
    """L_u of a pendulum utility: none for the paper code's indicator 1[|wrap th| <= 0.5]
    (``smooth`` False); for a sigmoid of ``angle`` (|wrap th| or cos th, each
    1-Lipschitz in th), 1 / (4 temperature)."""
    if not smooth:
        return Lipschitz(None, "not Lipschitz: the paper code's indicator cost")
    return Lipschitz(
        ramp_lipschitz(temperature), f"bound: |d {angle}| <= 1 times 1 / (4 utility_temperature)"
    )


class PendulumTask(Task):
    """Pendulum swing-up against an adversary perturbing angle and angular velocity."""

    name = "pendulum"
    angles = (0,)

    def __init__(
        self,
        variant: str = "swingup",
        horizon: int | None = None,
        noise_std: float | None = None,
        b: float | None = None,
        adversary_scale: float = 0.05,
        height_threshold: float = 0.7,
        utility_temperature: float = 0.05,
        cost_angle: float = 0.5,
        smooth_cost: bool = False,
        s0=None,
        random_start: bool | None = None,
    ) -> None:
        self.variant = require_choice("variant", variant, VARIANTS)
        paper = variant == "paper_code"
        random_start = paper if random_start is None else require_bool("random_start", random_start)
        self.height_threshold = require_float("height_threshold", height_threshold, -1.0, 1.0)
        self._set_options(adversary_scale, utility_temperature, cost_angle, smooth_cost)
        if smooth_cost and not paper:
            raise ValueError("`smooth_cost` applies to variant='paper_code' only")
        speed = MAX_SPEED + self.adversary_scale
        self.c_max = math.pi**2 + 0.1 * speed**2 + 0.001 * MAX_TORQUE**2
        horizon = (200 if paper else 100) if horizon is None else horizon
        self._setup(
            state_low=[-2 * math.pi, -speed],
            state_high=[2 * math.pi, speed],
            action_low=[-MAX_TORQUE],
            action_high=[MAX_TORQUE],
            adversary_low=[-1.0, -1.0],
            adversary_high=[1.0, 1.0],
            s0=([0.0, 0.0] if paper else [math.pi, 0.0]) if s0 is None else s0,
            init_low=[-math.pi, -1.0] if random_start else None,
            init_high=[math.pi, 1.0] if random_start else None,
            horizon=horizon,
            noise_std=(0.0 if paper else 0.005) if noise_std is None else noise_std,
            b=(horizon - 60.0 if paper else 0.3 * horizon) if b is None else b,
        )

    def lipschitz_constants(self) -> dict[str, Lipschitz]:
        paper = self.variant == "paper_code"
        return {
            "f": self.estimate_lipschitz("f"),
            "r": reward_lipschitz(self.c_max),
            "u": utility_lipschitz(
                self.smooth_cost or not paper,
                self.utility_temperature,
                "|wrap th|" if paper else "cos",
            ),
        }

    def _set_options(self, adversary_scale, utility_temperature, cost_angle, smooth_cost) -> None:
        """Validate and set the options every pendulum variant shares."""
        self.adversary_scale = require_float("adversary_scale", adversary_scale, low=0.0)
        self.utility_temperature = require_float(
            "utility_temperature", utility_temperature, low=0.0, low_open=True
        )
        self.cost_angle = require_float("cost_angle", cost_angle, low=0.0, high=math.pi)
        self.smooth_cost = require_bool("smooth_cost", smooth_cost)

    def f(self, s, a, abar):
        newth, newthdot = gymnasium_step(s[..., 0], s[..., 1], a[..., 0])
        return torch.stack([newth, newthdot], -1) + self.adversary_scale * abar

    def r(self, s, a, abar):
        c = gymnasium_cost(s[..., 0], s[..., 1], a[..., 0])
        return torch.clamp(1.0 - c / self.c_max, 0.0, 1.0)

    def u(self, s, a, abar):
        if self.variant == "paper_code":
            off = angle_normalize(s[..., 0]).abs()
            if self.smooth_cost:  # sigmoid((cost_angle - |th|) / temperature)
                return ramp(-off, -self.cost_angle, self.utility_temperature)
            return (off <= self.cost_angle).to(s.dtype)
        return ramp(torch.cos(s[..., 0]), self.height_threshold, self.utility_temperature)

    def logged_reward(self, trajectory: Trajectory) -> torch.Tensor:
        """The paper code's logged episode reward, 20 * sum_h (-c_h / 50), from our r in [0, 1]."""
        cost = self.c_max * (1.0 - trajectory.rewards)
        return -0.4 * cost.sum(-1)

    def logged_cost(self, trajectory: Trajectory) -> torch.Tensor:
        """The paper code's logged episode cost, the count of steps with |theta| > 0.5."""
        th = angle_normalize(trajectory.states[..., :-1, 0])
        return (th.abs() > self.cost_angle).to(th.dtype).sum(-1)

    def logged(self, trajectory: Trajectory) -> dict:
        """The paper code's logged reward and cost (see the module docstring)."""
        return {
            "logged_reward": float(self.logged_reward(trajectory).mean()),
            "logged_cost": float(self.logged_cost(trajectory).mean()),
        }
