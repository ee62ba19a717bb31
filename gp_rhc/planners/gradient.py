"""Lines 9 and 10 by simultaneous gradient play ([`gp_rhc.solvers`][gp_rhc.solvers]).

The planner owns the hallucination policies (eta^(o) for line 9, eta^(p) for line 10) and
warm-starts them, like the played pair, from the previous episode's solution.
"""

from __future__ import annotations

import copy
import math
import time

import torch

from gp_rhc.hallucination import CommonNoise, HallucinatedModel
from gp_rhc.oracles import mean_model_task, oracle_pi_star
from gp_rhc.planners.base import PlanningProblem, PlanResult
from gp_rhc.policies import BoxPolicy, adversary_policy, eta_policy
from gp_rhc.solvers import evaluator, line9, line10, restart_scores, solve
from gp_rhc.validation import require_bool, require_choice, require_float, require_int

INIT_SCALE = 0.1  # the scale of the etas' random initial parameters
TIE_METHODS = ("gradient", "oracle")  # how the tie-break's mean-model candidate is solved
TIE_ETAS = ("line9", "mean")  # the etas the candidate is scored with (choices 61 and 64)
TIE_COLUMNS = ("line9_tie_gap", "line9_tie_tol", "line9_tie_break")
# the ledger columns of line 10 and the plan's time, which every planner on this base shares
LINE10_COLUMNS = ("line10_iters", "line10_L", "plan_seconds")


class GradientPlayPlanner:
    """Gradient play on the hallucinated model, with the ``[planner]`` budget.

    Args:
        task: the task.
        config: the ``[planner]`` section ([`PlannerConfig`][gp_rhc.config.PlannerConfig]):
            ``iters``, ``lr``, ``particles``, ``restarts``, ``eta_mode``.
        generator: draws the etas' small random initial parameters (all-zero policies
            sit on a saddle of symmetric tasks, where every gradient vanishes).
        exact_every: > 0: every that many solves, measure line 9's solve error against
            the exact planner on the same model (``line9_solve_error``; 1-D tasks and
            affine policies only). 0: never.
        exact_options: the exact planner's options for that measurement.
        tie_break: > 0: break line 9's near-ties by the mean model (``tie_break``'s
            method; theory/README.md, choice 61), with tolerance ``tie_break`` H / sqrt(t)
            in plan t. 0: play line 9's solution, as Algorithm 1 reads.
        tie_break_iters: the mean-model candidate's gradient steps a plan (0: line 9's
            ``iters``). Needs ``tie_break``.
        tie_break_carry: the candidate starts each plan from its own previous solution
            (kept across plans, and in the checkpoint) instead of from the played pair's
            warm start, so its solve accumulates over the run. Needs ``tie_break``.
        tie_break_method: how the candidate is solved on the GP's mean: ``"gradient"``
            (line 9's program by gradient play) or ``"oracle"`` (the oracle's method,
            [`oracle_pi_star`][gp_rhc.oracles.oracle_pi_star], on the mean-model task;
            theory/README.md, choice 63). Needs ``tie_break``.
        tie_break_restarts: the oracle method's restarts (0: the planner's
            ``restarts``). Needs ``tie_break_method = "oracle"``.
        tie_break_etas: the etas the candidate brings to the scoring: ``"line9"``
            (copies of line 9's, choice 61) or ``"mean"`` (zero etas: the mean model it
            was solved on, a lower bound on its J^(o); theory/README.md, choice 64).
            Needs ``tie_break``.
    """

    diagnostic_columns = ("line9_iters", "line9_L", "line9_zero_gap", *LINE10_COLUMNS)
    # defaults for planners pickled before these options
    tie_iters, tie_carry, tie_method, tie_restarts, tie_etas = 0, False, "gradient", 0, "line9"
    candidate: tuple[BoxPolicy, BoxPolicy] | None = None  # carried across plans

    def __init__(
        self,
        task,
        config,
        generator: torch.Generator,
        exact_every: int = 0,
        exact_options: dict | None = None,
        tie_break: float = 0.0,
        tie_break_iters: int = 0,
        tie_break_carry: bool = False,
        tie_break_method: str = "gradient",
        tie_break_restarts: int = 0,
        tie_break_etas: str = "line9",
    ) -> None:
        self.task, self.config = task, config
        self.exact_every = require_int("planner.options.exact_every", exact_every, minimum=0)
        self.tie_tol = require_float("planner.options.tie_break", tie_break, low=0.0)
        self.tie_iters = require_int("planner.options.tie_break_iters", tie_break_iters, 0)
        self.tie_carry = require_bool("planner.options.tie_break_carry", tie_break_carry)
        self.tie_method = require_choice(
            "planner.options.tie_break_method", tie_break_method, TIE_METHODS
        )
        self.tie_etas = require_choice("planner.options.tie_break_etas", tie_break_etas, TIE_ETAS)
        self.tie_restarts = require_int("planner.options.tie_break_restarts", tie_break_restarts, 0)
        shaped = self.tie_iters or self.tie_carry or self.tie_method != "gradient"
        shaped = shaped or self.tie_etas != "line9"
        if (shaped or self.tie_restarts) and not self.tie_tol:
            raise ValueError(
                "planner.options.tie_break_iters, tie_break_carry, tie_break_method, "
                "tie_break_restarts and tie_break_etas shape the tie-break's candidate: set "
                "planner.options.tie_break > 0 too, or drop them"
            )
        if self.tie_restarts and self.tie_method != "oracle":
            raise ValueError(
                "`planner.options.tie_break_restarts` counts the oracle method's restarts: "
                'set planner.options.tie_break_method = "oracle" too, or drop it'
            )
        if self.tie_tol:
            self.diagnostic_columns = (*self.diagnostic_columns, *TIE_COLUMNS)
        self.exact = None
        self.plans = 0
        if self.exact_every:  # the solve error against the exact planner, every k-th solve
            from gp_rhc.planners.exact import ExactPlanner

            self.exact = ExactPlanner(task, config, None, **(exact_options or {}))
            self.diagnostic_columns = (*self.diagnostic_columns, "line9_solve_error")
        names = ["eta"] if config.eta_mode == "joint" else ["eta_r", "eta_u"]
        self.etas = {line: {k: eta_policy(task) for k in names} for line in ("line9", "line10")}
        for line in ("line9", "line10"):
            for eta in self.etas[line].values():
                eta.randomize(generator, INIT_SCALE)
        self.no_adversary = adversary_policy(task)  # zero parameters: the box's centre

    def hallucination(self) -> dict[str, dict[str, BoxPolicy]]:
        """The etas of lines 9 and 10 (the warm starts of the next solve)."""
        return self.etas

    def plan(self, problem: PlanningProblem, policy: BoxPolicy, adversary: BoxPolicy) -> PlanResult:
        """Line 9 then line 10 on one draw of common noise (see the module docstring).

        ``plan_seconds`` in the diagnostics is the whole plan's wall time (lines 9 and 10,
        the tie-break and the solve error included): issue 15's per-episode planning time.
        """
        t0 = time.perf_counter()
        c, v = self.config, problem.variant
        noise = CommonNoise.draw(self.task, c.particles, problem.generator)
        hm = HallucinatedModel(
            self.task,
            self.posterior(problem),
            problem.beta,
            noise,
            mean_only=not v.hallucinate,
        )
        budget = dict(iters=c.iters, lr=c.lr, restarts=c.restarts, generator=problem.generator)
        program9, opponent = self.line9_program(problem, adversary)
        start = (copy.deepcopy(policy), copy.deepcopy(opponent)) if self.tie_tol else None
        diagnostics = self.line9(program9, hm, policy, opponent, budget)
        if self.tie_tol:
            diagnostics.update(self.tie_break(program9, hm, policy, opponent, start, budget))
        diagnostics["line9_zero_gap"] = self.zero_gap(program9, hm, policy, opponent)
        program10 = line10(problem.weight, problem.b, v.objective, c.eta_mode, one_pass=c.one_pass)
        r10 = solve(program10, hm, policy, adversary, self.etas["line10"], **budget)
        diagnostics.update(line10_iters=r10.iterations, line10_L=r10.objective)
        if hm.model is not problem.model:
            diagnostics.update(hm.model.diagnostics())
        self.plans += 1
        if self.exact is not None:
            diagnostics["line9_solve_error"] = math.nan
            if self.plans % self.exact_every == 0:
                diagnostics["line9_solve_error"] = self.solve_error(problem, policy)
        diagnostics["plan_seconds"] = time.perf_counter() - t0
        return PlanResult(policy, adversary, self.etas, diagnostics)

    def line9_program(self, problem: PlanningProblem, adversary: BoxPolicy):
        """Line 9's program for the problem's variant, and the adversary it is played
        against (``adversary``, or the box's centre for a variant without one in line 9)."""
        v = problem.variant
        program = line9(
            problem.weight,
            problem.b,
            v.objective,
            self.config.eta_mode,
            v.line9_eta_sense,
            v.line9_adversary,
            self.config.one_pass,
        )
        return program, adversary if v.line9_adversary else self.no_adversary

    def posterior(self, problem: PlanningProblem):
        """The posterior the planning rollouts query: the problem's model itself (a
        subclass may put a cheaper one in its place)."""
        return problem.model

    def line9(self, program, hm: HallucinatedModel, policy, opponent, budget: dict) -> dict:
        """Line 9 by gradient play, in place; its ledger columns."""
        r9 = solve(program, hm, policy, opponent, self.etas["line9"], **budget)
        return {"line9_iters": r9.iterations, "line9_L": r9.objective}

    def tie_break(
        self, program, hm: HallucinatedModel, policy: BoxPolicy, opponent, start, budget: dict
    ) -> dict:
        """Among line 9's near-maximisers, play the one best on the mean model, in place.

        Line 9 asks for an argmax; where it is flat in the agent (choice 55) every agent
        attains it and the choice among them is arbitrary. A second candidate solves line
        9's program on the mean model (beta = 0, no hallucination) with the same budget
        (``tie_break_iters`` steps where set), from the same warm start ``start`` (copies
        of the agent and opponent made before line 9; they become the candidate's), or,
        with ``tie_break_carry``, from the candidate's own solution of the previous plan.
        Both candidates are then scored on line 9's
        own objective at beta_t by
        [`restart_scores`][gp_rhc.solvers.restart_scores] (each against both adversaries,
        with each J over both eta sets, and a fresh best response). If the mean-model
        agent's score is within eps_t = ``tie_break`` H / sqrt(t) of line 9's (t the plan's
        index from 1), it is played: an eps_t-maximiser of line 9, which adds at most
        sum_t eps_t <= 2 ``tie_break`` H sqrt(T) to optimism's step of the regret bound
        (theory/README.md, choice 61). The opponent becomes the adversary that attains
        the played agent's score (line 10's warm start); line 9's etas are kept.

        Returns:
            ledger columns: ``line9_tie_gap`` (line 9's score minus the mean-model agent's),
            ``line9_tie_tol`` (eps_t) and ``line9_tie_break`` (1: the mean-model agent is
            played; 0: line 9's). All NaN where the plan has no hallucination to break.
        """
        tol = self.tie_tol * self.task.horizon / math.sqrt(self.plans + 1)
        if hm.mean_only:  # line 9 is already on the mean model
            return dict.fromkeys(TIE_COLUMNS, math.nan)
        mean = HallucinatedModel(self.task, hm.model, hm.beta, hm.noise, mean_only=True)
        candidate, candidate_opponent = start
        if self.tie_carry and self.candidate is not None:
            candidate, candidate_opponent = self.candidate
        if self.tie_etas == "mean":  # zero etas: the mean model, where J^(o) >= J
            etas = {k: eta_policy(self.task) for k in self.etas["line9"]}
        else:
            etas = {k: copy.deepcopy(e) for k, e in self.etas["line9"].items()}
        steps = dict(budget, iters=self.tie_iters or budget["iters"])
        if self.tie_method == "oracle":
            candidate.set_vector(self.oracle_candidate(hm, program, candidate, steps))
        else:
            solve(program, mean, candidate, candidate_opponent, etas, **steps)
        if self.tie_carry:  # nothing below changes them in place: the next plan's start
            self.candidate = candidate, candidate_opponent
        states = [(policy, opponent, self.etas["line9"]), (candidate, candidate_opponent, etas)]
        (planned, _), (at_mean, adv) = restart_scores(
            hm, states, program, self.config.lr, self.config.iters
        )
        played = at_mean >= planned - tol
        if played:
            policy.set_vector(candidate.vector())
            opponent.set_vector(adv.vector())
        gap = planned - at_mean
        return dict(line9_tie_gap=gap, line9_tie_tol=tol, line9_tie_break=float(played))

    def oracle_candidate(
        self, hm: HallucinatedModel, program, start: BoxPolicy, steps: dict
    ) -> torch.Tensor:
        """The tie-break's candidate by the oracle's method on the GP's mean
        (theory/README.md, choice 63): [`oracle_pi_star`][gp_rhc.oracles.oracle_pi_star]
        on [`mean_model_task`][gp_rhc.oracles.mean_model_task], from ``start`` (restart 0)
        and random agents, ``steps["iters"]`` steps, on the plan's noise, its candidates
        scored by best responses on the mean of ``iters`` steps each (line 9's fresh best
        response's budget) and the planner's ``restarts``; no parameter grid. With a
        constraint term (lam > 0) it solves eqn:opt with the oracle's own penalty and
        feasibility-first choice; without (RH-UCRL, whose line 9 ignores the utility) b = 0,
        which every agent meets, and the penalty 0: the largest robust reward wins.

        Returns:
            the candidate's parameter vector [P].
        """
        twin = mean_model_task(self.task, hm.model)
        constrained = program.lam > 0
        kwargs = {} if constrained else {"penalty": 0.0}
        found = oracle_pi_star(
            twin,
            copy.deepcopy(start),
            copy.deepcopy(self.no_adversary),
            program.b if constrained else 0.0,
            hm.noise,
            iters=steps["iters"],
            restarts=self.tie_restarts or self.config.restarts,
            br_restarts=self.config.restarts,
            generator=steps["generator"],
            grid_points=0,
            score_iters=self.config.iters,
            **kwargs,
        )
        return found.policy.vector().detach()

    def zero_gap(self, program, hm: HallucinatedModel, policy: BoxPolicy, opponent) -> float:
        """Line 9's objective L^(o) (eqn:opt_def) of the planned agent minus the zero
        agent's (every parameter 0), both at line 9's final adversary and etas on the
        plan's noise. About 0 (or below) where line 9 is flat in the agent: the
        hallucinated control attains the value whatever the agent does, and line 9's
        maximiser is arbitrary (theory/README.md, choice 55). Any policy class; no
        random draw is made."""
        zero = copy.deepcopy(policy)
        zero.set_vector(torch.zeros_like(policy.vector()))
        with torch.no_grad():
            planned, at_zero = (
                float(evaluator(hm, p, opponent, self.etas["line9"], program)()["L"].value)
                for p in (policy, zero)
            )
        return planned - at_zero

    def solve_error(self, problem: PlanningProblem, policy: BoxPolicy) -> float:
        """Line 9's solve error on this model: the exact planner's max-min value over its
        class minus its score of the policy gradient play chose (min over the class's
        adversaries of L^(o), by the same DP). Positive: the class holds a better agent;
        negative: gradient play found one between the grid's points."""
        tables = self.exact.fine.posterior(problem.model)  # once, for both
        best = self.exact.solve(self.exact.fine, problem, tables)["line9_L"]
        return best - self.exact.line9_score(problem, policy, tables)
