"""A cheaper posterior for planning rollouts: the exact mean, the variance of a data subset.

Inside a planning rollout the exact GP's variance costs O(n^2) per query (a triangular
solve against the n x n factor, memory-bound: at n = 2,000 the factor is 32 MB per
output, read at every step of every rollout), while its mean costs O(n) (one kernel row
times the cached alpha). `SubsetPosterior` keeps the exact mean and replaces the variance
by the exact posterior variance given only a subset S of the data,

    sigma_S^2(z) = k(z, z) - k(z, X_S) (K_SS + lam I)^{-1} k(X_S, z),

an O(|S|^2) query. Conditioning on less data can only leave more variance:
sigma_S(z) >= sigma_{t-1}(z) at every z (the Schur complement of the data outside S is
positive semi-definite), so the hallucinated set {mu + beta eta sigma_S} contains the
confidence set of the exact posterior: the optimism of line 9 and the pessimism of line 10
stay valid, and what is given up is tightness (``planning_variance_left`` in the ledger
says how much variance the subset leaves at the data).

S is chosen greedily (pivoted Cholesky of K + lam I): each step adds the data point of
largest subset variance (largest over outputs, relative to the prior variance), until
``size`` points or until no data point has relative subset variance above ``tol``. The
variance left at the data is then at most ``tol`` times the prior variance.
"""

from __future__ import annotations

import torch

from gp_rhc.models.cholesky import robust_cholesky
from gp_rhc.models.exact import ExactGPModel
from gp_rhc.models.kernels import CrossKernel, evaluate
from gp_rhc.validation import require_float, require_int


def greedy_subset(model: ExactGPModel, size: int, tol: float) -> tuple[torch.Tensor, float]:
    """Indices of the greedy max-variance subset S of the model's data, and the largest
    relative subset variance left at a data point, max_i max_j sigma_S,j^2(x_i) / k_j(x_i, x_i).

    Pivoted Cholesky of K + lam I over the shared pivots: with V the [p, |S|, n] rows of
    the partial factor, sigma_S^2(x_i) = k(x_i, x_i) - sum_l V[:, l, i]^2, and adding the
    pivot s gives the row (k(s, X) - V[:, :, s]^T V) / sqrt(sigma_S^2(x_s) + lam).
    O(n |S|^2) time, O(n |S|) memory; with ``size`` >= n and ``tol`` = 0 every point is
    chosen, and what is left is the exact posterior's own variance at the data.
    """
    X, n = model.Z, model.n
    size = min(size, n)
    with torch.no_grad():
        prior = evaluate(model.kernel, X, X, diag=True)  # [p, n]
        resid = prior.clone()
        V = X.new_zeros(model.output_dim, size, n)
        chosen: list[int] = []
        for step in range(size):
            rel = (resid / prior).amax(0)
            if chosen:
                rel[chosen] = -1.0
            s = int(rel.argmax())
            if rel[s] <= tol:
                break
            k_s = evaluate(model.kernel, X[s : s + 1], X)[:, 0]  # [p, n]
            row = k_s - torch.einsum("pl,pln->pn", V[:, :step, s], V[:, :step])
            row = row / (resid[:, s] + model.noise).sqrt()[:, None]
            V[:, step] = row
            resid = (resid - row.pow(2)).clamp_min(0.0)
            chosen.append(s)
        rel = (resid / prior).amax(0)
        left = float(rel.max()) if n else 0.0
    return torch.tensor(chosen, dtype=torch.long), left


class SubsetPosterior:
    """The exact posterior mean with the subset variance sigma_S >= sigma_{t-1}.

    A read-only view of an `ExactGPModel` for planning rollouts: built once per solve
    (after the episode's data), it answers ``predict`` like the model. Its diagnostics
    ``planning_subset`` (|S|) and ``planning_variance_left`` (the largest relative
    variance left at a data point) go into the ledger.

    Args:
        model: the exact GP (its data, kernel, noise, mean and alpha are read, not copied).
        size: the largest subset |S| (>= 1); ``size`` >= n with ``tol`` = 0 gives the exact
            posterior.
        tol: stop adding points once every data point's relative subset variance is at
            most this (>= 0; 0 fills ``size``).
    """

    def __init__(self, model: ExactGPModel, size: int = 256, tol: float = 1e-3) -> None:
        if not isinstance(model, ExactGPModel) or type(model).predict is not ExactGPModel.predict:
            raise TypeError(
                "a subset posterior needs the function-space exact GP "
                f'(`model.kind = "exact"` with a non-linear kernel), got {type(model).__name__}'
            )
        self.model = model
        self.size = require_int("planner.options.subset_size", size)
        self.tol = require_float("planner.options.subset_tol", tol, low=0.0)
        self.input_dim, self.output_dim = model.input_dim, model.output_dim
        self.subset, self.variance_left = greedy_subset(model, self.size, self.tol)
        self._variance_of = None  # (cross-kernel to X_S, chol(K_SS + lam I)); none without data
        if model.n:
            X_S = model.Z[self.subset]
            with torch.no_grad():
                K = evaluate(model.kernel, X_S, X_S)
                K.diagonal(dim1=-2, dim2=-1).add_(model.noise[:, None])
                L_S = robust_cholesky(K, model.jitter, len(self.subset))
            self._variance_of = (CrossKernel(model.kernel, X_S), L_S)

    @property
    def n(self) -> int:
        """The data the exact model holds (the mean uses all of it)."""
        return self.model.n

    def predict(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """mu_{t-1}(z) (exact) and sigma_S(z) >= sigma_{t-1}(z), each [..., p];
        differentiable in ``z``."""
        return self.model.predict_with(z, self._variance_of)

    def diagnostics(self) -> dict[str, float]:
        """|S| and the largest relative variance left at a data point."""
        return {
            "planning_subset": float(len(self.subset)),
            "planning_variance_left": self.variance_left,
        }
