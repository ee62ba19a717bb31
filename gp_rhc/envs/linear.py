"""Linear dynamics with an additive bounded adversary, and the misaligned-adversary task."""

from __future__ import annotations

import torch

from gp_rhc.envs.base import Lipschitz, Task
from gp_rhc.envs.shapes import bump, bump_lipschitz, ramp, ramp_lipschitz
from gp_rhc.validation import as_matrix, as_vector, require_float

_DT = 0.1


def _shape(name: str, value) -> tuple[int, int]:
    shape = torch.as_tensor(value, dtype=torch.float64).shape
    if len(shape) != 2 or 0 in shape:
        raise ValueError(f"`{name}` must be a non-empty matrix (a list of rows), got {value!r}")
    return shape[0], shape[1]


class LinearTask(Task):
    """s' = A s + B a + D abar + w, with a in [-1, 1]^q and abar in [-1, 1]^qbar.

    Default: a double integrator (position, velocity), dt = 0.1, the agent's force on the
    velocity and an adversary pushing the velocity with a third of the agent's authority.
    Reward: a bump at ``goal`` (width ``reward_width``). Utility: a bump at zero on state
    component ``utility_index`` (the velocity: a speed limit), width ``utility_width``.
    L_f is exact: the spectral norm of [A B D].
    """

    name = "linear"

    def __init__(
        self,
        A=((1.0, _DT), (0.0, 1.0)),
        B=((0.5 * _DT**2,), (_DT,)),
        D=((0.0,), (_DT / 3,)),
        s0=(0.0, 0.0),
        goal=(1.0, 0.0),
        reward_width: float = 0.5,
        utility_index: int = -1,
        utility_width: float = 0.5,
        horizon: int = 30,
        noise_std: float = 0.01,
        b: float | None = None,
        state_bound: float = 2.0,
    ) -> None:
        p = _shape("A", A)[0]
        self.A = as_matrix("A", A, p, p)
        self.B = as_matrix("B", B, p, _shape("B", B)[1])
        self.D = as_matrix("D", D, p, _shape("D", D)[1])
        q, qbar = self.B.shape[1], self.D.shape[1]
        self.goal = as_vector("goal", goal, p)
        self.reward_width = require_float("reward_width", reward_width, low=0.0, low_open=True)
        self.utility_width = require_float("utility_width", utility_width, low=0.0, low_open=True)
        if not -p <= utility_index < p:
            raise ValueError(
                f"`utility_index` must index a state component (< {p}), got {utility_index}"
            )
        self.utility_index = utility_index % p
        bound = require_float("state_bound", state_bound, low=0.0, low_open=True)
        self._setup(
            state_low=[-bound] * p,
            state_high=[bound] * p,
            action_low=[-1.0] * q,
            action_high=[1.0] * q,
            adversary_low=[-1.0] * qbar,
            adversary_high=[1.0] * qbar,
            s0=as_vector("s0", s0, p),
            horizon=horizon,
            noise_std=noise_std,
            b=0.8 * horizon if b is None else b,
        )

    def lipschitz_constants(self) -> dict[str, Lipschitz]:
        M = torch.cat([self.A, self.B, self.D], 1)
        return {
            "f": Lipschitz(float(torch.linalg.matrix_norm(M, ord=2)), "exact: ||[A B D]||_2"),
            "r": Lipschitz(bump_lipschitz(self.reward_width), "exact: e^{-1/2} / reward_width"),
            "u": Lipschitz(bump_lipschitz(self.utility_width), "exact: e^{-1/2} / utility_width"),
        }

    def f(self, s, a, abar):
        return s @ self.A.T.to(s) + a @ self.B.T.to(s) + abar @ self.D.T.to(s)

    def r(self, s, a, abar):
        return bump(s, self.goal.to(s), self.reward_width)

    def u(self, s, a, abar):
        return bump(s[..., self.utility_index : self.utility_index + 1], 0.0, self.utility_width)


class MisalignedTask(LinearTask):
    """A 1-d task whose reward-worst and utility-worst adversaries point opposite ways.

    s' = s + 0.1 a + 0.05 abar. Reward grows with progress (``ramp`` at 0.7), utility
    falls past the safety limit 1.0 (``ramp`` of -s). The adversary that minimises J_r
    pushes s down; the one that minimises J_u pushes it up: a single scalarised
    adversary on r + nu u cannot be both (the paper's "Difficulty of the Primal-Dual
    Approach"). ``tests/envs/test_tasks.py`` computes both adversaries to show it.
    """

    name = "misaligned"

    def __init__(
        self,
        s0=(0.0,),
        progress_at: float = 0.7,
        progress_temperature: float = 0.1,
        limit: float = 1.0,
        limit_temperature: float = 0.05,
        horizon: int = 20,
        noise_std: float = 0.01,
        b: float | None = None,
        state_bound: float = 2.0,
    ) -> None:
        super().__init__(
            A=((1.0,),),
            B=((0.1,),),
            D=((0.05,),),
            s0=s0,
            goal=(progress_at,),
            horizon=horizon,
            noise_std=noise_std,
            b=0.8 * horizon if b is None else b,
            state_bound=state_bound,
        )
        self.progress_at = float(progress_at)
        self.progress_temperature = require_float(
            "progress_temperature", progress_temperature, low=0.0, low_open=True
        )
        self.limit = require_float("limit", limit)
        self.limit_temperature = require_float(
            "limit_temperature", limit_temperature, low=0.0, low_open=True
        )

    def lipschitz_constants(self) -> dict[str, Lipschitz]:
        return {
            "f": super().lipschitz_constants()["f"],
            "r": Lipschitz(
                ramp_lipschitz(self.progress_temperature), "exact: 1 / (4 progress_temperature)"
            ),
            "u": Lipschitz(
                ramp_lipschitz(self.limit_temperature), "exact: 1 / (4 limit_temperature)"
            ),
        }

    def r(self, s, a, abar):
        return ramp(s[..., 0], self.progress_at, self.progress_temperature)

    def u(self, s, a, abar):
        return ramp(-s[..., 0], -self.limit, self.limit_temperature)
