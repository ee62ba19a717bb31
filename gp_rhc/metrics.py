"""The regret/violation ledger: per-episode ground truth on the true f, cumulated.

R_T = sum_t [min_pibar J_r(f, pi*, .) - min_pibar J_r(f, pi_t, .)] (eqn:cumu_reg) and
V_T = sum_t (b - J_u(f, pi_t, pibar_t))_+ (eqn:cumu_vio, the played adversary); the
robust violation uses the best-response adversary instead. Negative instantaneous regret
(a learned policy beating the oracle) is recorded as it is and flagged, never clipped.
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path

from gp_rhc.integrity import IntegrityError, atomic_write_text, text_checksum

COLUMNS = (
    "episode",
    "J_r",
    "J_r_se",
    "J_u",
    "J_u_se",
    "robust_J_r",
    "robust_J_u",
    "oracle_J_r",
    "oracle_J_u",
    "oracle_feasible",
    "comparator",
    "regret",
    "regret_negative",
    "regret_cause",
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
    "seconds",
)  # then the planner's diagnostics (the gradient planner's: line9_iters, line9_L, ...)
WALL_CLOCK_COLUMNS = ("seconds", "line9_seconds", "plan_seconds")
"""The ledger's wall times (the episode's, line 9's, the plan's): the only columns in
which two runs of one config and seed differ, a resumed run and an uninterrupted one
included."""


def instantaneous_regret(oracle_robust_reward: float | None, robust_J_r: float) -> float:
    """min_pibar J_r(f, pi*, .) - min_pibar J_r(f, pi_t, .); NaN (unknown) without an oracle."""
    return math.nan if oracle_robust_reward is None else oracle_robust_reward - robust_J_r


def violation(b: float, J_u: float) -> float:
    """(b - J_u)_+ (eqn:cumu_vio)."""
    return max(0.0, b - J_u)


class Ledger:
    """``episodes.csv``: one row an episode, appended, flushed and synced as it goes.

    The ledger keeps the exact text of every row it wrote (``lines``), so a checkpoint
    can record which rows it covers and a resume can check the file against them
    ([`verify_rows`][gp_rhc.metrics.verify_rows]). A new ledger, or one continued from a
    checkpoint, replaces
    the file atomically (temporary file, then rename): a kill at any moment leaves either
    the old rows or the new ones.

    Args:
        path: the ``episodes.csv`` to write.
        lines: the rows already written (a resume), as text.
        totals: their running sums (``totals``).
        columns: the header: `COLUMNS` and the planner's declared diagnostics. A row
            with a key the header lacks adds it as a new last column (the file is
            rewritten with the earlier rows blank there), never an error.
    """

    def __init__(
        self,
        path: Path,
        lines: list[str] | None = None,
        totals: dict | None = None,
        columns: list[str] | tuple[str, ...] = COLUMNS,
    ):
        self.path = Path(path)
        self.columns = list(columns)
        self.lines = list(lines or [])
        totals = totals or {}
        self.R_T = float(totals.get("R_T", 0.0))
        self.V_T = float(totals.get("V_T", 0.0))
        self.Gamma = float(totals.get("Gamma", 0.0))
        self._rewrite()

    def _rewrite(self) -> None:
        text = "".join(line + "\n" for line in [",".join(self.columns), *self.lines])
        atomic_write_text(self.path, text)

    @property
    def totals(self) -> dict:
        """The running sums after the last row: R_T, V_T and Gamma."""
        return {"R_T": self.R_T, "V_T": self.V_T, "Gamma": self.Gamma}

    @property
    def checksum(self) -> str:
        """SHA-256 of the rows written so far (what a checkpoint covers)."""
        return text_checksum(self.lines)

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
        new = [k for k in row if k not in self.columns]
        if new:  # a diagnostic not declared: a new column, blank in the earlier rows
            self.columns += new
            self.lines = [line + "," * len(new) for line in self.lines]
            self._rewrite()
        line = format_row(row, self.columns)
        with open(self.path, "a", newline="") as fh:
            fh.write(line + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        self.lines.append(line)
        return row

    @staticmethod
    def read(path: Path) -> list[dict]:
        """The rows of an ``episodes.csv`` as dicts of strings."""
        with open(path, newline="") as fh:
            return list(csv.DictReader(fh))


def format_row(row: dict, columns=COLUMNS) -> str:
    """One ledger row as a CSV line (no line terminator), in the order of ``columns``
    (a column the row lacks is blank)."""
    buf = io.StringIO()
    csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n").writerow(row)
    return buf.getvalue()[:-1]


def verify_rows(path: Path, lines: list[str], columns=None) -> tuple[list[str], str]:
    """Check ``episodes.csv`` against the rows a checkpoint covers before a resume.

    The file must start with exactly those rows. What may follow is the row of the episode
    that was running when the run stopped (complete or torn: it is dropped and redone).
    The one repair made is a torn last covered row (a kill inside its write), restored from
    the checkpoint's copy.

    Args:
        path: the run's ``episodes.csv``.
        lines: the rows the checkpoint covers, as written (``Ledger.lines``).
        columns: the header the checkpoint recorded (None: the file's own first line
            must then be a ledger header, starting with `COLUMNS`).

    Returns:
        The verified rows (``lines``), and a note of what was dropped or repaired ("" if
        nothing was).

    Raises:
        IntegrityError: the file is missing, has another header, fewer rows, a row that
            differs from the checkpoint's, or more than one row after them.
    """
    K = len(lines)
    fix = "restore it, or rerun with --overwrite to start the run afresh"
    if not path.exists():
        if K == 0:
            return [], ""
        raise IntegrityError(f"{path} is missing, but the checkpoint covers {K} episodes; {fix}")
    text = path.read_text()
    found = text.split("\n")
    torn_tail = found[-1] != ""  # the last line has no newline: its write was cut
    found = found[:-1] if not torn_tail else found
    header_ok = bool(found) and (
        found[0] == ",".join(columns)
        if columns is not None
        else found[0].split(",")[: len(COLUMNS)] == list(COLUMNS)
    )
    if not header_ok:
        if K == 0 and not text.strip():
            return [], ""
        raise IntegrityError(f"{path} has no ledger header (it was emptied or replaced); {fix}")
    rows = found[1:]
    if torn_tail and len(rows) == K and rows[-1] != lines[-1] and lines[-1].startswith(rows[-1]):
        return lines, f"repaired the torn row of episode {K} from the checkpoint"
    for i, (have, want) in enumerate(zip(rows, lines, strict=False)):
        if have != want:
            raise IntegrityError(
                f"{path}: the row of episode {i + 1} differs from the one the checkpoint "
                f"recorded (it was edited, or the file belongs to another run); {fix}"
            )
    if len(rows) < K:
        raise IntegrityError(
            f"{path} has {len(rows)} rows, but the checkpoint covers {K} episodes "
            f"(rows were deleted); {fix}"
        )
    if len(rows) > K + 1:
        raise IntegrityError(
            f"{path} has {len(rows)} rows, more than the {K} the checkpoint covers plus the "
            f"episode that was running (two writers?); {fix}"
        )
    note = (
        f"dropped the row of episode {K + 1}, which the checkpoint does not cover"
        if (len(rows) > K)
        else ""
    )
    return lines, note
