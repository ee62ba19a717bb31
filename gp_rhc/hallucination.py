"""Rollouts on the true f and through the hallucinated model ftilde = mu + beta eta sigma.

Both are differentiable in every policy's parameters and draw their aleatoric noise from
one pre-drawn standard-normal tensor (common random numbers): policies compared in one
solve see the same noise, so their difference has small variance. J estimates are means
over the n sampled episodes with their standard errors; sums run over h = 0..H-1.
"""

from __future__ import annotations

import math
import time
from collections import defaultdict
from dataclasses import dataclass, field

import torch

from gp_rhc.envs.base import Trajectory
from gp_rhc.validation import require_float, require_int


@dataclass
class Estimate:
    """A Monte-Carlo estimate: ``value`` (a differentiable scalar) and its standard error."""

    value: torch.Tensor
    se: float

    @classmethod
    def of(cls, samples: torch.Tensor) -> Estimate:
        """The mean of ``samples`` [n] with its standard error (differentiable value)."""
        n = samples.numel()
        se = float(samples.detach().std() / math.sqrt(n)) if n > 1 else float("nan")
        return cls(samples.mean(), se)


@dataclass
class CommonNoise:
    """Pre-drawn randomness for n episodes: start states [n, p], step noise [n, H, p]."""

    s0: torch.Tensor
    steps: torch.Tensor

    @classmethod
    def draw(cls, task, n: int, generator: torch.Generator) -> CommonNoise:
        """n sequences for ``task``: initial states (``task.initial_state``) and H steps of
        standard-normal noise."""
        require_int("n", n)
        s0 = task.initial_state(n, generator)
        steps = torch.randn(
            n, task.horizon, task.state_dim, generator=generator, dtype=torch.float64
        )
        return cls(s0, steps)

    @property
    def n(self) -> int:
        """The number of noise sequences."""
        return self.s0.shape[-2]

    def stacked(self, K: int) -> CommonNoise:
        """The same draws for K stacked rollouts: s0 [K, n, p], steps shared."""
        return CommonNoise(self.s0.expand(K, *self.s0.shape[-2:]), self.steps)


@dataclass
class Timings:
    """Seconds spent per part (GP prediction, the rest of the rollout, backward)."""

    seconds: dict = field(default_factory=lambda: defaultdict(float))

    def add(self, part: str, t0: float) -> None:
        """Add the seconds since ``t0`` (a perf_counter reading) to ``part``."""
        self.seconds[part] += time.perf_counter() - t0


def _steps(task, policy, adversary, step, noise: CommonNoise):
    """Yield (s_h, a_h, abar_h, s_{h+1}) along one rollout with s' = step(s, a, abar, h).

    Inputs are validated at every step (shapes, finiteness, boxes): in full by
    ``Task.check_inputs`` at the first step and whenever the shapes change, else by the
    one-synchronisation ``Task.inputs_pass``, falling back to ``check_inputs`` (which
    raises naming the fault) where it fails. Where the shapes are those accepted before,
    ``check_inputs`` would return its inputs unchanged, so both give the same rollout.
    """
    s, accepted = noise.s0, None
    for h in range(task.horizon):
        a, abar = policy(s), adversary(s)
        shapes = (s.shape, getattr(a, "shape", None), getattr(abar, "shape", None))
        if shapes != accepted or not task.inputs_pass(s, a, abar):
            s, a, abar = task.check_inputs("rollout", s, a, abar)
            accepted = (s.shape, a.shape, abar.shape)
        s_next = step(s, a, abar, h)
        yield s, a, abar, s_next
        s = s_next


def rollout_sums(task, policy, adversary, step, noise: CommonNoise):
    """Per-episode sums (J_r, J_u samples [..., n]) of a rollout with s' = step(s, a, abar, h).

    ``step`` returns the next state; it is the true f plus noise, or the hallucinated
    model.
    """
    J_r = J_u = 0.0
    for s, a, abar, _ in _steps(task, policy, adversary, step, noise):
        J_r = J_r + task.r(s, a, abar)
        J_u = J_u + task.u(s, a, abar)
    return J_r, J_u


def rollout_path(task, policy, adversary, step, noise: CommonNoise) -> Trajectory:
    """The whole rollout (states [..., n, H+1, p], actions, rewards, utilities) for audits."""
    parts = list(_steps(task, policy, adversary, step, noise))
    states = torch.stack([parts[0][0]] + [p[3] for p in parts], -2)
    s, a, abar = (torch.stack([p[i] for p in parts], -2) for i in range(3))
    return Trajectory(states, a, abar, task.r(s, a, abar), task.u(s, a, abar))


def true_step(task, noise: CommonNoise, noise_std: float | None = None):
    """s' = f(s, a, abar) + noise_std * xi_h, differentiable (the true task's f)."""
    std = task.noise_std if noise_std is None else noise_std

    def step(s, a, abar, h):
        return task.f(s, a, abar) + std * noise.steps[:, h]

    return step


def true_J(task, policy, adversary, noise: CommonNoise) -> tuple[Estimate, Estimate]:
    """(J_r, J_u) of (policy, adversary) on the true f, estimated over the common noise."""
    J_r, J_u = rollout_sums(task, policy, adversary, true_step(task, noise), noise)
    return Estimate.of(J_r), Estimate.of(J_u)


@dataclass
class HalfSplit:
    """How the two halves of [`J_pair`][gp_rhc.hallucination.HallucinatedModel.J_pair]'s
    rollout depend on the players, for one backward pass of J_r + J_u instead of one per
    objective (``solvers.play_round``).

    Half 0 gives J_r (with eta_r), half 1 J_u (with eta_u). A player acting on both
    halves (the agent, the adversary) is called through ``views[id(policy)] = (policy,
    theta)``, theta [2, P] its flat parameters repeated per half, so d(J_r + J_u)/d theta
    holds dJ_r/d theta in row 0 and dJ_u/d theta in row 1. A player acting on one half
    only (an eta) is listed in ``halves[id(policy)]`` (0 or 1): its gradient of J_r + J_u
    is that of its half's objective, and the other's is zero.
    """

    views: dict = field(default_factory=dict)
    halves: dict = field(default_factory=dict)

    def view(self, policy):
        """``policy`` as a callable on both halves' inputs [2, ..., d] through its per-half
        parameter view (recorded in ``views``), or ``policy`` itself where it is not
        vectorised or has no parameter that needs a gradient."""
        params = list(policy.parameters())
        if not hasattr(policy, "evaluate") or not any(p.requires_grad for p in params):
            return policy
        theta = policy.flat().expand(2, -1)
        self.views[id(policy)] = (policy, theta)
        return lambda x: policy.evaluate(theta, x)


class HallucinatedModel:
    """ftilde(z) = s + mu_{t-1}(z) + beta_t eta(z) sigma_{t-1}(z) (eqn:opt_def / eqn:pes_def).

    ``model`` learns state differences; ``beta`` is beta_t (beta multiplies sigma); the
    aleatoric noise std defaults to the task's (the sub-Gaussian level R the learner is
    given). ``mean_only=True`` plans on the mean model (beta = 0, the greedy baseline).
    ``timings`` accumulates prediction time for the benchmarks.
    """

    def __init__(
        self,
        task,
        model,
        beta: float,
        noise: CommonNoise,
        noise_std: float | None = None,
        mean_only: bool = False,
    ):
        self.mean_only = bool(mean_only)  # the greedy baseline: ftilde = mu, beta = 0
        self.beta = 0.0 if mean_only else require_float("beta", beta, low=0.0, low_open=True)
        d = task.state_dim + task.action_dim + task.adversary_dim
        if model.input_dim != d or model.output_dim != task.state_dim:
            raise ValueError(
                f"model maps {model.input_dim} -> {model.output_dim} but task {task.name!r} needs "
                f"z = (s, a, abar) of {d} -> state differences of {task.state_dim}"
            )
        self.task, self.model, self.noise = task, model, noise
        self.noise_std = task.noise_std if noise_std is None else float(noise_std)
        self.timings = Timings()

    def step(self, eta, noise: CommonNoise | None = None):
        """The transition s' = s + mu + beta eta(z) sigma + noise for one eta policy."""
        noise = self.noise if noise is None else noise

        def step(s, a, abar, h):
            z = torch.cat([s, a, abar], -1)
            t0 = time.perf_counter()
            mu, sigma = self.model.predict(z)
            self.timings.add("gp_prediction", t0)
            return s + mu + self.beta * eta(z) * sigma + self.noise_std * noise.steps[:, h]

        return step

    def J(self, policy, adversary, eta) -> tuple[Estimate, Estimate]:
        """(J_r, J_u) of (policy, adversary) on ftilde with this eta, over the common noise."""
        J_r, J_u = self._timed_rollout(policy, adversary, eta, self.noise)
        return Estimate.of(J_r), Estimate.of(J_u)

    def J_pair(
        self, policy, adversary, eta_r, eta_u, split: HalfSplit | None = None
    ) -> tuple[Estimate, Estimate]:
        """(J_r with eta_r, J_u with eta_u): two hallucinated models, one batched rollout.

        The two rollouts share the common noise and every posterior call, so the cost of
        reading the GP's factor is paid once per step for both. With ``split`` (an empty
        [`HalfSplit`][gp_rhc.hallucination.HalfSplit], filled here while gradients are
        recorded) the vectorised players of both halves act through per-half views of
        their parameters, so one backward pass of J_r + J_u gives every player's gradient
        of J_r and of J_u apart.
        """
        if split is not None and torch.is_grad_enabled():
            policy, adversary = split.view(policy), split.view(adversary)
            if eta_r is not eta_u:
                split.halves.update({id(eta_r): 0, id(eta_u): 1})

        def eta(z: torch.Tensor) -> torch.Tensor:  # z [2, n, d]: half 0 for eta_r, 1 for eta_u
            return torch.stack([eta_r(z[0]), eta_u(z[1])])

        J_r, J_u = self._timed_rollout(policy, adversary, eta, self.noise.stacked(2))
        return Estimate.of(J_r[0]), Estimate.of(J_u[1])

    def _timed_rollout(self, policy, adversary, eta, noise: CommonNoise):
        t0 = time.perf_counter()
        before = self.timings.seconds["gp_prediction"]
        sums = rollout_sums(self.task, policy, adversary, self.step(eta, noise), noise)
        spent = time.perf_counter() - t0
        self.timings.seconds["rollout"] += spent - (self.timings.seconds["gp_prediction"] - before)
        return sums
