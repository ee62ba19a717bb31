"""Sparse GP dynamics: gpytorch's SGPR (Titsias 2009) with the same interface as ExactGPModel.

Its variance is NOT the exact posterior's: it is the variational (VFE) predictive
variance, K** - Q** + K*u Sigma Ku*, with Q the Nystrom approximation through m inducing
points (gpytorch's SGPR prediction with its default diagonal correction, which restores
the K** - Q** term; without it the variance collapses away from the inducing points). The
exact-GP confidence bounds (``gp_rhc.confidence.rkhs_beta``) therefore do not carry over:
measure the sparse model's coverage (``gp_rhc.calibration``) instead. The realized
information gain is not computed (reported as NaN, unknown).

Inducing points: a seeded random subset of the data (``hyper="fixed"``), then optimised
with the hyperparameters on the SGPR bound (``hyper="fitted"``).
"""

from __future__ import annotations

import gpytorch
import torch

from gp_rhc.models.exact import ExactGPModel, check_data, check_query, exact_settings
from gp_rhc.validation import require_int


class _SGPR(gpytorch.models.ExactGP):
    def __init__(self, Z, R, kernel, inducing, likelihood):
        p = R.shape[0]
        super().__init__(Z.expand(p, *Z.shape), R, likelihood)
        self.mean_module = gpytorch.means.ZeroMean(batch_shape=torch.Size([p]))
        self.covar_module = gpytorch.kernels.InducingPointKernel(
            kernel, inducing_points=inducing, likelihood=likelihood
        )

    def forward(self, x):
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))

    def transform_inputs(self, X, input_transform=None):
        return X


class SparseGPModel(ExactGPModel):
    """Inducing-point GP per output; ``predict`` returns the latent VFE mean and std."""

    def __init__(self, input_dim: int, output_dim: int, n_inducing: int = 64, seed: int = 0, **kw):
        super().__init__(input_dim, output_dim, **kw)
        self.n_inducing = require_int("n_inducing", n_inducing)
        self.seed = require_int("seed", seed, minimum=0)
        self._sgpr: _SGPR | None = None

    def set_data(self, Z: torch.Tensor, Y: torch.Tensor) -> None:
        self.Z, self.Y = check_data(Z, Y, self.input_dim, self.output_dim)
        self._sgpr = None
        if self.n == 0:
            return
        g = torch.Generator().manual_seed(self.seed)
        m = min(self.n_inducing, self.n)
        idx = torch.randperm(self.n, generator=g)[:m]
        inducing = self.Z[idx].expand(self.output_dim, m, self.input_dim).contiguous()
        model, likelihood = self._gpytorch_pair()
        self._sgpr = _SGPR(
            model.train_inputs[0][0], model.train_targets, self.kernel, inducing, likelihood
        )
        if self.hyper == "fitted":  # the SGPR bound (its added loss term) is the objective
            self._fit_hyperparameters(self._sgpr, likelihood)
        self._sgpr.requires_grad_(False)
        self._sgpr.eval()
        likelihood.eval()

    def add_data(self, Z: torch.Tensor, Y: torch.Tensor) -> None:
        """Append transitions and rebuild the SGPR (O(n m^2); not incremental)."""
        Z, Y = check_data(Z, Y, self.input_dim, self.output_dim)
        self.set_data(torch.cat([self.Z, Z]), torch.cat([self.Y, Y]))

    def predict(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Latent VFE posterior mean and std [..., p]; differentiable in ``z``."""
        if self._sgpr is None:
            return super().predict(z)
        zf, batch = check_query(z, self.input_dim), z.shape[:-1]
        p, M = self.output_dim, zf.shape[0]
        with exact_settings(self.n), gpytorch.settings.sgpr_diagonal_correction(True):
            post = self._sgpr(zf.expand(p, M, self.input_dim))
        mean = post.mean.T + self.prior_mean(zf)
        std = post.variance.clamp_min(1e-300).sqrt().T
        return mean.reshape(*batch, p), std.reshape(*batch, p)

    @property
    def information_gain(self) -> torch.Tensor:
        """Unknown for the sparse model (NaN): its variance is not the exact posterior's."""
        return torch.full((self.output_dim,), float("nan"), dtype=torch.float64)

    def diagnostics(self) -> dict:
        return {**super().diagnostics(), "n_inducing": min(self.n_inducing, self.n)}
