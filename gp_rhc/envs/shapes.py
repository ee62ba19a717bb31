"""Smooth [0, 1]-valued pieces of rewards and utilities, with their Lipschitz constants."""

from __future__ import annotations

import math

import torch


def bump(x: torch.Tensor, center: torch.Tensor | float, width: float) -> torch.Tensor:
    """exp(-||x - center||^2 / (2 width^2)) over the last axis: 1 at the centre, in (0, 1]."""
    d2 = ((x - center) / width).pow(2).sum(-1)
    return torch.exp(-0.5 * d2)


def bump_lipschitz(width: float) -> float:
    """Exact Lipschitz constant of `bump`: max_r (r / w^2) exp(-r^2 / 2w^2) = e^{-1/2} / w."""
    return math.exp(-0.5) / width


def ramp(x: torch.Tensor, threshold: float, temperature: float) -> torch.Tensor:
    """sigmoid((x - threshold) / temperature): a Lipschitz version of 1[x > threshold]."""
    return torch.sigmoid((x - threshold) / temperature)


def ramp_lipschitz(temperature: float) -> float:
    """Exact Lipschitz constant of `ramp` in x: sigmoid' <= 1/4, so 1 / (4 temperature)."""
    return 1.0 / (4.0 * temperature)
