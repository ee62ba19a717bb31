"""Have a sweep's learners converged? Each run's last episodes against the ones before.

Issue 15 asks for the control experiments "run until the learners' robust reward has
plateaued", and to say how that was judged. The judgement here: a run's robust reward
has **plateaued** when the mean robust J_r of its last ``window`` episodes differs from
the mean of the ``window`` episodes before by at most ``tol`` times the horizon H (J_r
is a sum of H rewards in [0, 1]). The robust violation [b - robust J_u]_+ is read the
same way and reported beside it (a run can settle in reward while its violation still
moves), as is the last window's robust J_u.

Run: ``python experiments/plateau.py RESULTS_FOLDER [--window 5] [--tol 0.05]`` (the
sweep's ``out``; every run folder in it, as the figures read them).
"""

from __future__ import annotations

import argparse
import statistics
from dataclasses import dataclass
from pathlib import Path

from gp_rhc.plotting import load_runs, series_of


@dataclass
class Change:
    """One run's last window against the window before (means over episodes)."""

    run: str
    before: float  # robust J_r, the window before the last
    last: float  # robust J_r, the last window
    violation_before: float
    violation_last: float
    utility_last: float  # robust J_u, the last window
    plateaued: bool


def windows(values: list[float], window: int) -> tuple[float, float]:
    """The means of the window before the last and of the last ``window`` values.

    Raises:
        ValueError: fewer than 2 ``window`` values, or ``window`` < 1.
    """
    if window < 1 or len(values) < 2 * window:
        raise ValueError(
            f"`window` = {window} needs >= 1 and at least {2 * max(window, 1)} episodes, "
            f"got {len(values)}"
        )
    return statistics.mean(values[-2 * window : -window]), statistics.mean(values[-window:])


def run_change(name: str, rows: list[dict], horizon: int, window: int, tol: float) -> Change:
    """The robust reward's and robust violation's last-window change of one run.

    Args:
        name: the run's folder name.
        rows: its ``episodes.csv`` rows.
        horizon: its task's H; the plateau tolerance is ``tol * horizon``.
        window: episodes per window.
        tol: the plateau tolerance, times H.
    """
    col = {k: [float(r[k]) for r in rows] for k in ("robust_J_r", "robust_violation", "robust_J_u")}
    before, last = windows(col["robust_J_r"], window)
    v_before, v_last = windows(col["robust_violation"], window)
    _, u_last = windows(col["robust_J_u"], window)
    plateaued = abs(last - before) <= tol * horizon
    return Change(name, before, last, v_before, v_last, u_last, plateaued)


def judge_runs(folder: Path, window: int, tol: float) -> tuple[list[Change], list[str]]:
    """Judge every ended run under ``folder`` (a sweep's ``out``, or one run folder).

    A run that has not ended (no ``summary.json``: still playing, or stopped) is not
    judged: its last window is not the run's last, so "plateaued" would describe an
    episode the run has not reached.

    Returns:
        The ended runs' changes, and the others as "name (k of T episodes)".

    Raises:
        FileNotFoundError: no run folder is under ``folder``.
    """
    changes, unfinished = [], []
    for run in load_runs(folder, with_empty=True):
        if run.ended:
            changes.append(run_change(run.folder.name, run.rows, run.task.horizon, window, tol))
        else:
            unfinished.append(run.progress)
    return changes, unfinished


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", type=Path, help="a sweep's results folder")
    parser.add_argument("--window", type=int, default=5, help="episodes per window")
    parser.add_argument("--tol", type=float, default=0.05, help="plateau tolerance, times H")
    args = parser.parse_args()
    try:
        changes, unfinished = judge_runs(args.folder, args.window, args.tol)
    except FileNotFoundError as err:
        raise SystemExit(str(err)) from None
    if not changes:
        raise SystemExit(
            f"{args.folder}: no run has ended yet"
            + (f" (not ended: {', '.join(unfinished)})" if unfinished else "")
        )
    w = args.window
    print(
        f"| run | robust J_r, {w} before | last {w} | change | plateaued | "
        f"robust violation, {w} before | last {w} | robust J_u, last {w} |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for c in changes:
        print(
            f"| {c.run} | {c.before:.1f} | {c.last:.1f} | {c.last - c.before:+.1f} | "
            f"{'yes' if c.plateaued else 'no'} | {c.violation_before:.2f} | "
            f"{c.violation_last:.2f} | {c.utility_last:.1f} |"
        )
    print("\n| series | runs plateaued | median abs. change | largest | violation change, mean |")
    print("|---|---|---|---|---|")
    for name in sorted({series_of(c.run) for c in changes}):
        group = [c for c in changes if series_of(c.run) == name]
        moves = [abs(c.last - c.before) for c in group]
        dv = statistics.mean(c.violation_last - c.violation_before for c in group)
        print(
            f"| {name} | {sum(c.plateaued for c in group)}/{len(group)} | "
            f"{statistics.median(moves):.1f} | {max(moves):.1f} | {dv:+.2f} |"
        )
    if unfinished:
        print(f"\nNot judged, not ended (no summary.json): {', '.join(unfinished)}")


if __name__ == "__main__":
    main()
