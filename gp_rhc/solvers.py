"""The min-max programs of Algorithm 1 (lines 9 and 10) and best responses, by gradient play.

Every program is a set of players, each with its own parameters, its own objective (one
entry of a dict of differentiable scalars), its own direction (ascent or descent), its
own Adam state and its own gradient clipping. One iteration evaluates all objectives at
the current point, takes each player's gradient of its own objective only, then steps all
players at once (simultaneous gradient descent-ascent). It stops after ``iters`` or when
the main objective moved less than ``tol`` (relative) over the last ``window`` steps.

- line 9: max_pi min_pibar J_r^(o) - lam [b - J_u^(o)]_+, with eta_r^(o) ascending J_r and
  eta_u^(o) ascending J_u (J^(o)_g = max_eta J_g, one eta per objective: eqn:opt_def);
- line 10: min_pibar J_r^(p)(pi_t, .) - lam [b - J_u^(p)(pi_t, .)]_+, pi_t fixed, with
  eta_r^(p) and eta_u^(p) descending their objectives (eqn:pes_def);
- ``eta_mode="joint"``: one eta per program following the program's own objective (what
  the RH-UCRL reference does), to measure the difference.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import torch

from gp_rhc.hallucination import CommonNoise, Estimate, HalfSplit, HallucinatedModel
from gp_rhc.policies import BoxPolicy
from gp_rhc.validation import require_choice, require_float, require_int

ETA_MODES = ("separate", "joint")


@dataclass
class Player:
    """One player: a policy, the objective key it follows, and ascent (+1) or descent (-1)."""

    name: str
    policy: BoxPolicy
    objective: str
    sign: int
    lr: float = 0.05
    clip: float = 10.0
    optimizer: torch.optim.Optimizer = field(init=False)

    def __post_init__(self) -> None:
        if self.sign not in (1, -1):
            raise ValueError(f"player {self.name}: `sign` must be +1 (ascent) or -1 (descent)")
        self.optimizer = torch.optim.Adam(
            self.policy.parameters(), lr=self.lr, maximize=self.sign > 0
        )


@dataclass
class SolveResult:
    """Diagnostics of one solve: iterations, final objectives (with standard errors), gap."""

    objective: float
    values: dict
    iterations: int
    converged: bool
    seconds: float
    history: list = field(default_factory=list)
    gap: float | None = None
    restarts: int = 1


Objectives = Callable[[], dict[str, torch.Tensor]]


LINEAR = "linear"  # vals[LINEAR] = {name: {base: weight}}: objectives that are sums of others
SPLIT = "split"  # vals[SPLIT] = HalfSplit: J_r and J_u from the two halves of one rollout


def play_round(players: list[Player], vals: dict) -> None:
    """One simultaneous step: each player's gradient of its own objective, then all steps.

    One backward pass per base objective, over the parameters of every player that
    needs it. An objective declared in ``vals[LINEAR]`` as a weighted sum of base
    objectives (the rectified L = J_r - lam [b - J_u]_+ is J_r + w J_u locally, w = lam
    or 0) gets its gradient from theirs by the chain rule, without a pass of its own.
    """
    linear = vals.get(LINEAR, {})
    needs: dict[str, dict[int, torch.nn.Parameter]] = {}
    for pl in players:
        for base in linear.get(pl.objective, {pl.objective: 1.0}):
            needs.setdefault(base, {}).update({id(p): p for p in pl.policy.parameters()})
    base_grads = _split_gradients(players, needs, vals)
    if base_grads is None:  # one backward pass per base objective
        base_grads = {}
        for base, by_id in needs.items():
            params = list(by_id.values())
            g = torch.autograd.grad(vals[base], params, retain_graph=True, allow_unused=True)
            base_grads[base] = {id(p): gi for p, gi in zip(params, g, strict=True)}
    grads = []
    for pl in players:
        weights = linear.get(pl.objective, {pl.objective: 1.0})
        g = []
        for p in pl.policy.parameters():
            total = torch.zeros_like(p)
            for base, w in weights.items():
                gi = base_grads[base][id(p)]
                if gi is not None and w != 0.0:
                    total = total + w * gi
            g.append(total)
        grads.append(g)
    for pl, g in zip(players, grads, strict=True):
        for p, gi in zip(pl.policy.parameters(), g, strict=True):
            p.grad = gi
        torch.nn.utils.clip_grad_norm_(list(pl.policy.parameters()), pl.clip)
        pl.optimizer.step()


def _split_gradients(players: list[Player], needs: dict, vals: dict) -> dict | None:
    """Each base objective's gradient {base: {id(param): grad}} from one backward pass of
    J_r + J_u, where ``vals[SPLIT]`` (a [`HalfSplit`][gp_rhc.hallucination.HalfSplit])
    says how the rollout's halves depend on every player; None where it does not (a
    player neither viewed nor on one half, a base other than J_r and J_u), and the
    caller then takes one pass per base."""
    split, bases = vals.get(SPLIT), ("J_r", "J_u")
    if split is None or sorted(needs) != sorted(bases):
        return None
    viewed, own = {}, []  # viewed: id(policy) -> (policy, theta); own: (param, its half)
    for pl in players:
        key = id(pl.policy)
        if key in split.views:
            viewed[key] = split.views[key]
        elif key in split.halves:
            own += [(p, split.halves[key]) for p in pl.policy.parameters()]
        else:
            return None
    inputs = [theta for _, theta in viewed.values()] + [p for p, _ in own]
    total = vals["J_r"] + vals["J_u"]
    grads = torch.autograd.grad(total, inputs, retain_graph=True, allow_unused=True)
    out: dict[str, dict] = {base: {} for base in bases}
    for (policy, _), g in zip(viewed.values(), grads, strict=False):
        params = list(policy.parameters())
        for k, base in enumerate(bases):
            parts = policy.unflatten(g[k]) if g is not None else [None] * len(params)
            out[base].update({id(p): gp for p, gp in zip(params, parts, strict=True)})
    for (p, half), g in zip(own, grads[len(viewed) :], strict=True):
        out[bases[half]][id(p)] = g
        out[bases[1 - half]][id(p)] = None  # the other half does not read this player
    return out


def gradient_play(
    players: list[Player],
    objectives: Objectives,
    main: str,
    iters: int = 100,
    tol: float = 1e-4,
    window: int = 10,
) -> tuple[list[float], int, bool]:
    """Simultaneous gradient play; returns (history of ``main``, iterations, converged).
    ``iters = 0`` plays no round (the players keep their parameters)."""
    require_int("iters", iters, 0)
    history: list[float] = []
    for it in range(1, iters + 1):
        vals = objectives()
        history.append(float(vals[main].detach()))
        play_round(players, vals)
        if it > window:
            old, new = history[-window - 1], history[-1]
            if abs(new - old) <= tol * max(1.0, abs(old)):
                return history, it, True
    return history, iters, False


def rectified(J_r: torch.Tensor, J_u: torch.Tensor, lam: float, b: float) -> torch.Tensor:
    """The surrogate objective J_r - lam [b - J_u]_+ (eqn:surrogate)."""
    return J_r - lam * torch.relu(b - J_u)


def lagrangian(J_r: torch.Tensor, J_u: torch.Tensor, nu: float, b: float) -> torch.Tensor:
    """The scalarised objective J_r + nu (J_u - b) of the primal-dual baseline (eqn:obj
    with one adversary for both terms: the reduction the paper says breaks down)."""
    return J_r + nu * (J_u - b)


OBJECTIVE_FUNCTIONS = {"rectified": rectified, "lagrangian": lagrangian}
OBJECTIVES = tuple(OBJECTIVE_FUNCTIONS)
ETA_SENSES = ("optimistic", "pessimistic")  # +1 and -1: the etas ascend or descend


def check_program(task, lam: float, b: float, beta: float | None = None) -> None:
    """Reject lam < 0, b outside [0, H] (what J_u can reach) and beta <= 0, naming the value."""
    require_float("lam", lam, low=0.0)
    require_float("b", b, low=0.0, high=float(task.horizon))
    if beta is not None:
        require_float("beta", beta, low=0.0, low_open=True)


def check_policies(task, policy: BoxPolicy, adversary: BoxPolicy, *etas: BoxPolicy) -> None:
    """Check that each policy's input and output dimensions fit the task."""
    p = task.state_dim
    d = p + task.action_dim + task.adversary_dim
    specs = [
        ("policy", policy, p, task.action_dim),
        ("adversary", adversary, p, task.adversary_dim),
    ]
    specs += [(f"eta[{i}]", e, d, p) for i, e in enumerate(etas)]
    for name, pol, din, dout in specs:
        if pol.input_dim != din or pol.output_dim != dout:
            raise ValueError(
                f"{name} maps {pol.input_dim} -> {pol.output_dim}, but task {task.name!r} needs "
                f"{din} -> {dout}"
            )


def _values(est: dict[str, Estimate]) -> dict:
    return {k: {"value": float(v.value.detach()), "se": v.se} for k, v in est.items()}


@dataclass(frozen=True)
class Program:
    """One min-max program of Algorithm 1, as gradient play solves it.

    Built by [`line9`][gp_rhc.solvers.line9] or [`line10`][gp_rhc.solvers.line10].

    Attributes:
        line: 9 (the agent ascends, the adversary descends) or 10 (the agent is fixed,
            the adversary descends).
        lam: the weight of the constraint term (the multiplier nu for the Lagrangian).
        b: the utility threshold.
        objective: ``"rectified"`` L = J_r - lam [b - J_u]_+ (eqn:surrogate) or
            ``"lagrangian"`` L = J_r + lam (J_u - b).
        joint: one eta following L (the RH-UCRL reference) instead of eta_r on J_r and
            eta_u on J_u.
        eta_sign: +1: the etas ascend (J^(o), eqn:opt_def); -1: they descend (J^(p),
            eqn:pes_def).
        adversary_moves: False: the adversary is held as given (the nominal baseline's
            line 9 plans against the box's centre).
        one_pass: separate etas: every player's gradients of J_r and J_u from one
            backward pass of J_r + J_u through the halves of one rollout
            ([`HalfSplit`][gp_rhc.hallucination.HalfSplit]); False: one pass per
            objective. Both are exact and differ only in the float order
            (``planner.one_pass``; theory/README.md, choice 70).
    """

    line: int
    lam: float
    b: float
    objective: str = "rectified"
    joint: bool = False
    eta_sign: int = 1
    adversary_moves: bool = True
    one_pass: bool = True

    def __post_init__(self) -> None:
        if self.line not in (9, 10):
            raise ValueError(f"`line` must be 9 or 10, got {self.line!r}")
        require_choice("objective", self.objective, OBJECTIVES)

    @property
    def eta_names(self) -> list[str]:
        """The etas' keys: ``["eta"]`` (joint) or ``["eta_r", "eta_u"]``."""
        return ["eta"] if self.joint else ["eta_r", "eta_u"]

    def eta_pair(self, etas: dict) -> tuple:
        """(the eta of J_r, the eta of J_u) from ``etas``: the joint eta twice, or eta_r
        and eta_u."""
        return (etas["eta"],) * 2 if self.joint else (etas["eta_r"], etas["eta_u"])

    def eta_objective(self, name: str) -> str:
        """The objective an eta follows: L (joint), else J_r for eta_r and J_u for eta_u."""
        return "L" if self.joint else {"eta_r": "J_r", "eta_u": "J_u"}[name]

    def combine(self, J_r: torch.Tensor, J_u: torch.Tensor) -> torch.Tensor:
        """L from J_r and J_u (rectified or Lagrangian)."""
        return OBJECTIVE_FUNCTIONS[self.objective](J_r, J_u, self.lam, self.b)


def eta_sign(eta_sense: str) -> int:
    """+1 for ``"optimistic"`` etas (they ascend: J^(o)), -1 for ``"pessimistic"`` (J^(p))."""
    if eta_sense not in ETA_SENSES:
        raise ValueError(f"`eta_sense` must be 'optimistic' or 'pessimistic', got {eta_sense!r}")
    return 1 if eta_sense == "optimistic" else -1


def line9(
    lam: float,
    b: float,
    objective: str = "rectified",
    eta_mode: str = "separate",
    eta_sense: str = "optimistic",
    adversary_moves: bool = True,
    one_pass: bool = True,
) -> Program:
    """Line 9's program: max_pi min_pibar L^(o)(pi, pibar) with optimistic etas (by
    default); ``adversary_moves=False`` plans against the given adversary (nominal);
    ``one_pass`` as [`Program`][gp_rhc.solvers.Program]'s."""
    joint, sign = _eta_mode(eta_mode), eta_sign(eta_sense)
    return Program(9, lam, b, objective, joint, sign, adversary_moves, one_pass)


def line10(
    lam: float,
    b: float,
    objective: str = "rectified",
    eta_mode: str = "separate",
    eta_sense: str = "pessimistic",
    one_pass: bool = True,
) -> Program:
    """Line 10's program: min_pibar L^(p)(pi_t, pibar) with pi_t fixed and pessimistic
    etas (by default); ``one_pass`` as [`Program`][gp_rhc.solvers.Program]'s."""
    joint, sign = _eta_mode(eta_mode), eta_sign(eta_sense)
    return Program(10, lam, b, objective, joint, sign, one_pass=one_pass)


def evaluator(
    hm: HallucinatedModel, policy, adversary, etas: dict, program: Program
) -> Callable[[], dict[str, Estimate]]:
    """Estimates J_r (with eta_r), J_u (with eta_u) and the program's objective L; with
    separate etas, ``evaluate(split)`` fills a [`HalfSplit`][gp_rhc.hallucination.HalfSplit]
    for one backward pass of both."""

    def evaluate(split: HalfSplit | None = None) -> dict[str, Estimate]:
        if program.joint:
            J_r, J_u = hm.J(policy, adversary, etas["eta"])
        else:
            J_r, J_u = hm.J_pair(policy, adversary, etas["eta_r"], etas["eta_u"], split)
        L = program.combine(J_r.value, J_u.value)
        return {"J_r": J_r, "J_u": J_u, "L": Estimate(L, math.nan)}

    return evaluate


def objectives_of(evaluate: Callable[..., dict[str, Estimate]], program: Program) -> Objectives:
    """Values for gradient play; with separate etas L is declared J_r + w J_u (rectified:
    w = lam where the constraint is violated, else 0; Lagrangian: w = nu), so its gradient
    needs no pass of its own; with ``program.one_pass`` the rollout's
    [`HalfSplit`][gp_rhc.hallucination.HalfSplit] is declared too, so that J_r and J_u
    share one pass (false: one pass each, the path ``benchmarks/gradient_play.py``
    compares with)."""

    def objectives() -> dict:
        split = None if program.joint or not program.one_pass else HalfSplit()
        est = evaluate(split)
        vals = {k: v.value for k, v in est.items()}
        if split:
            vals[SPLIT] = split
        if not program.joint:
            violated = float(program.b - vals["J_u"].detach()) > 0
            w = program.lam if program.objective == "lagrangian" or violated else 0.0
            vals[LINEAR] = {"L": {"J_r": 1.0, "J_u": w}}
        return vals

    return objectives


def _etas(task, etas: dict | None, program: Program) -> dict:
    from gp_rhc.policies import eta_policy

    names = program.eta_names
    if etas is None:
        return {k: eta_policy(task) for k in names}
    if sorted(etas) != sorted(names):
        raise ValueError(f"`etas` must have the keys {names}, got {sorted(etas)}")
    return etas


def solve_line9(
    hm: HallucinatedModel,
    policy: BoxPolicy,
    adversary: BoxPolicy,
    lam: float,
    b: float,
    etas: dict | None = None,
    eta_mode: str = "separate",
    objective: str = "rectified",
    **kw,
) -> SolveResult:
    """Line 9: pi_t in argmax_pi min_pibar ( J_r^(o) - lam [b - J_u^(o)]_+ ), in place.

    ``policy`` ascends L, ``adversary`` descends it, and the optimistic etas ascend their
    own objectives (separate mode: eta_r on J_r, eta_u on J_u; joint: one eta on L).
    Options of [`solve`][gp_rhc.solvers.solve]: ``iters``, ``lr``, ``tol``, ``window``
    (stopping rule), ``restarts`` (more random starts of every player; see
    [`select_restart`][gp_rhc.solvers.select_restart]), ``generator``, and ``gap_iters >
    0`` for a gap estimate: max_pi L(., pibar) - min_pibar L(pi, .) from best responses
    against the other's final policy.
    """
    return solve(line9(lam, b, objective, eta_mode), hm, policy, adversary, etas, **kw)


def solve_line10(
    hm: HallucinatedModel,
    policy: BoxPolicy,
    adversary: BoxPolicy,
    lam: float,
    b: float,
    etas: dict | None = None,
    eta_mode: str = "separate",
    objective: str = "rectified",
    **kw,
) -> SolveResult:
    """Line 10: pibar_t in argmin_pibar ( J_r^(p)(pi_t, .) - lam [b - J_u^(p)(pi_t, .)]_+ ).

    ``policy`` (pi_t) is fixed; ``adversary`` descends L and the pessimistic etas descend
    their own objectives (J^(p)_g = min_eta J_g). Options as
    [`solve_line9`][gp_rhc.solvers.solve_line9]; with ``restarts`` the smallest value wins.
    """
    return solve(line10(lam, b, objective, eta_mode), hm, policy, adversary, etas, **kw)


def players_of(program: Program, policy, adversary, etas: dict, lr: float) -> list[Player]:
    """The players of ``program``: pi ascending L (line 9), pibar descending it (unless
    held), and each eta following its own objective in the program's sense."""
    players = [Player("adversary", adversary, "L", -1, lr)] if program.adversary_moves else []
    if program.line == 9:
        players.insert(0, Player("policy", policy, "L", +1, lr))
    players += [
        Player(k, e, program.eta_objective(k), program.eta_sign, lr) for k, e in etas.items()
    ]
    return players


def solve(
    program: Program,
    hm: HallucinatedModel,
    policy: BoxPolicy,
    adversary: BoxPolicy,
    etas: dict | None = None,
    iters: int = 100,
    lr: float = 0.05,
    gap_iters: int = 0,
    restarts: int = 1,
    generator: torch.Generator | None = None,
    tol: float = 1e-4,
    window: int = 10,
) -> SolveResult:
    """Solve ``program`` by simultaneous gradient play, in place.

    Args:
        program: what moves and in which direction (line 9 or 10, see `Program`).
        hm: the hallucinated model.
        policy: pi (ascends on line 9, fixed on line 10); loaded with the solution.
        adversary: pibar (descends unless ``program.adversary_moves`` is False).
        etas: the hallucination policies, keyed as ``program.eta_names`` (new ones if None).
        iters: gradient steps; ``tol`` and ``window`` the stopping rule.
        lr: step size of every player.
        gap_iters: > 0: estimate the saddle gap with best responses of that many steps.
        restarts: independent starts (restart 0 from the given policies, the others
            random); the winner is chosen by [`select_restart`][gp_rhc.solvers.select_restart].
        generator: the restarts' draws.

    Returns:
        The winner's diagnostics (``objective`` its final, or selected, value of L).
    """
    task = hm.task
    check_program(task, program.lam, program.b, None if hm.mean_only else hm.beta)
    etas = _etas(task, etas, program)
    check_policies(task, policy, adversary, *etas.values())
    gen = generator or torch.Generator().manual_seed(0)
    runs = []  # (result, (pi, adv, etas)) per restart
    for r in range(require_int("restarts", restarts)):
        pi, adv = copy.deepcopy(policy), copy.deepcopy(adversary)
        et = {k: copy.deepcopy(e) for k, e in etas.items()}
        if r > 0:
            movers = [*et.values()] + ([adv] if program.adversary_moves else [])
            movers += [pi] if program.line == 9 else []
            for m in movers:
                m.randomize(gen)
        evaluate = evaluator(hm, pi, adv, et, program)
        players = players_of(program, pi, adv, et, lr)
        objectives = objectives_of(evaluate, program)
        result = _solve(players, evaluate, objectives, gap_iters, lr, pi, adv, iters, tol, window)
        runs.append((result, (pi, adv, et)))
    if len(runs) == 1:
        best, (pi, adv, et) = runs[0]
    else:
        best, (pi, adv, et) = select_restart(hm, runs, program, lr, iters)
    policy.load_state_dict(pi.state_dict())
    adversary.load_state_dict(adv.state_dict())
    for k, e in etas.items():
        e.load_state_dict(et[k].state_dict())
    best.restarts = restarts
    return best


def union_value(hm, policy, adversary, eta_sets: list[dict], program: Program) -> float:
    """The program's objective L for (policy, adversary) with each J_g at its best over a
    union of eta sets: max over the sets for optimistic etas (J^(o)_g >= J_g(eta) for every
    eta), min for pessimistic; L = J_r - lam [b - J_u]_+ (or the Lagrangian) from those.
    With one joint eta per set, the best L over the sets."""
    best = max if program.eta_sign > 0 else min
    with torch.no_grad():
        if program.joint:
            Ls = []
            for et in eta_sets:
                J_r, J_u = hm.J(policy, adversary, et["eta"])
                Ls.append(float(program.combine(J_r.value, J_u.value)))
            return best(Ls)
        pairs = [hm.J_pair(policy, adversary, et["eta_r"], et["eta_u"]) for et in eta_sets]
        J_r = best(float(r.value) for r, _ in pairs)
        J_u = best(float(u.value) for _, u in pairs)
        return float(program.combine(torch.tensor(J_r), torch.tensor(J_u)))


def floor_etas(hm, policy, adversary, etas: dict, program: Program, now: dict | None = None) -> int:
    """Reset to eta = 0 each of ``program``'s etas that does worse than eta = 0 in its
    own sense, at (``policy``, ``adversary``) on ``hm``'s common noise, in place.

    eta = 0 (the mean model, every policy class here at zero parameters) lies in each
    eta's class, so an optimistic eta (``eta_sign`` +1, eqn:opt_def) whose objective
    (J_r, J_u, or L for a joint eta) is below eta = 0's, or a pessimistic one
    (eqn:pes_def) above it, has been moved the wrong way by its solver: resetting it can
    only bring the program's sup (inf) over eta closer (theory/README.md, choice 58).

    Args:
        now: the objectives at the etas as they are, ``SolveResult.values`` of a solve
            that ended at these players on ``hm``; without it they are evaluated here.

    Returns:
        how many etas were reset.
    """
    zero = {name: copy.deepcopy(eta) for name, eta in etas.items()}
    for eta in zero.values():
        for p in eta.parameters():
            p.data.zero_()
    with torch.no_grad():
        if now is None:
            now = _values(evaluator(hm, policy, adversary, etas, program)())
        mean = evaluator(hm, policy, adversary, zero, program)()
    reset = 0
    for name in program.eta_names:
        key = program.eta_objective(name)
        if program.eta_sign * (float(mean[key].value) - now[key]["value"]) > 0:
            etas[name].load_state_dict(zero[name].state_dict())
            reset += 1
    return reset


def select_restart(hm, runs, program: Program, lr=0.05, fresh_iters=40):
    """Choose among restarts without favouring the one whose inner solve failed.

    Each restart is scored by [`restart_scores`][gp_rhc.solvers.restart_scores]; the
    largest score wins on line 9, the smallest on line 10.

    Args:
        hm: the hallucinated model the restarts solved on.
        runs: per restart, (SolveResult, (pi, adv, etas)).
        program: the program the restarts solved.
        lr: the fresh best response's step size.
        fresh_iters: the fresh best response's steps (0: none).

    Returns:
        (result, (pi, adv, etas)) of the winner, with ``result.objective`` its score and
        ``adv`` the adversary that attains it.
    """
    scored = restart_scores(hm, [state for _, state in runs], program, lr, fresh_iters)
    pick = min if program.line == 10 else max
    k = pick(range(len(runs)), key=lambda i: scored[i][0])
    result, (pi, _, et) = runs[k]
    result.objective, adv = scored[k]
    return result, (pi, adv, et)


def restart_scores(
    hm, states: list[tuple], program: Program, lr: float = 0.05, fresh_iters: int = 40
) -> list[tuple[float, BoxPolicy]]:
    """Score candidate solutions of one program on one footing.

    Line 9 (max over pi of min over pibar): every candidate pi_r is scored against the
    union of all candidates' adversaries, each pair with J_g taken over the union of the
    candidates' etas ([`union_value`][gp_rhc.solvers.union_value]), and against a fresh
    adversary that descends the program from the best of those (a best response in the
    model); its score is the smallest of these values. (Keeping "the largest final L",
    each candidate scored against its own adversary, picks the one whose adversary
    failed.) Line 10 (pi fixed, min over pibar), and line 9 with a held adversary
    (nominal): each candidate's union value against its own adversary.

    Args:
        hm: the hallucinated model the candidates solved on.
        states: per candidate, (pi, adv, etas).
        program: the program the candidates solved.
        lr: the fresh best response's step size.
        fresh_iters: the fresh best response's steps (0: none).

    Returns:
        per candidate, (score, the adversary attaining it).
    """
    eta_sets = [et for _, _, et in states]
    if program.line == 10 or not program.adversary_moves:
        return [(union_value(hm, pi, adv, eta_sets, program), adv) for pi, adv, _ in states]
    advs = [adv for _, adv, _ in states]
    response = dataclasses.replace(program, line=10)  # the adversary's best response
    scored = []
    for pi, _, et in states:
        values = [union_value(hm, pi, adv, eta_sets, program) for adv in advs]
        j = min(range(len(advs)), key=values.__getitem__)
        if not fresh_iters:
            scored.append((values[j], advs[j]))
            continue
        fresh_adv = copy.deepcopy(advs[j])
        fresh_etas = {name: copy.deepcopy(e) for name, e in et.items()}
        fresh = solve(
            response, hm, copy.deepcopy(pi), fresh_adv, fresh_etas, iters=fresh_iters, lr=lr
        )
        if fresh.objective < values[j]:
            scored.append((fresh.objective, fresh_adv))
        else:
            scored.append((values[j], advs[j]))
    return scored


def _eta_mode(eta_mode: str) -> bool:
    return require_choice("eta_mode", eta_mode, ETA_MODES) == "joint"


def _solve(
    players, evaluate, objectives, gap_iters, lr, policy, adversary, iters, tol, window
) -> SolveResult:
    t0 = time.perf_counter()
    history, its, converged = gradient_play(players, objectives, "L", iters, tol, window)
    with torch.no_grad():
        final = evaluate()
    result = SolveResult(
        float(final["L"].value), _values(final), its, converged, time.perf_counter() - t0, history
    )
    if gap_iters:
        result.gap = _gap(players, evaluate, objectives, policy, adversary, gap_iters, lr)
    return result


def _gap(players, evaluate, objectives, policy, adversary, iters, lr) -> float:
    """max_pi L(pi, pibar_final) - min_pibar L(pi_final, pibar), each by ``iters`` steps.

    The other players (etas) keep following their own objectives. Works on copies, so the
    solution itself is unchanged.
    """
    ends = []
    for mover in (policy, adversary):
        saved = [copy.deepcopy(pl.policy.state_dict()) for pl in players]
        movers = [
            pl for pl in players if pl.policy is not (adversary if mover is policy else policy)
        ]
        fresh = [Player(pl.name, pl.policy, pl.objective, pl.sign, lr, pl.clip) for pl in movers]
        gradient_play(fresh, objectives, "L", iters, tol=0.0)
        with torch.no_grad():
            ends.append(float(evaluate()["L"].value))
        for pl, state in zip(players, saved, strict=True):
            pl.policy.load_state_dict(state)
    return ends[0] - ends[1]


def best_responses(
    task,
    policies,
    adversary: BoxPolicy,
    objective: str,
    noise: CommonNoise,
    iters: int = 200,
    lr: float = 0.2,
    restarts: int = 6,
    spread: float = 3.0,
    generator: torch.Generator | None = None,
    corners: bool = True,
    grid_points: int = 0,
) -> tuple[list[Estimate], list[BoxPolicy]]:
    """min_pibar J_g(f, pi_k, pibar) on the TRUE dynamics for each member pi_k of a
    [`Population`][gp_rhc.policies.Population], g in {"J_r", "J_u"}, all in one batched rollout.

    Each member gets ``restarts`` adversaries, one from ``adversary``'s parameters and
    the rest drawn N(0, spread^2), plus (for an affine adversary, ``corners=True``) one at
    each saturated corner of the box, where bang-bang best responses live (J_g is often
    multi-modal in the adversary), plus with ``grid_points > 0`` (an affine adversary of
    at most 2 parameters) one at each member's best adversary on a grid of that many
    values per parameter on [-4, 4], so the answer is never above the grid's minimum;
    gradient descent on all of them, then the best per member. Returns the estimates over
    the common noise and the adversaries.
    """
    from gp_rhc.hallucination import rollout_sums, true_step
    from gp_rhc.policies import AffinePolicy, Population

    if objective not in ("J_r", "J_u"):
        raise ValueError(f"`objective` must be 'J_r' or 'J_u', got {objective!r}")
    gen = generator or torch.Generator().manual_seed(0)
    K, R = policies.K, require_int("restarts", restarts)
    index = 0 if objective == "J_r" else 1
    affine = isinstance(adversary, AffinePolicy)
    starts = []  # [K, P] each: one extra restart per entry
    if corners and affine:
        starts += [c.expand(K, -1) for c in adversary.corner_vectors()]
    if grid_points and affine and adversary.vector().numel() <= 2:
        starts.append(_grid_argmin(task, policies, adversary, index, noise, grid_points))
    R_rand = R
    R = R + len(starts)
    # member r*K + k faces pi_k; restart r starts every member at the same parameters
    # (restart 0 at ``adversary``, then N(0, spread^2) draws), so members get equal effort
    draws = Population(adversary, R_rand, gen, spread, keep=1)
    advs = Population(adversary, K * R)
    with torch.no_grad():
        if advs.members is None:  # affine: restart r's draw repeated for its K members
            advs.theta[: R_rand * K] = draws.theta.repeat_interleave(K, 0)
        else:
            for r in range(R_rand):
                for k in range(K):
                    advs.members[r * K + k].load_state_dict(draws.members[r].state_dict())
        for j, start in enumerate(starts):
            advs.theta[(R_rand + j) * K : (R_rand + j + 1) * K] = start
    batch = noise.stacked(K * R)

    def samples() -> torch.Tensor:  # [K * R, n]
        return rollout_sums(task, policies, advs, true_step(task, batch), batch)[index]

    gradient_play(
        [Player("adversaries", advs, "sum", -1, lr, clip=math.inf)],
        lambda: {"sum": samples().mean(-1).sum()},
        "sum",
        iters,
        tol=1e-6,  # on the batch's sum: the members of one batch stop together
    )
    with torch.no_grad():
        J = samples()
    best = J.mean(-1).reshape(R, K).argmin(0)  # [K]: the restart r of each member
    js = [int(r) * K + k for k, r in enumerate(best.tolist())]
    return [Estimate.of(J[j]) for j in js], [advs.member(j) for j in js]


def robust_values(
    task,
    policies,
    adversary: BoxPolicy,
    noise: CommonNoise,
    iters: int,
    restarts: int,
    generator: torch.Generator,
    grid_points: int = 0,
) -> tuple[tuple[list[Estimate], list[BoxPolicy]], tuple[list[Estimate], list[BoxPolicy]]]:
    """min_pibar J_r and min_pibar J_u (eqn:opt's two inner minima) of each member of a
    [`Population`][gp_rhc.policies.Population] on one draw ``noise``:
    [`best_responses`][gp_rhc.solvers.best_responses] of ``iters`` steps, ``restarts``
    starts and ``grid_points`` for each objective, each from a copy of ``generator``'s
    state (the same starts for J_r and J_u; ``generator`` itself is not advanced).
    Returns ((estimates, adversaries) for J_r, the same for J_u)."""
    out = []
    for objective in ("J_r", "J_u"):
        gen = torch.Generator()
        gen.set_state(generator.get_state())
        out.append(
            best_responses(
                task,
                policies,
                adversary,
                objective,
                noise,
                iters,
                restarts=restarts,
                generator=gen,
                grid_points=grid_points,
            )
        )
    return out[0], out[1]


def _grid_argmin(task, policies, adversary, index: int, noise, points: int) -> torch.Tensor:
    """Each member's best adversary parameters on a grid of ``points`` values per
    parameter on [-4, 4] (exhaustive, one batched rollout), [K, P]."""
    import itertools

    from gp_rhc.hallucination import rollout_sums, true_step

    values = torch.linspace(-4.0, 4.0, points, dtype=torch.float64).tolist()
    P = adversary.vector().numel()
    grid = torch.tensor(list(itertools.product(values, repeat=P)), dtype=torch.float64)
    K, G = policies.K, len(grid)
    thetas = grid.repeat_interleave(K, 0)  # rollout g*K + k: member k against grid point g
    batch = noise.stacked(K * G)
    with torch.no_grad():
        J = rollout_sums(
            task, policies, lambda s: adversary.evaluate(thetas, s), true_step(task, batch), batch
        )[index]
    best = J.mean(-1).reshape(G, K).argmin(0)  # [K]
    return grid[best]


def best_response(
    task, policy: BoxPolicy, adversary: BoxPolicy, objective: str, noise: CommonNoise, **kw
) -> tuple[Estimate, BoxPolicy]:
    """min_pibar J_g(f, pi, pibar) on the true f for one fixed pi (see
    [`best_responses`][gp_rhc.solvers.best_responses])."""
    from gp_rhc.policies import Population

    (est,), (adv,) = best_responses(task, Population(policy, 1), adversary, objective, noise, **kw)
    return est, adv


def hallucinated_value(
    hm: HallucinatedModel,
    policy: BoxPolicy,
    adversary: BoxPolicy,
    objective: str,
    sense: str,
    eta: BoxPolicy | None = None,
    iters: int = 100,
    lr: float = 0.1,
) -> tuple[Estimate, BoxPolicy]:
    """J^(o)_g = max_eta J_g(ftilde) (``sense="optimistic"``) or J^(p)_g = min_eta J_g(ftilde)
    (``"pessimistic"``) for fixed (pi, pibar), by gradient play on eta alone (eqn:opt_def,
    eqn:pes_def). Returns the estimate and the eta attaining it."""
    from gp_rhc.policies import eta_policy

    if objective not in ("J_r", "J_u"):
        raise ValueError(f"`objective` must be 'J_r' or 'J_u', got {objective!r}")
    if sense not in ("optimistic", "pessimistic"):
        raise ValueError(f"`sense` must be 'optimistic' or 'pessimistic', got {sense!r}")
    eta = eta_policy(hm.task) if eta is None else eta
    check_policies(hm.task, policy, adversary, eta)
    index = 0 if objective == "J_r" else 1

    def objectives():
        return {objective: hm.J(policy, adversary, eta)[index].value}

    sign = 1 if sense == "optimistic" else -1
    gradient_play([Player("eta", eta, objective, sign, lr)], objectives, objective, iters)
    with torch.no_grad():
        return hm.J(policy, adversary, eta)[index], eta
