"""Ground truth on the true f: the oracle pi* of eqn:opt, and exact grid solutions.

pi* solves max_pi min_pibar J_r(f, pi, pibar) s.t. min_pibar J_u(f, pi, pibar) >= b within a
policy class. The two inner minima may pick different adversaries (the paper's point), so
the gradient oracle keeps two adversaries, one per objective, and a penalty lam_o on the
constraint; its answer is then re-evaluated by best responses with restarts. For affine
classes of 1-2 parameters, the grid solver evaluates every (agent, adversary) pair of a
parameter grid at once and solves both minima and the constrained maximum exactly on it.
"""

from __future__ import annotations

import copy
import itertools
from dataclasses import dataclass

import torch

from gp_rhc.hallucination import CommonNoise, Estimate, true_J, true_step, rollout_sums
from gp_rhc.policies import AffinePolicy, BoxPolicy
from gp_rhc.solvers import Player, best_response, check_program, gradient_play, rectified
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
    penalty: float = 100.0,
    iters: int = 300,
    restarts: int = 3,
    br_restarts: int = 3,
    lr: float = 0.05,
    tolerance: float = 1e-6,
    generator: torch.Generator | None = None,
) -> Oracle:
    """The oracle pi* for eqn:opt in the class of ``policy`` on the true f.

    Each restart plays pi (ascending J_r(pi, pibar_r) - penalty [b - J_u(pi, pibar_u)]_+)
    against pibar_r (descending J_r) and pibar_u (descending J_u); the result is scored by
    best responses; feasible answers (robust J_u >= b - tolerance) beat infeasible ones,
    then the larger robust reward wins.
    """
    check_program(task, penalty, b)
    gen = generator or torch.Generator().manual_seed(0)
    best: Oracle | None = None
    for r in range(require_int("restarts", restarts)):
        pi, adv_r, adv_u = (copy.deepcopy(p) for p in (policy, adversary, adversary))
        if r > 0:
            pi.randomize(gen)

        def objectives(pi=pi, adv_r=adv_r, adv_u=adv_u):
            J_r, _ = true_J(task, pi, adv_r, noise)
            _, J_u = true_J(task, pi, adv_u, noise)
            L = rectified(J_r.value, J_u.value, penalty, b)
            return {"L": L, "J_r": J_r.value, "J_u": J_u.value}

        players = [Player("policy", pi, "L", +1, lr), Player("adversary_r", adv_r, "J_r", -1, lr),
                   Player("adversary_u", adv_u, "J_u", -1, lr)]
        gradient_play(players, objectives, "L", iters)
        R, _ = best_response(task, pi, adv_r, "J_r", noise, restarts=br_restarts, generator=gen)
        U, _ = best_response(task, pi, adv_u, "J_u", noise, restarts=br_restarts, generator=gen)
        cand = Oracle(pi, R, U, float(U.value) >= b - tolerance, b)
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
    Ka, Kb, n = len(agent_thetas), len(adversary_thetas), noise.n
    th_a = agent_thetas.repeat_interleave(Kb, 0)  # [Ka*Kb, Pa]
    th_b = adversary_thetas.repeat(Ka, 1)
    batch = CommonNoise(noise.s0.expand(Ka * Kb, n, task.state_dim), noise.steps)
    with torch.no_grad():
        J_r, J_u = rollout_sums(
            task,
            lambda s: policy.evaluate(th_a, s),
            lambda s: adversary.evaluate(th_b, s),
            true_step(task, batch),
            batch,
        )
    return GridSolution(agent_thetas, adversary_thetas, J_r.mean(-1).reshape(Ka, Kb),
                        J_u.mean(-1).reshape(Ka, Kb))
