"""Bounded parametric policies: agent pi(s), adversary pibar(s) and hallucination eta(z).

Every policy maps inputs [..., d] to an output box [low, high] through a tanh squash,
out = mid + half * tanh(g(x)), so it never leaves the box and stays differentiable. Each
reports an upper bound on its Lipschitz constant (Euclidean norms) from its parameters:
the squash is 1-Lipschitz and scaled by the half-widths. The affine class with a chosen
feature subset (``features=[]`` a constant, ``features=[0]`` a gain on one state) is the
1-2 parameter class that the exact grid oracles search.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence

import torch
from torch import nn

from gp_rhc.validation import require_int


class BoxPolicy(nn.Module):
    """Base: the tanh squash into [low, high]; subclasses give the pre-squash map g."""

    def __init__(self, input_dim: int, low, high) -> None:
        super().__init__()
        self.input_dim = require_int("input_dim", input_dim)
        low = torch.as_tensor(low, dtype=torch.float64).reshape(-1)
        high = torch.as_tensor(high, dtype=torch.float64).reshape(-1)
        if low.shape != high.shape or not (high > low).all():
            raise ValueError(f"policy box needs low < high elementwise, got {low} and {high}")
        self.output_dim = low.numel()
        self.options: dict = {}  # the subclass's constructor options (JSON-ready): spec()
        self.box = (low.tolist(), high.tolist())
        self.register_buffer("box_mid", (low + high) / 2)
        self.register_buffer("box_half", (high - low) / 2)

    def pre_squash(self, x: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        """The map g(x) [..., output_dim] before the tanh squash, on inputs [..., input_dim]."""
        raise NotImplementedError

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-1] != self.input_dim:
            raise ValueError(
                f"{type(self).__name__} expects inputs [..., {self.input_dim}], "
                f"got {tuple(x.shape)}"
            )
        return self.box_mid + self.box_half * torch.tanh(self.pre_squash(x))

    def lipschitz(self) -> float:
        """Upper bound on the Lipschitz constant of the policy (Euclidean norms)."""
        raise NotImplementedError  # pragma: no cover

    def vector(self) -> torch.Tensor:
        """All parameters as one flat vector (a copy)."""
        return self.flat().detach()

    def flat(self) -> torch.Tensor:
        """All parameters as one flat vector [P], differentiable in them (the layout of
        [`vector`][gp_rhc.policies.BoxPolicy.vector])."""
        return torch.cat([p.reshape(-1) for p in self.parameters()])

    def unflatten(self, v: torch.Tensor) -> list[torch.Tensor]:
        """A flat vector [P] (the layout of [`vector`][gp_rhc.policies.BoxPolicy.vector])
        cut into tensors shaped as the parameters, in their order."""
        v = torch.as_tensor(v, dtype=torch.float64).reshape(-1)
        total = sum(p.numel() for p in self.parameters())
        if v.numel() != total:
            raise ValueError(f"parameter vector must have {total} entries, got {v.numel()}")
        parts, offset = [], 0
        for p in self.parameters():
            parts.append(v[offset : offset + p.numel()].reshape(p.shape))
            offset += p.numel()
        return parts

    def set_vector(self, v: torch.Tensor) -> None:
        """Load parameters from a flat vector laid out as
        [`vector`][gp_rhc.policies.BoxPolicy.vector]."""
        with torch.no_grad():
            for p, part in zip(self.parameters(), self.unflatten(v), strict=True):
                p.copy_(part)

    def randomize(self, generator: torch.Generator, scale: float = 0.5) -> BoxPolicy:
        """Re-draw every parameter from N(0, scale^2) (a restart); returns self."""
        with torch.no_grad():
            for p in self.parameters():
                p.copy_(scale * torch.randn(p.shape, generator=generator, dtype=p.dtype))
        return self

    def _scaled_norm(self, W: torch.Tensor) -> float:
        return float(torch.linalg.matrix_norm(self.box_half[:, None] * W.detach(), ord=2))


class AffinePolicy(BoxPolicy):
    """g(x) = W x[features] + c; ``features`` None uses every input, [] gives a constant."""

    def __init__(self, input_dim: int, low, high, features: Sequence[int] | None = None) -> None:
        super().__init__(input_dim, low, high)
        feats = list(range(input_dim)) if features is None else list(features)
        if any(not 0 <= f < input_dim for f in feats):
            raise ValueError(f"`features` must index inputs 0..{input_dim - 1}, got {feats}")
        self.options = {"features": None if features is None else feats}
        self.register_buffer("features", torch.tensor(feats, dtype=torch.long))
        self.W = nn.Parameter(torch.zeros(self.output_dim, len(feats), dtype=torch.float64))
        self.c = nn.Parameter(torch.zeros(self.output_dim, dtype=torch.float64))

    def pre_squash(self, x: torch.Tensor) -> torch.Tensor:
        return x[..., self.features] @ self.W.T + self.c

    def lipschitz(self) -> float:
        """||diag(half) W||_2: tanh' <= 1."""
        return self._scaled_norm(self.W) if self.W.numel() else 0.0

    def corner_vectors(self, level: float = 3.0) -> torch.Tensor:
        """Parameters of the constant policies at the box's corners, [2^q, P]: W = 0 and
        c = +-level per output (tanh(3) = 0.995 of the half-width). Saturated corners are
        where bang-bang best responses live; starting a search there finds them."""
        q, P = self.output_dim, self.vector().numel()
        signs = torch.tensor(
            [[(k >> j) & 1 for j in range(q)] for k in range(2**q)], dtype=torch.float64
        )
        out = torch.zeros(2**q, P, dtype=torch.float64)
        out[:, P - q :] = level * (2 * signs - 1)
        return out

    def evaluate(self, theta: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """The policy at K parameter vectors at once: theta [K, P] (layout of
        [`vector`][gp_rhc.policies.BoxPolicy.vector]), x [K, ..., d] -> [K, ..., q]. For grid
        searches."""
        K, q, f = theta.shape[0], self.output_dim, len(self.features)
        W = theta[:, : q * f].reshape(K, q, f)
        c = theta[:, q * f :].reshape(K, *([1] * (x.dim() - 2)), q)
        pre = c.expand(*x.shape[:-1], q)
        if f:
            feats = x[..., self.features].reshape(K, -1, f)
            pre = pre + (feats @ W.transpose(-1, -2)).reshape(*x.shape[:-1], q)
        return self.box_mid + self.box_half * torch.tanh(pre)


class RBFPolicy(BoxPolicy):
    """g(x) = W phi(x) + c, phi_i(x) = exp(-d(x_F, c_i)^2 / 2) on fixed centres c_i.

    x_F are the inputs ``features`` (all by default). d(y, c)^2 = sum_k delta_k^2 / l_k^2
    with delta_k = y_k - c_k, or, for the inputs listed in ``periodic`` (angles), the chord
    delta_k = 2 sin((y_k - c_k) / 2) of the unit circle, so that the policy is 2
    pi-periodic in them (an unwrapped pendulum angle and the same angle a turn later get
    the same action). The chord is 1-Lipschitz in y_k, so the Lipschitz bound is the
    Euclidean one.

    Args:
        input_dim: d.
        low, high: the action box.
        centers: [m, f] with f = len(features).
        lengthscale: l, one number or [f] (per read input).
        periodic: indices (into the d inputs) of the angles among ``features``.
        features: the inputs the policy reads (None: all d).
    """

    def __init__(
        self,
        input_dim: int,
        low,
        high,
        centers,
        lengthscale: float | Sequence[float],
        periodic: Sequence[int] = (),
        features: Sequence[int] | None = None,
    ) -> None:
        super().__init__(input_dim, low, high)
        feats = list(range(input_dim)) if features is None else [int(k) for k in features]
        if not feats or any(not 0 <= k < input_dim for k in feats):
            raise ValueError(f"`features` must index inputs 0..{input_dim - 1}, got {feats}")
        f = len(feats)
        centers = torch.as_tensor(centers, dtype=torch.float64).clone()  # not the caller's
        if centers.dim() != 2 or centers.shape[1] != f:
            raise ValueError(f"`centers` must be [m, {f}], got {tuple(centers.shape)}")
        ls = torch.as_tensor(lengthscale, dtype=torch.float64).reshape(-1)
        if ls.numel() not in (1, f) or not (ls > 0).all():
            raise ValueError(
                f"`lengthscale` must be positive, one number or [{f}], got {lengthscale!r}"
            )
        periodic = sorted({int(k) for k in periodic})
        if any(k not in feats for k in periodic):
            raise ValueError(f"`periodic` must index read inputs {feats}, got {periodic}")
        self.register_buffer("centers", centers)
        # derived from the options, so not in the state dict (records keep the options)
        self.register_buffer("seen", torch.tensor(feats, dtype=torch.long), persistent=False)
        inv = 1.0 / ls.expand(f).clone()
        self.register_buffer("inv_lengthscale", inv, persistent=False)
        angle = torch.tensor([k in periodic for k in feats], dtype=torch.bool)
        self.register_buffer("angle", angle, persistent=False)
        self.options = {
            "centers": centers.tolist(),
            "lengthscale": ls.tolist() if ls.numel() > 1 else float(ls),
            "periodic": periodic,
            "features": None if features is None else feats,
        }
        self.W = nn.Parameter(torch.zeros(self.output_dim, len(centers), dtype=torch.float64))
        self.c = nn.Parameter(torch.zeros(self.output_dim, dtype=torch.float64))

    def basis(self, x: torch.Tensor) -> torch.Tensor:
        """phi(x) [..., m] on inputs [..., d], as one matrix product.

        With w_k = 1 / l_k^2 the exponent -d^2 / 2 expands: an angle's chord^2 is
        2 - 2 (cos y cos c + sin y sin c), any other input's delta^2 is y^2 - 2 y c + c^2,
        so -d^2 / 2 = a(y) + b(c) + F(y) G(c)^T with F(y) = w (cos y, sin y | y) and
        G(c) = (cos c, sin c | c): a [..., f'] x [f', m] product instead of an [..., m, f]
        tensor of differences (4-5x faster at 528 inputs and 100 centres; equal to the
        direct form to rounding, ``tests/test_policies.py``).
        """
        seen_angles, seen_other, G, b, w_other, w_F = self._centre_terms()
        y_angles, y_other = x[..., seen_angles], x[..., seen_other]
        F = torch.cat([torch.cos(y_angles), torch.sin(y_angles), y_other], -1)
        a_y = -0.5 * (y_other.pow(2) * w_other).sum(-1, keepdim=True)  # [..., 1]
        return torch.exp((a_y + b + (F * w_F) @ G.T).clamp_max(0.0))

    def _centre_terms(self) -> tuple[torch.Tensor, ...]:
        """What ``basis`` needs of the centres and lengthscales alone: the input indices of
        the angles and of the other read inputs, G(c) [m, f'], b(c) [m], the weights of
        the non-angle inputs and of F. Computed once and again whenever one of those
        buffers is replaced or changed in place (a rollout calls ``basis`` at every step,
        and these small operations were most of its time at 16 inputs)."""
        buffers = (self.centers, self.inv_lengthscale, self.angle, self.seen)
        key = tuple((id(t), t._version) for t in buffers)
        if self.__dict__.get("_terms_key") != key:
            c, w, a = self.centers, self.inv_lengthscale.pow(2), self.angle
            G = torch.cat([torch.cos(c[:, a]), torch.sin(c[:, a]), c[:, ~a]], -1)
            b = -0.5 * (c[:, ~a].pow(2) * w[~a]).sum(-1) - w[a].sum()  # [m]
            w_F = torch.cat([w[a], w[a], w[~a]])
            terms = (self.seen[a], self.seen[~a], G, b, w[~a], w_F)
            self.__dict__.update(_terms=terms, _terms_key=key)
        return self.__dict__["_terms"]

    def pre_squash(self, x: torch.Tensor) -> torch.Tensor:
        return self.basis(x) @ self.W.T + self.c

    def evaluate(self, theta: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """The policy at K parameter vectors at once: theta [K, P] (layout of
        [`vector`][gp_rhc.policies.BoxPolicy.vector]: W row-major, then c), x [K, ..., d]
        -> [K, ..., q]."""
        K, q, m = theta.shape[0], self.output_dim, self.centers.shape[0]
        W = theta[:, : q * m].reshape(K, q, m)
        c = theta[:, q * m :]
        phi = self.basis(x).reshape(K, -1, m)
        pre = phi @ W.transpose(-1, -2) + c[:, None, :]
        pre = pre.reshape(*x.shape[:-1], q)
        return self.box_mid + self.box_half * torch.tanh(pre)

    def lipschitz(self) -> float:
        """||diag(half) W||_2 * sqrt(m) e^{-1/2} / min l (Frobenius bound on the feature
        Jacobian: |d phi_i / dx| <= e^{-1/2} / min l)."""
        m = self.centers.shape[0]
        return (
            self._scaled_norm(self.W)
            * math.sqrt(m)
            * math.exp(-0.5)
            * float(self.inv_lengthscale.max())
        )


class MLPPolicy(BoxPolicy):
    """A tanh MLP: g = W_k tanh(... tanh(W_1 x + b_1) ...) + b_k."""

    def __init__(self, input_dim: int, low, high, hidden: Sequence[int] = (32, 32)) -> None:
        super().__init__(input_dim, low, high)
        self.options = {"hidden": list(hidden)}
        sizes = [input_dim, *hidden, self.output_dim]
        self.layers = nn.ModuleList(
            nn.Linear(a, b, dtype=torch.float64) for a, b in zip(sizes, sizes[1:], strict=False)
        )

    def pre_squash(self, x: torch.Tensor) -> torch.Tensor:
        for layer in self.layers[:-1]:
            x = torch.tanh(layer(x))
        return self.layers[-1](x)

    def lipschitz(self) -> float:
        """||diag(half) W_k||_2 * prod ||W_l||_2 (tanh is 1-Lipschitz)."""
        bound = self._scaled_norm(self.layers[-1].weight)
        for layer in self.layers[:-1]:
            bound *= float(torch.linalg.matrix_norm(layer.weight.detach(), ord=2))
        return bound


POLICY_CLASSES = {"affine": AffinePolicy, "rbf": RBFPolicy, "mlp": MLPPolicy}


def policy_record(policy: BoxPolicy) -> dict:
    """A JSON-ready record of a policy: its class's registry name, dimensions, box,
    constructor options and every parameter and buffer (exact: floats are written in
    full), read back by [`policy_from_record`][gp_rhc.policies.policy_from_record]."""
    from gp_rhc.records import tensor_record

    names = {cls: name for name, cls in POLICY_CLASSES.items()}
    if type(policy) not in names:
        raise TypeError(f"{type(policy).__name__} is not in POLICY_CLASSES: it has no record")
    low, high = policy.box
    return {
        "class": names[type(policy)],
        "input_dim": policy.input_dim,
        "low": low,
        "high": high,
        "options": policy.options,
        "state": {k: tensor_record(v) for k, v in policy.state_dict().items()},
    }


def policy_from_record(record: dict) -> BoxPolicy:
    """The policy of a [`policy_record`][gp_rhc.policies.policy_record]."""
    from gp_rhc.records import tensor_from_record

    pol = make_policy(
        record["class"], record["input_dim"], record["low"], record["high"], **record["options"]
    )
    pol.load_state_dict({k: tensor_from_record(v) for k, v in record["state"].items()})
    return pol


def make_policy(kind: str, input_dim: int, low, high, **kw) -> BoxPolicy:
    """Build a policy class by name: ``affine`` (features), ``rbf`` (centers, lengthscale),
    ``mlp`` (hidden)."""
    if kind not in POLICY_CLASSES:
        raise ValueError(f"unknown policy class {kind!r}; expected one of {sorted(POLICY_CLASSES)}")
    return POLICY_CLASSES[kind](input_dim, low, high, **kw)


def rbf_options(task, centers: int = 100, seed: int = 0, features=None) -> dict:
    """Default options of an RBF policy on ``task``'s states (the components ``features``,
    all by default): ``centers`` points of a scrambled Sobol sequence (seeded) over the
    state box, the task's angles (``task.angles``) periodic with their centres in
    [-pi, pi), and per input the lengthscale width / centers^(1/f) (the spacing of a grid
    of as many points)."""
    require_int("centers", centers)
    feats = list(range(task.state_dim)) if features is None else list(features)
    low, high = task.state_low.clone(), task.state_high.clone()
    angles = [k for k in getattr(task, "angles", ()) if k in feats]
    low[angles], high[angles] = -math.pi, math.pi
    low, high = low[feats], high[feats]
    sobol = torch.quasirandom.SobolEngine(len(feats), scramble=True, seed=seed)
    points = low + (high - low) * sobol.draw(centers, dtype=torch.float64)
    spacing = (high - low) / centers ** (1.0 / len(feats))
    options = {"centers": points, "lengthscale": spacing.tolist(), "periodic": angles}
    return options if features is None else {**options, "features": feats}


def agent_policy(task, kind: str = "affine", **kw) -> BoxPolicy:
    """pi: S -> A for ``task``, reading only the state components the task's agent
    observes (``task.agent_features``; all by default). The RBF class without options
    gets [`rbf_options`][gp_rhc.policies.rbf_options]."""
    seen = getattr(task, "agent_features", None)
    if seen is not None:
        if kind not in ("affine", "rbf"):
            raise ValueError(
                f"task {task.name!r}: its agent observes state components {list(seen)} only, "
                f"and only the affine and RBF classes read a subset; set `planner.policy = "
                f'"affine"` or "rbf"'
            )
        kw.setdefault("features", list(seen))
    if kind == "rbf" and "centers" not in kw:
        kw = {**rbf_options(task, features=kw.get("features")), **kw}
    return make_policy(kind, task.state_dim, task.action_low, task.action_high, **kw)


def adversary_policy(task, kind: str = "affine", **kw) -> BoxPolicy:
    """pibar: S -> Abar for ``task``."""
    return make_policy(kind, task.state_dim, task.adversary_low, task.adversary_high, **kw)


def eta_policy(task, kind: str = "affine", **kw) -> BoxPolicy:
    """eta: S x A x Abar -> [-1, 1]^p, the hallucinated control (eqn:opt_def)."""
    d = task.state_dim + task.action_dim + task.adversary_dim
    ones = torch.ones(task.state_dim, dtype=torch.float64)
    return make_policy(kind, d, -ones, ones, **kw)


class Population(nn.Module):
    """K independent copies of a policy, run on a stack of K rollouts (restarts at once).

    ``forward`` maps s [m*K, ..., d] (m groups of K) so that rollout k of each group uses
    member k. Affine policies are vectorised (one [K, P] parameter; Adam is elementwise,
    so members stay independent); other classes fall back to a list of copies. Member 0
    starts at ``policy``'s parameters (the first ``keep`` members), the others at
    N(0, spread^2) draws.
    """

    def __init__(
        self,
        policy: BoxPolicy,
        K: int,
        generator: torch.Generator | None = None,
        spread: float = 0.0,
        keep: int = 1,
    ) -> None:
        super().__init__()
        self.K = require_int("K", K)
        self._base = [copy.deepcopy(policy)]  # a list, so its parameters are not registered
        thetas = policy.vector().expand(K, -1).clone()
        if keep < K and spread > 0:
            thetas[keep:] = spread * torch.randn(
                K - keep, thetas.shape[1], generator=generator, dtype=torch.float64
            )
        if hasattr(policy, "evaluate"):  # a vectorised class (affine, RBF)
            self.theta = nn.Parameter(thetas)
            self.members = None
        else:
            self.members = nn.ModuleList(copy.deepcopy(policy) for _ in range(K))
            for member, theta in zip(self.members, thetas, strict=True):
                member.set_vector(theta)

    @classmethod
    def of(cls, policies: Sequence[BoxPolicy]) -> Population:
        """A population whose member k is (a copy of) ``policies[k]``, all of one class."""
        pop = cls(policies[0], len(policies))
        with torch.no_grad():
            if pop.members is None:
                pop.theta.copy_(torch.stack([p.vector() for p in policies]))
            else:
                for member, p in zip(pop.members, policies, strict=True):
                    member.load_state_dict(p.state_dict())
        return pop

    def _group(self, s: torch.Tensor) -> torch.Tensor:
        return torch.stack([m(s[k]) for k, m in enumerate(self.members)])

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        if s.shape[0] % self.K:
            raise ValueError(
                f"population of {self.K} needs s [m * {self.K}, ...], got {tuple(s.shape)}"
            )
        if self.members is None:  # all m groups at once: [m, K, ...] -> [K, m, ...]
            groups = s.reshape(-1, self.K, *s.shape[1:]).movedim(1, 0)
            out = self._base[0].evaluate(self.theta, groups).movedim(0, 1)
            return out.reshape(s.shape[0], *out.shape[2:])
        return torch.cat([self._group(g) for g in s.split(self.K)])

    def member(self, k: int) -> BoxPolicy:
        """Member k as a standalone policy (a copy)."""
        if self.members is not None:
            return copy.deepcopy(self.members[k])
        out = copy.deepcopy(self._base[0])
        out.set_vector(self.theta[k].detach())
        return out
