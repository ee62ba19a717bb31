"""Line 9 with the agent moved by evolution strategies, for long-horizon control tasks.

Still Algorithm 1: line 9 is max_pi min_pibar J_r^(o) - lam [b - J_u^(o)]_+ with the
optimistic etas (eqn:opt_def), line 10 is gradient play's (``planners.gradient``). What
changes is how the agent's parameters move. Each of ``rounds`` rounds

1. takes one antithetic-ES step of the agent ([`ESAscent`][gp_rhc.evolution.ESAscent])
   on L^(o)(., pibar, eta_r, eta_u) at the current adversary and etas, from objective
   values only: all 2 ``pairs`` + 1 agents in one batched hallucinated rollout
   ([`hallucinated_objective`][gp_rhc.evolution.hallucinated_objective]);
2. then plays ``inner_iters`` gradient steps of the inner program min_pibar max_eta L^(o)
   with the agent held (the adversary descends L, the etas ascend their objectives).

Why: on 200-step tasks the autograd gradient of the agent's objective through a sharp
utility is unreliable (``gp_rhc.evolution``; ``benchmarks/policy_search.py``), while
the adversary's and the etas' programs are short-range corrections that gradient play
handles. The agent must be of a vectorised class (affine or RBF).

``subset_size > 0`` puts a [`SubsetPosterior`][gp_rhc.models.planning.SubsetPosterior]
(the exact mean, the variance of a greedy data subset, never below the exact one) under
every planning rollout of the episode, lines 9 and 10; 0 plans on the model itself.
``subset_mean = true`` reads the mean from the subset too, its certified error folded
into the width (theory/README.md, choice 52): each rollout step then costs kernel rows
of |S| points instead of n + |S|.

``keep_best = true`` makes a plan never worse than its warm start by line 9's own
measure: ES ends at its last centre, and the objective moves between rounds (the
adversary and the etas step), so that centre can be worse than where the plan began.
Three candidates, the warm start, the round's centre that scored best against its own
round's players, and the last centre, are rescored on one footing by
[`select_restart`][gp_rhc.solvers.select_restart] (each against every candidate's
adversary and etas and a fresh best response of ``iters`` steps, so none wins because
its own adversary was weak; theory/README.md, choice 56); ``rescore_iters`` sets that
response's steps (by default line 10's ``iters``).

``fresh_noise = true`` draws new common noise (``particles`` start states and step noise)
for each ES round, its ES step and its inner steps alike; false plans every round on the
plan's one draw. Line 9's objective is an expectation over starts and noise: on one
draw of a few starts, 40 rounds a plan for many plans fit the agent to those starts
(theory/README.md, choice 57). Line 10 and the ``keep_best`` rescoring use the plan's
draw either way.

``eta_floor = true`` resets, after each round's inner steps, each line-9 eta that scores
below eta = 0 (the mean model) at the round's agent and adversary
([`floor_etas`][gp_rhc.solvers.floor_etas]; theory/README.md, choice 58): gradient ascent
of an eta through 200 steps can lower the very J it ascends, and line 9's "optimistic"
value is then below the mean model's. The ledger's ``line9_eta_floored`` counts the resets.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from types import SimpleNamespace

import torch

from gp_rhc.evolution import ESAscent, hallucinated_objective
from gp_rhc.hallucination import CommonNoise, HallucinatedModel
from gp_rhc.models.planning import SubsetPosterior
from gp_rhc.planners.base import PlanningProblem
from gp_rhc.planners.gradient import LINE10_COLUMNS, GradientPlayPlanner
from gp_rhc.solvers import floor_etas, select_restart, solve
from gp_rhc.validation import require_bool, require_float, require_int


class EvolutionPlanner(GradientPlayPlanner):
    """Lines 9 and 10 with the agent's step by antithetic ES (see the module docstring).

    Args:
        task, config, generator: as
            [`GradientPlayPlanner`][gp_rhc.planners.gradient.GradientPlayPlanner]
            (``config.lr`` is the inner players' step, ``config.iters`` line 10's).
        rounds: ES rounds of line 9 per episode.
        first_rounds: ES rounds of line 9 in this planner's first plan (0: ``rounds``):
            the agent starts there from its initial parameters (with a warm-up, on the
            random-play data D_0), and every later plan warm-starts from the one before.
        pairs: antithetic pairs per ES step.
        sigma: the ES perturbation scale (in parameter units).
        es_lr: the ES Adam step size.
        inner_iters: gradient steps of the adversary and the etas per round.
        subset_size: > 0: plan on the subset posterior of at most that many points.
        subset_tol: its stopping tolerance (relative variance left at the data).
        subset_mean: with ``subset_size``, the mean from the subset too (certified).
        keep_best: choose among the warm start, the best round's centre and the last
            centre by an unbiased rescoring (the module docstring); false: the last.
        rescore_iters: the steps of ``keep_best``'s fresh best response to each
            candidate (None: ``config.iters``, line 10's; 0: none, each candidate scored
            against the candidates' adversaries only). Needs ``keep_best``.
        fresh_noise: a new draw of common noise for each ES round (the module
            docstring); false: the plan's one draw for every round.
        eta_floor: reset each line-9 eta that scores below eta = 0 after each round
            (the module docstring).
    """

    rescore_iters: int | None = None  # the default, for planners pickled before the option

    def __init__(
        self,
        task,
        config,
        generator: torch.Generator,
        rounds: int = 30,
        first_rounds: int = 0,
        pairs: int = 8,
        sigma: float = 0.1,
        es_lr: float = 0.05,
        inner_iters: int = 2,
        subset_size: int = 0,
        subset_tol: float = 1e-3,
        subset_mean: bool = False,
        keep_best: bool = False,
        rescore_iters: int | None = None,
        fresh_noise: bool = False,
        eta_floor: bool = False,
    ) -> None:
        if config.policy not in ("affine", "rbf"):
            raise ValueError(
                f'config key `planner.policy`: planner.kind = "evolution" moves a vectorised '
                f'agent, "affine" or "rbf", not {config.policy!r}'
            )
        super().__init__(task, config, generator)
        self.rounds = require_int("planner.options.rounds", rounds)
        self.first_rounds = require_int("planner.options.first_rounds", first_rounds, minimum=0)
        self.pairs = require_int("planner.options.pairs", pairs)
        self.sigma = require_float("planner.options.sigma", sigma, low=0.0, low_open=True)
        self.es_lr = require_float("planner.options.es_lr", es_lr, low=0.0, low_open=True)
        self.inner_iters = require_int("planner.options.inner_iters", inner_iters, minimum=0)
        self.subset_size = require_int("planner.options.subset_size", subset_size, minimum=0)
        self.subset_tol = require_float("planner.options.subset_tol", subset_tol, low=0.0)
        self.subset_mean = require_bool("planner.options.subset_mean", subset_mean)
        if subset_mean and not self.subset_size:
            raise ValueError(
                "config key `planner.options.subset_mean`: true only with "
                f"`planner.options.subset_size` > 0; got subset_size = {self.subset_size}"
            )
        self.keep_best = require_bool("planner.options.keep_best", keep_best)
        if rescore_iters is not None:
            if not keep_best:
                raise ValueError(
                    "config key `planner.options.rescore_iters` sets keep_best's rescoring: "
                    "set `planner.options.keep_best = true` too, or drop it"
                )
            require_int("planner.options.rescore_iters", rescore_iters, minimum=0)
        self.rescore_iters = rescore_iters
        self.fresh_noise = require_bool("planner.options.fresh_noise", fresh_noise)
        self.eta_floor = require_bool("planner.options.eta_floor", eta_floor)
        self.generator = generator
        self.diagnostic_columns = (
            "line9_rounds",
            "line9_L",
            "line9_seconds",
            "line9_zero_gap",
            *(("line9_kept",) if keep_best else ()),
            *(("line9_eta_floored",) if eta_floor else ()),
            *LINE10_COLUMNS,
        )

    def posterior(self, problem: PlanningProblem):
        """The subset posterior of the problem's model (``subset_size > 0``), else the
        model."""
        if not self.subset_size:
            return problem.model
        return SubsetPosterior(
            problem.model, self.subset_size, self.subset_tol, self.subset_mean, problem.beta
        )

    def line9(self, program, hm: HallucinatedModel, policy, opponent, budget: dict) -> dict:
        """``rounds`` (``first_rounds`` in the first plan) of (one ES step of the agent,
        ``inner_iters`` gradient steps of the adversary and the etas with the agent
        held), in place."""
        t0 = time.perf_counter()
        rounds = self.first_rounds if self.plans == 0 and self.first_rounds else self.rounds
        etas = self.etas["line9"]
        eta_r, eta_u = program.eta_pair(etas)
        inner = dataclasses.replace(program, line=10)  # pi held: min_pibar max_eta L^(o)
        es = ESAscent(policy.vector(), self.generator, self.pairs, self.sigma, self.es_lr)
        warm = best = self.snapshot(policy, opponent, etas) if self.keep_best else None
        best_value, plan_noise, floored = -math.inf, hm.noise, 0
        for _ in range(rounds):
            if self.fresh_noise:
                hm.noise = CommonNoise.draw(self.task, plan_noise.n, self.generator)
            value = es.step(hallucinated_objective(hm, policy, opponent, eta_r, eta_u, program))
            if self.keep_best and value > best_value:  # the step left the players as they were
                best, best_value = self.snapshot(policy, opponent, etas), value
            policy.set_vector(es.theta)
            inner_result = None
            if self.inner_iters:
                inner_result = solve(
                    inner,
                    hm,
                    policy,
                    opponent,
                    etas,
                    iters=self.inner_iters,
                    lr=budget["lr"],
                    tol=0.0,
                )
            if self.eta_floor and not hm.mean_only:
                now = inner_result.values if inner_result else None  # at these players
                floored += floor_etas(hm, policy, opponent, etas, program, now)
        hm.noise = plan_noise
        diagnostics = {"line9_rounds": es.iterations}
        if self.eta_floor:
            diagnostics["line9_eta_floored"] = float(floored)
        if self.keep_best:
            candidates = [warm, best, self.snapshot(policy, opponent, etas)]
            runs = [(SimpleNamespace(objective=math.nan), candidate) for candidate in candidates]
            winner, (pi, adv, et) = select_restart(
                hm, runs, program, budget["lr"], self.fresh_iters()
            )
            policy.set_vector(pi.vector())
            opponent.load_state_dict(adv.state_dict())
            for name, eta in etas.items():
                eta.load_state_dict(et[name].state_dict())
            value = winner.objective  # select_restart wrote the winner's score
            diagnostics["line9_kept"] = float(
                next(k for k, c in enumerate(candidates) if c[0] is pi)
            )
        else:
            final = hallucinated_objective(hm, policy, opponent, eta_r, eta_u, program)
            with torch.no_grad():
                value = float(final(policy.vector()[None])[0])
        diagnostics.update(line9_L=value, line9_seconds=time.perf_counter() - t0)
        return diagnostics

    def fresh_iters(self) -> int:
        """The steps of ``keep_best``'s fresh best responses: ``rescore_iters``, else line
        10's ``iters``."""
        return self.config.iters if self.rescore_iters is None else self.rescore_iters

    @staticmethod
    def snapshot(policy, opponent, etas: dict) -> tuple:
        """Copies of (the agent, the adversary, the etas), a candidate for ``keep_best``."""
        return copy.deepcopy(policy), copy.deepcopy(opponent), copy.deepcopy(etas)
