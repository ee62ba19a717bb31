"""Figures render from a small audited run and draw the expected series (via their CSV)."""

import csv
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from gp_rhc.audit import AuditOptions, audit_run
from gp_rhc.config import load_config
from gp_rhc.plotting import fit_loglog_slope, interval_text, mean_band, plot_all, slope_text
from gp_rhc.runner import run

THEORY = Path(__file__).parent / "fixtures" / "rkhs_theory.toml"


def series(path):
    with open(path) as fh:
        return {(r.get("series"), r.get("label")) for r in csv.DictReader(fh)}


def test_every_figure_renders_with_its_series(tmp_path):
    for seed in (0, 1):
        folder = tmp_path / f"s{seed}"
        run(load_config(THEORY, seed=seed), folder)
        audit_run(folder, AuditOptions(particles=4, minmax_iters=10, lsigma_points=200))
    figures = plot_all(tmp_path)
    names = {f.stem for f in figures}
    assert names == {"curves", "paper_style", "bounds", "calibration", "information", "audit"}
    for f in figures:
        assert f.exists() and f.with_suffix(".svg").exists() and f.with_suffix(".csv").exists()
    bounds = {s for s, _ in series(tmp_path / "figures" / "bounds.csv")}
    assert {"R_T", "V_T", "R_T/sqrt(T Gamma_T)", "log10_bound_R_T", "log10_bound_V_T"} <= bounds
    assert {"reliability", "coverage"} <= {
        s for s, _ in series(tmp_path / "figures" / "calibration.csv")
    }
    assert {"info_gain", "Gamma", "rate"} <= {
        s for s, _ in series(tmp_path / "figures" / "information.csv")
    }
    audit_series = {s for s, _ in series(tmp_path / "figures" / "audit.csv")}
    assert {"calibration", "state_bind", "reward_bind"} <= audit_series
    with open(tmp_path / "figures" / "bounds.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if r["series"] == "log10_bound_R_T"]
    assert len(rows) == 4 and all(math.isfinite(float(r["mean"])) for r in rows)
    # the experiments' result table reads the same runs
    from tests.test_runner import summarize_module

    table = summarize_module().summarize(tmp_path)
    assert "| rhc_ucrl | 2 |" in table and "| transition_bind |" in table
    assert "| rhc_ucrl | 8/8 | 8/8 |" in table  # 2 seeds x 4 episodes, all held
    # the robust columns name the fixture's own best-response budget ([ledger] there)
    assert "best response (20 steps × 2 starts on 4 noise sequences;" in table
    # a run still playing (no summary.json yet) is named, not tabled beside the ended ones
    shutil.copytree(tmp_path / "s1", tmp_path / "s9")
    (tmp_path / "s9" / "summary.json").unlink()
    table = summarize_module().summarize(tmp_path)
    assert "| rhc_ucrl | 2 |" in table and "| rhc_ucrl | 8/8 | 8/8 |" in table
    assert "not ended (no summary.json: still playing, or stopped): s9 (4 of 4" in table


def test_slope_text_tells_unknown_regret_from_an_unfittable_slope():
    """R_T ~ sqrt(T) reads "0.50 [...]"; a run without an oracle (R_T all NaN) reads
    unknown; negative R_T (robustly infeasible play beating pi*) has no log-log slope,
    which is not the same as an unknown regret."""
    T = np.arange(1, 21, dtype=float)
    assert slope_text([3 * T**0.5, 2 * T**0.5]).startswith("0.50 [")
    assert slope_text([np.full(20, np.nan)] * 2) == "unknown (no oracle)"
    assert slope_text([-T, -2 * T]) == "undefined (R_T > 0 in < 3 episodes)"


def test_a_tables_interval_is_the_student_t_interval_of_its_seeds():
    """The tables' "mean ± w" over k seeds is t_{0.975, k-1} s / sqrt(k), hand-solved: for
    1, 2, ..., 5, s = sqrt(2.5) and t_{0.975, 4} = 2.7764 give w = 1.963 ("2"; the normal
    1.96 would give 1.39, "1.4"); for 1 and 3 (a NaN seed dropped) s = sqrt(2) and
    t_{0.975, 1} = tan(0.475 pi) give w = 12.7 ("13"; normal: "2")."""
    assert interval_text([1.0, 2.0, 3.0, 4.0, 5.0]) == "3 ± 2"
    assert interval_text([1.0, math.nan, 3.0]) == "2 ± 13"
    assert interval_text([4.25]) == "4.25"
    assert interval_text([math.nan, math.nan]) == "unknown"


def test_mean_band_and_loglog_slope():
    t, m, w = mean_band([np.array([1.0, 2.0, 3.0]), np.array([3.0, 4.0])])
    assert list(t) == [1, 2] and list(m) == [2.0, 3.0]
    # two seeds: Student's t with 1 degree of freedom, t_0.975 = tan(0.475 pi) = 12.706,
    # times s / sqrt(2) = sqrt(2) / sqrt(2) (the normal 1.96 would be 6.5 times narrower)
    assert w[0] == pytest.approx(math.tan(0.475 * math.pi))
    T = np.arange(1, 51, dtype=float)
    slope, lo, hi = fit_loglog_slope([3 * T**0.5, 2 * T**0.5 * (1 + 0.01 * np.sin(T))])
    assert slope == pytest.approx(0.5, abs=0.01) and lo <= slope <= hi
    assert math.isnan(fit_loglog_slope([np.zeros(5)])[0])
    # one seed of three positive points: the least-squares interval has n - 2 = 1 degree
    # of freedom, so its half-width is tan(0.475 pi) = 12.706 standard errors, not 1.96
    R = np.array([1.0, 3.0, 2.5])
    slope, lo, hi = fit_loglog_slope([R])
    se = stats.linregress(np.log([1.0, 2.0, 3.0]), np.log(R)).stderr
    assert (hi - slope) / se == pytest.approx(math.tan(0.475 * math.pi)) and lo < slope


def test_trajectory_figure_of_a_lane_merge(tmp_path):
    from gp_rhc.audit import worst_case_trajectory
    from gp_rhc.plotting import load_runs, plot_information, plot_trajectory

    tiny = Path(__file__).parent / "fixtures" / "tiny.toml"
    cfg = load_config(
        tiny,
        task="lane_merge",
        task_options={"horizon": 6, "b": 4.0},
        episodes=1,
        ledger={"oracle": False},
    )
    run(cfg, tmp_path / "run")
    worst_case_trajectory(tmp_path / "run")
    png = plot_trajectory(load_runs(tmp_path / "run")[0], tmp_path / "fig")
    with open(png.with_suffix(".csv")) as fh:
        rows = list(csv.DictReader(fh))
    assert {r["series"] for r in rows} == {
        "ego position p_e [m]",
        "ego speed v_e [m/s]",
        "other position p_o [m]",
        "other speed v_o [m/s]",
        "utility u",
    }
    assert len([r for r in rows if r["series"] == "utility u"]) == 8 * 6  # particles x H
    # the information figure on a non-RKHS task (its rate needs the input dimension 6)
    png = plot_information(load_runs(tmp_path / "run"), tmp_path / "fig")
    with open(png.with_suffix(".csv")) as fh:
        assert "rate" in {r["series"] for r in csv.DictReader(fh)}


def test_a_legend_under_the_axes_never_collapses_the_layout():
    """Two columns of labels too wide for the axes' half of the figure collapsed the
    axes of two 30-episode figures ("constrained_layout not applied": CartPole's
    "primal_dual, long (best-response adversary)", 43 characters, and Pendulum's
    "rhc_ucrl, long (best-response adversary)", 40), and at 34 ("rhc_ucrl
    (best-response adversary)", the default experiment) the two legends overlapped.
    Each series' entries, in a figure as the curves figure builds it, must render
    without a warning, in one column where they are that long and in two where short."""
    import warnings

    import matplotlib.pyplot as plt

    from gp_rhc.plotting import _legend_below, _subplots

    columns = {"pd": 2, "rhc_ucrl": 1, "rhc_ucrl, long": 1, "primal_dual, long": 1}
    for series, expected in columns.items():
        fig, axes = _subplots(2, "t")
        for a in axes:  # the curves figure's entries: each series, then its robust curve
            for name in (series, series.replace("rhc", "rh")):
                a.plot([0, 1], label=name)
                a.plot([0, 1], "--", label=f"{name} (best-response adversary)")
        axes[1].axhline(0.5, ls=":", label="threshold b = 14")
        for a in axes:
            _legend_below(a)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # the collapse is a UserWarning at draw time
            fig.canvas.draw()
        assert axes[0].get_legend()._ncols == expected, series
        plt.close(fig)


def test_the_flatness_table_counts_episodes_within_tol_h_of_the_zero_agent():
    """Planted rows of two runs of an H = 5 task (tolerance 0.02 H = 0.1), each resumed
    from an earlier version (a blank first row): gaps 0.05, 0.2, -0.3, then 0.1; flat
    where the gap is at most 0.1, so 3 of 4 recorded episodes (75%), median gap 0.075.
    Runs that record no gap get no table."""
    from gp_rhc.plotting import RunData
    from tests.test_runner import summarize_module

    cfg = {"task": "rkhs", "task_options": {"horizon": 5}, "algorithm": "rhc_ucrl"}
    gaps = (["", "0.05", "0.2", "-0.3"], ["", "0.1"])  # resumed runs: row 1 predates it
    runs = [
        RunData(Path(f"s{k}"), cfg, [{"line9_zero_gap": g} for g in gs])
        for k, gs in enumerate(gaps)
    ]
    lines = summarize_module().flatness_section(runs)
    assert "| rhc_ucrl | 4 | 75% | 0.075 |" in lines
    assert summarize_module().flatness_section([RunData(Path("s0"), cfg, [{"regret": "1"}])]) == []


def test_the_tie_break_table_counts_plans_that_played_the_mean_model_agent():
    """Planted rows: played 1, 0, 1 and a plan on the mean model (NaN); gaps 0.1, 2.0,
    -0.5: 2 of 3 plans (67%), median gap 0.1. Runs without the column get no table."""
    from gp_rhc.plotting import RunData
    from tests.test_runner import summarize_module

    cfg = {"task": "rkhs", "task_options": {"horizon": 5}, "algorithm": "rhc_ucrl"}
    rows = [
        {"line9_tie_break": b, "line9_tie_gap": g}
        for b, g in (("1.0", "0.1"), ("0.0", "2.0"), ("1.0", "-0.5"), ("nan", "nan"))
    ]
    lines = summarize_module().tie_break_section([RunData(Path("s0"), cfg, rows)])
    assert "| rhc_ucrl | 3 | 67% | 0.1 |" in lines
    assert summarize_module().tie_break_section([RunData(Path("s0"), cfg, [{"regret": "1"}])]) == []


def test_the_information_rate_of_an_angle_kernel_counts_the_embedded_inputs(tmp_path):
    """``rbf_angles`` on the tiny RKHS run with ``model.angles = [0]``: the rate curve is
    the SE rate in the embedding's d + 1 = 4 inputs, (log n)^5 through n = 5, 10, 15
    (the sweep's figures once refused the kernel's name)."""
    from gp_rhc.plotting import load_runs, plot_information

    tiny = Path(__file__).parent / "fixtures" / "tiny.toml"
    model = {"kernel": "rbf_angles", "angles": [0], "lengthscale": 0.5, "noise": 1e-4}
    run(load_config(tiny, model=model, ledger={"oracle": False}), tmp_path / "run")
    png = plot_information(load_runs(tmp_path / "run"), tmp_path / "fig")
    with open(png.with_suffix(".csv")) as fh:
        rate = [float(r["mean"]) for r in csv.DictReader(fh) if r["series"] == "rate"]
    want = [(math.log(n) / math.log(15)) ** 5 for n in (5, 10, 15)]
    assert np.allclose(np.array(rate) / rate[-1], want, rtol=1e-9)
