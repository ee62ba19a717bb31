"""The contract every dynamics model meets, and the registry that builds one from a config.

A model learns the state difference f(s, a, abar) - s on z = (s, a, abar), one output per
state dimension. The planner, the ledger and the audits need nothing else of it than
[`DynamicsModel`][gp_rhc.models.base.DynamicsModel] says.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import torch

from gp_rhc.config import kernel_angles


@runtime_checkable
class DynamicsModel(Protocol):
    """What the rest of gp-rhc needs of a model of f(s, a, abar) - s.

    Attributes:
        input_dim: d = p + q + qbar.
        output_dim: p.
        n: the number of transitions in the model.
    """

    input_dim: int
    output_dim: int

    @property
    def n(self) -> int:
        """The number of transitions in the model."""
        ...  # pragma: no cover - protocol

    def predict(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The mean mu [..., p] and the latent (noise-free) std sigma [..., p] at z [..., d],
        differentiable in z."""
        ...  # pragma: no cover - protocol

    def add_data(self, Z: torch.Tensor, Y: torch.Tensor) -> None:
        """Add transitions: inputs Z [n, d], targets Y [n, p] (s' - s)."""
        ...  # pragma: no cover - protocol

    @property
    def information_gain(self) -> torch.Tensor:
        """I_t per output [p] (1/2 log det(I + K / noise)); NaN where unknown."""
        ...  # pragma: no cover - protocol

    def diagnostics(self) -> dict:
        """A JSON-ready summary of the model (hyperparameters, size)."""
        ...  # pragma: no cover - protocol


def hyperparameters_of(model: DynamicsModel) -> dict[str, torch.Tensor] | None:
    """The model's hyperparameters (``model.hyperparameters()``: name -> tensor copies),
    or None for a model that has none to report (the network ensemble)."""
    return model.hyperparameters() if hasattr(model, "hyperparameters") else None


ModelBuilder = Callable[..., DynamicsModel]  # (task, model config, seed) -> model

MODELS: dict[str, ModelBuilder] = {}


def register_model(kind: str, builder: ModelBuilder) -> ModelBuilder:
    """Register ``builder(task, model_config, seed) -> DynamicsModel`` as ``[model] kind``.

    Args:
        kind: the config's ``model.kind`` value; a built-in kind cannot be replaced.
        builder: called with the task, the ``[model]`` section
            ([`ModelConfig`][gp_rhc.config.ModelConfig]) and the run's seed.

    Returns:
        ``builder``.
    """
    if kind in MODELS and MODELS[kind] is not builder:
        raise ValueError(f"model kind {kind!r} is taken")
    MODELS[kind] = builder
    return builder


def build_model(task, config, seed: int) -> DynamicsModel:
    """The model of kind ``config.kind`` for ``task`` (see `register_model`)."""
    if config.kind not in MODELS:
        raise ValueError(f"config key `model.kind`: {config.kind!r} is not one of {tuple(MODELS)}")
    return MODELS[config.kind](task, config, seed)


def _gp(cls, task, m, seed: int, **extra):
    if m.kernel == "rbf_angles":  # periodic in model.angles (default: the task's angles)
        extra["angles"] = kernel_angles(m, task)
    return cls(
        task.input_dim,
        task.state_dim,
        kernel=m.kernel,
        lengthscale=m.lengthscale,
        outputscale=m.outputscale,
        noise=m.noise,
        hyper=m.hyper,
        **extra,
    )


def exact_gp(task, m, seed: int):
    """The exact GP, with a task's known prior mean (the RKHS world's -mean_decay s); with
    the linear kernel, computed in weight space
    ([`LinearGPModel`][gp_rhc.models.linear.LinearGPModel]: the same posterior)."""
    from gp_rhc.models.exact import ExactGPModel
    from gp_rhc.models.linear import LinearGPModel

    cls = LinearGPModel if m.kernel == "linear" else ExactGPModel
    return _gp(cls, task, m, seed, mean=task.mean_function)


def sparse_gp(task, m, seed: int):
    """The sparse (SGPR) GP."""
    from gp_rhc.models.sparse import SparseGPModel

    return _gp(SparseGPModel, task, m, seed)


def ensemble(task, m, seed: int):
    """The probabilistic network ensemble (the paper's experiments' model)."""
    from gp_rhc.models.ensemble import EnsembleModel

    return EnsembleModel(
        task.input_dim,
        task.state_dim,
        members=m.members,
        hidden=m.hidden,
        epochs=m.epochs,
        seed=seed,
    )


for _kind, _builder in (("exact", exact_gp), ("sparse", sparse_gp), ("ensemble", ensemble)):
    register_model(_kind, _builder)
