"""Robust values of the Pendulum tasks over every policy, by value iteration on a grid.

The oracle pi* (``gp_rhc.oracles``) is the best policy a solver found in one class: a
lower bound on the robust optimum of eqn:opt, with no word on how far below it lies. On
a task whose state is two-dimensional and whose dynamics are deterministic, dynamic
programming over a grid of states answers the two questions a lower bound cannot.

- **The game value** (``game_value``): V_h(s) = max_a min_abar [g(s, a, abar) +
  V_{h+1}(f(s, a, abar))], V_H = 0, with g the per-step reward r (objective ``J_r``) or
  utility u (``J_u``). Its mean over the start distribution is max_pi min_pibar J_g over
  *all* Markov (time-dependent) policies of both players: the adversary, choosing its
  policy after pi, knows a = pi(s) at every state. A restricted adversary class can only
  do worse, so this is a lower bound on what some agent policy attains against the
  adversary classes of this project, and the robust value against an unrestricted
  adversary. A threshold b above the game value for J_u is infeasible against such an
  adversary: no agent policy of any class keeps its worst-case utility at b.
- **A fixed adversary's value** (``fixed_adversary_value``): V_h(s) = max_a [g(s, a,
  pibar0(s)) + V_{h+1}(f(s, a, pibar0(s)))], the best any agent policy does against one
  adversary policy pibar0. By weak duality, max_pi min_pibar J <= min_pibar max_pi J <=
  max_pi J(pi, pibar0) for any pibar0 in the adversary class, so this is an upper bound
  on the robust value of every agent policy of every class, against that adversary class
  (on pi*'s robust reward: how far the oracle can be below the optimum; on the robust
  utility: the largest b that can be feasible).

Discretisation, and how the numbers could be wrong: the angle is periodic (the pendulum's
f, r and u depend on it through sin and the wrapped angle only) and sampled at
``angle_points`` points, the speed at ``speed_points`` points on [-(8 + scale), 8 + scale]
(every reachable speed), V_{h+1} is read between grid points by bilinear interpolation,
the torque takes ``torques`` evenly spaced values in its box [-2, 2], and the adversary
(game value) ``adversary_levels`` values per component of its box [-1, 1]. Finite
torque levels and interpolation move the values either way, so a value is a computed
estimate, not a certificate: refine the grid and report the change
(``experiments/feasibility.py``). The brute-force test checks the recursion itself on
short horizons, where every action sequence can be enumerated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from gp_rhc.policies import AffinePolicy, BoxPolicy, adversary_policy
from gp_rhc.validation import require_int

OBJECTIVES = ("J_r", "J_u")


@dataclass
class GridValue:
    """V_0 on a grid of (wrapped angle, speed), and what it is the value of.

    Attributes:
        values: V_0 at the grid points [angle_points, speed_points].
        speed_max: the speed axis spans [-speed_max, speed_max].
        objective: ``"J_r"`` or ``"J_u"``.
        kind: ``"game"`` or ``"fixed adversary"``.
        torques: torque levels used; ``adversary_levels``: per component (1: fixed).
    """

    values: torch.Tensor
    speed_max: float
    objective: str
    kind: str
    torques: int
    adversary_levels: int

    def at(self, states: torch.Tensor) -> torch.Tensor:
        """V_0 at states [..., 2] (angle unwrapped or not), by bilinear interpolation."""
        return interpolate(self.values, self.speed_max, states)

    def expected(self, task, points: int = 201) -> float:
        """The mean of V_0 over the task's start distribution (uniform on its initial
        box), by the midpoint rule with ``points`` nodes per axis; V_0(s0) for a fixed
        start."""
        require_int("points", points)
        low, high = task.init_low, task.init_high
        axes = [
            lo + (hi - lo) * (torch.arange(points, dtype=torch.float64) + 0.5) / points
            if hi > lo
            else lo.reshape(1)
            for lo, hi in zip(low, high, strict=True)
        ]
        grid = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 2)
        return float(self.at(grid).mean())


def interpolate(values: torch.Tensor, speed_max: float, states: torch.Tensor) -> torch.Tensor:
    """Bilinear interpolation of ``values`` [A, V] (angles 2 pi k / A - pi, periodic;
    speeds evenly on [-speed_max, speed_max], clamped) at ``states`` [..., 2] -> [...]."""
    A, V = values.shape
    x = torch.remainder(states[..., 0] + math.pi, 2 * math.pi) / (2 * math.pi) * A
    y = ((states[..., 1] + speed_max) / (2 * speed_max) * (V - 1)).clamp(0.0, V - 1.0)
    x0, y0 = x.floor(), y.floor().clamp(max=V - 2)
    fx, fy = x - x0, y - y0
    i0 = x0.long() % A
    i1 = (i0 + 1) % A
    j0 = y0.long()
    flat = values.reshape(-1)

    def v(i, j):
        return flat[i * V + j]

    return (v(i0, j0) * (1 - fx) + v(i1, j0) * fx) * (1 - fy) + (
        v(i0, j0 + 1) * (1 - fx) + v(i1, j0 + 1) * fx
    ) * fy


def check_pendulum(task) -> float:
    """Refuse a task the grid cannot represent; return the speed range's half-width."""
    if getattr(task, "name", None) != "pendulum" or task.state_dim != 2:
        raise ValueError(
            "value iteration covers the two-dimensional Pendulum tasks "
            f'(`task = "pendulum"`), got {getattr(task, "name", type(task).__name__)!r}'
        )
    if task.noise_std != 0.0:
        raise ValueError(
            f"value iteration needs deterministic dynamics; task noise_std = "
            f"{task.noise_std:g} (pass noise_std=0, or use variant='paper_code')"
        )
    return float(task.state_high[1])  # every reachable speed: 8 + the push's scale


def _axes(task, angle_points: int, speed_points: int) -> tuple[torch.Tensor, float]:
    """Grid states [A * V, 2] (angle-major) and the speed half-width."""
    speed_max = check_pendulum(task)
    A = require_int("angle_points", angle_points, minimum=4)
    V = require_int("speed_points", speed_points, minimum=2)
    angles = torch.arange(A, dtype=torch.float64) * (2 * math.pi / A) - math.pi
    speeds = torch.linspace(-speed_max, speed_max, V, dtype=torch.float64)
    return torch.cartesian_prod(angles, speeds), speed_max


def _iterate(task, objective, angle_points, speed_points, torques, pushes, horizon, chunk):
    """(V_0 [A, V] of max_a min_abar [g + V_{h+1}(f)] over ``horizon`` steps (default
    H), the speed half-width).

    ``pushes(S_chunk)`` gives the adversary's candidates at each grid state [G, B, 2]
    (B = 1 for a fixed adversary)."""
    S, speed_max = _axes(task, angle_points, speed_points)
    grid_shape = (angle_points, speed_points)
    horizon = task.horizon if horizon is None else horizon
    if objective not in OBJECTIVES:
        raise ValueError(f"`objective` must be 'J_r' or 'J_u', got {objective!r}")
    stage_of = task.r if objective == "J_r" else task.u
    low, high = float(task.action_low[0]), float(task.action_high[0])  # the torque box
    a = torch.linspace(low, high, require_int("torques", torques, minimum=2), dtype=torch.float64)
    a = a[None, :, None, None]  # [1, Na, 1, 1]
    parts = []  # per chunk: (stage [G, Na, B], next states [G, Na, B, 2])
    for lo in range(0, S.shape[0], chunk):
        abar = pushes(S[lo : lo + chunk])  # [G, B, 2]
        shape = (abar.shape[0], a.shape[1], abar.shape[1])  # [G, Na, B]
        s = S[lo : lo + chunk, None, None, :].expand(*shape, 2)
        abar = abar[:, None].expand(*shape, 2)
        torque = a.expand(*shape, 1)
        parts.append((stage_of(s, torque, abar), task.f(s, torque, abar)))
    V = torch.zeros(grid_shape, dtype=torch.float64)
    for _ in range(require_int("horizon", horizon)):
        V = torch.cat(
            [(g + interpolate(V, speed_max, nxt)).amin(2).amax(1) for g, nxt in parts]
        ).reshape(grid_shape)
    return V, speed_max


def speed_adversary(task, weight=0.0, bias=0.0) -> AffinePolicy:
    """abar_j = tanh(weight_j thdot + bias_j): an affine adversary of the speed alone (a
    member of the affine class, and one the wrapped grid represents). ``weight`` and
    ``bias`` are numbers (the same on both components) or one per component; ``weight``
    = -10 pushes against the motion."""
    adv = adversary_policy(task, features=[1])
    with torch.no_grad():
        adv.W.copy_(torch.as_tensor(weight, dtype=torch.float64).reshape(-1, 1).expand_as(adv.W))
        adv.c.copy_(torch.as_tensor(bias, dtype=torch.float64).expand_as(adv.c))
    return adv


def tightest_speed_adversary(
    task,
    objective: str = "J_u",
    points: int = 64,
    weights: tuple[float, ...] = (-10.0, -1.0, 0.0, 1.0, 10.0),
    evaluations: int = 80,
    horizon: int | None = None,
) -> tuple[AffinePolicy, float]:
    """The speed-only adversary whose fixed-adversary value is the smallest found: the
    tightest weak-duality bound (``fixed_adversary_value``) this family gives.

    Every member of the family bounds every agent's robust value against the affine
    class, so the search can only tighten the bound, never make it invalid: the best of
    the grid of per-component weights ``weights`` (bias 0), then Nelder-Mead over the
    two weights and two biases from there, ``evaluations`` values at most, each at
    ``points`` x ``points`` (the coarse grid makes the search cheap; evaluate the
    adversary returned at finer grids for the bound itself).

    Returns:
        (the adversary, its fixed-adversary value at ``points``, mean over starts).
    """
    from scipy.optimize import minimize

    def value(x) -> float:
        adv = speed_adversary(task, weight=x[:2], bias=x[2:])
        v = fixed_adversary_value(task, adv, objective, points, points, horizon=horizon)
        return v.expected(task)

    _, x = min((value(x), x) for x in [(w0, w1, 0.0, 0.0) for w0 in weights for w1 in weights])
    steps = [max(1.0, abs(x[0]) / 2), max(1.0, abs(x[1]) / 2), 1.0, 1.0]  # the first simplex
    simplex = [list(x)] + [
        [xi + (h if i == j else 0.0) for j, xi in enumerate(x)] for i, h in enumerate(steps)
    ]
    fit = minimize(
        value, x, method="Nelder-Mead", options={"maxfev": evaluations, "initial_simplex": simplex}
    )
    x = list(fit.x)  # the best vertex seen, the grid's best among them
    return speed_adversary(task, weight=x[:2], bias=x[2:]), float(fit.fun)


def game_value(
    task,
    objective: str = "J_u",
    angle_points: int = 128,
    speed_points: int = 128,
    torques: int = 21,
    adversary_levels: int = 3,
    horizon: int | None = None,
    chunk: int = 4096,
) -> GridValue:
    """V_0 of max_a min_abar on the grid (the module docstring): max_pi min_pibar J_g over
    all Markov policies of both players.

    Args:
        task: a Pendulum task with deterministic dynamics.
        objective: ``"J_r"`` (reward) or ``"J_u"`` (utility).
        angle_points, speed_points: grid points per axis.
        torques: torque levels on [-2, 2].
        adversary_levels: levels per adversary component on [-1, 1] (their product).
        horizon: steps (default the task's H).
        chunk: grid states per block (memory).

    Returns:
        the [`GridValue`][gp_rhc.value_iteration.GridValue].
    """
    n = require_int("adversary_levels", adversary_levels, minimum=2)
    axes = [
        torch.linspace(float(lo), float(hi), n, dtype=torch.float64)
        for lo, hi in zip(task.adversary_low, task.adversary_high, strict=True)
    ]
    box = torch.cartesian_prod(*axes)  # [B, 2]: the push box's levels

    def pushes(s):
        return box.expand(s.shape[0], *box.shape)

    V, speed_max = _iterate(
        task, objective, angle_points, speed_points, torques, pushes, horizon, chunk
    )
    return GridValue(V, speed_max, objective, "game", torques, adversary_levels)


def fixed_adversary_value(
    task,
    adversary: BoxPolicy,
    objective: str = "J_u",
    angle_points: int = 128,
    speed_points: int = 128,
    torques: int = 21,
    horizon: int | None = None,
    chunk: int = 4096,
) -> GridValue:
    """V_0 of max_a against the fixed ``adversary`` on the grid: max_pi J_g(pi, pibar0)
    over all Markov agent policies, an upper bound on max_pi min_pibar J_g for every
    adversary class containing pibar0 (weak duality; the module docstring).

    The adversary must not depend on the unwrapped angle (the grid wraps it): e.g. an
    affine adversary of the speed alone (``features=[1]``, as `speed_adversary` builds).
    This is checked at the grid points, a shift of the angle by 2 pi must leave its
    output unchanged, and refused otherwise.
    """
    turn = torch.tensor([2 * math.pi, 0.0], dtype=torch.float64)

    def pushes(s):
        with torch.no_grad():
            abar = adversary(s)
            if not torch.allclose(abar, adversary(s + turn), rtol=0.0, atol=1e-12):
                raise ValueError(
                    "the adversary's output changes when the angle moves by 2 pi, so the "
                    "wrapped grid cannot represent it; use one of the speed alone "
                    "(adversary_policy(task, features=[1]))"
                )
        return abar[:, None]  # [G, 1, 2]

    V, speed_max = _iterate(
        task, objective, angle_points, speed_points, torques, pushes, horizon, chunk
    )
    return GridValue(V, speed_max, objective, "fixed adversary", torques, 1)


def feasibility_verdict(b: float, game_u: float, upper_u: float) -> str:
    """What a game value and a fixed-adversary value of J_u say about a threshold b.

    b <= the game value: some Markov agent meets b against every adversary (feasible);
    b > the fixed-adversary value: no agent of any class meets b against an adversary
    class that holds that adversary (infeasible); in between, infeasible against an
    unrestricted adversary and open against the class.
    """
    if b <= game_u:
        return f"b = {b:g} is feasible against every adversary (game value {game_u:.1f})"
    if b > upper_u:
        return f"b = {b:g} is infeasible in every agent class (upper bound {upper_u:.1f})"
    return (
        f"b = {b:g} is infeasible against an unrestricted adversary (game value "
        f"{game_u:.1f}); against the affine class it is open (upper bound {upper_u:.1f})"
    )


def feasibility_bracket(task, b: float, points: int = 128) -> dict:
    """The game value and the tightest speed-only bound of J_u and J_r at ``points`` x
    ``points`` (means over the start distribution), and the verdict on b.

    One grid, so the values are estimates whose discretisation error is not measured
    here (``experiments/feasibility.py`` refines the grid); the bound's adversary is
    searched at ``points // 2`` (`tightest_speed_adversary`).

    Returns:
        {"game_J_u", "bound_J_u", "game_J_r", "bound_J_r", "verdict"}.
    """
    points = require_int("points", points, minimum=8)
    out = {}
    for objective in OBJECTIVES:
        game = game_value(task, objective, points, points).expected(task)
        adversary, _ = tightest_speed_adversary(task, objective, points // 2)
        bound = fixed_adversary_value(task, adversary, objective, points, points)
        out |= {f"game_{objective}": game, f"bound_{objective}": bound.expected(task)}
    return out | {"verdict": feasibility_verdict(b, out["game_J_u"], out["bound_J_u"])}
