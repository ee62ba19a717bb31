"""Exponent fits against planted power laws, the bootstrap against hand-computed cases,
and the theorem's nominal exponents against the rates written out in theory/README.md."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gp_rhc.plotting import RunData
from gp_rhc.rates import (
    bootstrap_mean,
    family_rates,
    nominal_exponent,
    rates_table,
    second_half,
    verdict,
    window_slope,
)


def fake_run(R, V, seed=0, kappa=None, Gamma=None, label="s"):
    T = len(R)
    Gamma = np.log1p(np.arange(1, T + 1)) if Gamma is None else Gamma
    rows = [
        {"R_T": str(r), "V_T": str(v), "Gamma": str(g), "robust_violation": "0.5"}
        for r, v, g in zip(R, V, Gamma, strict=True)
    ]
    cfg = {"label": label, "algorithm": "rhc_ucrl", "seed": seed, "lam_kappa": kappa, "task": "w"}
    return RunData(Path("."), cfg, rows)


def test_window_slope_recovers_a_planted_power_law():
    T = np.arange(1.0, 201.0)
    assert window_slope(*second_half(3.0 * T**0.7)) == pytest.approx(0.7, abs=1e-12)
    assert math.isnan(window_slope(T, np.where(T > 150, -1.0, T)))  # not positive throughout
    assert second_half(np.arange(10.0))[0][0] == 5.0  # episodes 5..10 of 10


def test_bootstrap_mean_interval():
    assert bootstrap_mean([2.0, 2.0, 2.0]) == (2.0, 2.0, 2.0)
    m, lo, hi = bootstrap_mean([0.0, 1.0] * 10)
    assert m == 0.5 and 0.25 < lo < 0.5 < hi < 0.75  # sd of the mean 0.11: +-0.22
    assert bootstrap_mean([math.nan, 1.5]) == (1.5, 1.5, 1.5)
    assert all(math.isnan(x) for x in bootstrap_mean([]))


@pytest.mark.parametrize("kappa, R, V", [(None, 0.5, 1.0), (0.25, 0.75, 0.75), (0.4, 0.9, 0.6)])
def test_nominal_exponents_are_the_written_out_bounds(kappa, R, V):
    assert nominal_exponent("R_T", kappa) == pytest.approx(R)
    assert nominal_exponent("V_T", kappa) == pytest.approx(V)
    with pytest.raises(ValueError, match="quantity"):
        nominal_exponent("regret", kappa)
    assert math.isnan(nominal_exponent("robust_V_T", kappa))


def test_verdicts():
    assert verdict((0.4, 0.3, 0.5), 0.5, 0.9) == "yes"
    assert verdict((0.6, 0.5, 0.7), 0.5, 0.9) == "within the log factors"
    assert verdict((0.95, 0.9, 1.0), 0.5, 0.9) == "no"
    assert verdict((0.95, 0.9, 1.0), 0.5, math.nan) == "no"
    assert verdict((math.nan,) * 3, 0.5, 0.9) == "unknown"


def test_series_rates_measure_each_seed_and_scale_by_information():
    T = np.arange(1.0, 101.0)
    runs = [fake_run(c * T**0.6, 2.0 * T**0.9, seed=k) for k, c in enumerate((1.0, 2.0, 4.0))]
    runs.append(fake_run(-T, 2.0 * T**0.9, seed=3))  # R_T < 0: left out of the R_T fit
    R, V, robust = rates_table(runs)
    assert R.measured[0] == pytest.approx(0.6, abs=1e-9) and R.not_positive == 1
    assert V.measured == pytest.approx((0.9, 0.9, 0.9), abs=1e-9) and V.not_positive == 0
    assert R.nominal == 0.5 and V.nominal == 1.0
    assert R.held.startswith("no") and "1 of 4 seeds" in R.held  # no bound slope: no audit
    assert V.held == "yes"
    # V_T / sqrt(T Gamma_T) at T = 100, averaged over the four seeds
    assert V.scaled[100] == pytest.approx(2.0 * 100**0.9 / math.sqrt(100 * math.log(101)))
    # the robust violations 0.5 an episode sum to T / 2: exponent 1, which thm:1 does not bound
    assert robust.measured[0] == pytest.approx(1.0) and math.isnan(robust.nominal)
    assert robust.held == "not bounded by thm:1 (measured only)"
    negative = rates_table([fake_run(-T, T, seed=k) for k in range(2)])[0]
    assert negative.held == "R_T <= 0 in every seed (somewhere in its window): holds trivially"


def test_family_rates_fit_across_the_runs_lengths():
    runs = []
    for seed in (0, 1):
        for T in (25, 50, 100, 200):
            t = np.arange(1.0, T + 1)
            runs.append(fake_run(5.0 * t**0.3, 0.0 * t + T**0.8, seed=seed, kappa=0.25))
    R, V, _ = family_rates("f", runs)
    assert R.measured[0] == pytest.approx(0.3, abs=1e-9)  # the finals 5 T^0.3
    assert V.measured[0] == pytest.approx(0.8, abs=1e-9)
    assert (R.nominal, V.nominal, R.T, R.seeds) == (0.75, 0.75, 200, 2)


def test_rates_figure_draws_every_series_and_family(tmp_path):
    import csv

    from gp_rhc.plotting import plot_rates

    T = np.arange(1.0, 61.0)
    runs = [fake_run(T**0.6, T**0.9, seed=k, label="fixed") for k in range(2)]
    for T_ in (25, 50):
        t = np.arange(1.0, T_ + 1)
        runs.append(fake_run(t**0.7, t**0.5, kappa=0.25))
    png = plot_rates(runs, tmp_path)
    assert png.exists() and (tmp_path / "rates.svg").exists()
    with open(tmp_path / "rates.csv", newline="") as fh:
        series = {row["series"] for row in csv.DictReader(fh)}
    assert {"fixed:R_T", "fixed:V_T", "w, lam = T^0.25:R_T", "w, lam = T^0.25:V_T"} <= series
