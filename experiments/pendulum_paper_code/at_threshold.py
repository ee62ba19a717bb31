"""Runs scored against another threshold b: the violation columns at b, for runs whose
play does not depend on b.

A run's ledger writes the played pair's J_u and the played agent's robust J_u (the min
over best responses on the true f), neither of which depends on b; only the violations
(b - J_u)_+ and (b - robust J_u)_+ (eqn:cumu_vio) and V_T do. An unconstrained variant
(RH-UCRL: lam = 0, no dual step) plays the same episodes at every b, so its run at one b
is its run at every b, and this script reads its violations at another b from the columns
it has. A constrained or dual variant plans with b (line 9's [b - J_u]_+, the dual step):
its run at another b is another run, and the script refuses it unless it was run at that
b (where the columns it prints are the ledger's own).

Per run: the episodes played, how many have robust J_u < b, the robust violation over
the last ``--last`` episodes (mean), V_T at the last episode, and the lowest and highest
robust J_u. Per series (algorithm): the mean and 95% Student-t interval over seeds of the
last episodes' robust violation and of V_T.

Run: ``python experiments/pendulum_paper_code/at_threshold.py FOLDER [FOLDER ...] --b B
[--last N]`` (reads the folders' files; under a second).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from gp_rhc.algorithms.variants import variant
from gp_rhc.metrics import violation
from gp_rhc.plotting import RunData, group_runs, interval_text, load_runs


def plays_with_b(algorithm: str) -> bool:
    """Whether a variant's play depends on b: line 9 or 10 weighs [b - J_u]_+ (a
    constrained variant) or its multiplier moves with b - J_u (a dual one)."""
    v = variant(algorithm)
    return v.constrained or v.dual


def violations_at(rows: list[dict], b: float) -> tuple[np.ndarray, np.ndarray]:
    """(robust violation [T], V_T [T]) of a run's ledger rows at threshold ``b``:
    (b - robust J_u)_+ per episode and the running sum of (b - J_u)_+ (eqn:cumu_vio)."""
    robust = np.array([violation(b, float(r["robust_J_u"])) for r in rows])
    played = np.array([violation(b, float(r["J_u"])) for r in rows])
    return robust, np.cumsum(played)


def scored(run: RunData, b: float) -> tuple[np.ndarray, np.ndarray]:
    """``violations_at`` for one run, after checking that its play does not depend on b
    or that it was run at ``b``.

    Raises:
        ValueError: the run's variant plans with b and the run's b is another.
    """
    if plays_with_b(run.cfg["algorithm"]) and abs(run.threshold - b) > 1e-9:
        raise ValueError(
            f"{run.folder}: {run.cfg['algorithm']} plans with b (its run at b = "
            f"{run.threshold:g} is not its run at --b {b:g}); rerun it with b = {b:g} or "
            "score it at its own b"
        )
    return violations_at(run.rows, b)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folders", nargs="+", type=Path)
    parser.add_argument("--b", type=float, required=True, help="the threshold to score at")
    parser.add_argument("--last", type=int, default=3, help="episodes the violation averages")
    args = parser.parse_args()
    if args.last < 1:
        parser.error(f"--last must be at least 1, got {args.last}")
    for folder in args.folders:  # before any run is read
        if not (folder / "episodes.csv").is_file():
            parser.error(f"{folder} is not a results folder with episodes: no episodes.csv")
    runs = load_runs(args.folders[0], folders=args.folders)
    try:
        scores = {run.folder: scored(run, args.b) for run in runs}
    except ValueError as err:
        parser.error(str(err))
    print(f"At b = {args.b:g} (robust violation: mean of the last {args.last} episodes)\n")
    print(
        "| run | algorithm | run's b | episodes | robust J_u < b | robust violation | V_T "
        "| robust J_u |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for run in runs:
        robust, V = scores[run.folder]
        U = run.col("robust_J_u")
        print(
            f"| {run.folder.parent.name}/{run.folder.name} | {run.cfg['algorithm']} "
            f"| {run.threshold:g} | {len(U)} | {int((robust > 0).sum())} "
            f"| {robust[-args.last :].mean():.3g} | {V[-1]:.3g} | {U.min():.1f}-{U.max():.1f} |"
        )
    print("\n| series | seeds | robust violation [95%] | V_T [95%] |")
    print("|---|---|---|---|")
    for label, group in group_runs(runs).items():
        robust = [scores[r.folder][0][-args.last :].mean() for r in group]
        V = [scores[r.folder][1][-1] for r in group]
        print(f"| {label} | {len(group)} | {interval_text(robust)} | {interval_text(V)} |")


if __name__ == "__main__":
    main()
