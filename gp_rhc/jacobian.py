"""Largest Jacobian spectral norm over sample points: the numerical Lipschitz estimates."""

from __future__ import annotations

from collections.abc import Callable

import torch


def max_jacobian_norm(fn: Callable[[torch.Tensor], torch.Tensor], z: torch.Tensor) -> float:
    """max_i ||d fn(z_i) / d z_i||_2 for a batched ``fn`` [n, d] -> [n, m] (or [n]).

    One backward pass per output: the points are independent, so the gradient of a sum
    over points is each point's own row of its Jacobian.
    """
    z = z.detach().clone().to(torch.float64).requires_grad_(True)
    out = fn(z).reshape(z.shape[0], -1)
    if not out.requires_grad:  # fn does not depend on z (e.g. a stationary prior's std)
        return 0.0
    rows = [
        torch.autograd.grad(out[:, j].sum(), z, retain_graph=True)[0] for j in range(out.shape[1])
    ]
    return float(torch.linalg.matrix_norm(torch.stack(rows, 1), ord=2).max())
