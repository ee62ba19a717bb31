"""Figures. Each figure is saved as PNG and SVG, with the data it draws beside it as CSV.

``plot_all(run_or_sweep_dir)`` draws, for the run folders at or under a path:

1. ``bounds``: R_T and V_T (mean, 95% band over seeds) against the explicit bounds of
   thm:1 on a log axis, the fitted log-log slope of R_T with its interval, and
   R_T / sqrt(T Gamma_T);
2. ``calibration``: nominal vs observed coverage of the new transitions, and the
   per-episode coverage against 1 - delta;
3. ``information``: I_T and Gamma_T against T with the kernel's rate curve;
4. ``curves``: reward and utility per episode (played and robust) with the threshold;
5. ``paper_style``: reward and cost (H - J_u) per episode against true transitions, with
   the budget, as the paper's figures draw them;
6. ``audit``: log10 LHS/RHS per episode for each lemma (above 0 = the lemma failed);
7. ``trajectory``: a run's worst-case trajectory, where its ``trajectory.csv`` exists;
8. ``rates``: measured exponents of R_T and V_T against thm:1's (runs of 50 episodes or
   more; [`plot_rates`][gp_rhc.plotting.plot_rates]).

Figures are read-only: they draw what is on disk (the ledger, ``audit/`` and
``trajectory.csv``) and compute nothing that needs the model or a solve. A run without an
audit (``gp-rhc audit RUN``, or a sweep's cells) gets no bound, calibration or audit
figure.
"""

from __future__ import annotations

import csv
import functools
import json
import math
import re
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

LEVELS = np.linspace(0.05, 0.99, 48)


@dataclass
class RunData:
    """One run folder: its config, ledger rows and (when audited) constants and rows."""

    folder: Path
    cfg: dict
    rows: list
    constants: dict | None = None

    @property
    def label(self) -> str:
        """The run's series name: the config's label, else its algorithm."""
        return self.cfg.get("label") or self.cfg["algorithm"]

    @functools.cached_property
    def task(self):
        """The run's task, rebuilt from its config."""
        from gp_rhc.envs import make

        return make(self.cfg["task"], **self.cfg["task_options"])

    @property
    def warmup_transitions(self) -> int:
        """The transitions of the run's warm-up (data D_0 before episode 1; 0 without)."""
        return self.cfg.get("warmup_episodes", 0) * self.task.horizon

    @property
    def threshold(self) -> float:
        """The b the run used: the config's, else the task's default."""
        return self.task.b if self.cfg["b"] is None else self.cfg["b"]

    @property
    def ended(self) -> bool:
        """Whether the run has ended: its ``summary.json`` is written after its last
        episode (a run still playing, or killed, has none)."""
        return (self.folder / "summary.json").exists()

    @property
    def progress(self) -> str:
        """How far the run has played, as "folder (k of T episodes)"."""
        return f"{self.folder.name} ({len(self.rows)} of {self.cfg['episodes']} episodes)"

    def col(self, name: str) -> np.ndarray:
        """The ledger column ``name`` as floats, one per episode."""
        return np.array([float(r[name]) for r in self.rows], dtype=float)

    def audit_file(self, name: str) -> list:
        """The rows of ``audit/<name>`` (empty if the run has no audit)."""
        path = self.folder / "audit" / name
        return _read_csv(path) if path.exists() else []


def _read_csv(path: Path) -> list:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def load_runs(
    path: str | Path, folders: list[str | Path] | None = None, with_empty: bool = False
) -> list[RunData]:
    """The run folders at or under ``path`` (or exactly ``folders``, say a sweep's own
    cells), with their audit constants where ``audit/constants.json`` exists.

    Args:
        path: a run folder, or a folder of run folders (a sweep's ``out``).
        folders: exactly these run folders instead of those under ``path``.
        with_empty: keep the runs that have played no episode yet (no ledger row), for a
            listing of progress; the figures skip them.

    Raises:
        FileNotFoundError: no run (with an episode, unless ``with_empty``) is there.
    """
    runs = []
    chosen = [Path(f) for f in folders] if folders is not None else None
    for folder in chosen if chosen is not None else [Path(c.out) for c in run_folders(path)]:
        if not (folder / "episodes.csv").exists():
            continue
        cfg = json.loads((folder / "config.json").read_text())
        rows = _read_csv(folder / "episodes.csv")
        if not rows and not with_empty:
            continue
        constants_path = folder / "audit" / "constants.json"
        constants = json.loads(constants_path.read_text()) if constants_path.exists() else None
        runs.append(RunData(folder, cfg, rows, constants))
    if not runs:
        raise FileNotFoundError(f"no run with episodes at or under {path}")
    labels = {r.cfg["task"] for r in runs}
    if len(labels) > 1:  # several tasks: name each series by task too
        for r in runs:
            r.cfg = {**r.cfg, "label": f"{r.cfg['task']}/{r.label}"}
    return runs


def series_of(run: str) -> str:
    """A run folder's series: its name without the seed (``..._s3`` -> ``...``)."""
    return re.sub(r"_s\d+$", "", run)


def group_runs(runs: list[RunData]) -> dict:
    """The runs by series label (one curve each), in order of first appearance."""
    grouped: dict = defaultdict(list)
    for r in runs:
        grouped[r.label].append(r)
    return dict(grouped)


def mean_band(series: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, mean, half-width of the 95% band) over seeds, on the episodes every seed has.

    The band is Student's t interval of the mean, t_{0.975, k-1} s / sqrt(k) over k
    seeds (with 2 seeds t = 12.7, 6.5 times the normal 1.96); zero for one seed.
    """
    from scipy import stats

    n = min(len(x) for x in series)
    data = np.stack([x[:n] for x in series], 1)
    mean = data.mean(1)
    k = data.shape[1]
    if k < 2:
        return np.arange(1, n + 1), mean, np.zeros_like(mean)
    band = stats.t.ppf(0.975, k - 1) * data.std(1, ddof=1) / np.sqrt(k)
    return np.arange(1, n + 1), mean, band


def interval_text(values: list[float]) -> str:
    """The finite ``values`` (one per seed) as "mean ± half-width" of the 95% Student-t
    interval of their mean, [`mean_band`][gp_rhc.plotting.mean_band]'s: a table's
    interval is the figure's band (theory/README.md choice 74).

    Returns:
        "unknown" where no value is finite; the value alone for one.
    """
    finite = [float(v) for v in values if math.isfinite(v)]
    if not finite:
        return "unknown"
    if len(finite) == 1:
        return f"{finite[0]:.3g}"
    mean, half = seed_interval(finite)
    return f"{mean:.3g} ± {half:.2g}"


def seed_interval(values: list[float]) -> tuple[float, float]:
    """Mean and half-width of the 95% Student-t interval of one value per seed:
    [`mean_band`][gp_rhc.plotting.mean_band] of a one-episode series (half-width 0 for
    one seed)."""
    _, mean, band = mean_band([np.array([v]) for v in values])
    return float(mean[0]), float(band[0])


def fit_loglog_slope(series: list[np.ndarray]) -> tuple[float, float, float]:
    """Slope of log R_T on log T with a 95% interval: per seed by least squares over the
    episodes with R_T > 0, then mean and Student-t interval over seeds; with one seed the
    least-squares standard error of its n points gives it, t_{0.975, n-2} times it. NaN
    when too few points."""
    from scipy import stats

    fits = []  # per seed: its least-squares fit and how many points it has
    for R in series:
        T = np.arange(1, len(R) + 1, dtype=float)
        keep = np.isfinite(R) & (R > 0)
        if keep.sum() < 3:
            continue
        fits.append((stats.linregress(np.log(T[keep]), np.log(R[keep])), int(keep.sum())))
    if not fits:
        return math.nan, math.nan, math.nan
    if len(fits) == 1:
        fit, n = fits[0]
        slope, w = float(fit.slope), float(stats.t.ppf(0.975, n - 2) * fit.stderr)
        return slope, slope - w, slope + w
    m, w = seed_interval([fit.slope for fit, _ in fits])
    return m, m - w, m + w


def slope_text(series: list[np.ndarray]) -> str:
    """[`fit_loglog_slope`][gp_rhc.plotting.fit_loglog_slope] of the R_T ``series`` as
    "slope [lo, hi]"; "unknown (no oracle)" where every R_T is unknown, and "undefined
    (R_T > 0 in < 3 episodes)" where too few episodes have a positive R_T to fit one."""
    slope, lo, hi = fit_loglog_slope(series)
    if math.isfinite(slope):
        return f"{slope:.2f} [{lo:.2f}, {hi:.2f}]"
    if all(np.isnan(R).all() for R in series):
        return "unknown (no oracle)"
    return "undefined (R_T > 0 in < 3 episodes)"


def log10_bounds(run: RunData) -> dict | None:
    """Per-T log10 of thm:1's explicit bounds for one run (bounds.log10_regret_bound and
    log10_violation_bound with beta_T = max_{t <= T} beta_t, the run's C, and Gamma_T from
    the ledger), and the two terms of the V_T bound apart. None when a constant is unknown."""
    from gp_rhc import bounds

    K = run.constants
    if K is None or K.get("C") is None:
        return None
    H, lam, c, R_max = K["H"], K["lam"], K["c"], K["R_max"]
    if K.get("L_u") is None and lam > 0:  # L_{r,lam,u} needs L_u
        return None
    beta = np.maximum.accumulate(run.col("beta"))
    if not beta[-1] > 0:  # no confidence set (the greedy baseline): the bound is not defined
        return None
    Gamma = run.col("Gamma")
    L = K["L_r"] if lam == 0 else bounds.L_rlu(K["L_r"], K["L_u"], lam)
    out = defaultdict(list)
    for T, (b_T, G) in enumerate(zip(beta, Gamma, strict=True), start=1):
        if G <= 0:
            return None
        out["R_T"].append(bounds.log10_regret_bound(L, b_T, K["C"], H, T, G))
        if lam > 0:  # without a penalty (RH-UCRL) there is no violation bound
            out["V_T"].append(
                bounds.log10_violation_bound(K["L_u"], b_T, K["C"], H, T, G, c, R_max, lam)
            )
            out["V_T_sqrt_term"].append(
                bounds.log10_violation_sqrt_term(K["L_u"], b_T, K["C"], H, T, G)
            )
            out["V_T_lam_term"].append(bounds.log10_violation_lam_term(T, c, R_max, lam))
    return {k: np.array(v) for k, v in out.items()}


def _save(fig, table: list[dict], out_dir: Path, name: str) -> Path:
    """Save the figure as PNG and SVG and its data as CSV; returns the PNG's path."""
    import matplotlib.pyplot as plt

    for a in fig.axes:
        _linear_if_nothing_positive(a)
    out_dir.mkdir(parents=True, exist_ok=True)
    png = out_dir / f"{name}.png"
    fig.savefig(png, dpi=110)
    fig.savefig(out_dir / f"{name}.svg")
    plt.close(fig)
    fields = list(dict.fromkeys(k for row in table for k in row))
    with open(out_dir / f"{name}.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields or ["empty"])
        writer.writeheader()
        writer.writerows(table)
    return png


def _linear_if_nothing_positive(a) -> None:
    """A log y axis with no positive value to draw (R_T unknown without an oracle, V_T = 0
    throughout) cannot be drawn: it becomes linear and says so."""
    if a.get_yscale() != "log":
        return
    ys = [np.asarray(line.get_ydata(), dtype=float) for line in a.get_lines()]
    if any(np.isfinite(y[y > 0]).any() for y in ys if y.size):
        return
    for c in list(a.collections):  # bands of nothing
        c.remove()
    a.set_xscale("linear")
    a.set_yscale("linear")
    a.text(
        0.5,
        0.5,
        "nothing positive to draw (unknown, or 0 throughout)",
        transform=a.transAxes,
        ha="center",
    )


def _subplots(n: int, title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        1, n, figsize=(max(4.6 * n, 7.5), 4), constrained_layout=True, squeeze=False
    )
    fig.suptitle(title)
    return fig, axes[0]


def _band(ax, table, label, series, t, mean, band, style="-", x=None, color=None, clip=None):
    """Draw mean +- band (``clip`` = (low, high): the band stays in the valid range, e.g.
    (0, 1) for a coverage, (0, None) for a cost) and add the series to ``table``."""
    x = t if x is None else x
    (line,) = ax.plot(x, mean, style, label=label, color=color)
    low, high = mean - band, mean + band
    if clip is not None:
        low, high = np.clip(low, clip[0], clip[1]), np.clip(high, clip[0], clip[1])
    ax.fill_between(x, low, high, alpha=0.2, color=line.get_color())
    table += [
        {"series": series, "label": label, "x": float(xi), "mean": float(m), "band": float(w)}
        for xi, m, w in zip(x, mean, band, strict=True)
    ]
    return line


def oracle_infeasible_share(run: RunData) -> float:
    """The share of episodes in which the comparator missed b on that episode's fresh
    evaluation noise (an oracle certified on its own noise with a thin margin can)."""
    flags = [row.get("oracle_feasible") == "False" for row in run.rows]
    return sum(flags) / len(flags) if flags else 0.0


def _log_axes(a, T: int) -> None:
    """Log-log axes with readable episode ticks (1, 2, 5, 10, ...)."""
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    a.set_xscale("log")
    a.set_yscale("log")
    ticks = [x for x in (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000) if x <= max(T, 2)]
    a.set_xticks(ticks)
    a.xaxis.set_major_formatter(ScalarFormatter())
    a.xaxis.set_minor_formatter(NullFormatter())


def _positive(x: np.ndarray) -> np.ndarray:
    """x with values <= 0 as NaN: a log axis draws the positive part and leaves gaps."""
    return np.where(x > 0, x, np.nan)


def _floor(m: np.ndarray) -> float:
    """The lowest value a band may reach on a log axis: a tenth of the smallest positive
    mean (a band that reaches 0 would stretch the axis over decades of nothing)."""
    positive = m[m > 0]
    return float(positive.min()) / 10 if positive.size else 1e-12


def plot_bounds(runs: list[RunData], out_dir: Path) -> Path:
    """Figure 1 (2 x 2): R_T and V_T on log-log axes with the trivial bounds (R_T <= T
    J_r(pi*) <= H T, V_T <= b T), the T^1/2 and T reference rates and the fitted slope of
    R_T; log10 of thm:1's explicit bounds beside log10 of the trivial ones (how loose the
    theorem is); R_T / sqrt(T Gamma_T).

    A series whose oracle was infeasible in some episode (no policy reached b: regret is
    then measured against the least-infeasible policy) says so in its label and in the
    figure's title. Values <= 0 (V_T = 0) leave gaps on the log axes instead of breaking
    them."""
    import matplotlib.pyplot as plt

    groups = group_runs(runs)
    share = {label: np.mean([oracle_infeasible_share(r) for r in g]) for label, g in groups.items()}
    infeasible = [label for label in groups if share[label] > 0]
    title = "Measured R_T and V_T against the trivial and thm:1 bounds (95% bands over seeds)"
    if infeasible:
        title += "\npi* misses b on the evaluation noise (regret partly against an infeasible " + (
            "policy): "
            + ", ".join(f"{lb} in {100 * share[lb]:.0f}% of episodes" for lb in infeasible)
        )
    fig, axes = plt.subplots(2, 2, figsize=(12, 9), constrained_layout=True)
    fig.suptitle(title)
    ax = axes.flat
    table: list[dict] = []
    T_max = max(len(r.rows) for r in runs)
    for k, (label, group) in enumerate(groups.items()):
        color = f"C{k}"
        H, b = group[0].task.horizon, group[0].threshold
        R = [r.col("R_T") for r in group]
        t, m, w = mean_band(R)
        name = f"{label}: R_T, slope {slope_text(R)}"
        if label in infeasible:
            name += f" [oracle infeasible in {100 * share[label]:.0f}% of episodes]"
        _band(ax[0], table, name, "R_T", t, _positive(m), w, color=color, clip=(_floor(m), None))
        star = np.nanmean([np.nanmean(r.col("oracle_J_r")) for r in group])
        if np.isfinite(star):  # regret per episode <= J_r(pi*): R_T <= T J_r(pi*)
            ax[0].plot(t, star * t, "--", color=color, lw=1, label=f"{label}: T J_r(pi*)")
            table += [
                {"series": "trivial_R", "label": label, "x": float(x), "mean": float(star * x)}
                for x in t
            ]
        t, m, w = mean_band([r.col("V_T") for r in group])
        vname = f"{label}: V_T" + ("" if (m > 0).any() else " (0 in every episode)")
        _band(ax[1], table, vname, "V_T", t, _positive(m), w, color=color, clip=(_floor(m), None))
        ax[1].plot(t, b * t, "--", color=color, lw=1, label=f"{label}: b T (trivial)")
        ratio = [
            r.col("R_T") / np.sqrt(np.arange(1, len(r.rows) + 1) * r.col("Gamma")) for r in group
        ]
        t, m, w = mean_band(ratio)
        _band(ax[3], table, label, "R_T/sqrt(T Gamma_T)", t, m, w, color=color)
        logs = [bd for bd in (log10_bounds(r) for r in group) if bd is not None]
        for key, style in (("R_T", "-"), ("V_T", "--"), ("V_T_lam_term", ":")):
            if logs and key in logs[0]:  # mean of log10 over seeds: the geometric mean
                t, m, w = mean_band([bd[key] for bd in logs])
                name = f"{label}: thm:1 bound on {key}"
                _band(ax[2], table, name, f"log10_bound_{key}", t, m, w, style, color=color)
        t = np.arange(1, T_max + 1)
        ax[2].plot(t, np.log10(H * t), "k-.", lw=0.8, label="trivial H T" if k == 0 else None)
    # reference rates anchored at the first series' R_1: what sub-linear and linear look like
    first = next(iter(groups.values()))
    t, m, _ = mean_band([r.col("R_T") for r in first])
    if m[0] > 0:
        for power, name in ((0.5, "T^1/2"), (1.0, "T (linear)")):
            ax[0].plot(t, m[0] * t**power, color="0.55", lw=0.9, ls=(0, (1, 2)), label=name)
            table += [
                {"series": f"rate {name}", "label": name, "x": float(x), "mean": float(v)}
                for x, v in zip(t, m[0] * t**power, strict=True)
            ]
    for a, title, ylabel in (
        (ax[0], "cumulative robust regret R_T", "R_T (reward units)"),
        (ax[1], "cumulative violation V_T (played adversary)", "V_T (utility units)"),
        (ax[2], "log10 of the bounds: thm:1 against the trivial H T", "log10 bound"),
        (ax[3], "R_T / sqrt(T Gamma_T)", "ratio"),
    ):
        a.set_title(title, fontsize=11)
        a.set_xlabel("episode T")
        a.set_ylabel(ylabel)
        a.legend(fontsize=8, loc="best", framealpha=0.8)
    for a in ax[:2]:
        _log_axes(a, T_max)
    return _save(fig, table, out_dir, "bounds")


def joint_event(run: RunData) -> np.ndarray:
    """Assumption 2's event up to each T, on the run's played transitions: 1 while every
    new transition of episodes 1..T was inside mu +- beta sigma (coverage 1), then 0."""
    return np.minimum.accumulate((run.col("coverage") >= 1.0).astype(float))


def plot_calibration(runs: list[RunData], out_dir: Path) -> Path:
    """Figure 2: nominal vs observed coverage of the new transitions (pooled over episodes
    and seeds); per-episode coverage at beta_t; and assumption 2's joint event, "every
    transition of episodes 1..T covered", as the share of seeds in which it held up to T,
    against 1 - delta (the assumption asks for that probability jointly over all t)."""
    fig, ax = _subplots(3, "Calibration of the model on each episode's new transitions")
    table: list[dict] = []
    ax[0].plot([0, 1], [0, 1], "k:", lw=1, label="perfect calibration")
    for label, group in group_runs(runs).items():
        errors = np.array([float(e["error"]) for r in group for e in r.audit_file("errors.csv")])
        if errors.size:
            z = math.sqrt(2) * np.array([float(torch_erfinv(c)) for c in LEVELS])
            observed = (np.abs(errors)[None, :] <= z[:, None]).mean(1)
            ax[0].plot(LEVELS, observed, label=f"{label} ({errors.size} errors)")
            table += [
                {
                    "series": "reliability",
                    "label": label,
                    "x": float(c),
                    "mean": float(o),
                    "band": 0.0,
                }
                for c, o in zip(LEVELS, observed, strict=True)
            ]
        cov = [r.col("coverage") for r in group]
        if all(np.isfinite(c).any() for c in cov):
            t, m, w = mean_band(cov)
            _band(ax[1], table, label, "coverage", t, m, w, "-o", clip=(0.0, 1.0))
            events = [joint_event(r) for r in group]
            n = min(len(e) for e in events)
            share = np.mean([e[:n] for e in events], 0)
            ax[2].step(
                np.arange(1, n + 1), share, where="post", label=f"{label} ({len(group)} seeds)"
            )
            table += [
                {
                    "series": "joint_event",
                    "label": label,
                    "x": float(x),
                    "mean": float(v),
                    "band": 0.0,
                }
                for x, v in zip(range(1, n + 1), share, strict=True)
            ]
    delta = runs[0].cfg["beta"]["delta"]
    for a in ax[1:]:
        a.axhline(1 - delta, color="k", ls=":", lw=1, label=f"1 - delta = {1 - delta:g}")
    ax[2].set(
        xlabel="episode T",
        ylabel="share of seeds",
        title="joint event: all transitions of 1..T covered",
        ylim=(-0.05, 1.05),
    )
    ax[0].set(
        xlabel="nominal coverage (Gaussian interval)",
        ylabel="observed coverage",
        title="reliability of mu +- z sigma",
    )
    ax[1].set(
        xlabel="episode t",
        ylabel="fraction of new transitions covered",
        title="coverage of |f - mu| <= beta_t sigma",
    )
    for a in ax:
        a.legend(fontsize=7)
    return _save(fig, table, out_dir, "calibration")


def torch_erfinv(x: float) -> float:
    """erf^{-1}(x), by torch (the calibration figure's nominal levels)."""
    import torch

    return float(torch.erfinv(torch.tensor(x, dtype=torch.float64)))


def plot_information(runs: list[RunData], out_dir: Path) -> Path:
    """Figure 3: I_T (realized information gain) and Gamma_T against T with the kernel's
    rate of gamma_T (constants dropped, scaled to the last point of I_T)."""
    import torch

    from gp_rhc.config import ModelConfig, kernel_angles
    from gp_rhc.information import gamma_rate

    fig, ax = _subplots(2, "Information gain I_T and the paper's Gamma_T")
    table: list[dict] = []
    for k, (label, group) in enumerate(group_runs(runs).items()):
        cfg, H, color = group[0].cfg, group[0].task.horizon, f"C{k}"  # one colour a series
        t, m_info, w = mean_band([r.col("info_gain") for r in group])
        _band(ax[0], table, label, "info_gain", t, m_info, w, color=color, clip=(0.0, None))
        t, m, w = mean_band([r.col("Gamma") for r in group])
        _band(ax[1], table, label, "Gamma", t, m, w, color=color, clip=(0.0, None))
        kernel, task = cfg["model"]["kernel"], group[0].task
        angles = kernel_angles(ModelConfig(**cfg["model"]), task)
        d = task.input_dim + len(angles)  # the embedding's inputs (gamma_rate)
        n = t * H
        rate = gamma_rate(kernel, torch.tensor(n, dtype=torch.float64), d).numpy()
        # the rate curve goes through I_T's last point (it is drawn on I_T's panel)
        scaled = rate * m_info[-1] / rate[-1] if rate[-1] > 0 else rate
        ax[0].plot(
            t, scaled, ":", color=color, label=f"{label}: {cfg['model']['kernel']} rate in n = T H"
        )
        table += [
            {"series": "rate", "label": label, "x": float(x), "mean": float(v), "band": 0.0}
            for x, v in zip(t, scaled, strict=True)
        ]
    ax[0].set(xlabel="episode T", ylabel="I_T (nats, summed over outputs)", title="I_T")
    ax[1].set(xlabel="episode T", ylabel="Gamma_T = sum ||sigma||^2", title="Gamma_T")
    for a in ax:
        a.legend(fontsize=7)
    return _save(fig, table, out_dir, "information")


def plot_curves(runs: list[RunData], out_dir: Path) -> Path:
    """Figure 4: reward and utility per episode (played and best-response adversary)."""
    fig, ax = _subplots(2, "Reward and utility per episode (mean, 95% band over seeds)")
    table: list[dict] = []
    for k, (label, group) in enumerate(group_runs(runs).items()):
        H = group[0].task.horizon
        for axis, key in ((0, "J_r"), (0, "robust_J_r"), (1, "J_u"), (1, "robust_J_u")):
            t, m, w = mean_band([r.col(key) for r in group])
            style = "--" if key.startswith("robust") else "-"
            name = label + (" (best-response adversary)" if style == "--" else "")
            _band(ax[axis], table, name, key, t, m, w, style, color=f"C{k}", clip=(0.0, H))
    b = runs[0].threshold
    ax[1].axhline(b, color="k", lw=1, ls=":", label=f"threshold b = {b:g}")
    ax[0].set(xlabel="episode t", ylabel="J_r (sum of r in [0, 1])", title="reward J_r")
    ax[1].set(xlabel="episode t", ylabel="J_u (sum of u in [0, 1])", title="utility J_u")
    for a in ax:
        _legend_below(a)
    return _save(fig, table, out_dir, "curves")


def _legend_below(a) -> None:
    """The legend under the axes, where it cannot cover data: in two columns where they
    fit in the axes' share of the figure's width, else in one (a legend wider than its
    share overlapped the next axes' legend, or made the layout collapse the axes)."""
    style = dict(fontsize=8, loc="upper center", frameon=False)
    legend = a.legend(ncol=2, bbox_to_anchor=(0.5, -0.14), **style)
    fig = a.get_figure()
    width = legend.get_window_extent(fig.canvas.get_renderer()).width
    share = fig.get_figwidth() * fig.dpi / a.get_subplotspec().get_gridspec().ncols
    if width > share:  # wider: it overlaps its neighbour's (1.05) or collapses the axes (1.19)
        a.legend(ncol=1, bbox_to_anchor=(0.5, -0.18), **style)


def plot_paper_style(runs: list[RunData], out_dir: Path, anchors: dict | None = None) -> Path:
    """Figure 5: reward and cost per step against true transitions, with the budget, as
    the paper's figures draw them; ``anchors`` {label: (transitions, reward per step, cost
    per step)} are the paper's published curves, drawn beside. Per step, so that episodes
    of different lengths compare; the published code's logged reward and cost are used
    where a task has them (Pendulum), else r and 1 - u. Episode t is drawn at the true
    transitions spent by its end, a warm-up's included: warm-up + t H."""
    fig, ax = _subplots(2, "Reward and cost per step against true transitions")
    table: list[dict] = []
    H = None
    logged = all(np.isfinite(r.col("logged_reward")).all() for r in runs)
    for label, group in group_runs(runs).items():
        H = group[0].task.horizon
        if logged:
            reward = [r.col("logged_reward") / H for r in group]
            cost = [r.col("logged_cost") / H for r in group]
        else:
            reward = [r.col("J_r") / H for r in group]
            cost = [1.0 - r.col("J_u") / H for r in group]
        spent = group[0].warmup_transitions
        t, m, w = mean_band(reward)
        _band(ax[0], table, label, "reward", t, m, w, "-o", x=spent + t * H)
        t, m, w = mean_band(cost)
        _band(ax[1], table, label, "cost", t, m, w, "-o", x=spent + t * H, clip=(0.0, 1.0))
    for label, (x, reward, cost) in (anchors or {}).items():
        ax[0].plot(x, reward, lw=0.6, alpha=0.6, label=f"{label} (published)")
        ax[1].plot(x, cost, lw=0.6, alpha=0.6, label=f"{label} (published)")
    budget = 1.0 - runs[0].threshold / H
    ax[1].axhline(budget, color="k", lw=1, ls=":", label=f"budget (H - b) / H = {budget:.2g}")
    unit = "logged by the paper's code" if logged else "r"
    ax[0].set(xlabel="true transitions", ylabel=f"reward per step ({unit})", title="reward")
    ax[1].set(xlabel="true transitions", ylabel="cost per step (fraction unsafe)", title="cost")
    if anchors:
        for a in ax:
            a.set_xscale("log")
    for a in ax:
        _legend_below(a)
    return _save(fig, table, out_dir, "paper_style")


def plot_audit(runs: list[RunData], out_dir: Path) -> Path:
    """Figure 6: log10(LHS / RHS) per episode for each lemma, worst over the seeds of each
    series (one row of panels a series: algorithms are not pooled). The lemmas with a
    C^H beta^H factor (tens of orders of magnitude of slack) have their own panel. Episodes
    in which calibration (the lemmas' premise, f in M_t) failed are shaded."""
    import matplotlib.pyplot as plt

    from gp_rhc.audit import ALGORITHM_LEMMAS, LEMMAS

    groups = group_runs(runs)
    fig, axes = plt.subplots(
        len(groups), 2, figsize=(13, 4 * len(groups)), constrained_layout=True, squeeze=False
    )
    fig.suptitle(
        "Lemma audits: log10 LHS/RHS per episode (above 0: violated; shaded: calibration failed)"
    )
    table: list[dict] = []
    far = ("robust_viol_bound", "opt_pes_rew_util")
    for (label, group), ax in zip(groups.items(), axes, strict=True):
        failed_calibration = set()
        for lemma_index, lemma in enumerate(LEMMAS):
            worst: dict = {}
            for r in group:
                for row in r.audit_file("lemmas.csv"):
                    v = float(row["log10_ratio"])
                    if row["lemma"] == lemma and row["counted"] == "True" and math.isfinite(v):
                        e = int(row["episode"])
                        worst[e] = max(worst.get(e, -math.inf), v)
                        if lemma == "calibration" and v > 0:
                            failed_calibration.add(e)
            if worst:
                e = sorted(worst)
                style = "--o" if lemma in ALGORITHM_LEMMAS else "-o"
                ax[int(lemma in far)].plot(
                    e, [worst[i] for i in e], style, ms=3, color=f"C{lemma_index}", label=lemma
                )
                table += [{"series": lemma, "label": label, "x": i, "mean": worst[i]} for i in e]
        titles = ("Lipschitz, state, calibration, optimism, opt_viol", "per-episode bounds")
        for a, title in zip(ax, titles, strict=True):
            for e in sorted(failed_calibration):
                a.axvspan(e - 0.5, e + 0.5, color="red", alpha=0.08, lw=0)
            a.axhline(0.0, color="k", lw=1, ls=":", label="LHS = RHS")
            a.set(xlabel="episode t", ylabel="log10(LHS / RHS), worst over seeds")
            a.set_title(f"{label}: {title}", fontsize=10)
            a.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    return _save(fig, table, out_dir, "audit")


def plot_trajectory(run: RunData, out_dir: Path) -> Path:
    """Figure 7: the run's last played policy against the worst-case adversary for the
    utility, every state coordinate and u per step, from the run's ``trajectory.csv``
    ([`worst_case_trajectory`][gp_rhc.audit.worst_case_trajectory])."""
    table = _read_csv(run.folder / "trajectory.csv")
    names = list(dict.fromkeys(r["series"] for r in table))
    fig, ax = _subplots(
        len(names),
        f"{run.label} (seed {run.cfg['seed']}): last played policy against the worst-case "
        "adversary",
    )
    for a, name in zip(ax, names, strict=True):
        mine = [r for r in table if r["series"] == name]
        for k in sorted({int(r["particle"]) for r in mine}):
            pts = [(int(r["x"]), float(r["mean"])) for r in mine if int(r["particle"]) == k]
            a.plot([x for x, _ in pts], [y for _, y in pts], lw=0.8, alpha=0.6)
        a.set(xlabel="step h", ylabel=name, title=name)
    return _save(fig, table, out_dir, "trajectory")


def plot_rates(runs: list[RunData], out_dir: Path) -> Path:
    """The ``rates`` figure: R_T, V_T and the sum of robust violations (which thm:1 does
    not bound) per fixed-lam series on log-log axes (mean over seeds), each with its
    measured exponent over the second half [95% bootstrap] and the theorem's nominal
    exponent drawn as a dashed line through the series at T/2
    ([`gp_rhc.rates`][gp_rhc.rates]); and, where the runs hold lam = T^kappa families,
    their final R_T and V_T against T with the T^(1/2 + kappa) and T^(1 - kappa) lines.
    Values <= 0 leave gaps (R_T < 0: the played policies beat pi* while infeasible). The
    title says how the numbers could be wrong: the share of episodes in which pi* missed
    b on the evaluation noise, and the exact planner's resolution gap where it planned."""
    from gp_rhc.rates import QUANTITIES, cumulative, families, rates_table

    fixed, by_kappa = families(runs)
    rows = {(r.series, r.quantity): r for r in rates_table(runs)}
    gaps = [
        float(row["resolution_gap"]) for r in runs for row in r.rows if row.get("resolution_gap")
    ]
    gaps = [g for g in gaps if math.isfinite(g)]
    missed = 100 * np.mean([oracle_infeasible_share(r) for r in runs])
    how_wrong = f"pi* missed b in {missed:.0f}% of episodes" + (
        f"; exact planner's resolution gap median {np.median(gaps):.2g}, max {max(gaps):.2g}"
        if gaps
        else ""
    )
    fig, axes = _subplots(
        len(QUANTITIES) + bool(by_kappa),
        f"Measured rates against thm:1's exponents (dashed: nominal)\n{how_wrong}",
    )
    table: list[dict] = []
    for a, q in zip(axes, QUANTITIES, strict=False):
        for label, group in fixed.items():
            rate = rows[(label, q)]
            t, m, _ = mean_band([cumulative(r, q) for r in group])
            m_, lo, hi = rate.measured
            text = f"{label}: {m_:.2f} [{lo:.2f}, {hi:.2f}]" if math.isfinite(m_) else label
            line = _band(a, table, text, f"{label}:{q}", t, _positive(m), 0 * m)
            half = len(t) // 2
            if m[half] > 0 and math.isfinite(rate.nominal):
                ref = m[half] * (t / t[half]) ** rate.nominal
                a.plot(t, ref, "--", color=line.get_color(), lw=0.8)
        _log_axes(a, max(len(r.rows) for r in runs))
        a.set_xlabel("episode T")
        a.set_title(f"{q} (exponent over T/2..T [95%])" + ("; not in thm:1" * (q == "robust_V_T")))
        a.legend(fontsize=6)
    if by_kappa:
        a = axes[len(QUANTITIES)]
        for label, group in by_kappa.items():
            for q, style in (("R_T", "o-"), ("V_T", "s:")):
                finals = defaultdict(list)
                for r in group:
                    finals[len(r.rows)].append(r.col(q)[-1])
                Ts = np.array(sorted(finals), dtype=float)
                m = np.array([np.mean(finals[int(T)]) for T in Ts])
                rate = rows[(label, q)]
                (line,) = a.plot(
                    Ts,
                    _positive(m),
                    style,
                    label=f"{label} {q}: {rate.measured[0]:.2f} (nominal {rate.nominal:.2f})",
                )
                if m[0] > 0:
                    a.plot(Ts, m[0] * (Ts / Ts[0]) ** rate.nominal, "--", color=line.get_color())
                table += [
                    {"series": f"{label}:{q}", "label": label, "x": float(T), "mean": float(v)}
                    for T, v in zip(Ts, m, strict=True)
                ]
        _log_axes(a, int(max(len(r.rows) for r in runs)))
        a.set_xlabel("T (one run per T)")
        a.set_title("lam = T^kappa: final R_T and V_T")
        a.legend(fontsize=6)
    return _save(fig, table, out_dir, "rates")


def plot_all(
    path: str | Path,
    out_dir: str | Path | None = None,
    anchors: dict | None = None,
    folders: list[str | Path] | None = None,
) -> list[Path]:
    """Every figure for the runs at or under ``path`` (or exactly ``folders``) into
    ``out_dir`` (path/figures); ``anchors`` are published curves for the paper-style
    figure."""
    runs = load_runs(path, folders=folders)
    out_dir = Path(path) / "figures" if out_dir is None else Path(out_dir)
    figures = [plot_curves(runs, out_dir), plot_paper_style(runs, out_dir, anchors)]
    if any(r.constants for r in runs):
        figures += [
            plot_bounds(runs, out_dir),
            plot_calibration(runs, out_dir),
            plot_information(runs, out_dir),
            plot_audit(runs, out_dir),
        ]
    if any(len(r.rows) >= 50 for r in runs):  # long enough for a rate
        figures.append(plot_rates(runs, out_dir))
    with_trajectory = [r for r in runs if (r.folder / "trajectory.csv").exists()]
    if with_trajectory:  # the first run that has one (a sweep's `trajectory` key)
        figures.append(plot_trajectory(with_trajectory[0], out_dir))
    return figures


def run_folders(path: str | Path) -> list:
    """The run folders (with config.json and episodes.csv) at ``path`` or one level below,
    as cells for [`plot_curves`][gp_rhc.plotting.plot_curves]."""
    import json

    from gp_rhc.sweep import Cell

    path = Path(path)
    folders = (
        [path]
        if (path / "episodes.csv").exists()
        else sorted(
            p
            for p in path.iterdir()
            if (p / "episodes.csv").exists() and (p / "config.json").exists()
        )
    )
    if not folders:
        raise FileNotFoundError(f"no run folder (episodes.csv + config.json) at or under {path}")
    cells = []
    for folder in folders:
        cfg = json.loads((folder / "config.json").read_text())
        cells.append(Cell("", {"algorithm": cfg["algorithm"], "seed": cfg["seed"]}, str(folder)))
    return cells
