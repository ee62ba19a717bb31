"""A new task in one file: a 1-D drift the agent steers and the adversary pushes."""

from gp_rhc.envs import register_task
from gp_rhc.envs.base import Lipschitz, Task


class Drift(Task):
    name = "drift"

    def __init__(self, horizon: int = 20, noise_std: float = 0.01, b: float = 10.0):
        self._setup(
            state_low=[-2.0],
            state_high=[2.0],
            action_low=[-1.0],
            action_high=[1.0],
            adversary_low=[-1.0],
            adversary_high=[1.0],
            s0=[0.0],
            horizon=horizon,
            noise_std=noise_std,
            b=b,
        )

    def lipschitz_constants(self):
        return {
            "f": Lipschitz(1.0063, "bound: ||[1, 0.1, 0.05]||_2 = 1.00623"),
            "r": Lipschitz(1.0, "exact"),
            "u": Lipschitz(0.5, "exact"),
        }

    def f(self, s, a, abar):
        return s + 0.1 * a + 0.05 * abar

    def r(self, s, a, abar):
        return 1.0 - s.abs().clamp(max=1.0)[..., 0]

    def u(self, s, a, abar):
        return 1.0 - (s[..., 0] / 2).abs().clamp(max=1.0)


register_task("drift", Drift)
