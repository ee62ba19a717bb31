"""Checks at the library's boundary: every error names the argument and the fix."""

from __future__ import annotations

import math
import types
import typing
from collections.abc import Sequence

import torch

#: Actions may exceed their box by this much (float rounding of a squashed policy).
BOX_TOLERANCE = 1e-9


def require_int(name: str, value: object, minimum: int = 1) -> int:
    """Return ``value`` as an int, or raise naming ``name`` if it is not an int >= minimum."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"`{name}` must be an integer >= {minimum}, got {value!r}")
    return value


def require_bool(name: str, value: object) -> bool:
    """Return ``value``, or raise naming ``name`` if it is not true or false."""
    if not isinstance(value, bool):
        raise ValueError(f"`{name}` must be true or false, got {value!r}")
    return value


def require_choice(name: str, value: object, choices: tuple) -> object:
    """Return ``value``, or raise naming ``name`` and the ``choices`` if it is none of them."""
    if value not in choices:
        raise ValueError(f"`{name}` must be one of {choices}, got {value!r}")
    return value


def require_float(
    name: str,
    value: object,
    low: float = -math.inf,
    high: float = math.inf,
    low_open: bool = False,
) -> float:
    """Return ``value`` as a finite float in [low, high] (or (low, high] if ``low_open``)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"`{name}` must be a real number, got {value!r}")
    x = float(value)
    below = x <= low if low_open else x < low
    if not math.isfinite(x) or below or x > high:
        bracket = "(" if low_open else "["
        raise ValueError(
            f"`{name}` must be a finite number in {bracket}{low}, {high}], got {value!r}"
        )
    return x


def as_vector(name: str, value: object, dim: int) -> torch.Tensor:
    """Convert ``value`` to a finite float64 vector of length ``dim``."""
    t = torch.as_tensor(value, dtype=torch.float64).reshape(-1).clone()
    if t.numel() != dim:
        raise ValueError(f"`{name}` must have {dim} entries, got {t.numel()} ({value!r})")
    if not torch.isfinite(t).all():
        raise ValueError(f"`{name}` must be finite, got {value!r}")
    return t


def as_matrix(name: str, value: object, rows: int, cols: int) -> torch.Tensor:
    """Convert ``value`` to a finite float64 matrix of shape (rows, cols)."""
    t = torch.as_tensor(value, dtype=torch.float64).clone()
    if t.shape != (rows, cols):
        raise ValueError(f"`{name}` must have shape ({rows}, {cols}), got {tuple(t.shape)}")
    if not torch.isfinite(t).all():
        raise ValueError(f"`{name}` must be finite, got {value!r}")
    return t


def check_batch(where: str, name: str, x: object, dim: int) -> torch.Tensor:
    """Check that ``x`` is a finite floating tensor of shape [..., dim]."""
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{where}: `{name}` must be a torch.Tensor, got {type(x).__name__}")
    if not x.is_floating_point():
        raise TypeError(f"{where}: `{name}` must be a floating tensor, got dtype {x.dtype}")
    if x.dim() == 0 or x.shape[-1] != dim:
        raise ValueError(f"{where}: `{name}` must have shape [..., {dim}], got {tuple(x.shape)}")
    bad = ~torch.isfinite(x)
    if bad.any():
        raise ValueError(
            f"{where}: `{name}` has {int(bad.sum())} non-finite entries (NaN or inf); "
            "states and actions must be finite"
        )
    return x


def box_excess(x: torch.Tensor, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
    """How far each entry of ``x`` [..., d] lies outside [low, high] (low, high [d]):
    max(low - x, x - high) [..., d], negative inside the box, NaN where x is NaN. The one
    formula that [`check_in_box`][gp_rhc.validation.check_in_box] and
    ``Task.inputs_pass`` compare with BOX_TOLERANCE, so the two agree at the boundary."""
    return torch.maximum(low - x, x - high)


def check_in_box(
    where: str, name: str, x: torch.Tensor, low: torch.Tensor, high: torch.Tensor
) -> None:
    """Reject values outside [low, high] (beyond BOX_TOLERANCE).

    Tasks reject rather than clip: clipping would hide a planner that leaves the box
    and would zero its gradients. Policies in this library are squashed into the box.
    """
    if x.numel() == 0:
        return
    low = low.to(x)
    high = high.to(x)
    excess = box_excess(x, low, high).max()
    if excess > BOX_TOLERANCE:
        raise ValueError(
            f"{where}: `{name}` leaves its box [{_fmt(low)}, {_fmt(high)}] by {float(excess):.3g}; "
            "squash or clip the policy output into the box"
        )


def broadcast_batch(where: str, named: Sequence[tuple[str, torch.Tensor]]) -> torch.Size:
    """The common batch shape of tensors [..., d_i], or an error naming the shapes."""
    try:
        return torch.broadcast_shapes(*(x.shape[:-1] for _, x in named))
    except RuntimeError:
        shapes = ", ".join(f"{n}: {tuple(x.shape)}" for n, x in named)
        raise ValueError(f"{where}: batch shapes do not broadcast ({shapes})") from None


def _fmt(t: torch.Tensor) -> str:
    return "[" + ", ".join(f"{v:g}" for v in t.tolist()) + "]"


def check_type(name: str, value, annotation):
    """Return ``value`` if it fits the type ``annotation`` (int is accepted for float, and
    a bool is never a number), else raise a ``TypeError`` that starts with ``name`` (say
    "config key `lam`")."""
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(annotation)
        for option in options:
            try:
                return check_type(name, value, option)
            except TypeError:
                pass
        raise TypeError(f"{name} must be {annotation}, got {value!r}")
    if annotation is type(None):
        if value is None:
            return None
        raise TypeError(f"{name} must be None, got {value!r}")
    if annotation is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    expected = origin or annotation
    if expected is dict and isinstance(value, dict):
        return dict(value)
    if isinstance(value, bool) and expected is not bool:
        raise TypeError(f"{name} must be {annotation.__name__}, got {value!r}")
    if not isinstance(value, expected):
        type_name = getattr(annotation, "__name__", str(annotation))
        raise TypeError(f"{name} must be {type_name}, got {value!r}")
    return value
