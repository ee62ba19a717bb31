"""The posterior on a fixed set of inputs, kept up to date as the model's data grow.

A planner that reads mu_{t-1} and sigma_{t-1} on the same grid of G inputs every episode
(the exact planner's (s, a, abar) grid) pays O(G n^2) a solve through ``predict``. When
the model only appended data since the last read, with unchanged hyperparameters, the
exact block update of the posterior
([`ExactGPModel.posterior_change`][gp_rhc.models.exact.ExactGPModel.posterior_change])
costs O(G n m) for the m new points. Anything else (fitted hyperparameters that moved,
data replaced, a model without the update) recomputes the posterior from scratch, so the
values are always the model's posterior, up to rounding.
"""

from __future__ import annotations

import torch

from gp_rhc.models.base import hyperparameters_of


class TrackedPosterior:
    """mu and sigma of a model on a fixed product grid, updated incrementally.

    Args:
        axes: the grid's d axes (1-D tensors); its G points are in
            ``torch.meshgrid(*axes, indexing="ij")`` order.
    """

    def __init__(self, axes: tuple[torch.Tensor, ...]) -> None:
        self.axes = tuple(a.to(torch.float64) for a in axes)
        grid = torch.meshgrid(*self.axes, indexing="ij")
        self.z = torch.stack(grid, -1).reshape(-1, len(axes))  # [G, d]
        self.data: torch.Tensor | None = None  # the model's inputs the values cover
        self.hyper: dict | None = None
        self.mean: torch.Tensor | None = None  # [G, p]
        self.var: torch.Tensor | None = None  # [G, p]

    def __call__(self, model) -> tuple[torch.Tensor, torch.Tensor]:
        """The model's posterior mean and std at the inputs, each [G, p]."""
        if self.current(model):
            since = self.data.shape[0]
            if since < model.n:
                dmu, dvar = model.posterior_change(self.axes, since)
                self.mean, self.var = self.mean + dmu, self.var + dvar
        else:
            with torch.no_grad():
                self.mean, std = model.predict(self.z)
            self.var = std.pow(2)
        self.data = model.Z.clone() if _updatable(model) else None
        self.hyper = hyperparameters_of(model)
        return self.mean, self.var.clamp_min(1e-300).sqrt()

    def current(self, model) -> bool:
        """True when the stored values can be brought up to date by the block update: the
        model has it, keeps the data the values cover as its first rows, and has the same
        hyperparameters."""
        if self.data is None or not _updatable(model):
            return False
        n = self.data.shape[0]
        if model.n < n or not torch.equal(model.Z[:n], self.data):
            return False
        old, new = self.hyper or {}, hyperparameters_of(model) or {}
        return old.keys() == new.keys() and all(torch.equal(old[k], new[k]) for k in old)


def _updatable(model) -> bool:
    """Whether the model offers the block update (a model may set it to None where a full
    predict is cheaper, as the weight-space linear GP does)."""
    return getattr(model, "posterior_change", None) is not None
