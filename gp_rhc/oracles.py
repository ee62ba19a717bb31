"""Ground truth on the true f: the oracle pi* of eqn:opt, and exact grid solutions.

pi* solves max_pi min_pibar J_r(f, pi, pibar) s.t. min_pibar J_u(f, pi, pibar) >= b within a
policy class. The two inner minima may pick different adversaries (the paper's point), so
the gradient oracle keeps two adversaries, one per objective, and a penalty lam_o on the
constraint. It plays on two time scales: ``inner`` adversary steps per policy step, so the
policy follows (by Danskin's theorem) the gradient of its robust objective at the current
best responses. Its answer is then re-evaluated by best responses with restarts. For affine
classes of 1-2 parameters, the grid solver evaluates every (agent, adversary) pair of a
parameter grid at once and solves both minima and the constrained maximum exactly on it.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import torch

from gp_rhc.hallucination import CommonNoise, Estimate, rollout_sums, true_step
from gp_rhc.policies import AffinePolicy, BoxPolicy, Population
from gp_rhc.solvers import Player, best_responses, check_program, play_round, rectified
from gp_rhc.validation import require_int


@dataclass
class Oracle:
    """pi* with its robust reward and utility (best responses) and a feasibility flag."""

    policy: BoxPolicy
    robust_reward: Estimate
    robust_utility: Estimate
    feasible: bool
    b: float


def oracle_pi_star(
    task,
    policy: BoxPolicy,
    adversary: BoxPolicy,
    b: float,
    noise: CommonNoise,
    penalty: float = 5.0,
    iters: int = 200,
    inner: int = 2,
    restarts: int = 16,
    spread: float = 4.0,
    br_restarts: int = 6,
    lr: float = 0.1,
    tolerance: float = 1e-6,
    generator: torch.Generator | None = None,
) -> Oracle:
    """The oracle pi* for eqn:opt in the class of ``policy`` on the true f.

    ``restarts`` agents (``policy`` itself and random N(0, spread^2) draws), each with its
    own pibar_r and pibar_u, play in one batched rollout: every agent ascends its own
    J_r(pi, pibar_r) - penalty [b - J_u(pi, pibar_u)]_+ one step after ``inner`` steps of
    its adversaries (pibar_r descending J_r, pibar_u descending J_u). Every candidate is
    then scored by best responses with restarts: the feasible one (robust J_u >= b -
    tolerance) of largest robust reward wins, else the least infeasible.
    """
    check_program(task, penalty, b)
    gen = generator or torch.Generator().manual_seed(0)
    K = require_int("restarts", restarts)
    agents = Population(policy, K, gen, spread)
    adv_r, adv_u = Population(adversary, K), Population(adversary, K)
    batch = noise.stacked(2 * K)  # rollouts 0..K-1: agent k vs adv_r[k]; K..2K-1: vs adv_u[k]

    def adversaries(s: torch.Tensor) -> torch.Tensor:
        return torch.cat([adv_r(s[:K]), adv_u(s[K:])])

    def objectives():
        J_r, J_u = rollout_sums(task, agents, adversaries, true_step(task, batch), batch)
        J_r, J_u = J_r[:K].mean(-1), J_u[K:].mean(-1)  # [K] each
        L = rectified(J_r, J_u, penalty, b)
        return {"L": L.sum(), "J_r": J_r.sum(), "J_u": J_u.sum(), "each": L.detach()}

    inf = math.inf
    agent_players = [Player("policies", agents, "L", +1, lr, clip=inf)]
    adversary_players = [
        Player("adversaries_r", adv_r, "J_r", -1, 2 * lr, clip=inf),
        Player("adversaries_u", adv_u, "J_u", -1, 2 * lr, clip=inf),
    ]
    for _ in range(require_int("iters", iters)):
        for _ in range(inner):
            play_round(adversary_players, objectives())
        play_round(agent_players, objectives())
    kw = dict(restarts=br_restarts, generator=gen)
    R, _ = best_responses(task, agents, adversary, "J_r", noise, **kw)
    U, _ = best_responses(task, agents, adversary, "J_u", noise, **kw)
    best: Oracle | None = None
    for k in range(K):
        cand = Oracle(agents.member(k), R[k], U[k], float(U[k].value) >= b - tolerance, b)
        if best is None or _better(cand, best):
            best = cand
    return best


def _better(a: Oracle, b: Oracle) -> bool:
    if a.feasible != b.feasible:
        return a.feasible
    if not a.feasible:  # both infeasible: the smaller violation first
        return float(a.robust_utility.value) > float(b.robust_utility.value)
    return float(a.robust_reward.value) > float(b.robust_reward.value)


def parameter_grid(policy: AffinePolicy, values: torch.Tensor) -> torch.Tensor:
    """Every combination of ``values`` for each parameter of ``policy``: [k^P, P]."""
    P = policy.vector().numel()
    if P > 2:
        raise ValueError(f"grid solutions are for 1-2 parameter classes, this one has {P}")
    return torch.tensor(list(itertools.product(values.tolist(), repeat=P)), dtype=torch.float64)


@dataclass
class GridSolution:
    """J_r, J_u [Ka, Kb] over the grid and the exact solutions on it."""

    agent_thetas: torch.Tensor
    adversary_thetas: torch.Tensor
    J_r: torch.Tensor
    J_u: torch.Tensor

    @property
    def robust_reward(self) -> torch.Tensor:
        """min over adversaries of J_r, per agent parameter [Ka]."""
        return self.J_r.min(1).values

    @property
    def robust_utility(self) -> torch.Tensor:
        """min over adversaries of J_u, per agent parameter [Ka] (its own minimiser)."""
        return self.J_u.min(1).values

    def oracle(self, b: float) -> tuple[int, float, float, bool]:
        """(index, robust reward, robust utility, feasible) of the grid's pi* for eqn:opt."""
        feasible = self.robust_utility >= b
        if feasible.any():
            score = torch.where(feasible, self.robust_reward, torch.tensor(-torch.inf))
        else:
            score = self.robust_utility
        i = int(score.argmax())
        return i, float(self.robust_reward[i]), float(self.robust_utility[i]), bool(feasible.any())


def grid_solution(
    task,
    policy: AffinePolicy,
    adversary: AffinePolicy,
    agent_thetas: torch.Tensor,
    adversary_thetas: torch.Tensor,
    noise: CommonNoise,
) -> GridSolution:
    """J_r and J_u on the true f for every (agent, adversary) parameter pair, in one batch."""
    Ka, Kb = len(agent_thetas), len(adversary_thetas)
    th_a = agent_thetas.repeat_interleave(Kb, 0)  # [Ka*Kb, Pa]
    th_b = adversary_thetas.repeat(Ka, 1)
    batch = noise.stacked(Ka * Kb)
    with torch.no_grad():
        J_r, J_u = rollout_sums(
            task,
            lambda s: policy.evaluate(th_a, s),
            lambda s: adversary.evaluate(th_b, s),
            true_step(task, batch),
            batch,
        )
    return GridSolution(
        agent_thetas, adversary_thetas, J_r.mean(-1).reshape(Ka, Kb), J_u.mean(-1).reshape(Ka, Kb)
    )
