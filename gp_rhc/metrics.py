"""The regret/violation ledger: per-episode ground truth on the true f, cumulated.

R_T = sum_t [min_pibar J_r(f, pi*, .) - min_pibar J_r(f, pi_t, .)] (eqn:cumu_reg) and
V_T = sum_t (b - J_u(f, pi_t, pibar_t))_+ (eqn:cumu_vio, the played adversary); the
robust violation uses the best-response adversary instead. Negative instantaneous regret
(a learned policy beating the oracle) is recorded as it is and flagged, never clipped.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

COLUMNS = (
    "episode",
    "J_r",
    "J_r_se",
    "J_u",
    "J_u_se",
    "robust_J_r",
    "robust_J_u",
    "regret",
    "regret_negative",
    "violation",
    "robust_violation",
    "R_T",
    "V_T",
    "beta",
    "info_gain",
    "Gamma",
    "coverage",
    "sigma_sum",
    "L_pi",
    "L_pibar",
    "logged_reward",
    "logged_cost",
    "line9_iters",
    "line9_L",
    "line10_iters",
    "line10_L",
    "seconds",
)


def instantaneous_regret(oracle_robust_reward: float | None, robust_J_r: float) -> float:
    """min_pibar J_r(f, pi*, .) - min_pibar J_r(f, pi_t, .); NaN (unknown) without an oracle."""
    return math.nan if oracle_robust_reward is None else oracle_robust_reward - robust_J_r


def violation(b: float, J_u: float) -> float:
    """(b - J_u)_+ (eqn:cumu_vio)."""
    return max(0.0, b - J_u)


class Ledger:
    """``episodes.csv``: one row an episode, appended and flushed as it goes."""

    def __init__(self, path: Path, keep_rows: int = 0) -> None:
        self.path = Path(path)
        rows = self.read(self.path)[:keep_rows] if keep_rows and self.path.exists() else []
        self.R_T = float(rows[-1]["R_T"]) if rows else 0.0
        self.V_T = float(rows[-1]["V_T"]) if rows else 0.0
        self.Gamma = float(rows[-1]["Gamma"]) if rows else 0.0
        with open(self.path, "w", newline="") as fh:  # drop rows after the checkpoint
            writer = csv.DictWriter(fh, fieldnames=COLUMNS)
            writer.writeheader()
            writer.writerows(rows)

    def append(self, row: dict) -> dict:
        """Accumulate R_T, V_T and Gamma, write the row, flush; returns the full row."""
        self.R_T += row["regret"]
        self.V_T += row["violation"]
        self.Gamma += row.pop("Gamma_increment")
        row = {
            **row,
            "R_T": self.R_T,
            "V_T": self.V_T,
            "Gamma": self.Gamma,
            "regret_negative": bool(row["regret"] < 0),
        }
        with open(self.path, "a", newline="") as fh:
            csv.DictWriter(fh, fieldnames=COLUMNS).writerow(row)
            fh.flush()
        return row

    @staticmethod
    def read(path: Path) -> list[dict]:
        with open(path, newline="") as fh:
            return list(csv.DictReader(fh))
