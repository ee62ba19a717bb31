"""Exact GP dynamics: one GP per state dimension on state differences, a cached Cholesky.

The model learns y = s' - s from z = (s, a, abar). Its latent (epistemic) posterior,
mu_{t-1}(z) and sigma_{t-1}(z) of Assumption assume2, is kept apart from the observation
noise variance lam_j (aleatoric), which is also the regulariser of the RKHS confidence
bounds in ``gp_rhc.confidence``. Kernels come from gpytorch; the posterior is computed
from our own cached Cholesky factor of K + lam I per output, exactly (no CG, no LOVE), in
float64, and differentiable in z by autograd. With ``hyper="fixed"`` adding m points
updates the factor in O(n^2 m); with ``hyper="fitted"`` the hyperparameters are refitted
by marginal likelihood (botorch's ``fit_gpytorch_mll``) and the factor rebuilt.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import gpytorch
import torch

from gp_rhc.models.cholesky import JitterLog, QuadForm, append_rows, robust_cholesky
from gp_rhc.models.kernels import CrossKernel, cross_times, evaluate, make_kernel, prior_variance
from gp_rhc.validation import require_choice, require_float, require_int

MeanFn = Callable[[torch.Tensor], torch.Tensor]
HYPER_MODES = ("fixed", "fitted")


class Conditioning(NamedTuple):
    """The inputs X a posterior conditions on, ready for queries: the cross-kernel to X,
    the Cholesky factor L of K_XX + lam I [p, n, n], and whether L is the same matrix for
    every output (``shared``: a shared kernel and equal noise; then the quadratic form
    k(z, X) (K_XX + lam I)^{-1} k(X, z) is computed once for all p outputs)."""

    cross: CrossKernel
    L: torch.Tensor
    shared: bool

    @classmethod
    def of(cls, kernel, X: torch.Tensor, L: torch.Tensor) -> Conditioning:
        """The conditioning on X with factor L (``shared`` checked bit for bit)."""
        cross = CrossKernel(kernel, X)
        if not cross.shared:  # a factor per kernel: nothing to compare
            return cls(cross, L, False)
        low = L.tril()  # the factor proper (a reused buffer may hold stale upper entries)
        return cls(cross, L, bool((low == low[:1]).all()))


def rows_times(k: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """k(z, X) w per output [M, p], for kernel rows k [q, M, n] (q = 1: one block for all
    outputs, one matrix product) and weights w [p, n, 1]."""
    if k.shape[0] == 1 and w.shape[0] > 1:
        return k[0] @ w[..., 0].T
    return (k @ w).squeeze(-1).T


def rows_quadform(k: torch.Tensor, cond: Conditioning) -> torch.Tensor:
    """k(z, X) (K_XX + lam I)^{-1} k(X, z) per output [p, M] for kernel rows k [q, M, n],
    one triangular solve for all outputs when both the rows and the factor are shared."""
    p = cond.L.shape[0]
    if k.shape[0] == p:
        return QuadForm.apply(k, cond.L)
    if cond.shared:
        return QuadForm.apply(k, cond.L[:1]).expand(p, k.shape[1])
    return QuadForm.apply(k.expand(p, *k.shape[1:]), cond.L)


def check_data(Z: torch.Tensor, Y: torch.Tensor, input_dim: int, output_dim: int):
    """Validate a batch of transitions: Z [n, d], Y [n, p], finite, same n; as float64."""
    for name, x, dim in (("Z", Z, input_dim), ("Y", Y, output_dim)):
        if not isinstance(x, torch.Tensor) or x.dim() != 2 or x.shape[-1] != dim:
            shape = tuple(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__
            raise ValueError(f"`{name}` must be a tensor of shape [n, {dim}], got {shape}")
        if not torch.isfinite(x).all():
            raise ValueError(
                f"`{name}` has {int((~torch.isfinite(x)).sum())} non-finite entries; "
                "GP data must be finite"
            )
    if Z.shape[0] != Y.shape[0]:
        raise ValueError(f"`Z` has {Z.shape[0]} rows but `Y` has {Y.shape[0]}")
    return Z.detach().to(torch.float64), Y.detach().to(torch.float64)


def check_query(z: torch.Tensor, input_dim: int) -> torch.Tensor:
    """Validate prediction inputs z [..., d]; returns them flattened, [M, d] float64 (the
    caller reshapes its outputs to ``z.shape[:-1]``)."""
    if not isinstance(z, torch.Tensor) or z.shape[-1:] != (input_dim,):
        shape = tuple(z.shape) if isinstance(z, torch.Tensor) else type(z).__name__
        raise ValueError(f"`z` must have shape [..., {input_dim}], got {shape}")
    return z.reshape(-1, input_dim).to(torch.float64)


class _GPyTorchExact(gpytorch.models.ExactGP):
    """gpytorch's batch ExactGP over the same kernel: used for fitting and cross-checks."""

    def __init__(self, Z, R, kernel, likelihood):
        super().__init__(Z.expand(R.shape[0], *Z.shape), R, likelihood)
        self.mean_module = gpytorch.means.ZeroMean(batch_shape=R.shape[:1])
        self.covar_module = kernel

    def forward(self, x):
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))

    def transform_inputs(self, X, input_transform=None):
        """No input transform (botorch's fitting loop asks for this hook)."""
        return X


class ExactGPModel:
    """One exact GP per output over z = (s, a, abar); see the module docstring."""

    def __init__(
        self,
        input_dim: int,
        output_dim: int,
        kernel: str = "rbf",
        lengthscale: float | torch.Tensor = 1.0,
        outputscale: float | torch.Tensor = 1.0,
        noise: float | torch.Tensor = 1e-2,
        mean: MeanFn | None = None,
        hyper: str = "fixed",
        noise_floor: float = 1e-8,
        angles=(),
    ) -> None:
        self.input_dim = require_int("input_dim", input_dim)
        self.output_dim = require_int("output_dim", output_dim)
        self.hyper = require_choice("hyper", hyper, HYPER_MODES)
        self.kernel_name = kernel
        self.kernel = make_kernel(kernel, input_dim, output_dim, lengthscale, outputscale, angles)
        self.kernel.requires_grad_(False)
        noise = torch.as_tensor(noise, dtype=torch.float64).expand(output_dim).clone()
        if not (torch.isfinite(noise).all() and (noise > 0).all()):
            raise ValueError(f"`noise` (the noise variance lam) must be positive, got {noise}")
        self.noise = noise
        self.noise_floor = require_float("noise_floor", noise_floor, low=0.0, low_open=True)
        self.mean = mean
        self.jitter = JitterLog()
        self.Z = torch.zeros(0, input_dim, dtype=torch.float64)
        self.Y = torch.zeros(0, output_dim, dtype=torch.float64)
        self.L: torch.Tensor | None = None  # [p, n, n], chol(K + lam I)
        self.alpha: torch.Tensor | None = None  # [p, n, 1], (K + lam I)^{-1} (y - m)
        self._c: torch.Tensor | None = None  # [p, n, 1], L^{-1} (y - m)
        self._spare: torch.Tensor | None = None  # flat memory of the factor before last
        self._L_base: torch.Tensor | None = None  # flat memory under self.L

    def __getstate__(self) -> dict:
        """What a checkpoint keeps: the factor as a compact copy, without the spare
        buffer of the factor before last or the slack under the current one (at n = 2,000
        they tripled the checkpoint written every episode)."""
        state = dict(self.__dict__)
        state["_spare"] = state["_L_base"] = None
        if self.L is not None:
            state["L"] = self.L.clone()
            state["_data"] = self._data._replace(L=state["L"])  # one copy, pickled once
        return state

    @classmethod
    def for_rkhs_task(cls, task, noise: float | None = None, **kw) -> ExactGPModel:
        """The model with the RKHS world's true kernel and known mean (the theory's model)."""
        lam = task.noise_std**2 if noise is None else noise
        return cls(
            task.input_dim,
            task.state_dim,
            kernel="rbf",
            lengthscale=task.lengthscale,
            outputscale=task.outputscale,
            noise=lam,
            mean=task.mean_function,
            **kw,
        )

    # -- data --------------------------------------------------------------------------

    @property
    def n(self) -> int:
        """Number of transitions the model holds."""
        return self.Z.shape[0]

    def prior_mean(self, z: torch.Tensor) -> torch.Tensor:
        """Known prior mean m(z) of the state difference, [..., p] (zero by default)."""
        if self.mean is None:
            return torch.zeros(*z.shape[:-1], self.output_dim, dtype=z.dtype)
        return self.mean(z)

    def set_data(self, Z: torch.Tensor, Y: torch.Tensor) -> None:
        """Replace the data and factor K + lam I from scratch (refits hyper if fitted)."""
        self.Z, self.Y = check_data(Z, Y, self.input_dim, self.output_dim)
        if self.hyper == "fitted" and self.n > 0:
            self._fit_hyperparameters()
        self._refactor()

    def add_data(self, Z: torch.Tensor, Y: torch.Tensor) -> None:
        """Append transitions Z [m, d] -> Y [m, p] (state differences).

        With fixed hyperparameters the factor is extended in O(n^2 m); with fitted ones
        the hyperparameters are refitted and the factor rebuilt.
        """
        Z, Y = check_data(Z, Y, self.input_dim, self.output_dim)
        if self.hyper == "fitted" or self.L is None:
            self.set_data(torch.cat([self.Z, Z]), torch.cat([self.Y, Y]))
            return
        n_total = self.n + Z.shape[0]
        with torch.no_grad():
            K_cross = evaluate(self.kernel, self.Z, Z)
            K_new = self._noisy_kernel(Z)
            out, base = self._buffer(n_total)
            self.L, B, C = append_rows(self.L, K_cross, K_new, self.jitter, n_total, out=out)
            self._spare, self._L_base = self._L_base, base
            # forward substitution extends too: c_new = [c; C^{-1} (r_new - B^T c)]
            r_new = (Y - self.prior_mean(Z)).T.unsqueeze(-1)
            c_new = torch.linalg.solve_triangular(
                C, r_new - B.transpose(-1, -2) @ self._c, upper=False
            )
            self._c = torch.cat([self._c, c_new], -2)
        self.Z, self.Y = torch.cat([self.Z, Z]), torch.cat([self.Y, Y])
        self._finish_solve()

    def _buffer(self, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        """A contiguous [p, n, n] tensor for the next factor, and the flat memory under it.

        Writing into fresh pages costs more than the copy itself, so the memory of the
        factor before last is reused, but only when nothing else (a caller, an autograd
        graph) still refers to it; otherwise fresh memory is taken.
        """
        need = self.output_dim * n * n
        spare, self._spare = self._spare, None
        if spare is None or spare.numel() < need or not _sole_owner(spare):
            spare = torch.empty(int(1.25 * need), dtype=torch.float64)
        return spare[:need].view(self.output_dim, n, n), spare

    def _noisy_kernel(self, Z: torch.Tensor, chunk: int = 1024) -> torch.Tensor:
        """K + lam I [p, n, n], built in row blocks so large n keeps few n x n temporaries."""
        n = Z.shape[0]
        K = torch.empty(self.output_dim, n, n, dtype=torch.float64)
        for start in range(0, n, chunk):
            K[:, start : start + chunk] = evaluate(self.kernel, Z[start : start + chunk], Z)
        K.diagonal(dim1=-2, dim2=-1).add_(self.noise[:, None])
        return K

    def _refactor(self) -> None:
        self._spare = None
        if self.n == 0:
            self.L = self.alpha = self._c = None
            return
        with torch.no_grad():
            self.L = robust_cholesky(self._noisy_kernel(self.Z), self.jitter, self.n)
        self._L_base = self.L.reshape(-1)
        self._solve_alpha()

    def _solve_alpha(self) -> None:
        resid = (self.Y - self.prior_mean(self.Z)).T.unsqueeze(-1)  # [p, n, 1]
        self._c = torch.linalg.solve_triangular(self.L, resid, upper=False)
        self._finish_solve()

    def _finish_solve(self) -> None:
        """alpha = L^{-T} c (with c = L^{-1} (y - m)) and the cross-kernel cache for the data."""
        self.alpha = torch.linalg.solve_triangular(self.L.transpose(-1, -2), self._c, upper=True)
        self._data = Conditioning.of(self.kernel, self.Z, self.L)

    # -- posterior ---------------------------------------------------------------------

    def predict(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Latent posterior mean mu_{t-1}(z) and std sigma_{t-1}(z), each [..., p].

        Exact (cached Cholesky, triangular solves) and differentiable in ``z``. The std
        is epistemic only; the noise variance is ``self.noise``.
        """
        return self.predict_with(z)

    def posterior_mean(self, z: torch.Tensor) -> torch.Tensor:
        """The posterior mean mu_{t-1}(z) alone, [..., p]: ``predict``'s mean without the
        variance's triangular solves (one kernel row per query, O(n d) instead of
        O(n^2)). Differentiable in ``z``."""
        zf, batch = check_query(z, self.input_dim), z.shape[:-1]
        mean = self.prior_mean(zf)
        if self.L is not None:
            mean = mean + rows_times(self._data.cross.rows(zf), self.alpha)
        return mean.reshape(*batch, self.output_dim)

    def predict_with(
        self,
        z: torch.Tensor,
        variance_of: Conditioning | None = None,
        mean_of: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``predict``, with the variance (and optionally the mean) from other inputs.

        Args:
            z: query points [..., d].
            variance_of: None (the exact posterior), or the conditioning on some inputs
                X_S: the variance is k(z, z) - k(z, X_S) (K_SS + lam I)^{-1} k(X_S, z)
                ([`SubsetPosterior`][gp_rhc.models.planning.SubsetPosterior]).
            mean_of: None (the mean is mu_{t-1} over all the data), or weights w [p, |S|, 1]
                on the inputs of ``variance_of``: the mean is m(z) + k(z, X_S) w (one kernel
                row of |S| points for both, instead of n + |S|).

        Returns:
            (mean, std), each [..., p], differentiable in ``z``.
        """
        zf, batch = check_query(z, self.input_dim), z.shape[:-1]
        prior_var = prior_variance(self.kernel, zf).expand(self.output_dim, zf.shape[0])
        mean = self.prior_mean(zf)
        if self.L is None:
            var = prior_var
        else:
            cond = self._data if variance_of is None else variance_of
            k_var = cond.cross.rows(zf)  # [q, M, |X|], q = 1 for a shared kernel
            if mean_of is not None:
                k_star, weights = k_var, mean_of
            else:
                k_star = k_var if variance_of is None else self._data.cross.rows(zf)
                weights = self.alpha
            mean = mean + rows_times(k_star, weights)
            var = prior_var - rows_quadform(k_var, cond)
        std = var.clamp_min(1e-300).sqrt().T
        return mean.reshape(*batch, self.output_dim), std.reshape(*batch, self.output_dim)

    def posterior_change(
        self, z: torch.Tensor | tuple[torch.Tensor, ...], since: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """What the data after the first ``since`` points changed in the posterior at z.

        With the factor [[L, 0], [B^T, C]] of K + lam I over the first n = ``since`` points
        and the m after them, and v(z) = L^{-1} k(X, z), the new block of the whitened
        cross-kernel is v_m(z) = C^{-1} (k(X_m, z) - D^T k(X, z)) with D = L^{-T} B, so

            mu_new(z) = mu_old(z) + v_m(z)^T c_m,   sigma^2_new(z) = sigma^2_old(z) - |v_m(z)|^2,

        (c_m the new block of L^{-1} (y - m)): the exact block update of the GP posterior,
        in O(G n m) for G points instead of the O(G (n + m)^2) of ``predict`` (and with
        O((sum of the axes) n) kernel evaluations on a product grid of the RBF kernel,
        [`cross_times`][gp_rhc.models.kernels.cross_times]). Valid while the first
        ``since`` points and the hyperparameters are those the old posterior was computed
        with (the caller checks: [`TrackedPosterior`][gp_rhc.models.grid.TrackedPosterior]).

        Args:
            z: points [G, d], or the d axes of a product grid (meshgrid "ij" order).
            since: n, the data the old posterior had (0 <= since <= self.n).

        Returns:
            (mean change [G, p], variance change [G, p], <= 0).
        """
        if not 0 <= since <= self.n:
            raise ValueError(f"`since` must be in [0, {self.n}], got {since}")
        G = math.prod(len(a) for a in z) if isinstance(z, tuple) else z.shape[0]
        p, n, m = self.output_dim, since, self.n - since
        if m == 0:
            zero = torch.zeros(G, p, dtype=torch.float64)
            return zero, zero.clone()
        with torch.no_grad():
            L_old, Bt = self.L[:, :n, :n], self.L[:, n:, :n]  # [p, n, n], [p, m, n]
            C, c_m = self.L[:, n:, n:], self._c[:, n:]  # [p, m, m], [p, m, 1]
            D = torch.linalg.solve_triangular(L_old.mT, Bt.mT, upper=True)  # [p, n, m]
            eye = torch.eye(m, dtype=torch.float64).expand(p, m, m)
            # (k(X_m, z) - D^T k(X, z))^T = k(z, X_all) [-D; I]
            rhs = cross_times(self.kernel, self.Z, z, torch.cat([-D, eye], -2))  # [p, G, m]
            vT = torch.linalg.solve_triangular(C.mT, rhs, upper=True, left=False)
        return (vT @ c_m).squeeze(-1).T, -vT.pow(2).sum(-1).T

    @property
    def information_gain(self) -> torch.Tensor:
        """Realized I_t per output, 1/2 log det(I + K/lam) = sum log L_ii - n/2 log lam, [p].

        Read off the cached Cholesky factor (jitter, if any was needed, is included and
        recorded in ``self.jitter``).
        """
        if self.L is None:
            return torch.zeros(self.output_dim, dtype=torch.float64)
        logdiag = self.L.diagonal(dim1=-2, dim2=-1).log().sum(-1)
        return logdiag - 0.5 * self.n * self.noise.log()

    def hyperparameters(self) -> dict[str, torch.Tensor]:
        """The kernel's parameters (its state dict, ``kernel.``-prefixed) and the noise
        variance [p], as copies: what ``load_hyperparameters`` restores."""
        out = {f"kernel.{k}": v.detach().clone() for k, v in self.kernel.state_dict().items()}
        return {**out, "noise": self.noise.detach().clone()}

    def load_hyperparameters(self, hyper: dict[str, torch.Tensor]) -> None:
        """Set the hyperparameters that ``hyperparameters()`` returned (before
        ``set_data``: the factor is not refreshed here)."""
        kernel = {k.removeprefix("kernel."): v for k, v in hyper.items() if k.startswith("kernel.")}
        self.kernel.load_state_dict(kernel)
        self.noise = hyper["noise"].clone()

    def diagnostics(self) -> dict:
        """Data size, hyperparameters and jitter record, JSON-ready."""
        return {
            "n": self.n,
            "hyper": self.hyper,
            "kernel": self.kernel_name,
            "noise": self.noise.tolist(),
            "outputscale": self.kernel.outputscale.tolist(),
            "lengthscale": _lengthscale(self.kernel),
            "jitter_events": len(self.jitter.events),
            "max_jitter": self.jitter.max_jitter,
        }

    # -- gpytorch ----------------------------------------------------------------------

    def to_gpytorch(self) -> tuple[_GPyTorchExact, gpytorch.likelihoods.GaussianLikelihood]:
        """The same GP (kernel, noise, residual targets) as a gpytorch ExactGP, in eval mode."""
        model, likelihood = self._gpytorch_pair()
        model.eval()
        likelihood.eval()
        return model, likelihood

    def _gpytorch_pair(self):
        p = self.output_dim
        floor = min(self.noise_floor, float(self.noise.min()) / 2)
        likelihood = gpytorch.likelihoods.GaussianLikelihood(
            batch_shape=torch.Size([p]), noise_constraint=gpytorch.constraints.GreaterThan(floor)
        ).to(torch.float64)
        likelihood.noise = self.noise.reshape(p, 1)
        R = (self.Y - self.prior_mean(self.Z)).T.contiguous()
        return _GPyTorchExact(self.Z, R, self.kernel, likelihood), likelihood

    def _fit_hyperparameters(self, model=None, likelihood=None) -> None:
        """Maximise the marginal likelihood (botorch's ``fit_gpytorch_mll``, one start) of
        ``model`` (default: the exact GP over this data); updates kernel and noise."""
        from botorch.fit import fit_gpytorch_mll

        if model is None:
            model, likelihood = self._gpytorch_pair()
        mll = gpytorch.mlls.ExactMarginalLogLikelihood(likelihood, model)
        self.kernel.requires_grad_(True)
        try:
            with exact_settings(self.n), torch.enable_grad():
                fit_gpytorch_mll(mll)
        finally:
            self.kernel.requires_grad_(False)
        self.noise = likelihood.noise.detach().reshape(self.output_dim).clone()


def _sole_owner(flat: torch.Tensor) -> bool:
    """True when ``flat``'s memory is referenced by this tensor alone (no view, no graph)."""
    use_count = getattr(torch._C, "_storage_Use_Count", None)
    if use_count is None:  # private API gone: never reuse
        return False
    storage = flat.untyped_storage()
    return use_count(storage._cdata) <= 2  # ``flat`` and the ``storage`` handle


def exact_settings(n: int):
    """gpytorch settings for exact algebra: Cholesky above n, no CG, no LOVE."""
    import contextlib

    stack = contextlib.ExitStack()
    stack.enter_context(gpytorch.settings.fast_computations(False, False, False))
    stack.enter_context(gpytorch.settings.max_cholesky_size(max(n, 1) + 1))
    stack.enter_context(gpytorch.settings.fast_pred_var(False))
    return stack


def _lengthscale(kernel) -> list | None:
    base = kernel.base_kernel
    ls = getattr(getattr(base, "base", base), "lengthscale", None)  # through AngleEmbedding
    return None if ls is None else ls.detach().squeeze(-2).tolist()
