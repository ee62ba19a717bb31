"""Ground truth on the true f: the oracle pi* of eqn:opt, and exact grid solutions.

pi* solves max_pi min_pibar J_r(f, pi, pibar) s.t. min_pibar J_u(f, pi, pibar) >= b within a
policy class. The two inner minima may pick different adversaries (the paper's point), so
the gradient oracle keeps two adversaries, one per objective, and a penalty lam_o on the
constraint. It plays on two time scales: ``inner`` adversary steps per policy step, so the
policy follows (by Danskin's theorem) the gradient of its robust objective at the current
best responses. Its answer is then re-evaluated by best responses with restarts. For affine
classes of 1-2 parameters, the grid solver evaluates every (agent, adversary) pair of a
parameter grid at once and solves both minima and the constrained maximum exactly on it.
Several solves of different seeds are compared on fresh noise by
[`best_of_solves`][gp_rhc.oracles.best_of_solves] (``ledger.oracle_solves``).
"""

from __future__ import annotations

import copy
import itertools
import math
from dataclasses import dataclass

import torch

from gp_rhc.evolution import ESAscent, population_sums
from gp_rhc.hallucination import CommonNoise, Estimate, rollout_sums, true_step
from gp_rhc.policies import AffinePolicy, BoxPolicy, Population
from gp_rhc.solvers import Player, best_responses, check_program, play_round, rectified
from gp_rhc.validation import require_float, require_int

#: robust J_u >= b - FEASIBILITY_TOLERANCE counts as feasible (the oracle's solves, the
#: ledger's regret causes and the dominance check alike)
FEASIBILITY_TOLERANCE = 1e-6


def mean_model_task(task, model):
    """A copy of ``task`` whose f is a GP's posterior mean, f(s, a, abar) = s + mu(z), so
    that the oracle's solve runs as if the model's mean were the world (certainty
    equivalence). Its reward, utility, boxes, starts and noise are the task's.

    Args:
        task: the task.
        model: a model with ``posterior_mean(z)``, z [..., input_dim] -> [..., state_dim]
            ([`ExactGPModel.posterior_mean`][gp_rhc.models.exact.ExactGPModel.posterior_mean]).

    Raises:
        ValueError: the model has no ``posterior_mean``.
    """
    if not callable(getattr(model, "posterior_mean", None)):
        raise ValueError(
            f"the mean-model task needs a model with posterior_mean (model.kind = "
            f"'exact'); {type(model).__name__} has none"
        )
    twin = copy.copy(task)

    def f(s, a, abar):
        return s + model.posterior_mean(torch.cat([s, a, abar], -1))

    twin.f = f
    return twin


@dataclass
class Oracle:
    """pi* with its robust reward and utility (best responses) and a feasibility flag.

    Attributes:
        policy: pi* itself.
        robust_reward: min_pibar J_r(f, pi*, .) by best responses (an estimate with its
            standard error over the common noise).
        robust_utility: min_pibar J_u(f, pi*, .), its own minimiser.
        feasible: robust_utility >= b (up to the tolerance). When False, pi* is the least
            infeasible candidate and regret is measured against it: say so.
        b: the threshold.
        source: where pi* came from: "gradient" (the two-time-scale solve) or "grid"
            (the exact parameter-grid solution, refined locally).
        unconstrained_reward: the largest robust reward of any scored candidate, feasible
            or not: a lower bound on max_pi min_pibar J_r. Far above ``robust_reward``
            means the constraint binds.
        max_utility: the largest robust utility of any scored candidate: b is feasible
            with margin ``max_utility - b``.
        candidates: how many candidates were scored.
    """

    policy: BoxPolicy
    robust_reward: Estimate
    robust_utility: Estimate
    feasible: bool
    b: float
    source: str = "gradient"
    unconstrained_reward: float = math.nan
    max_utility: float = math.nan
    candidates: int = 1

    def record(self) -> dict:
        """The fields an oracle record (``oracle.pt``) keeps of this solve: robust
        reward and utility (values), ``feasible``, ``b``, ``source``,
        ``unconstrained_reward``, ``max_robust_utility``, ``candidates`` and ``policy``
        (its state dict)."""
        return {
            "robust_reward": float(self.robust_reward.value),
            "robust_utility": float(self.robust_utility.value),
            "feasible": self.feasible,
            "b": self.b,
            "source": self.source,
            "unconstrained_reward": self.unconstrained_reward,
            "max_robust_utility": self.max_utility,
            "candidates": self.candidates,
            "policy": self.policy.state_dict(),
        }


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
    tolerance: float = FEASIBILITY_TOLERANCE,
    generator: torch.Generator | None = None,
    grid_points: int = 17,
    es_rounds: int = 0,
    score_iters: int = 200,
) -> Oracle:
    """The oracle pi* for eqn:opt in the class of ``policy`` on the true f.

    ``restarts`` agents (``policy`` itself and random N(0, spread^2) draws), each with its
    own pibar_r and pibar_u (started wide, N(0, spread^2)), play in one batched rollout:
    every agent ascends its own J_r(pi, pibar_r) - penalty [b - J_u(pi, pibar_u)]_+ one step
    after ``inner`` steps of its adversaries (pibar_r descending J_r, pibar_u descending
    J_u). Where both classes are affine with at most 2 parameters and ``grid_points > 0``,
    the exact grid solution ([`grid_candidates`][gp_rhc.oracles.grid_candidates]: ``grid_points``
    values per
    parameter on [-4, 4], refined locally) adds its best candidates, and the best
    responses also start from each candidate's best grid adversary. Every candidate is then
    scored by best responses
    with restarts and saturated-corner starts: the feasible one (robust J_u >= b -
    tolerance) of largest robust reward wins, else the least infeasible. ``es_rounds > 0``
    adds the candidates of [`es_candidates`][gp_rhc.oracles.es_candidates] (the
    evolution planner's method on the true f; vectorised classes only). ``score_iters``:
    the scoring best responses' gradient steps.
    """
    check_program(task, penalty, b)
    gen = generator or torch.Generator().manual_seed(0)
    K = require_int("restarts", restarts)
    agents = Population(policy, K, gen, spread)
    adv_r = Population(adversary, K, gen, spread, keep=0)
    adv_u = Population(adversary, K, gen, spread, keep=0)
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
    members = [agents.member(k) for k in range(K)]
    sources = ["gradient"] * K
    if grid_points and grid_applies(policy, adversary):
        extra = grid_candidates(task, policy, adversary, b, noise, grid_points)
        members += [_with_vector(policy, th) for th in extra]
        sources += ["grid"] * len(extra)
    if es_rounds:
        extra = es_candidates(task, policy, adversary, b, noise, penalty, es_rounds, inner, gen)
        members += [_with_vector(policy, th) for th in extra]
        sources += ["evolution"] * len(extra)
    return score_candidates(
        task,
        members,
        adversary,
        b,
        noise,
        sources,
        br_restarts,
        gen,
        tolerance,
        grid_points,
        score_iters,
    )


def es_candidates(
    task,
    policy: BoxPolicy,
    adversary: BoxPolicy,
    b: float,
    noise: CommonNoise,
    penalty: float,
    rounds: int,
    inner: int = 2,
    generator: torch.Generator | None = None,
    starts: int = 4,
    pairs: int = 16,
    lr: float = 0.1,
) -> list[torch.Tensor]:
    """Agents for eqn:opt by evolution strategies on the true f, [P] each.

    From ``policy`` and ``starts - 1`` random agents: ``rounds`` rounds of one antithetic
    ES step ([`ESAscent`][gp_rhc.evolution.ESAscent]) of the agent on J_r(pi, pibar_r) -
    penalty [b - J_u(pi, pibar_u)]_+, then ``inner`` gradient steps of its two
    adversaries (pibar_r descending J_r, pibar_u descending J_u, started wide as in
    [`oracle_pi_star`][gp_rhc.oracles.oracle_pi_star]). Each start's final agent is a
    candidate; the scoring by best responses decides. A local method: on the binding
    3-step RKHS world of the tests, 3 of 4 seeds reach the exact grid solution within
    0.01 and one stops 0.07 below it.
    """
    gen = generator or torch.Generator().manual_seed(0)
    step_of = lambda nz: true_step(task, nz)  # noqa: E731
    out = []
    for k in range(require_int("starts", starts)):
        agent = copy.deepcopy(policy) if k == 0 else copy.deepcopy(policy).randomize(gen)
        adv_r = copy.deepcopy(adversary).randomize(gen, 4.0)
        adv_u = copy.deepcopy(adversary).randomize(gen, 4.0)
        players = [Player("adv_r", adv_r, "J_r", -1, lr), Player("adv_u", adv_u, "J_u", -1, lr)]

        def objectives(agent=agent, adv_r=adv_r, adv_u=adv_u):
            J_r, _ = rollout_sums(task, agent, adv_r, true_step(task, noise), noise)
            _, J_u = rollout_sums(task, agent, adv_u, true_step(task, noise), noise)
            return {"J_r": J_r.mean(), "J_u": J_u.mean()}

        def objective(thetas, adv_r=adv_r, adv_u=adv_u):
            J_r, _ = population_sums(task, policy, thetas, adv_r, step_of, noise)
            _, J_u = population_sums(task, policy, thetas, adv_u, step_of, noise)
            return rectified(J_r.mean(-1), J_u.mean(-1), penalty, b)

        es = ESAscent(agent.vector(), gen, pairs=pairs)
        for _ in range(require_int("rounds", rounds)):
            es.step(objective)
            agent.set_vector(es.theta)
            for _ in range(inner):
                play_round(players, objectives())
        out.append(es.theta.clone())
    return out


def _with_vector(policy: BoxPolicy, theta: torch.Tensor) -> BoxPolicy:
    out = copy.deepcopy(policy)
    out.set_vector(theta)
    return out


def score_candidates(
    task,
    candidates: list[BoxPolicy],
    adversary: BoxPolicy,
    b: float,
    noise: CommonNoise,
    sources: list[str] | None = None,
    br_restarts: int = 6,
    generator: torch.Generator | None = None,
    tolerance: float = FEASIBILITY_TOLERANCE,
    grid_points: int = 0,
    iters: int = 200,
    margin: float = 0.0,
) -> Oracle:
    """Score every candidate agent by best responses (J_r and J_u, one batch each, of
    ``iters`` gradient steps) and return the best as an [`Oracle`][gp_rhc.oracles.Oracle]:
    the feasible one of largest robust reward, else the least infeasible. ``sources``
    names where each candidate came from. With ``margin`` = m > 0 a candidate counts as
    feasible only when its robust J_u less m standard errors still meets b (choice 65)."""
    require_float("margin", margin, low=0.0)
    pop = Population.of(candidates)
    kw = dict(restarts=br_restarts, generator=generator, grid_points=grid_points, iters=iters)
    R, _ = best_responses(task, pop, adversary, "J_r", noise, **kw)
    U, _ = best_responses(task, pop, adversary, "J_u", noise, **kw)
    sources = sources or ["given"] * len(candidates)
    best: Oracle | None = None
    for k, cand in enumerate(candidates):
        slack = margin * U[k].se if margin else 0.0  # se is NaN for one sequence
        feasible = float(U[k].value) - slack >= b - tolerance
        o = Oracle(copy.deepcopy(cand), R[k], U[k], feasible, b, sources[k])
        if best is None or _better(o, best):
            best = o
    best.unconstrained_reward = max(float(r.value) for r in R)
    best.max_utility = max(float(u.value) for u in U)
    best.candidates = len(candidates)
    return best


def best_of_solves(
    task,
    solves: list[Oracle],
    sources: list[str],
    adversary: BoxPolicy,
    b: float,
    noise: CommonNoise,
    br_restarts: int = 6,
    generator: torch.Generator | None = None,
    grid_points: int = 0,
) -> Oracle:
    """pi* as the best of independent solves of eqn:opt (theory/README.md choice 60).

    Each solve picked its answer on its own noise, so their values are not comparable:
    the answers are scored again together, by the same best responses on one fresh
    ``noise`` ([`score_candidates`][gp_rhc.oracles.score_candidates]), and the feasible one
    of largest robust reward wins, else the least infeasible. Its ``unconstrained_reward``
    and ``max_utility`` are the largest over the solves and this scoring, ``candidates``
    the solves' candidates in all.

    Args:
        solves: the k solves' answers.
        sources: a name per solve (where the winner came from, e.g. its seed).
        noise: the noise the answers are compared on, drawn for this comparison only.
    """
    best = score_candidates(
        task,
        [o.policy for o in solves],
        adversary,
        b,
        noise,
        sources,
        br_restarts,
        generator,
        grid_points=grid_points,
    )
    best.unconstrained_reward = max(
        best.unconstrained_reward, *(o.unconstrained_reward for o in solves)
    )
    best.max_utility = max(best.max_utility, *(o.max_utility for o in solves))
    best.candidates = sum(o.candidates for o in solves)
    return best


def polish_pi_star(
    task,
    start: Oracle,
    adversary: BoxPolicy,
    noise: CommonNoise,
    rounds: int,
    candidates: int = 16,
    step: float = 0.5,
    br_iters: int = 100,
    br_restarts: int = 4,
    generator: torch.Generator | None = None,
    grid_points: int = 0,
    margin: float = 0.0,
) -> Oracle:
    """pi* refined by local search on the ledger's own objective (theory/README.md
    choice 65).

    A solve's gradient play ends where its two-time-scale dynamics end, not at the best
    robust value: on the Pendulum (H = 20) it can leave a near-optimal start for a worse
    agent. This search climbs min_pibar J_r subject to min_pibar J_u >= b, as the ledger
    measures them (best responses of ``br_iters`` steps and ``br_restarts`` starts). Each
    round draws ``candidates`` agents theta + sigma N(0, I) around the incumbent theta and
    scores them together with the incumbent on ``noise`` (one batch: common noise and
    starts); the best by the oracle's rule (feasible and largest robust reward, else least
    infeasible) becomes the incumbent. sigma starts at ``step``, grows by 1.5 after a move
    and halves after a round the incumbent won (the search stops below 1e-4 ``step``): a
    (1 + lambda) evolution strategy with a success rule. The incumbent is always scored,
    so on ``noise`` the answer is never worse than ``start.policy`` (up to the best
    responses' own randomness).

    Args:
        start: the solve to refine (its policy is the first incumbent).
        noise: the noise every round scores on, fixed over the rounds.
        rounds: rounds of search (0 returns ``start`` scored on ``noise``).
        candidates: agents drawn a round.
        step: the first round's standard deviation, in parameter units.
        margin: standard errors of robust J_u kept above b: a candidate is feasible only
            when J_u - margin se >= b on ``noise``. At a binding constraint the search
            otherwise ends on b itself, where fresh noise can put it below b.

    Returns:
        The final incumbent as an [`Oracle`][gp_rhc.oracles.Oracle], scored in the last
        round (``feasible``: robust J_u >= b, without the margin); ``unconstrained_reward``
        and ``max_utility`` are the largest of ``start``'s and of every round's,
        ``candidates`` adds the agents scored, and ``source`` is ``start.source`` +
        ", polished".
    """
    gen = generator or torch.Generator().manual_seed(0)
    P = require_int("candidates", candidates)
    best_scale = 1e-4 * step  # below this the search has converged

    def score(members: list[BoxPolicy]) -> Oracle:
        sources = ["incumbent"] + ["search"] * (len(members) - 1)
        return score_candidates(
            task,
            members,
            adversary,
            start.b,
            noise,
            sources,
            br_restarts,
            gen,
            FEASIBILITY_TOLERANCE,
            grid_points,
            br_iters,
            margin,
        )

    best = score([start.policy])
    unconstrained, utility, scored = start.unconstrained_reward, start.max_utility, 0
    sigma = float(step)
    for _ in range(require_int("rounds", rounds, 0)):
        theta = best.policy.vector()
        draws = theta + sigma * torch.randn(P, theta.numel(), generator=gen, dtype=theta.dtype)
        o = score([best.policy] + [_with_vector(best.policy, th) for th in draws])
        unconstrained = _largest(unconstrained, o.unconstrained_reward)
        utility = _largest(utility, o.max_utility)
        scored += P
        sigma = sigma * 0.5 if o.source == "incumbent" else sigma * 1.5
        best = o
        if sigma < best_scale:
            break
    best.source = f"{start.source}, polished"
    # the flag is b itself, no margin
    best.feasible = float(best.robust_utility.value) >= start.b - FEASIBILITY_TOLERANCE
    best.unconstrained_reward = _largest(unconstrained, best.unconstrained_reward)
    best.max_utility = _largest(utility, best.max_utility)
    best.candidates = start.candidates + scored
    return best


def _largest(*values: float) -> float:
    """The largest of ``values`` that is not NaN (NaN if all are)."""
    return max((v for v in values if not math.isnan(v)), default=math.nan)


def grid_applies(policy: BoxPolicy, adversary: BoxPolicy) -> bool:
    """True when both classes are affine with at most 2 parameters (the exact grid)."""
    return all(isinstance(p, AffinePolicy) and p.vector().numel() <= 2 for p in (policy, adversary))


def grid_candidates(
    task,
    policy: AffinePolicy,
    adversary: AffinePolicy,
    b: float,
    noise: CommonNoise,
    points: int = 17,
    top: int = 4,
    fine_points: int = 9,
) -> list[torch.Tensor]:
    """The best agent parameters of the exact grid solution of eqn:opt, refined locally.

    A grid of ``points`` values per parameter on [-4, 4] for both players; both inner
    minima and the constrained maximum are solved exactly on it
    ([`GridSolution`][gp_rhc.oracles.GridSolution]).
    Around its pi*, a second grid of ``fine_points`` values per parameter spans one coarse
    step either side.
    Returns the ``top`` agents of each grid (feasible ones by robust reward first, then
    the rest by robust utility) and the coarse grid's 2 agents of largest robust reward
    whatever their utility (so that the unconstrained optimum is among the candidates and
    the binding gap is measured), [P] each: candidates for
    [`score_candidates`][gp_rhc.oracles.score_candidates], whose best responses can only
    lower the grid's inner minima.
    """
    values = torch.linspace(-4.0, 4.0, points, dtype=torch.float64)
    adv_thetas = parameter_grid(adversary, values)
    coarse = grid_solution(
        task, policy, adversary, parameter_grid(policy, values), adv_thetas, noise
    )
    i, *_ = coarse.oracle(b)
    step = float(values[1] - values[0])
    local = torch.linspace(-step, step, fine_points, dtype=torch.float64)
    fine_thetas = coarse.agent_thetas[i] + parameter_grid(policy, local)
    fine = grid_solution(task, policy, adversary, fine_thetas, adv_thetas, noise)
    out = []
    for g in (coarse, fine):
        feasible = g.robust_utility >= b
        score = torch.where(feasible, g.robust_reward + 1e6, g.robust_utility)
        out += [g.agent_thetas[j] for j in score.argsort(descending=True)[:top].tolist()]
    free = coarse.robust_reward.argsort(descending=True)[:2].tolist()
    return out + [coarse.agent_thetas[j] for j in free]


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
    chunk: int = 5000,
) -> GridSolution:
    """J_r and J_u on the true f for every (agent, adversary) parameter pair.

    Args:
        agent_thetas: [Ka, Pa] agent parameters; adversary_thetas: [Kb, Pb].
        noise: the common noise (n sequences), the same for every pair.
        chunk: pairs per batched rollout (smaller batches stay in cache: about 2x faster
            than one batch of 83,521 pairs).

    Returns:
        The [`GridSolution`][gp_rhc.oracles.GridSolution] with J_r, J_u [Ka, Kb] (means over the
        noise).
    """
    Ka, Kb = len(agent_thetas), len(adversary_thetas)
    step = max(1, chunk // Kb)  # agents per batch
    J_r, J_u = [], []
    for lo in range(0, Ka, step):
        part = agent_thetas[lo : lo + step]
        th_a = part.repeat_interleave(Kb, 0)  # [k*Kb, Pa]
        th_b = adversary_thetas.repeat(len(part), 1)
        batch = noise.stacked(len(th_a))
        with torch.no_grad():
            r, u = rollout_sums(
                task,
                lambda s, th=th_a: policy.evaluate(th, s),
                lambda s, th=th_b: adversary.evaluate(th, s),
                true_step(task, batch),
                batch,
            )
        J_r.append(r.mean(-1).reshape(len(part), Kb))
        J_u.append(u.mean(-1).reshape(len(part), Kb))
    return GridSolution(agent_thetas, adversary_thetas, torch.cat(J_r), torch.cat(J_u))
