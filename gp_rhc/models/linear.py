"""The exact GP with the linear kernel, computed in weight space.

With k_j(z, z') = v_j z . z' (``kernel = "linear"``: outputscale times gpytorch's
variance, fixed at 1) the GP of output j is Bayesian linear regression y_j = z . w_j +
m_j(z) + noise, w_j ~ N(0, v_j I), noise variance lam_j. Its posterior is that of the
weights, with precision and mean

    A_j = I / v_j + Z^T Z / lam_j   [d, d],     wbar_j = A_j^{-1} Z^T (y_j - m_j(Z)) / lam_j,

so mu_j(z) = m_j(z) + z . wbar_j and sigma_j^2(z) = z^T A_j^{-1} z: by the Woodbury
identity exactly the function-space mean k^T (K + lam I)^{-1} (y - m) and variance
k(z, z) - k^T (K + lam I)^{-1} k of [`ExactGPModel`][gp_rhc.models.exact.ExactGPModel],
and 1/2 log det(I + K / lam) = 1/2 log det(v A) (Sylvester). Adding m points costs
O(m d^2) and a prediction O(d^2) a point, against O(n^2 m) and O(n^2) in function space:
at n = 4,000 the n x n factor (128 MB an output) is never formed. ``model.kind =
"exact"`` with ``kernel = "linear"`` builds this model (same numbers, up to rounding).
"""

from __future__ import annotations

import torch

from gp_rhc.models.exact import ExactGPModel, check_data, check_query


class LinearGPModel(ExactGPModel):
    """The exact GP of [`ExactGPModel`][gp_rhc.models.exact.ExactGPModel] with
    ``kernel="linear"``, kept as the weights' posterior (module docstring). Its posterior
    on a grid is recomputed in O(G d^2), so it offers no ``posterior_change``."""

    posterior_change = None  # a full predict is cheaper than any block update

    def __init__(self, input_dim: int, output_dim: int, **kw) -> None:
        if kw.setdefault("kernel", "linear") != "linear":
            raise ValueError(f"LinearGPModel needs `kernel = 'linear'`, got {kw['kernel']!r}")
        super().__init__(input_dim, output_dim, **kw)
        self._ZtZ = torch.zeros(input_dim, input_dim, dtype=torch.float64)  # [d, d]
        self._Ztr = torch.zeros(output_dim, input_dim, dtype=torch.float64)  # [p, d]
        self._solve_weights()

    def prior_variance(self) -> torch.Tensor:
        """v_j, the weights' prior variance per output [p] (outputscale x variance)."""
        base = self.kernel.base_kernel.variance.reshape(self.output_dim)
        return (self.kernel.outputscale * base).detach()

    # -- data --------------------------------------------------------------------------

    def set_data(self, Z: torch.Tensor, Y: torch.Tensor) -> None:
        """Replace the data (refits the hyperparameters when fitted) and rebuild the
        weights' posterior."""
        self.Z, self.Y = check_data(Z, Y, self.input_dim, self.output_dim)
        if self.hyper == "fitted" and self.n > 0:
            self._fit_hyperparameters()
        self._ZtZ = self.Z.T @ self.Z
        self._Ztr = (self.Y - self.prior_mean(self.Z)).T @ self.Z
        self._solve_weights()

    def add_data(self, Z: torch.Tensor, Y: torch.Tensor) -> None:
        """Append transitions Z [m, d] -> Y [m, p]: O(m d^2) (fitted hyperparameters:
        refit and rebuild)."""
        Z, Y = check_data(Z, Y, self.input_dim, self.output_dim)
        if self.hyper == "fitted":
            self.set_data(torch.cat([self.Z, Z]), torch.cat([self.Y, Y]))
            return
        self._ZtZ = self._ZtZ + Z.T @ Z
        self._Ztr = self._Ztr + (Y - self.prior_mean(Z)).T @ Z
        self.Z, self.Y = torch.cat([self.Z, Z]), torch.cat([self.Y, Y])
        self._solve_weights()

    def _solve_weights(self) -> None:
        """The factor L_A of A_j [p, d, d] and the posterior mean weights wbar [p, d]."""
        d = self.input_dim
        eye = torch.eye(d, dtype=torch.float64)
        lam = self.noise.detach()[:, None, None]
        A = eye / self.prior_variance()[:, None, None] + self._ZtZ / lam  # [p, d, d]
        self._LA = torch.linalg.cholesky(A)
        rhs = (self._Ztr / lam[:, :, 0]).unsqueeze(-1)  # [p, d, 1]
        self._wbar = torch.cholesky_solve(rhs, self._LA).squeeze(-1)  # [p, d]

    # -- posterior ---------------------------------------------------------------------

    def predict(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Latent posterior mean and std at z [..., d], each [..., p], differentiable in z."""
        zf, batch = check_query(z, self.input_dim), z.shape[:-1]  # [M, d]
        mean = self.prior_mean(zf) + zf @ self._wbar.T  # [M, p]
        rhs = zf.T.expand(self.output_dim, -1, -1)  # [p, d, M]
        v = torch.linalg.solve_triangular(self._LA, rhs, upper=False)  # L_A^{-1} z
        std = v.pow(2).sum(-2).clamp_min(1e-300).sqrt().T  # [M, p]
        return mean.reshape(*batch, self.output_dim), std.reshape(*batch, self.output_dim)

    @property
    def information_gain(self) -> torch.Tensor:
        """Realized I_t per output, 1/2 log det(I + K / lam) = 1/2 log det(v A) [p]."""
        logdet = 2 * self._LA.diagonal(dim1=-2, dim2=-1).log().sum(-1)
        return 0.5 * (logdet + self.input_dim * self.prior_variance().log())
