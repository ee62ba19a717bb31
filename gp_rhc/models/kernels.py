"""gpytorch kernels with one independent copy per output (batch shape [p])."""

from __future__ import annotations

import gpytorch
import torch

from gp_rhc.validation import require_choice

KERNELS = ("rbf", "matern12", "matern32", "matern52", "linear", "rbf_angles")


class AngleEmbedding(gpytorch.kernels.Kernel):
    """k(x, y) = base(e(x), e(y)), e replacing each angle input th by (cos th, sin th).

    With an RBF base whose two lengthscales of an angle are equal (l), the angle's term
    of the squared distance is (cos a - cos b)^2 + (sin a - sin b)^2 = 4 sin^2((a - b) / 2),
    the chord of the unit circle: the kernel is 2 pi-periodic in the angle and, for
    nearby angles, the RBF of lengthscale l (``model.kernel = "rbf_angles"``; the
    angles are the task's, ``Task.angles``).

    Args:
        base: the kernel on the embedded inputs (d + len(angles) of them).
        angles: indices of the angle inputs.
    """

    def __init__(self, base: gpytorch.kernels.Kernel, angles) -> None:
        super().__init__(batch_shape=base.batch_shape)
        self.base = base
        self.angles = tuple(int(k) for k in angles)

    def embed(self, x: torch.Tensor) -> torch.Tensor:
        """e(x) [..., d + len(angles)]: each angle th becomes (cos th, sin th) at its
        position, the other inputs are kept (one cos, one sin and one gather for all
        columns: a planning rollout embeds its queries at every step)."""
        d = x.shape[-1]
        # (d, the angles' index, the gather's order), built for d inputs; one entry, so
        # that an embedding pickled before a part of it existed (a checkpoint of older
        # code, whose cache held only the order) builds it all again
        gather = self.__dict__.get("_gather")
        if gather is None or gather[0] != d:
            A, order = len(self.angles), []
            for k in range(d):
                j = self.angles.index(k) if k in self.angles else None
                order += [k] if j is None else [d + j, d + A + j]
            index = torch.tensor(self.angles, dtype=torch.long)
            gather = self.__dict__["_gather"] = (d, index, torch.tensor(order))
        _, index, order = gather
        angles = x[..., index]
        return torch.cat([x, torch.cos(angles), torch.sin(angles)], -1)[..., order]

    def forward(self, x1, x2, diag: bool = False, **params):
        return self.base.forward(self.embed(x1), self.embed(x2), diag=diag, **params)


def embedded_lengthscale(ls: torch.Tensor, angles) -> torch.Tensor:
    """Lengthscales [p, d] of the inputs -> [p, d + len(angles)] of their embedding (an
    angle's lengthscale for both its cos and its sin)."""
    cols = []
    for k in range(ls.shape[-1]):
        cols += [ls[..., k]] * (2 if k in angles else 1)
    return torch.stack(cols, -1)


def make_kernel(
    name: str,
    input_dim: int,
    output_dim: int,
    lengthscale: float | torch.Tensor = 1.0,
    outputscale: float | torch.Tensor = 1.0,
    angles=(),
) -> gpytorch.kernels.ScaleKernel:
    """A ScaleKernel(base) with ARD lengthscales [p, 1, d] and outputscales [p], in float64.

    ``lengthscale`` is a number, a [d] vector shared by all outputs, or a [p, d] matrix;
    ``outputscale`` is a number or a [p] vector. The linear kernel has no lengthscale.
    ``"rbf_angles"`` is the RBF periodic in the inputs ``angles``
    ([`AngleEmbedding`][gp_rhc.models.kernels.AngleEmbedding]); its lengthscale may also
    be the embedding's own, [p, d + len(angles)] (an angle's cos and sin apart, as a
    marginal-likelihood fit leaves them).
    """
    require_choice("kernel", name, KERNELS)
    angles = tuple(int(k) for k in angles)
    if name == "rbf_angles" and not angles:
        raise ValueError(
            'model.kernel = "rbf_angles" needs a task with angles (Task.angles); this one has '
            'none: use kernel = "rbf"'
        )
    batch = torch.Size([output_dim])
    if name == "rbf_angles":
        base = gpytorch.kernels.RBFKernel(ard_num_dims=input_dim + len(angles), batch_shape=batch)
    elif name == "rbf":
        base = gpytorch.kernels.RBFKernel(ard_num_dims=input_dim, batch_shape=batch)
    elif name == "linear":
        base = gpytorch.kernels.LinearKernel(batch_shape=batch)
        # gpytorch's own variance starts at softplus(0) = 0.693; fix it at 1 so that
        # k(x, y) = outputscale * x . y and ||theta . x||_k = ||theta|| / sqrt(outputscale)
        base.variance = torch.ones_like(base.variance)
    else:
        nu = {"matern12": 0.5, "matern32": 1.5, "matern52": 2.5}[name]
        base = gpytorch.kernels.MaternKernel(nu=nu, ard_num_dims=input_dim, batch_shape=batch)
    kernel = gpytorch.kernels.ScaleKernel(base, batch_shape=batch).to(torch.float64)
    if name != "linear":
        ls = torch.as_tensor(lengthscale, dtype=torch.float64)
        if ls.dim() < 2 and ls.numel() in (1, input_dim):
            ls = ls.expand(output_dim, input_dim)
        embedded = name == "rbf_angles" and ls.shape == (output_dim, input_dim + len(angles))
        if not (embedded or ls.shape == (output_dim, input_dim)) or not (ls > 0).all():
            extra = f" or [{output_dim}, {input_dim + len(angles)}]" if angles else ""
            raise ValueError(
                f"`lengthscale` must be positive, a number, [{input_dim}] or "
                f"[{output_dim}, {input_dim}]{extra}; got shape {tuple(ls.shape)}"
            )
        if name == "rbf_angles" and not embedded:
            ls = embedded_lengthscale(ls, angles)
        base.lengthscale = ls.reshape(output_dim, 1, ls.shape[-1])
    if name == "rbf_angles":
        kernel.base_kernel = AngleEmbedding(base, angles).to(torch.float64)
    os_ = torch.as_tensor(outputscale, dtype=torch.float64).expand(output_dim)
    if not (os_ > 0).all():
        raise ValueError(f"`outputscale` must be positive, got {outputscale!r}")
    kernel.outputscale = os_.clone()
    return kernel


def evaluate(kernel, x1: torch.Tensor, x2: torch.Tensor, diag: bool = False) -> torch.Tensor:
    """Dense kernel values k(x1, x2) [p, n, m] (or the diagonal [p, n]), differentiable."""
    out = kernel.forward(x1, x2, diag=diag)
    return out if isinstance(out, torch.Tensor) else out.to_dense()


def prior_variance(kernel: gpytorch.kernels.ScaleKernel, z: torch.Tensor) -> torch.Tensor:
    """The prior variance k(z, z) [p, M] at inputs z [M, d], differentiable.

    A stationary kernel (RBF, Matern, the RBF periodic in angles) has k(z, z) = its
    outputscale at every z, so no kernel is evaluated: inside a planning rollout this is
    one of the few per-step calls that is pure overhead (gpytorch embeds, scales and
    differences z against itself to find 1). The values are those of gpytorch's own
    diagonal bit for bit (``tests/models/test_exact.py``). Other kernels (linear) evaluate it.
    """
    base = kernel.base_kernel
    base = base.base if isinstance(base, AngleEmbedding) else base
    if isinstance(base, gpytorch.kernels.RBFKernel | gpytorch.kernels.MaternKernel):
        return kernel.outputscale[:, None].expand(kernel.outputscale.numel(), z.shape[0])
    return evaluate(kernel, z, z, diag=True)


def kernel_bound(
    kernel: gpytorch.kernels.ScaleKernel, z: torch.Tensor | None = None
) -> torch.Tensor:
    """kappa_j = sup_z k_j(z, z) per output: the outputscale for stationary kernels.

    For the linear kernel the supremum depends on the domain; pass sample points ``z``.
    """
    if isinstance(kernel.base_kernel, gpytorch.kernels.LinearKernel):
        if z is None:
            raise ValueError("the linear kernel's bound needs the domain: pass `z`")
        return evaluate(kernel, z, z, diag=True).amax(-1).detach()
    return kernel.outputscale.detach().clone()


class CrossKernel:
    """k(z, X) [p, M, n] against fixed inputs X, for repeated posterior queries.

    For the RBF kernel the scaled inputs X / l and their squared norms are cached and the
    values computed in one fused expression (the same numbers as gpytorch's RBFKernel,
    without its per-call overhead); other kernels go through gpytorch. The cache reads
    the kernel's hyperparameters once: build a new one after changing them. When every
    output has the same RBF lengthscales and outputscale (``shared``; fixed
    hyperparameters given as numbers, say), ``rows`` computes the block once, [1, M, n],
    instead of p identical copies.
    """

    def __init__(self, kernel: gpytorch.kernels.ScaleKernel, X: torch.Tensor) -> None:
        self.kernel, self.X = kernel, X
        base = kernel.base_kernel
        self.embed = base.embed if isinstance(base, AngleEmbedding) else None
        rbf = base.base if self.embed else base
        self.fused = isinstance(rbf, gpytorch.kernels.RBFKernel)
        self.outputs = kernel.outputscale.numel()
        self.shared = False
        if self.fused:
            X = self.embed(X) if self.embed else X
            lengthscale = rbf.lengthscale.detach()  # [p, 1, d]
            log_s = kernel.outputscale.detach().log()[:, None, None]  # [p, 1, 1]
            same = (lengthscale == lengthscale[:1]).all() and (log_s == log_s[:1]).all()
            self.shared = bool(same)
            if self.shared:  # one kernel for every output: its rows are computed once
                lengthscale, log_s = lengthscale[:1], log_s[:1]
            self.lengthscale = lengthscale
            self.X_scaled_T = (X / lengthscale).mT.contiguous()  # [q, d, n]
            # log k = log s - |z|^2 / 2 - |x|^2 / 2 + z.x, all scaled by the lengthscale
            self.offset = log_s - 0.5 * self.X_scaled_T.pow(2).sum(-2, keepdim=True)  # [q, 1, n]

    def rows(self, z: torch.Tensor) -> torch.Tensor:
        """k(z, X) [q, M, n]: q = 1 when every output has the same kernel (``shared``: the
        one row block stands for all p), else q = p."""
        if not self.fused:
            return evaluate(self.kernel, z, self.X)
        zs = (self.embed(z) if self.embed else z) / self.lengthscale  # [q, M, d]
        log_k = torch.baddbmm(
            self.offset - 0.5 * zs.pow(2).sum(-1, keepdim=True), zs, self.X_scaled_T
        )
        return torch.exp(log_k)

    def __call__(self, z: torch.Tensor) -> torch.Tensor:
        """k(z, X) [p, M, n] (with ``shared``, a view of the one block repeated p times)."""
        k = self.rows(z)
        return k.expand(self.outputs, *k.shape[1:])


def cross_times(
    kernel: gpytorch.kernels.ScaleKernel,
    X: torch.Tensor,
    z: torch.Tensor | tuple[torch.Tensor, ...],
    M: torch.Tensor,
    chunk: int = 4096,
) -> torch.Tensor:
    """k(z, X) @ M [p, G, m] for inputs X [N, d] and a matrix M [p, N, m], without the
    [G, N] kernel matrix in memory at once.

    ``z`` is points [G, d], or a product grid given by its d axes (1-D tensors; the
    points in ``torch.meshgrid(*axes, indexing="ij")`` order). On a grid the RBF kernel
    factorises over dimensions, k(z, x) = s prod_d exp(-(z_d - x_d)^2 / (2 l_d^2)), so
    the product is a chain of matrix products over the axes with sum_d |axis_d| N kernel
    exponentials instead of G N; the linear kernel k(z, x) = s v z . x gives s v z (X^T M)
    in O((G + N) d m); other kernels evaluate the points in chunks.
    """
    if isinstance(z, tuple):
        if isinstance(kernel.base_kernel, gpytorch.kernels.RBFKernel):
            return _rbf_grid_times(kernel, X, z, M)
        z = torch.stack(torch.meshgrid(*z, indexing="ij"), -1).reshape(-1, len(z))
    if isinstance(kernel.base_kernel, gpytorch.kernels.LinearKernel):
        # k(z, x) = s v z . x: k(z, X) M = s v z (X^T M), O((G + N) d m)
        scale = kernel.outputscale.detach()[:, None, None] * kernel.base_kernel.variance.detach()
        return scale * (z @ (X.T @ M))
    cross = CrossKernel(kernel, X)
    return torch.cat([cross(z[k : k + chunk]) @ M for k in range(0, z.shape[0], chunk)], -2)


def _rbf_grid_times(kernel, X: torch.Tensor, axes: tuple, M: torch.Tensor) -> torch.Tensor:
    """``cross_times`` on a product grid for the RBF kernel (see there)."""
    ls = kernel.base_kernel.lengthscale.detach()[:, 0]  # [p, d]
    factors = [  # [p, |axis_d|, N]
        torch.exp(-0.5 * ((axis[None, :, None] - X[None, None, :, d]) / ls[:, d, None, None]) ** 2)
        for d, axis in enumerate(axes)
    ]
    p, N = ls.shape[0], X.shape[0]
    E = torch.ones(p, 1, N, dtype=torch.float64)
    for f in factors[:-1]:  # [p, G', N], the grid's leading axes
        E = (E[:, :, None, :] * f[:, None, :, :]).reshape(p, -1, N)
    last = factors[-1][..., None] * M[:, None]  # [p, A, N, m]
    A, m = last.shape[1], M.shape[-1]
    out = E @ last.permute(0, 2, 1, 3).reshape(p, N, A * m)  # [p, G', A m]
    return kernel.outputscale.detach()[:, None, None] * out.reshape(p, -1, m)
