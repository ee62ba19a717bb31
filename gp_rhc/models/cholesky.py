"""Cholesky factors with recorded jitter, and the O(n^2 m) block update for m new points."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

#: Jitter tried in turn, relative to the mean diagonal of the matrix (0 first).
JITTER_LADDER = (0.0, 1e-12, 1e-10, 1e-8, 1e-6)


class NotPSDError(RuntimeError):
    """A kernel matrix stayed numerically not positive definite after all jitter."""


@dataclass
class JitterLog:
    """Every jitter that had to be added: (data size, output, absolute jitter)."""

    events: list[tuple[int, int, float]] = field(default_factory=list)

    @property
    def max_jitter(self) -> float:
        """The largest jitter added to any factor so far (0 if none)."""
        return max((e[2] for e in self.events), default=0.0)


def robust_cholesky(A: torch.Tensor, log: JitterLog, n_data: int) -> torch.Tensor:
    """Lower Cholesky factor of each matrix in the batch [..., k, k], escalating jitter.

    Jitter is added per batch member only where needed, and each use is recorded in
    ``log``; a failure after the whole ladder raises `NotPSDError` naming the data
    size and the jitter tried.
    """
    scale = A.diagonal(dim1=-2, dim2=-1).mean(-1).clamp_min(1e-300)  # [...]
    eye = torch.eye(A.shape[-1], dtype=A.dtype)
    L, info = torch.linalg.cholesky_ex(A)
    for rel in JITTER_LADDER[1:]:
        bad = info != 0
        if not bad.any():
            break
        jitter = rel * scale
        retry, info_r = torch.linalg.cholesky_ex(A + jitter[..., None, None] * eye)
        L = torch.where(bad[..., None, None], retry, L)
        for j in bad.reshape(-1).nonzero().flatten().tolist():
            log.events.append((n_data, j, float(jitter.reshape(-1)[j])))
        info = torch.where(bad, info_r, info)
    if (info != 0).any():
        tried = ", ".join(f"{r:g}" for r in JITTER_LADDER)
        raise NotPSDError(
            f"kernel matrix not positive definite with {n_data} data points after jitter "
            f"(relative to the mean diagonal) {tried}; check for duplicated inputs with zero "
            "noise, or raise the noise variance"
        )
    return L


def append_rows(
    L: torch.Tensor,
    K_cross: torch.Tensor,
    K_new: torch.Tensor,
    log: JitterLog,
    n_data: int,
    out: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Factor of [[A, K_cross], [K_cross^T, K_new]] from the factor L of A, in O(n^2 m).

    ``L`` is [..., n, n], ``K_cross`` [..., n, m], ``K_new`` [..., m, m] (noise included).
    The new factor is [[L, 0], [B^T, C]] with B = L^{-1} K_cross and C = chol(K_new -
    B^T B); it is written into ``out`` ([..., n+m, n+m], e.g. a reused buffer) or a new
    tensor. Returns (new factor, B, C).
    """
    B = torch.linalg.solve_triangular(L, K_cross, upper=False)  # [..., n, m]
    C = robust_cholesky(K_new - B.transpose(-1, -2) @ B, log, n_data)
    n, m = L.shape[-1], C.shape[-1]
    if out is None:
        out = L.new_empty(*L.shape[:-2], n + m, n + m)
    out[..., :n, :n] = L
    out[..., :n, n:] = 0.0
    out[..., n:, :n] = B.transpose(-1, -2)
    out[..., n:, n:] = C
    return out, B, C


class QuadForm(torch.autograd.Function):
    """q_i = k_i^T (K + lam I)^{-1} k_i for the rows k_i of k [..., M, n], from L = chol(K + lam I).

    Forward: v = k L^{-T} (one triangular solve), q = rowsum(v^2). Backward: dq/dk =
    2 v L^{-1} (one more), without autograd's intermediate copies. First order only.
    """

    @staticmethod
    def forward(ctx, k: torch.Tensor, L: torch.Tensor) -> torch.Tensor:
        v = torch.linalg.solve_triangular(L.transpose(-1, -2), k, upper=True, left=False)
        ctx.save_for_backward(v, L)
        return v.pow(2).sum(-1)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad):
        v, L = ctx.saved_tensors
        rhs = v * (2.0 * grad.unsqueeze(-1))
        return torch.linalg.solve_triangular(L, rhs, upper=False, left=False), None
