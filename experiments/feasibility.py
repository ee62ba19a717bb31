"""Is an experiment's threshold b robustly feasible, and how far can pi* be below the
best policy? Value iteration on the Pendulum tasks says.

The oracle pi* of an experiment is the best policy a solver found in one class: it shows
that *its* answer is or is not robustly feasible, and gives a lower bound on the robust
reward. This script computes, by value iteration over a grid of (angle, speed)
(``gp_rhc.value_iteration``, theory/README.md choice 59) on the experiment's true f with
the process noise off, the mean over the experiment's start distribution of

- the **game value** of J_u and J_r: max_pi min_pibar over all Markov policies of both
  players. A b above the game value of J_u is infeasible against an unrestricted
  state-feedback adversary; one below it is met by some Markov agent against every
  adversary. The game value of J_r is what some agent attains against every adversary:
  pi*'s robust reward below it is the price of its class and its solve;
- the **fixed-adversary value** against an affine adversary of the speed alone (a
  member of the affine class the ledger's best responses search): max over all agent
  policies, an upper bound on every agent's robust value against that class. A b above
  it is infeasible in every agent class. Three such adversaries: abar = 0 (no push),
  abar = -tanh(10 thdot) on both components (pushes against the motion), and the
  tightest of the speed-only family found by ``tightest_speed_adversary`` (a weight
  grid, then Nelder-Mead over the two weights and biases, at half the smallest grid);
  the verdict takes the smallest bound. The zero adversary's is the largest; it is the
  one that bounds the published observation attack too (task ``pendulum_observation``,
  whose zero shift is this task's zero push to the bit): no agent's robust J_u against
  that attack exceeds the best Markov agent's J_u on the unattacked pendulum;

each at several grid sizes (the change under refinement is the discretisation's error),
then the verdict on b at the finest grid, and for the game value and the tightest bound
whether b is clear of it by more than the last refinement's change (``edge_note``; "at
the edge" where it is not: one more refinement could reverse the verdict).

Experiments: ``pendulum_paper_code`` (200 steps from random starts, b = 140 on the
sigmoid utility the ledger scores; also the indicator of the logged cost) and
``pendulum`` (experiment 2a: 20 steps from upright, b = 14; its process noise, std
0.005, is off here); ``pendulum_swingup200`` and ``pendulum_swingup200_random_start``
(experiment 2a's height cost over 200 steps, b = 140, from the hanging start and from
the paper code's random starts; ``experiments/pendulum/swingup200*.toml``).

Run: ``python experiments/feasibility.py EXPERIMENT [--quick] [--grids N ...]
[--bounds-only]`` (``pendulum_paper_code`` about 40 minutes on one core, ``pendulum``
about 10, each swing-up about 20; ``--quick``: the two smallest grids, a minute or two;
``--grids N [N ...]``: these grids, ascending, J_r on all but the finest as by default;
``--bounds-only``: the fixed-adversary rows alone, minutes).
"""

from __future__ import annotations

import argparse
import time

import torch

from gp_rhc.envs import make
from gp_rhc.value_iteration import (
    feasibility_verdict,
    fixed_adversary_value,
    game_value,
    speed_adversary,
    tightest_speed_adversary,
)

EXPERIMENTS = {  # name: (the experiment's task options with the noise off, whose b is the
    # experiment's; J_r's finest grid too: the 200-step game costs about 15 minutes a value
    # at 512 x 512)
    "pendulum_paper_code": (dict(variant="paper_code", smooth_cost=True), False),  # b = 140
    "pendulum": (dict(horizon=20, s0=[0.0, 0.0], noise_std=0.0, b=14.0), True),
    # experiments/pendulum/swingup200*.toml: the height cost over 200 steps, b = 140
    "pendulum_swingup200": (dict(horizon=200, noise_std=0.0, b=140.0), False),
    "pendulum_swingup200_random_start": (
        dict(horizon=200, noise_std=0.0, b=140.0, random_start=True),
        False,
    ),
}


def timed(fn, *args, **kw):
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t0


def rows(
    task, label: str, grids: list[int], objectives: tuple[str, ...], levels: int, game: bool = True
):
    """Yield (value, utility, grid, mean over starts, seconds) per objective, kind and
    grid, each as soon as it is computed; nothing for an empty ``grids``."""
    for objective in objectives if grids else ():
        for points in grids if game else []:
            v, s = timed(game_value, task, objective, points, points, adversary_levels=levels)
            yield (f"game, {objective}", label, points, v.expected(task), s)
        # searched at half the smallest grid, at most 64 (a search at 512 takes too long)
        search_points = min(grids[0] // 2, 64)
        (tight, _), search = timed(tightest_speed_adversary, task, objective, search_points)
        adversaries = {
            "zero (no push)": speed_adversary(task),  # bounds the observation attack too
            "-tanh(10 thdot)": speed_adversary(task, weight=-10.0),  # against the motion
            f"tightest speed-only ({search:.0f} s search)": tight,
        }
        for name, adv in adversaries.items():
            for points in grids:
                v, s = timed(fixed_adversary_value, task, adv, objective, points, points)
                yield (f"{name}, {objective}", label, points, v.expected(task), s)


def main(
    name: str, quick: bool, levels: int, game: bool = True, grids: list[int] | None = None
) -> None:
    """Print the table row by row as each value is computed (a long run that stops keeps
    what it printed), then the verdict on b at the finest grid."""
    torch.set_num_threads(1)
    options, finest_J_r = EXPERIMENTS[name]
    grids = grids or ([64, 128] if quick else [128, 256, 512])
    task = make("pendulum", **options)
    b = task.b
    parts = [
        rows(task, "as the ledger scores", grids, ("J_u",), levels, game),
        rows(task, "-", grids if finest_J_r else grids[:-1], ("J_r",), levels, game),
    ]
    if options.get("smooth_cost"):
        logged = make("pendulum", **{**options, "smooth_cost": False})
        parts.append(rows(logged, "indicator (logged cost)", grids[:-1], ("J_u",), levels, game))
    print(f"{name}: mean over the start distribution, b = {b:g}, {levels} push levels\n")
    print("| value | utility | grid (angle x speed) | mean over starts | seconds |")
    print("|---|---|---|---|---|", flush=True)
    table = []
    for row in (row for part in parts for row in part):
        value, utility, points, mean, seconds = row
        print(
            f"| {value} | {utility} | {points} x {points} | {mean:.2f} | {seconds:.0f} |",
            flush=True,
        )
        table.append(row)
    if not game:
        return
    ledger = [row for row in table if row[1] == table[0][1]]  # J_u as the ledger scores
    finest = [row for row in ledger if row[2] == grids[-1]]
    game_u = next(mean for value, _, _, mean, _ in finest if value == "game, J_u")
    tight = min((row for row in finest if "game" not in row[0]), key=lambda row: row[3])
    print("\n" + feasibility_verdict(b, game_u, tight[3]))
    for label, name in (("game value", "game, J_u"), ("upper bound", tight[0])):
        print(edge_note(b, label, [row[3] for row in ledger if row[0] == name]))


def edge_note(b: float, label: str, values: list[float]) -> str:
    """Whether b is clear of a value by more than its last change under refinement.

    Args:
        b: the threshold.
        label: what the value is ("game value", "upper bound").
        values: the value at each grid, coarsest first.

    Returns:
        A line saying b's margin to the value at the finest grid and that grid's change
        from the one before; "at the edge" where the margin is not larger than the
        change (one more refinement could move the value past b), and "not measured"
        where there is one grid.
    """
    head = f"{label} {values[-1]:.2f}, minus b: {values[-1] - b:+.2f}"
    if len(values) < 2:
        return f"{head}; one grid, so its change under refinement is not measured"
    change = values[-1] - values[-2]
    edge = "at the edge: refine the grid" if abs(values[-1] - b) <= abs(change) else "clear"
    return f"{head}; the last refinement moved it by {change:+.2f} ({edge})"


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("experiment", choices=sorted(EXPERIMENTS))
    parser.add_argument("--quick", action="store_true", help="the two smallest grids only")
    parser.add_argument("--levels", type=int, default=3, help="push levels per component")
    parser.add_argument(
        "--grids", type=int, nargs="+", help="grid sizes, ascending (default 128 256 512)"
    )
    parser.add_argument(
        "--bounds-only",
        action="store_true",
        help="the fixed-adversary rows alone, no game values (they take most of the time) "
        "and no verdict",
    )
    args = parser.parse_args()
    if args.grids and (args.quick or args.grids != sorted(set(args.grids)) or args.grids[0] < 16):
        parser.error("--grids: distinct sizes of at least 16, ascending, and not with --quick")
    main(args.experiment, args.quick, args.levels, game=not args.bounds_only, grids=args.grids)
