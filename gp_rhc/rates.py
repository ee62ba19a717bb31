"""Measured growth rates of R_T and V_T set against thm:1's predicted exponents.

The theorem bounds R_T and V_T by O~(sqrt(T Gamma_T)); written out (theory/README.md
choice 28) the regret bound carries L_{r,lam,u} = L_r + lam L_u and the violation bound
the term T c R_max / lam, so the **nominal exponents** (Gamma_T and beta_T
poly-logarithmic, their factors dropped) are

    lam fixed:      R_T ~ T^{1/2},          V_T ~ T^{1}   (the lam term is linear),
    lam = T^kappa:  R_T ~ T^{1/2 + kappa},  V_T ~ T^{1 - kappa}.

Over a finite range the log factors (beta_T^H above all) steepen the bound itself, so
each prediction is also given as the **bound's own slope**: the log-log slope of the
explicit bound ([`log10_bounds`][gp_rhc.plotting.log10_bounds], with the run's measured
beta_t, Gamma_t and constants) over the same window as the measurement.

A measured exponent is the least-squares slope of log X_T on log T over the second half
of a run (T/2 .. T), per seed, with a percentile bootstrap interval of the mean over
seeds. For lam = T^kappa, where lam depends on T, each T is a run of its own and the
slope is taken across the runs' final values.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from gp_rhc.validation import require_choice

QUANTITIES = ("R_T", "V_T", "robust_V_T")


def nominal_exponent(quantity: str, lam_kappa: float | None) -> float:
    """The exponent of T in thm:1's written-out bound on ``quantity`` ("R_T" or "V_T"),
    log factors dropped (module docstring; theory/README.md choice 28); NaN for
    "robust_V_T", the sum of the robust violations (b - min_pibar J_u(f, pi_t, .))_+,
    which the theorem does not bound (its V_T is eqn:cumu_vio's, with the played
    adversary; theory/README.md choice 48)."""
    require_choice("quantity", quantity, QUANTITIES)
    kappa = 0.0 if lam_kappa is None else lam_kappa
    if quantity == "R_T":
        return 0.5 + kappa
    if quantity == "V_T":
        return 1.0 - kappa
    return math.nan


def cumulative(run, quantity: str) -> np.ndarray:
    """The per-T series of ``quantity`` for one run [T]: the ledger's R_T or V_T, or the
    running sum of its robust violations for "robust_V_T"."""
    if quantity == "robust_V_T":
        return np.cumsum(run.col("robust_violation"))
    return run.col(quantity)


def window_slope(T: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of log y on log T; NaN when fewer than 3 points or any y <= 0
    (a log-log slope of a sum that is not positive throughout is not defined)."""
    T, y = np.asarray(T, dtype=float), np.asarray(y, dtype=float)
    if T.size < 3 or not np.all(np.isfinite(y)) or np.any(y <= 0):
        return math.nan
    return float(np.polyfit(np.log(T), np.log(y), 1)[0])


def second_half(y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, y_T) over episodes ceil(T/2) .. T of a per-episode series y [T]."""
    T = np.arange(1, len(y) + 1, dtype=float)
    start = math.ceil(len(y) / 2) - 1
    return T[start:], np.asarray(y, dtype=float)[start:]


def bootstrap_mean(
    values: list[float], draws: int = 4000, seed: int = 0
) -> tuple[float, float, float]:
    """(mean, 2.5% and 97.5% percentiles of the bootstrap mean) over the finite values,
    resampled with replacement; the interval is one point for one value, NaN for none."""
    v = np.array([x for x in values if math.isfinite(x)], dtype=float)
    if v.size == 0:
        return math.nan, math.nan, math.nan
    if v.size == 1:
        return float(v[0]), float(v[0]), float(v[0])
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, v.size, size=(draws, v.size))].mean(1)
    return float(v.mean()), float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))


def verdict(measured: tuple[float, float, float], nominal: float, bound: float) -> str:
    """Did the run grow no faster than predicted? "yes" when the interval's upper end is
    at most the nominal exponent; "within the log factors" when it is above the nominal
    exponent but at most the bound's own slope; "no" when above both; "unknown" when
    nothing was measured."""
    _, _, hi = measured
    if not math.isfinite(hi):
        return "unknown"
    if not math.isfinite(nominal):
        return "not bounded by thm:1 (measured only)"
    if hi <= nominal:
        return "yes"
    if math.isfinite(bound) and hi <= bound:
        return "within the log factors"
    return "no"


@dataclass
class Rate:
    """One row of the rates table: a quantity of one series."""

    series: str
    quantity: str
    T: int
    seeds: int
    nominal: float
    bound_slope: float
    measured: tuple[float, float, float]
    not_positive: int  # seeds whose X_T was <= 0 somewhere in the window
    scaled: dict[int, float] = field(default_factory=dict)  # T -> mean X_T / sqrt(T Gamma_T)

    @property
    def held(self) -> str:
        """The verdict, or why there is none (X_T <= 0 in every seed: the bound holds
        trivially)."""
        if self.not_positive == self.seeds:
            return f"{self.quantity} <= 0 in every seed (somewhere in its window): holds trivially"
        out = verdict(self.measured, self.nominal, self.bound_slope)
        if self.not_positive:
            out += f" ({self.not_positive} of {self.seeds} seeds <= 0, left out)"
        return out


def finite_mean(values: list[float]) -> float:
    """The mean of the finite values (NaN when there is none)."""
    v = [x for x in values if math.isfinite(x)]
    return float(np.mean(v)) if v else math.nan


def scaled_by_information(run, quantity: str) -> dict[int, float]:
    """X_T / sqrt(T Gamma_T) at T/4, T/2 and T of one run (Gamma_T from its ledger)."""
    y, Gamma = cumulative(run, quantity), run.col("Gamma")
    T = len(y)
    out = {}
    for t in sorted({max(1, T // 4), max(1, T // 2), T}):
        denominator = math.sqrt(t * Gamma[t - 1]) if Gamma[t - 1] > 0 else math.nan
        out[t] = float(y[t - 1] / denominator)
    return out


def bound_slope(run, quantity: str) -> float:
    """The log-log slope of the explicit bound on ``quantity`` over the run's second half
    (NaN without the audit's constants, or without a violation bound)."""
    from gp_rhc.plotting import log10_bounds

    bounds = log10_bounds(run)
    if bounds is None or quantity not in bounds:
        return math.nan
    T, log10 = second_half(bounds[quantity])
    return window_slope(T, 10.0**log10) if np.all(np.isfinite(log10)) else math.nan


def series_rates(label: str, group: list) -> list[Rate]:
    """The rates rows of one series of runs of equal length (one per seed)."""
    T = min(len(r.rows) for r in group)
    kappa = group[0].cfg.get("lam_kappa")
    rows = []
    for q in QUANTITIES:
        slopes = [window_slope(*second_half(cumulative(r, q)[:T])) for r in group]
        scaled = defaultdict(list)
        for r in group:
            for t, v in scaled_by_information(r, q).items():
                scaled[t].append(v)
        rows.append(
            Rate(
                series=label,
                quantity=q,
                T=T,
                seeds=len(group),
                nominal=nominal_exponent(q, kappa),
                bound_slope=finite_mean([bound_slope(r, q) for r in group]),
                measured=bootstrap_mean(slopes),
                not_positive=sum(not math.isfinite(s) for s in slopes),
                scaled={t: finite_mean(v) for t, v in scaled.items()},
            )
        )
    return rows


def family_rates(label: str, runs: list) -> list[Rate]:
    """The rates rows of a lam = T^kappa family: runs of several lengths T (lam depends
    on T), the slope per seed across the runs' final X_T, bootstrapped over seeds."""
    by_seed = defaultdict(list)
    for r in runs:
        by_seed[r.cfg["seed"]].append(r)
    kappa = runs[0].cfg["lam_kappa"]
    lengths = sorted({len(r.rows) for r in runs})
    rows = []
    for q in QUANTITIES:
        slopes = []
        for seed_runs in by_seed.values():
            finals = sorted((len(r.rows), cumulative(r, q)[-1]) for r in seed_runs)
            Ts, ys = zip(*finals, strict=True)
            slopes.append(window_slope(np.array(Ts), np.array(ys)))
        rows.append(
            Rate(
                series=label,
                quantity=q,
                T=lengths[-1],
                seeds=len(by_seed),
                nominal=nominal_exponent(q, kappa),
                bound_slope=math.nan,
                measured=bootstrap_mean(slopes),
                not_positive=sum(not math.isfinite(s) for s in slopes),
            )
        )
    return rows


def families(runs: list) -> tuple[dict, dict]:
    """The runs split into series of fixed lam ({label: runs}) and lam = T^kappa families
    ({"<task>, lam = T^kappa": runs}, every length T together)."""
    fixed, by_kappa = defaultdict(list), defaultdict(list)
    for r in runs:
        kappa = r.cfg.get("lam_kappa")
        if kappa is None:
            fixed[r.label].append(r)
        else:
            by_kappa[f"{r.cfg['task']}, lam = T^{kappa:g}"].append(r)
    return dict(fixed), dict(by_kappa)


def rates_table(runs: list) -> list[Rate]:
    """Every rates row of a set of runs: each fixed-lam series, then each kappa family."""
    fixed, by_kappa = families(runs)
    out = []
    for label, group in fixed.items():
        out += series_rates(label, group)
    for label, group in by_kappa.items():
        out += family_rates(label, group)
    return out
