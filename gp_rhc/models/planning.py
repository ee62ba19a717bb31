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

With ``mean = True`` the mean too is read from S alone
([`subset_mean_weights`][gp_rhc.models.planning.subset_mean_weights]): one kernel row of
|S| points per query instead of n + |S|, at a certified cost. The subset mean
mu_S = m + k(., X_S) w' is within c sigma_S(z) of mu_{t-1}(z) at every z, with c a number
computed once per solve, so the set {mu_S + (beta + c) eta sigma_S} still contains the
exact confidence set; the view returns sigma_S (1 + c / beta) as its std for that reason
(theory/README.md, choice 52).
"""

from __future__ import annotations

import torch

from gp_rhc.models.cholesky import robust_cholesky
from gp_rhc.models.exact import Conditioning, ExactGPModel
from gp_rhc.models.kernels import cross_times, evaluate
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


def subset_mean_weights(
    model: ExactGPModel, subset: torch.Tensor, L_S: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Weights w' of a posterior mean read from the subset S, and its certified error c.

    Per output, g = sum_i alpha_i k(., x_i) is the data's part of mu_{t-1} = m + g (an
    element of the kernel's RKHS H). For any weights w on X_S, the function
    h = g - sum_s w_s k(., x_s) has the computable norm

        c^2 = ||h||_H^2 = alpha^T K alpha - 2 w^T g(X_S) + w^T K_SS w,

    and the mean mu_S(z) = m(z) + k(z, X_S) w' with w' = w + (K_SS + lam I)^{-1} h(X_S)
    satisfies, at every z,

        |mu_{t-1}(z) - mu_S(z)| = |h(z) - k(z, X_S) (K_SS + lam I)^{-1} h(X_S)|
                                <= ||h||_H sigma_S(z) = c sigma_S(z),

    because sup over ||u||_H <= 1 of (u(z) - k(z, X_S) A u(X_S))^2, A = (K_SS + lam I)^{-1},
    is k(z, z) - k(z, X_S) A k(X_S, z) - lam |A k(X_S, z)|^2 <= sigma_S^2(z). The bound holds
    for every w; w = K_SS^{-1} g(X_S), the projection of g on span{k(., x_s)}, makes c the
    norm of the part of g that S cannot represent (0 when S holds all the data).

    Args:
        model: the exact GP with data (its kernel, alpha, noise).
        subset: indices S into the model's data [|S|].
        L_S: the Cholesky factor of K_SS + lam I [p, |S|, |S|] (as the subset view's).

    Returns:
        (w' [p, |S|, 1], c [p]).
    """
    X, X_S = model.Z, model.Z[subset]
    with torch.no_grad():
        alpha = model.alpha  # [p, n, 1]
        g_X = cross_times(model.kernel, X, X, alpha)  # g at the data, K alpha [p, n, 1]
        g_S = g_X[:, subset]  # g(X_S) [p, |S|, 1]
        K_SS = evaluate(model.kernel, X_S, X_S)
        w = torch.cholesky_solve(g_S, robust_cholesky(K_SS, model.jitter, len(subset)))
        norm_g = (alpha * g_X).sum((1, 2))
        c2 = norm_g - 2 * (w * g_S).sum((1, 2)) + (w * (K_SS @ w)).sum((1, 2))
        w_prime = w + torch.cholesky_solve(g_S - K_SS @ w, L_S)
    return w_prime, c2.clamp_min(0.0).sqrt()


class SubsetPosterior:
    """The exact posterior mean (or a certified subset mean) with the subset variance
    sigma_S >= sigma_{t-1}.

    A read-only view of an `ExactGPModel` for planning rollouts: built once per solve
    (after the episode's data), it answers ``predict`` like the model. Its diagnostics
    ``planning_subset`` (|S|), ``planning_variance_left`` (the largest relative
    variance left at a data point) and ``planning_mean_bound`` (the largest c of
    [`subset_mean_weights`][gp_rhc.models.planning.subset_mean_weights]; 0 for the exact
    mean) go into the ledger.

    Args:
        model: the exact GP (its data, kernel, noise, mean and alpha are read, not copied).
        size: the largest subset |S| (>= 1); ``size`` >= n with ``tol`` = 0 gives the exact
            posterior.
        tol: stop adding points once every data point's relative subset variance is at
            most this (>= 0; 0 fills ``size``).
        mean: False: the exact mean over all n points; True: the subset mean mu_S, its
            error c sigma_S folded into the std returned, sigma_S (1 + c / beta).
        beta: the beta_t the rollouts scale the std by (> 0 with ``mean``; 0, a variant
            that does not hallucinate, leaves the std unscaled: there is no set to keep).
    """

    def __init__(
        self,
        model: ExactGPModel,
        size: int = 256,
        tol: float = 1e-3,
        mean: bool = False,
        beta: float = 0.0,
    ) -> None:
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
        self._variance_of = None  # the conditioning on X_S; none without data
        if model.n:
            X_S = model.Z[self.subset]
            with torch.no_grad():
                K = evaluate(model.kernel, X_S, X_S)
                K.diagonal(dim1=-2, dim2=-1).add_(model.noise[:, None])
                L_S = robust_cholesky(K, model.jitter, len(self.subset))
            self._variance_of = Conditioning.of(model.kernel, X_S, L_S)
        beta = require_float("beta", beta, low=0.0)
        self._weights, self.mean_bound, self._scale = None, 0.0, None
        if mean and model.n:
            self._weights, c = subset_mean_weights(model, self.subset, L_S)
            self.mean_bound = float(c.max())
            if beta > 0:
                self._scale = 1.0 + c / beta  # [p]

    @property
    def n(self) -> int:
        """The data the exact model holds (the mean uses all of it)."""
        return self.model.n

    def predict(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The mean (mu_{t-1}, or mu_S with ``mean``) and the std (sigma_S >=
        sigma_{t-1}, times 1 + c / beta with ``mean``), each [..., p]; differentiable in
        ``z``."""
        mu, sd = self.model.predict_with(z, self._variance_of, self._weights)
        return mu, sd if self._scale is None else sd * self._scale

    def diagnostics(self) -> dict[str, float]:
        """|S|, the largest relative variance left at a data point, the mean's bound c."""
        return {
            "planning_subset": float(len(self.subset)),
            "planning_variance_left": self.variance_left,
            "planning_mean_bound": self.mean_bound,
        }
