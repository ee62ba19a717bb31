"""The RKHS world: dynamics whose state difference lies exactly in a known RKHS.

Per output j, f_j(z) - s_j = m_j(z) + g_j(z) with g_j(z) = sum_i alpha_ij k(z, c_i), z =
(s, a, abar), k the squared-exponential kernel k(x, y) = outputscale * exp(-||x - y||^2 /
(2 lengthscale^2)), and the known mean m(z) = -mean_decay * s. Hence ||g_j||_k^2 =
alpha_j^T K_c alpha_j exactly, and a GP model built with this kernel and prior mean
satisfies the RKHS calibration assumptions (Assumption assume2) without approximation.
Centres are uniform in the input box; alpha_j is a standard normal draw rescaled so
that ||g_j||_k = B. All of it is fixed by ``seed``.
"""

from __future__ import annotations

import math

import torch

from gp_rhc.envs.base import Lipschitz, Task
from gp_rhc.envs.shapes import bump, bump_lipschitz
from gp_rhc.validation import require_float, require_int


class RKHSWorldTask(Task):
    """A small world with dynamics in a known RKHS of known norm."""

    name = "rkhs"

    def __init__(
        self,
        seed: int = 0,
        B: float = 0.3,
        state_dim: int = 1,
        n_centers: int = 16,
        lengthscale: float = 0.5,
        outputscale: float = 1.0,
        mean_decay: float = 0.0,
        horizon: int = 10,
        noise_std: float = 0.01,
        b: float | None = None,
        reward_width: float = 0.5,
        utility_width: float = 0.5,
        goal: float = 0.5,
        hazard: float = -0.5,
    ) -> None:
        self.seed = require_int("seed", seed, minimum=0)
        p = require_int("state_dim", state_dim)
        if p > 2:
            raise ValueError(f"`state_dim` must be 1 or 2 for the RKHS world, got {p}")
        self.B = require_float("B", B, low=0.0, low_open=True)
        m = require_int("n_centers", n_centers)
        self.lengthscale = require_float("lengthscale", lengthscale, low=0.0, low_open=True)
        self.outputscale = require_float("outputscale", outputscale, low=0.0, low_open=True)
        self.mean_decay = require_float("mean_decay", mean_decay, low=0.0, high=1.0)
        self.reward_width = require_float("reward_width", reward_width, low=0.0, low_open=True)
        self.utility_width = require_float("utility_width", utility_width, low=0.0, low_open=True)
        self._setup(
            state_low=[-1.0] * p,
            state_high=[1.0] * p,
            action_low=[-1.0],
            action_high=[1.0],
            adversary_low=[-1.0],
            adversary_high=[1.0],
            s0=[0.0] * p,
            horizon=horizon,
            noise_std=noise_std,
            b=0.5 * horizon if b is None else b,
        )
        g = torch.Generator().manual_seed(self.seed)
        low, high = self.input_low, self.input_high
        d = low.numel()
        self.centers = low + torch.rand(m, d, generator=g, dtype=torch.float64) * (high - low)
        K_c = self.kernel(self.centers, self.centers)
        alpha = torch.randn(m, p, generator=g, dtype=torch.float64)
        norms = torch.einsum("ij,ik,kj->j", alpha, K_c, alpha).sqrt()
        self.alpha = alpha * (self.B / norms)
        # the goal (reward bump) and the hazard (utility dip), the same in every coordinate;
        # a hazard beside the goal makes the constraint bind (theory/README.md)
        goal = require_float("goal", goal, low=-1.0, high=1.0)
        hazard = require_float("hazard", hazard, low=-1.0, high=1.0)
        self.goal = torch.full((p,), goal, dtype=torch.float64)
        self.hazard = torch.full((p,), hazard, dtype=torch.float64)

    def lipschitz_constants(self) -> dict[str, Lipschitz]:
        # |D_u g_j(x)| = |<g_j, D_u k(x, .)>| <= B ||D_u k(x, .)||_k = B sqrt(outputscale) / l
        # for a unit direction u; the Frobenius norm bounds the Jacobian of g.
        grad_g = math.sqrt(self.state_dim) * self.B * math.sqrt(self.outputscale) / self.lengthscale
        return {
            "f": Lipschitz(
                1.0 - self.mean_decay + grad_g,
                "bound: (1 - mean_decay) + sqrt(p) B sqrt(outputscale) / lengthscale "
                "(reproducing property of kernel derivatives)",
            ),
            "r": Lipschitz(bump_lipschitz(self.reward_width), "exact: e^{-1/2} / reward_width"),
            "u": Lipschitz(bump_lipschitz(self.utility_width), "exact: e^{-1/2} / utility_width"),
        }

    def kernel(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """The true kernel matrix k(x_i, y_j) = outputscale exp(-||x_i - y_j||^2 / 2 l^2).

        ``x`` is [..., n, d] and ``y`` [..., m, d]; the result is [..., n, m].
        """
        d2 = (x.unsqueeze(-2) - y.unsqueeze(-3)).pow(2).sum(-1)
        return self.outputscale * torch.exp(-0.5 * d2 / self.lengthscale**2)

    def gpytorch_kernel(self):
        """A gpytorch ScaleKernel(RBFKernel) equal to `kernel`, one copy per output.

        Its batch shape is [state_dim], the layout of one GP per state dimension.
        """
        import gpytorch

        batch = torch.Size([self.state_dim])
        base = gpytorch.kernels.RBFKernel(batch_shape=batch)
        kern = gpytorch.kernels.ScaleKernel(base, batch_shape=batch).to(torch.float64)
        kern.base_kernel.lengthscale = torch.full((self.state_dim, 1, 1), self.lengthscale)
        kern.outputscale = torch.full((self.state_dim,), self.outputscale)
        return kern

    def mean_function(self, z: torch.Tensor) -> torch.Tensor:
        """The known prior mean m(z) = -mean_decay * s of the state difference, [..., p]."""
        return -self.mean_decay * z[..., : self.state_dim]

    def difference(self, z: torch.Tensor) -> torch.Tensor:
        """The RKHS part g(z) = sum_i alpha_i k(z, c_i) of the state difference, [..., p]."""
        d2 = (z.unsqueeze(-2) - self.centers.to(z)).pow(2).sum(-1)  # [..., m]
        k = self.outputscale * torch.exp(-0.5 * d2 / self.lengthscale**2)
        return k @ self.alpha.to(z)

    @property
    def rkhs_norms(self) -> torch.Tensor:
        """||g_j||_k = sqrt(alpha_j^T K_c alpha_j) per output, [p] (equals B by construction)."""
        K_c = self.kernel(self.centers, self.centers)
        return torch.einsum("ij,ik,kj->j", self.alpha, K_c, self.alpha).sqrt()

    def f(self, s, a, abar):
        z = torch.cat([s, a, abar], -1)
        return s + self.mean_function(z) + self.difference(z)

    def r(self, s, a, abar):
        return bump(s, self.goal.to(s), self.reward_width)

    def u(self, s, a, abar):
        return 1.0 - bump(s, self.hazard.to(s), self.utility_width)
