"""Antithetic evolution strategies: a derivative-free ascent for policy parameters.

Pathwise (autograd) gradients of a long rollout through sharp terms are unreliable:
on the paper-code Pendulum (200 steps, the cost 1[|th| > 0.5] smoothed by a sigmoid of
temperature 0.05, lam = 50) Adam on the autograd gradient of J_r - lam [b - J_u]_+
*lowers* the objective from a good swing-up policy, even on the true f with fixed start
states (``benchmarks/policy_search.py``). Evolution strategies estimate the gradient of
the Gaussian-smoothed objective from objective values only (Salimans et al. 2017,
"Evolution Strategies as a Scalable Alternative to Reinforcement Learning"):

    g = 1 / (N sigma) sum_i (w(theta + sigma eps_i) - w(theta - sigma eps_i)) eps_i,
    eps_i ~ N(0, I),

antithetic pairs with w the centred ranks of the 2N values (so g does not depend on the
objective's scale or on a monotone transform of it), followed by an Adam step. The
objective is evaluated on a batch of parameter vectors at once (one batched rollout),
on common random numbers, so the 2N + 1 values of an iteration are comparable and the
centre's value is a deterministic function of theta: ``es_maximise`` returns the best
centre it saw, never a worse one than its start.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import torch

from gp_rhc.hallucination import CommonNoise, rollout_sums
from gp_rhc.policies import BoxPolicy, Population
from gp_rhc.solvers import rectified
from gp_rhc.validation import require_float, require_int

BatchObjective = Callable[[torch.Tensor], torch.Tensor]  # theta [B, P] -> values [B]


def require_vectorised(policy: BoxPolicy) -> None:
    """Raise unless ``policy``'s class evaluates many parameter vectors at once."""
    if not hasattr(policy, "evaluate"):
        raise TypeError(f"{type(policy).__name__} is not vectorised; use an affine or RBF policy")


def centred_ranks(values: torch.Tensor) -> torch.Tensor:
    """Ranks of ``values`` [B] scaled to [-1/2, 1/2] (ties broken by position)."""
    ranks = torch.empty_like(values)
    ranks[values.argsort()] = torch.arange(len(values), dtype=values.dtype)
    return ranks / max(len(values) - 1, 1) - 0.5


def antithetic_gradient(
    plus: torch.Tensor, minus: torch.Tensor, eps: torch.Tensor, sigma: float
) -> torch.Tensor:
    """The ES gradient estimate [P] from the values at theta + sigma eps_i (``plus`` [N])
    and theta - sigma eps_i (``minus`` [N]), eps [N, P], through centred ranks of all 2N."""
    w = centred_ranks(torch.cat([plus, minus]))
    N = len(plus)
    return ((w[:N] - w[N:]) @ eps) / (N * sigma)


@dataclass
class ESResult:
    """The best centre seen, its value, the centre's value per iteration, and the time."""

    theta: torch.Tensor
    value: float
    history: list[float] = field(default_factory=list)
    iterations: int = 0
    seconds: float = 0.0


class ESAscent:
    """Antithetic ES with Adam steps, one iteration at a time (for alternating schemes).

    Args:
        theta: the starting parameters [P].
        generator: the perturbations' draws.
        pairs: antithetic pairs per iteration (the batch is 2 pairs + 1, the centre first).
        sigma: the perturbation scale.
        lr: Adam's step size.
    """

    B1, B2 = 0.9, 0.999

    def __init__(
        self,
        theta: torch.Tensor,
        generator: torch.Generator,
        pairs: int = 16,
        sigma: float = 0.1,
        lr: float = 0.05,
    ) -> None:
        self.pairs = require_int("pairs", pairs)
        self.sigma = require_float("sigma", sigma, low=0.0, low_open=True)
        self.lr = require_float("lr", lr, low=0.0, low_open=True)
        self.theta = theta.detach().to(torch.float64).reshape(-1).clone()
        self.generator = generator
        self.m, self.v = torch.zeros_like(self.theta), torch.zeros_like(self.theta)
        self.iterations = 0

    def step(self, objective: BatchObjective) -> float:
        """Evaluate the centre and the perturbations in one batch, step theta; returns
        the centre's value (at theta before the step)."""
        eps = torch.randn(
            self.pairs, self.theta.numel(), generator=self.generator, dtype=torch.float64
        )
        batch = torch.cat(
            [self.theta[None], self.theta + self.sigma * eps, self.theta - self.sigma * eps]
        )
        with torch.no_grad():
            values = objective(batch).detach()
        P = self.pairs
        g = antithetic_gradient(values[1 : P + 1], values[P + 1 :], eps, self.sigma)
        self.iterations += 1
        t = self.iterations
        self.m = self.B1 * self.m + (1 - self.B1) * g
        self.v = self.B2 * self.v + (1 - self.B2) * g.pow(2)
        m_hat, v_hat = self.m / (1 - self.B1**t), self.v / (1 - self.B2**t)
        self.theta = self.theta + self.lr * m_hat / (v_hat.sqrt() + 1e-8)
        return float(values[0])


def es_maximise(
    objective: BatchObjective,
    theta: torch.Tensor,
    iters: int,
    generator: torch.Generator,
    pairs: int = 16,
    sigma: float = 0.1,
    lr: float = 0.05,
    seconds: float | None = None,
) -> ESResult:
    """Maximise a fixed ``objective`` from ``theta`` [P] by [`ESAscent`][gp_rhc.evolution.ESAscent].

    Stops after ``iters`` iterations or, if given, once ``seconds`` have passed.

    Returns:
        the best centre evaluated (``ESResult.theta``, a copy) and its value.
    """
    require_int("iters", iters, minimum=0)
    es = ESAscent(theta, generator, pairs, sigma, lr)
    best, best_value, history = es.theta.clone(), -math.inf, []
    t0 = time.perf_counter()
    while es.iterations < iters:
        before = es.theta
        centre = es.step(objective)
        history.append(centre)
        if centre > best_value:
            best, best_value = before.clone(), centre
        if seconds is not None and time.perf_counter() - t0 >= seconds:
            break
    return ESResult(best, best_value, history, es.iterations, time.perf_counter() - t0)


def population_sums(task, policy: BoxPolicy, thetas, adversary, step_of, noise: CommonNoise):
    """Per-episode sums (J_r, J_u) [B, n] of ``policy``'s class at each of the B parameter
    vectors ``thetas`` [B, P], in one batched rollout of B stacked copies of ``noise``;
    ``step_of(stacked noise)`` is the transition. ``policy`` must be of a vectorised class."""
    require_vectorised(policy)
    population = Population(policy, thetas.shape[0])
    population.theta.data.copy_(thetas)
    stacked = noise.stacked(thetas.shape[0])
    return rollout_sums(task, population, adversary, step_of(stacked), stacked)


def rectified_objective(
    task,
    policy: BoxPolicy,
    adversary: BoxPolicy,
    step_of: Callable[[CommonNoise], Callable],
    noise: CommonNoise,
    weight: float,
    b: float,
) -> BatchObjective:
    """theta [B, P] -> J_r - weight [b - J_u]_+ [B] (eqn:surrogate) of ``policy``'s class at
    each parameter vector against ``adversary``, all B in one batched rollout on the same
    ``noise`` (common random numbers; [`population_sums`][gp_rhc.evolution.population_sums]).

    ``step_of(noise)`` gives the transition for the stacked noise, e.g. ``lambda nz:
    true_step(task, nz)`` for the true f.
    """
    require_vectorised(policy)  # here, not at the first call

    def objective(thetas: torch.Tensor) -> torch.Tensor:
        J_r, J_u = population_sums(task, policy, thetas, adversary, step_of, noise)
        return rectified(J_r.mean(-1), J_u.mean(-1), weight, b)

    return objective


def hallucinated_objective(hm, policy: BoxPolicy, adversary: BoxPolicy, eta_r, eta_u, program):
    """theta [B, P] -> the program's L^(o) [B] (J_r with ``eta_r``, J_u with ``eta_u``, as
    [`HallucinatedModel.J_pair`][gp_rhc.hallucination.HallucinatedModel.J_pair]) of
    ``policy``'s class at each parameter vector: one batched rollout of 2B copies of the
    model's common noise, the first B hallucinated by eta_r, the last B by eta_u. Where
    both halves would be the same rollout (the mean model of a variant that does not
    hallucinate, or one joint eta) it is B copies, J_r and J_u read from the same ones."""
    same = hm.mean_only or eta_r is eta_u

    def objective(thetas: torch.Tensor) -> torch.Tensor:
        B = thetas.shape[0]
        if same:
            copies, eta = thetas, eta_r
        else:
            copies = torch.cat([thetas, thetas])

            def eta(z: torch.Tensor) -> torch.Tensor:
                return torch.cat([eta_r(z[:B]), eta_u(z[B:])])

        J_r, J_u = population_sums(
            hm.task, policy, copies, adversary, lambda nz: hm.step(eta, nz), hm.noise
        )
        return program.combine(J_r[:B].mean(-1), J_u[-B:].mean(-1))

    return objective
