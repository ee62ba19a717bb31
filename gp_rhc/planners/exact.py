"""Lines 9 and 10 solved exactly within a stated finite policy class, on 1-D worlds.

The policy class: affine agents and adversaries (``[planner] policy = "affine"``) whose
parameters (W, c) lie on a grid of ``points`` values per parameter on [-span, span].
For each pair (pi, pibar) of the class, J^(o)_g = max_eta J_g(f~) and J^(p)_g = min_eta
J_g(f~) (eqn:opt_def, eqn:pes_def) are solved by dynamic programming over the
hallucination. With z = (s, pi(s), pibar(s)), the next state before the noise ranges over
the interval [s + mu(z) - beta sigma(z), s + mu(z) + beta sigma(z)] as eta ranges over
[-1, 1], so

    V_H = 0,   V_h(s) = g(z) + max_{y in that interval} W_{h+1}(y),
    W_{h+1}(y) = E_w V_{h+1}(y + w),  w ~ N(0, R^2),

(min for J^(p)) and J = V_0(s_0). The DP's eta is any function of the step and the
state, a class that contains every time-homogeneous eta(z) of the paper (z is a function
of s for a fixed pair), so J^(o)_DP >= J^(o) and optimism J^(o) >= J(f) holds by
construction on M_t (theory/README.md). Line 9 is then max_pi min_pibar L^(o) over the
class (branch and bound with the enumeration's answer:
[`line9_argmax`][gp_rhc.planners.exact.ExactPlanner.line9_argmax]) and line 10
min_pibar L^(p)(pi_t, .) by enumeration. The posterior on the (s, a, abar) grid is kept
from one solve to the next and updated by the exact block formula for the points added
since ([`TrackedPosterior`][gp_rhc.models.grid.TrackedPosterior]).

Discretisation, stated: V and W live on ``state_points`` states spanning the task's
state box widened by ``state_margin`` on each side, linear between them and constant
beyond the ends; W's nodes are E_w V by ``quadrature``-node Gauss-Hermite; mu and sigma
come from a grid of (s, a, abar) with ``action_points`` values per action, bilinear in
the actions. The max over the interval is exact for the piecewise-linear W: it is at an
end of the interval or at a node inside it. Every solve reports its certificate: the
two lines solved again at half the resolution (``resolution_gap``, the largest change of
the programs' values: an estimate of the discretisation error, not a bound) and the
share of the chosen pair's states whose interval leaves the state grid (``grid_exit``:
where it is large, the constant extension beyond the ends matters).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import torch

from gp_rhc.models.grid import TrackedPosterior
from gp_rhc.planners.base import PlanningProblem, PlanResult
from gp_rhc.policies import AffinePolicy, BoxPolicy, adversary_policy, agent_policy
from gp_rhc.solvers import OBJECTIVE_FUNCTIONS, eta_sign
from gp_rhc.validation import require_float, require_int

CHUNK = 512  # pairs per batched DP (memory: CHUNK x S x E x Q next states)


def parameter_grid(policy: AffinePolicy, points: int, span: float) -> torch.Tensor:
    """Every parameter vector of the class: ``points`` values per parameter on [-span,
    span], [points^P, P] (layout of ``policy.vector()``)."""
    values = torch.linspace(-span, span, points, dtype=torch.float64).tolist()
    P = policy.vector().numel()
    return torch.tensor(list(itertools.product(values, repeat=P)), dtype=torch.float64)


class Interpolation:
    """Linear interpolation on a uniform grid, constant beyond its ends, with the indices
    and weights computed once for fixed query points (the DP's next states do not depend
    on the step, so every step reuses them).

    Args:
        K: rows (pairs); row k of the values is read at row k of the queries.
        S: grid points.
        x0: the grid's first point.
        dx: its spacing.
        s: query points [K, ...].
    """

    def __init__(self, K: int, S: int, x0: float, dx: float, s: torch.Tensor) -> None:
        u = ((s - x0) / dx).clamp(0.0, S - 1.0)
        i = u.floor().clamp(max=S - 2).long()
        self.frac = u - i
        rows = (torch.arange(K).reshape(K, *([1] * (s.dim() - 1))) * S).expand_as(i)
        self.index = rows + i
        self.upper = self.index + 1

    def __call__(self, V: torch.Tensor) -> torch.Tensor:
        """The values V [K, S] at the query points, shaped like them."""
        flat = V.reshape(-1)
        low, high = flat[self.index], flat[self.upper]
        return torch.lerp(low, high, self.frac)


class RangeBest:
    """The max (or min) of each row's values over a range of grid nodes, for fixed ranges
    and many value rows: a sparse table (level k holds the best of 2^k consecutive
    nodes), so each query is two lookups.

    Args:
        K: rows.
        S: grid nodes per row.
        first: the first node of each range [K, M] (a range with first > last is empty).
        last: the last node of each range [K, M].
        sense: +1 for the max, -1 for the min.
    """

    def __init__(self, K: int, S: int, first: torch.Tensor, last: torch.Tensor, sense: int):
        self.sense, self.S = sense, S
        self.empty = first > last
        first, last = first.clamp(0, S - 1), last.clamp(0, S - 1)
        length = (last - first + 1).clamp_min(1)
        self.level = torch.floor(torch.log2(length.to(torch.float64))).long()
        self.top = int(self.level.max()) if self.level.numel() else 0
        rows = torch.arange(K).reshape(K, *([1] * (first.dim() - 1))) * S
        self.a = rows + first
        self.b = rows + last - (1 << self.level) + 1
        self.fill = -math.inf if sense > 0 else math.inf

    def __call__(self, W: torch.Tensor) -> torch.Tensor:
        """The best of W [K, S] over each range, [K, M] (``fill`` where a range is empty)."""
        best = torch.maximum if self.sense > 0 else torch.minimum
        levels = [W]
        while len(levels) <= self.top:  # the longest range needs levels 0..top
            prev, span = levels[-1], 1 << (len(levels) - 1)
            nxt = prev.clone()
            nxt[:, : self.S - span] = best(prev[:, : self.S - span], prev[:, span:])
            levels.append(nxt)
        table = torch.stack(levels).reshape(len(levels), -1)  # [levels, K * S]
        out = best(table[self.level, self.a], table[self.level, self.b])
        return out.masked_fill(self.empty, self.fill)


class Resolution:
    """One discretisation: the state grid, the action grid, the Gauss-Hermite nodes and
    weights of N(0, 1)."""

    def __init__(self, task, states: int, actions: int, nodes: int, margin: float):
        low = float(task.state_low[0]) - margin
        high = float(task.state_high[0]) + margin
        self.x = torch.linspace(low, high, states, dtype=torch.float64)
        self.x0, self.dx = low, (high - low) / (states - 1)
        self.a = torch.linspace(
            float(task.action_low[0]), float(task.action_high[0]), actions, dtype=torch.float64
        )
        self.abar = torch.linspace(
            float(task.adversary_low[0]),
            float(task.adversary_high[0]),
            actions,
            dtype=torch.float64,
        )
        xi, w = np.polynomial.hermite_e.hermegauss(nodes)  # weight exp(-x^2 / 2)
        self.xi = torch.tensor(xi, dtype=torch.float64)
        self.w = torch.tensor(w / w.sum(), dtype=torch.float64)
        self.tracked: TrackedPosterior | None = None

    def expectation(self, noise_std: float) -> torch.Tensor:
        """The matrix E [S, S] with (V E)_j = E_w V(x_j + R w), w ~ N(0, 1), for V
        piecewise linear on the grid (constant beyond its ends) and the expectation by
        Gauss-Hermite: column j holds the interpolation weights of x_j + R xi_q, times w_q."""
        S = len(self.x)
        u = ((self.x[:, None] + noise_std * self.xi - self.x0) / self.dx).clamp(0.0, S - 1.0)
        i = u.floor().clamp(max=S - 2).long()  # [S, Q]
        f = u - i
        E = torch.zeros(S, S, dtype=torch.float64)
        cols = torch.arange(S)[:, None].expand_as(i)
        E.index_put_((i, cols), (1 - f) * self.w, accumulate=True)
        E.index_put_((i + 1, cols), f * self.w, accumulate=True)
        return E

    def posterior(self, model) -> tuple[torch.Tensor, torch.Tensor]:
        """mu and sigma on the grid of (s, a, abar), each [S, A, A]: the model's posterior,
        updated in O(G n m) for the m points added since the last call where the model
        allows it ([`TrackedPosterior`][gp_rhc.models.grid.TrackedPosterior])."""
        S, A = len(self.x), len(self.a)
        if self.tracked is None:
            self.tracked = TrackedPosterior((self.x, self.a, self.abar))
        mu, sigma = self.tracked(model)
        return mu.reshape(S, A, A), sigma.reshape(S, A, A)

    def at_actions(self, table: torch.Tensor, a: torch.Tensor, abar: torch.Tensor):
        """Bilinear interpolation of a [S, A, A] table at actions a, abar [K, S] -> [K, S]."""
        A = len(self.a)

        def locate(grid, v):
            u = ((v - grid[0]) / (grid[1] - grid[0])).clamp(0.0, A - 1.0)
            i = u.floor().clamp(max=A - 2).long()
            return i, u - i

        i, fi = locate(self.a, a)
        j, fj = locate(self.abar, abar)
        s = torch.arange(len(self.x)).expand_as(i)
        t = table  # [S, A, A]
        return (
            t[s, i, j] * (1 - fi) * (1 - fj)
            + t[s, i + 1, j] * fi * (1 - fj)
            + t[s, i, j + 1] * (1 - fi) * fj
            + t[s, i + 1, j + 1] * fi * fj
        )


class ExactPlanner:
    """Lines 9 and 10 by enumeration of a parameter grid and dynamic programming over the
    hallucination (see the module docstring).

    Args:
        task: a task with one state, one action and one adversary dimension.
        config: the ``[planner]`` section; ``policy`` must be ``"affine"``.
        generator: unused (the solve draws nothing); part of the factory signature.
        points: grid values per policy parameter (an odd number puts 0, the box's centre, in).
        span: the parameter grid's range [-span, span].
        state_points: states of the value grid (odd: the certificate's grid is every
            other one).
        state_margin: how far the value grid reaches beyond the task's state box.
        action_points: values per action of the posterior's grid (odd).
        quadrature: Gauss-Hermite nodes for the noise.
        certify: also solve at half the resolution and report the change.
    """

    diagnostic_columns = ("line9_L", "line10_L", "resolution_gap", "grid_exit")

    def __init__(
        self,
        task,
        config,
        generator: torch.Generator | None = None,
        points: int = 9,
        span: float = 4.0,
        state_points: int = 61,
        state_margin: float = 1.0,
        action_points: int = 21,
        quadrature: int = 3,
        certify: bool = True,
    ) -> None:
        where = "config key `planner.options`"
        dims = (task.state_dim, task.action_dim, task.adversary_dim)
        if dims != (1, 1, 1):
            raise ValueError(
                f"the exact planner needs one state, action and adversary dimension; task "
                f'{task.name!r} has {dims}: use `planner.kind = "gradient"`'
            )
        if config.policy != "affine":
            raise ValueError(
                f"the exact planner searches affine policies; config key `planner.policy` "
                f"is {config.policy!r}"
            )
        for name, value, low in (
            ("points", points, 2),
            ("state_points", state_points, 5),
            ("action_points", action_points, 3),
            ("quadrature", quadrature, 1),
        ):
            if require_int(f"planner.options.{name}", value) < low:
                raise ValueError(f"{where}: `{name}` must be at least {low}, got {value}")
        for name, value in (("state_points", state_points), ("action_points", action_points)):
            if value % 2 == 0:  # the half-resolution grid is then every other node
                raise ValueError(f"{where}: `{name}` must be odd, got {value}")
        self.task = task
        self.span = require_float("planner.options.span", span, low=0.0, low_open=True)
        margin = require_float("planner.options.state_margin", state_margin, low=0.0)
        self.templates = {"agent": agent_policy(task), "adversary": adversary_policy(task)}
        self.agents = parameter_grid(self.templates["agent"], points, span)
        self.policy_class = self.agents  # the finite class; the oracle's too (runner)
        self.adversaries = parameter_grid(self.templates["adversary"], points, span)
        self.fine = Resolution(task, state_points, action_points, quadrature, margin)
        coarse = (state_points // 2 + 1, action_points // 2 + 1)  # every other node
        self.coarse = (
            Resolution(task, *coarse, max(1, quadrature // 2 + 1), margin) if certify else None
        )

    def hallucination(self) -> None:
        """None: the DP's eta is a table per step and state, not a policy of the class."""
        return None

    # -- the two programs --------------------------------------------------------------

    def actions(self, who: str, thetas: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """The policies of parameters ``thetas`` [K, P] (``who``: "agent" or "adversary")
        at the states x [S], [K, S]."""
        states = x.reshape(1, -1, 1).expand(thetas.shape[0], -1, 1)
        with torch.no_grad():
            return self.templates[who].evaluate(thetas, states)[..., 0]

    def values(self, grid: Resolution, problem, tables, agents, adversaries, sense):
        """(J_r, J_u, grid exit) of each pair (agents[k], adversaries[k]) [K, P], each [K].

        J_g is the DP's max over eta (``sense`` +1, J^(o)) or min (-1, J^(p)); with a
        variant that does not hallucinate, eta = 0 (the mean model). Pairs are solved in
        chunks of ``CHUNK``. ``tables``: mu and sigma on the grid
        ([`Resolution.posterior`][gp_rhc.planners.exact.Resolution.posterior]).
        """
        parts = [
            self._values(
                grid, problem, tables, agents[k : k + CHUNK], adversaries[k : k + CHUNK], sense
            )
            for k in range(0, len(agents), CHUNK)
        ]
        return tuple(torch.cat(v) for v in zip(*parts, strict=True))

    def _values(self, grid, problem, tables, agents, adversaries, sense):
        task, x = self.task, grid.x  # x [S]
        pi, pibar = self.actions("agent", agents, x), self.actions("adversary", adversaries, x)
        mu, sigma = (grid.at_actions(t, pi, pibar) for t in tables)  # [K, S]
        s, a, abar = x.expand_as(pi)[..., None], pi[..., None], pibar[..., None]
        # rows 0..K-1 carry the reward r, rows K..2K-1 the utility u: one DP for both
        reward = torch.cat([task.r(s, a, abar), task.u(s, a, abar)])  # [2K, S]
        beta = problem.beta if problem.variant.hallucinate else 0.0
        # the hallucinated next state before the noise ranges over [lo, hi]
        lo, hi = x + mu - beta * sigma, x + mu + beta * sigma  # [K, S]
        K, S = pi.shape
        lo2, hi2 = lo.repeat(2, 1), hi.repeat(2, 1)
        at_lo = Interpolation(2 * K, S, grid.x0, grid.dx, lo2)
        at_hi = Interpolation(2 * K, S, grid.x0, grid.dx, hi2)
        first = torch.ceil((lo2 - grid.x0) / grid.dx - 1e-12).long()  # nodes inside [lo, hi]
        last = torch.floor((hi2 - grid.x0) / grid.dx + 1e-12).long()
        inside = RangeBest(2 * K, S, first, last, sense)
        expect = grid.expectation(task.noise_std)  # [S, S]
        pick = torch.maximum if sense > 0 else torch.minimum
        V = torch.zeros_like(reward)
        for _ in range(task.horizon):
            W = V @ expect  # W(y) = E_w V(y + R w) on the nodes, [2K, S]
            V = reward + pick(pick(at_lo(W), at_hi(W)), inside(W))
        J_r, J_u = self.start_value(V, grid).split(K)
        exit_share = ((lo < grid.x[0]) | (hi > grid.x[-1])).to(torch.float64).mean(-1)
        return J_r, J_u, exit_share

    def start_value(self, V: torch.Tensor, grid: Resolution) -> torch.Tensor:
        """J = E V_0(s_0) [K]: at s_0, or averaged over 9 points of a wide initial box."""
        lo, hi = float(self.task.init_low[0]), float(self.task.init_high[0])
        starts = torch.tensor([lo], dtype=torch.float64)
        if hi > lo:
            starts = lo + (hi - lo) * (torch.arange(9, dtype=torch.float64) + 0.5) / 9
        at = Interpolation(V.shape[0], V.shape[1], grid.x0, grid.dx, starts.expand(V.shape[0], -1))
        return at(V).mean(-1)

    def objective(self, problem: PlanningProblem):
        """L(J_r, J_u) of the problem's variant (rectified or Lagrangian)."""
        combine = OBJECTIVE_FUNCTIONS[problem.variant.objective]
        return lambda J_r, J_u: combine(J_r, J_u, problem.weight, problem.b)

    def line9_advs(self, problem: PlanningProblem) -> torch.Tensor:
        """The adversaries line 9 plans against: the class, or the box's centre alone for
        a variant that plans against none, [Q, P]."""
        v = problem.variant
        return self.adversaries if v.line9_adversary else torch.zeros_like(self.adversaries[:1])

    def line9_pairs(self, grid, problem, tables, agents: torch.Tensor, advs: torch.Tensor):
        """L^(o) of every pair (agents[i], advs[j]) [P, Q] and its grid exit [P, Q]."""
        P, Q = len(agents), len(advs)
        sense = eta_sign(problem.variant.line9_eta_sense)
        J_r, J_u, exits = self.values(
            grid, problem, tables, agents.repeat_interleave(Q, 0), advs.repeat(P, 1), sense
        )
        return self.objective(problem)(J_r, J_u).reshape(P, Q), exits.reshape(P, Q)

    def line9_values(self, grid: Resolution, problem, tables, agents: torch.Tensor):
        """For each agent [P, 2]: its worst line-9 value over the adversaries of
        ``line9_advs``, min_pibar L^(o), that adversary's index and the worst grid exit,
        each [P]."""
        L, exits = self.line9_pairs(grid, problem, tables, agents, self.line9_advs(problem))
        worst, j = L.min(1)
        return worst, j, exits.amax(1)

    def line9_argmax(self, grid: Resolution, problem, tables, batch: int = 8):
        """max_pi min_pibar L^(o) over the class by branch and bound, with the same answer
        as enumerating every pair.

        Every agent is first solved against a few adversaries (the grid's corners and
        centre): the minimum over a subset is an upper bound UB_i on the agent's value.
        Then, in rounds, the ``batch`` agents of largest bound are solved against all
        adversaries (their exact values; the largest is a lower bound LB on the answer),
        and the adversaries that were worst for them are added to every open agent's
        subset. An agent with UB_i < LB cannot be the answer; the rounds end when every
        agent with UB_i >= LB is solved exactly (ties kept, so the first maximiser is the
        enumeration's).

        Returns:
            (the index of pi_t in the class, its value, its worst grid exit, the number
            of pairs solved).
        """
        agents, advs = self.agents, self.line9_advs(problem)
        P, Q = len(agents), len(advs)
        side = round(Q ** (1 / advs.shape[1]))  # the grid's points per parameter
        corner = [0, side - 1]
        seen = torch.zeros(P, Q, dtype=torch.bool)  # pairs solved
        L = torch.full((P, Q), math.inf, dtype=torch.float64)
        exits = torch.zeros(P, Q, dtype=torch.float64)
        first = {
            sum(c * side**k for k, c in enumerate(reversed(ix)))
            for ix in itertools.product(corner, repeat=advs.shape[1])
        } | {Q // 2}

        def solve(rows: torch.Tensor, cols: list[int]) -> None:
            if not cols:  # every pair of these rows is solved already
                return
            cols = torch.tensor(sorted(cols), dtype=torch.long)
            L_, e_ = self.line9_pairs(grid, problem, tables, agents[rows], advs[cols])
            L[rows[:, None], cols] = L_
            exits[rows[:, None], cols] = e_
            seen[rows[:, None], cols] = True

        solve(torch.arange(P), list(first))
        exact = torch.zeros(P, dtype=torch.bool)
        while True:
            bound = L.min(1).values  # exact where ``exact``, else an upper bound
            LB = bound[exact].max() if exact.any() else -math.inf
            open_ = (~exact) & (bound >= LB)
            if not open_.any():
                break
            order = torch.argsort(bound.masked_fill(~open_, -math.inf), descending=True)
            rows = order[: min(batch, int(open_.sum()))]
            missing = sorted(set(torch.nonzero(~seen[rows].all(0)).flatten().tolist()))
            solve(rows, missing)
            exact[rows] = True
            worst = set(L[rows].argmin(1).tolist())
            rest = torch.nonzero((~exact) & (L.min(1).values >= LB)).flatten()
            new = sorted(j for j in worst if not seen[rest, j].all()) if len(rest) else []
            if new:
                solve(rest, new)
        value = L.min(1).values.masked_fill(~exact, -math.inf)
        i = int(value.argmax())
        return i, float(value[i]), float(exits[i].max()), int(seen.sum())

    def line9_score(self, problem: PlanningProblem, policy: BoxPolicy, tables=None) -> float:
        """min_pibar L^(o)(pi, pibar) over the class at the fine resolution for any affine
        ``policy`` (in the class or not): what line 9 scores it (``tables``: the fine
        posterior, computed here if None)."""
        tables = self.fine.posterior(problem.model) if tables is None else tables
        agent = policy.vector().detach()[None]
        worst, _, _ = self.line9_values(self.fine, problem, tables, agent)
        return float(worst[0])

    def solve(self, grid: Resolution, problem: PlanningProblem, tables=None) -> dict:
        """Both lines at one resolution: the chosen parameters, values and grid exit
        (``tables``: the posterior on the grid, computed here if None)."""
        tables = grid.posterior(problem.model) if tables is None else tables
        i, line9, exit9, _ = self.line9_argmax(grid, problem, tables)
        pi = self.agents[i]
        J_r, J_u, exit10 = self.values(
            grid, problem, tables, pi.expand(len(self.adversaries), -1), self.adversaries, -1
        )
        L10 = self.objective(problem)(J_r, J_u)
        j = int(L10.argmin())
        return {
            "agent": pi,
            "adversary": self.adversaries[j],
            "line9_L": line9,
            "line10_L": float(L10[j]),
            "grid_exit": max(exit9, float(exit10[j])),
        }

    def plan(self, problem: PlanningProblem, policy: BoxPolicy, adversary: BoxPolicy):
        """Line 9 then line 10 over the class, with the certificate (module docstring)."""
        tables = self.fine.posterior(problem.model)
        best = self.solve(self.fine, problem, tables)
        gap = math.nan
        if self.coarse is not None:  # every other node of the fine grid: its posterior too
            rough = self.solve(self.coarse, problem, tuple(t[::2, ::2, ::2] for t in tables))
            gap = max(
                abs(best["line9_L"] - rough["line9_L"]), abs(best["line10_L"] - rough["line10_L"])
            )
        policy.set_vector(best["agent"])
        adversary.set_vector(best["adversary"])
        diagnostics = {k: best[k] for k in ("line9_L", "line10_L", "grid_exit")}
        return PlanResult(policy, adversary, None, {**diagnostics, "resolution_gap": gap})
