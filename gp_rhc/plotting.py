"""Figures. Each figure is saved as PNG and SVG, with the data it draws beside it as CSV."""

from __future__ import annotations

import csv
from collections import defaultdict
from pathlib import Path

import numpy as np


def _series(cells) -> dict:
    """{algorithm: {column: [episodes x seeds] array}} from the cells' episodes.csv."""
    from gp_rhc.metrics import Ledger

    grouped: dict = defaultdict(lambda: defaultdict(list))
    for cell in cells:
        rows = Ledger.read(Path(cell.out) / "episodes.csv")
        algorithm = cell.overrides["algorithm"]
        for col in ("J_r", "J_u", "robust_J_r", "robust_J_u", "R_T", "V_T"):
            grouped[algorithm][col].append([float(r[col]) for r in rows])
    return {
        a: {c: np.array(v, dtype=float).T for c, v in cols.items()} for a, cols in grouped.items()
    }


def plot_curves(cells, b: float, out_dir: str | Path, name: str = "curves") -> Path:
    """Per-episode reward and utility (played and robust) and R_T, V_T per algorithm.

    Mean over seeds with a band of +-1.96 standard errors; the threshold b is drawn on
    the utility panel.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    series = _series(cells)
    panels = [
        ("J_r", "robust_J_r", "reward per episode  J_r"),
        ("J_u", "robust_J_u", "utility per episode  J_u"),
        ("R_T", None, "cumulative regret  R_T"),
        ("V_T", None, "cumulative violation  V_T"),
    ]
    fig, axes = plt.subplots(1, 4, figsize=(17, 4), constrained_layout=True)
    table = []
    for ax, (col, robust, title) in zip(axes, panels, strict=True):
        for algorithm, cols in series.items():
            for key, style in ((col, "-"), (robust, "--")):
                if key is None:
                    continue
                data = cols[key]
                t = np.arange(1, data.shape[0] + 1)
                mean = data.mean(1)
                band = (
                    1.96 * data.std(1, ddof=1) / np.sqrt(data.shape[1])
                    if data.shape[1] > 1
                    else np.zeros_like(mean)
                )
                label = f"{algorithm}" + (" (best-response adversary)" if key == robust else "")
                ax.plot(t, mean, style, label=label)
                ax.fill_between(t, mean - band, mean + band, alpha=0.2)
                table += [
                    {"algorithm": algorithm, "series": key, "episode": int(i), "mean": m, "band": w}
                    for i, m, w in zip(t, mean, band, strict=True)
                ]
        if col == "J_u":
            ax.axhline(b, color="k", lw=1, ls=":", label=f"threshold b = {b:g}")
        ax.set_title(title)
        ax.set_xlabel("episode t")
        ax.set_ylabel(title.split("  ")[-1])
    axes[1].legend(fontsize=7)
    axes[2].legend(fontsize=7)
    fig.suptitle(f"{', '.join(series)}: mean over seeds, 95% band ({len(cells)} runs)")
    png = out_dir / f"{name}.png"
    fig.savefig(png, dpi=110)
    fig.savefig(out_dir / f"{name}.svg")
    plt.close(fig)
    with open(out_dir / f"{name}.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=["algorithm", "series", "episode", "mean", "band"])
        writer.writeheader()
        writer.writerows(table)
    return png


def run_folders(path: str | Path) -> list:
    """The run folders (with config.json and episodes.csv) at ``path`` or one level below,
    as cells for :func:`plot_curves`."""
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
