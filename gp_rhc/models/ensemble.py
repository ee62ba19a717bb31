"""A probabilistic neural-network ensemble: the model of the paper's experiments.

As in the paper (and Curi et al. 2020, Chua et al. 2018): M networks, each predicting a
Gaussian over the state difference y = s' - s from z = (s, a, abar), trained by maximum
likelihood (Gaussian NLL) from different random initialisations. The ensemble's mean is
the average of the members' means, its epistemic std ``sigma`` the spread of the
members' means, and the members' average predicted variance is the aleatoric part
(``noise``). There is no RKHS behind it: no beta schedule with a guarantee applies
(the RKHS and IGP-UCB schedules refuse it, its information gain is unknown), so the
calibration of its sigma is measured, not assumed (Assumption assume2 may fail).

The M members are one batched network (weights [M, in, out]), trained full-batch with
Adam, warm-started from the previous fit after each episode; inputs and targets are
standardised with the data's statistics. Everything is float64 and seeded.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from gp_rhc.models.exact import check_data, check_query
from gp_rhc.validation import require_int


class _Members(nn.Module):
    """M tanh MLPs at once: [M, N, d] -> means and log-variances [M, N, p]."""

    def __init__(self, M: int, d: int, p: int, hidden: int, layers: int, gen) -> None:
        super().__init__()
        sizes = [d] + [hidden] * layers + [2 * p]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for a, b in zip(sizes[:-1], sizes[1:], strict=True):
            w = torch.randn(M, a, b, generator=gen, dtype=torch.float64) / math.sqrt(a)
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(torch.zeros(M, 1, b, dtype=torch.float64)))
        self.p = p

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(b, x, w)
            if i < len(self.weights) - 1:
                x = torch.tanh(x)
        mean, log_var = x[..., : self.p], x[..., self.p :]
        return mean, log_var.clamp(-12.0, 4.0)


class EnsembleModel:
    """M probabilistic networks over z -> s' - s, behind the GP models' interface."""

    def __init__(
        self,
        input_dim: int,
        output_dim: int,
        members: int = 5,
        hidden: int = 32,
        layers: int = 2,
        epochs: int = 300,
        lr: float = 3e-3,
        seed: int = 0,
    ) -> None:
        self.input_dim = require_int("input_dim", input_dim)
        self.output_dim = require_int("output_dim", output_dim)
        self.members = require_int("members", members, minimum=2)
        self.epochs = require_int("epochs", epochs)
        self.lr = float(lr)
        gen = torch.Generator().manual_seed(require_int("seed", seed, minimum=0))
        self.net = _Members(self.members, input_dim, output_dim, hidden, layers, gen)
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=self.lr)
        self.Z = torch.zeros(0, input_dim, dtype=torch.float64)
        self.Y = torch.zeros(0, output_dim, dtype=torch.float64)
        self.noise = torch.full((output_dim,), float("nan"), dtype=torch.float64)
        self._scale = None  # (z mean, z std, y mean, y std)
        self.last_loss = math.nan

    @property
    def n(self) -> int:
        """Number of transitions the model holds."""
        return self.Z.shape[0]

    def add_data(self, Z: torch.Tensor, Y: torch.Tensor) -> None:
        """Append transitions and retrain (warm start, ``epochs`` full-batch Adam steps)."""
        Z, Y = check_data(Z, Y, self.input_dim, self.output_dim)
        self.set_data(torch.cat([self.Z, Z]), torch.cat([self.Y, Y]))

    def set_data(self, Z: torch.Tensor, Y: torch.Tensor) -> None:
        """Replace the data and train on it."""
        self.Z, self.Y = check_data(Z, Y, self.input_dim, self.output_dim)
        if self.n == 0:
            self._scale = None
            return
        zs = self.Z.std(0).clamp_min(1e-6) if self.n > 1 else torch.ones(self.input_dim)
        ys = self.Y.std(0).clamp_min(1e-6) if self.n > 1 else torch.ones(self.output_dim)
        self._scale = (self.Z.mean(0), zs, self.Y.mean(0), ys)
        x = ((self.Z - self._scale[0]) / zs).expand(self.members, -1, -1)
        y = ((self.Y - self._scale[2]) / ys).expand(self.members, -1, -1)
        for _ in range(self.epochs):
            self.optimizer.zero_grad()
            mean, log_var = self.net(x)
            loss = (0.5 * (log_var + (y - mean) ** 2 / log_var.exp())).mean()
            loss.backward()
            self.optimizer.step()
        self.last_loss = float(loss.detach())
        with torch.no_grad():
            self.noise = (self.net(x)[1].exp().mean((0, 1))) * ys**2  # aleatoric variance

    def predict(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Ensemble mean and epistemic std (spread of the members' means), [..., p];
        differentiable in ``z``. Before any data: zero mean, unit std."""
        zf, batch = check_query(z, self.input_dim), z.shape[:-1]
        if self._scale is None:
            zero = zf[:, :1] * 0.0  # keeps the graph to z
            mean = zero.expand(-1, self.output_dim)
            return mean.reshape(*batch, -1), (mean + 1.0).reshape(*batch, -1)
        zm, zs, ym, ys = self._scale
        means, _ = self.net(((zf - zm) / zs).expand(self.members, -1, -1))
        mean = means.mean(0) * ys + ym
        std = means.std(0).clamp_min(1e-12) * ys
        return mean.reshape(*batch, self.output_dim), std.reshape(*batch, self.output_dim)

    @property
    def information_gain(self) -> torch.Tensor:
        """Unknown for an ensemble (NaN): there is no kernel, so no log det."""
        return torch.full((self.output_dim,), float("nan"), dtype=torch.float64)

    def diagnostics(self) -> dict:
        """Data size, members and training settings, JSON-ready."""
        return {"n": self.n, "members": self.members, "loss": self.last_loss}
