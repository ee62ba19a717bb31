"""Sweeps: a pure ``run(config)`` mapped over seeds x algorithms x tasks x lam.

```toml
base = "pendulum_rhc_ucrl.toml"   # a run config, relative to this file
out = "results/default"           # relative to the working directory
seeds = [0, 1]
algorithms = ["rhc_ucrl", "rh_ucrl"]
tasks = ["pendulum"]              # optional: the base's task
lams = [50.0]                     # optional: the base's lam
workers = 2                       # local processes, one torch thread each
```

Optional keys: ``variants`` (a table of named config overrides, e.g.
``[variants.theory] beta = {schedule = "rkhs"}``; each is crossed with the grid and
labels its runs in the figures), ``figures`` (the figures' folder, relative to the
working directory; ``out/figures`` by default) and ``anchors`` (published curves for the
paper-style figure: ``[[anchors]] file = "...", label = "...", steps = 200``) and
``audit`` (a table of :class:`~gp_rhc.audit.AuditOptions` fields, e.g. ``audit =
{particles = 8, minmax_iters = 30}`` for a cheaper audit of long horizons).

Each cell runs into ``out/<task>_<algorithm>_lam<lam>[_<variant>]_s<seed>`` and is
audited there (exact models); a cell whose ``summary.json`` already reports all its
episodes is skipped, an unfinished one resumes.
``backend="submitit"`` sends the same cells as a Slurm array (or, with ``cluster="local"``,
runs them through submitit's local executor).
"""

from __future__ import annotations

import itertools
import json
import multiprocessing as mp
import sys
from dataclasses import dataclass
from pathlib import Path

from gp_rhc.config import load_config

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SWEEP_KEYS = (
    "base",
    "out",
    "seeds",
    "algorithms",
    "tasks",
    "lams",
    "workers",
    "variants",
    "figures",
    "anchors",
    "audit",
)


@dataclass(frozen=True)
class Cell:
    """One run of the grid: its config overrides and its results folder."""

    base: str
    overrides: dict
    out: str

    @property
    def name(self) -> str:
        return Path(self.out).name


def read_sweep(path: str | Path) -> dict:
    """A sweep file's settings, with its keys checked (the grid is not built)."""
    with open(path, "rb") as fh:
        data = tomllib.load(fh)
    unknown = sorted(set(data) - set(SWEEP_KEYS))
    if unknown:
        raise ValueError(f"unknown sweep key(s) {unknown}; expected one of {list(SWEEP_KEYS)}")
    return data


def load_sweep(path: str | Path) -> tuple[list[Cell], dict]:
    """The cells of a sweep file (validated), and the file's settings."""
    path = Path(path)
    data = read_sweep(path)
    for key in ("base", "out", "seeds", "algorithms"):
        if key not in data:
            raise ValueError(f"sweep file {path} is missing the key `{key}`")
    base = str((path.parent / data["base"]).resolve())
    cfg = load_config(base)
    tasks = data.get("tasks", [cfg.task])
    lams = data.get("lams", [cfg.lam])
    if "audit" in data:
        from gp_rhc.audit import AuditOptions

        try:
            AuditOptions(**data["audit"])
        except TypeError as err:
            raise ValueError(f"sweep key `audit`: {err}") from None
    variants = data.get("variants", {"": {}})
    if not isinstance(variants, dict) or not all(isinstance(v, dict) for v in variants.values()):
        raise ValueError("sweep key `variants` must be a table of tables of config overrides")
    cells = []
    for task, algorithm, lam, (variant, extra), seed in itertools.product(
        tasks, data["algorithms"], lams, variants.items(), data["seeds"]
    ):
        overrides = {"task": task, "algorithm": algorithm, "lam": float(lam), "seed": int(seed)}
        if variant:
            overrides.update(extra, label=f"{algorithm}, {variant}")
        load_config(base, **overrides)  # validate every cell before running any
        name = f"{task}_{algorithm}_lam{float(lam):g}{'_' + variant if variant else ''}_s{seed}"
        cells.append(Cell(base, overrides, str(Path(data["out"]) / name)))
    return cells, data


def anchors_of(path: str | Path) -> dict:
    """The sweep's ``anchors``: published per-episode curves to draw beside the runs,
    {label: (cumulative transitions, reward per step, cost per step)}. Each entry names a
    CSV (relative to the sweep file) with columns episode, Reward, Cost, and ``steps``:
    transitions per episode, or "reward" when an episode's reward counts its steps
    (CartPole: its reward per step is then 1 by construction); optional ``smooth``: a
    rolling mean over that many episodes (the published curves are noisy)."""
    import csv

    import numpy as np

    path = Path(path)
    out = {}
    for entry in read_sweep(path).get("anchors", []):
        with open(path.parent / entry["file"], newline="") as fh:
            rows = list(csv.DictReader(fh))
        reward = np.array([float(r["Reward"]) for r in rows])
        cost = np.array([float(r["Cost"]) for r in rows])
        steps = reward if entry["steps"] == "reward" else np.full(len(rows), float(entry["steps"]))
        window = int(entry.get("smooth", 1))  # a rolling mean over this many episodes
        kernel = np.ones(window) / window
        smooth = [np.convolve(x / steps, kernel, mode="valid") for x in (reward, cost)]
        out[entry["label"]] = (np.cumsum(steps)[window - 1 :], *smooth)
    return out


def finished(cell: Cell) -> bool:
    """True when the cell's summary reports every episode of its config and, for an exact
    GP, its audit has been written."""
    summary = Path(cell.out) / "summary.json"
    if not summary.exists():
        return False
    cfg = load_config(cell.base, **cell.overrides)
    audited = cfg.model.kind != "exact" or (Path(cell.out) / "audit" / "constants.json").exists()
    return json.loads(summary.read_text()).get("episodes") == cfg.episodes and audited


def run_cell(cell: Cell, audit: dict | None = None) -> dict:
    """Run one cell (pure in its inputs: the config file, the overrides, the folder) and
    audit it; ``audit`` holds :class:`~gp_rhc.audit.AuditOptions` fields."""
    from gp_rhc.audit import AuditOptions, audit_run
    from gp_rhc.runner import run

    cfg = load_config(cell.base, **cell.overrides)
    resume = (Path(cell.out) / "config.json").exists()
    summary = run(cfg, cell.out, resume=resume)
    if cfg.model.kind == "exact":  # audit in the worker: the figures need its constants
        audit_run(cell.out, AuditOptions(**(audit or {})))
    return summary


def _one_thread() -> None:
    import torch

    torch.set_num_threads(1)


def run_cell_job(cell: Cell, audit: dict | None = None) -> dict:
    """A cell in a worker process of its own: one torch thread."""
    _one_thread()
    return run_cell(cell, audit)


def run_sweep(
    path: str | Path, backend: str = "local", workers: int | None = None, cluster: str | None = None
) -> list[Cell]:
    """Run every unfinished cell of a sweep; returns all its cells."""
    import functools

    cells, data = load_sweep(path)
    todo = [c for c in cells if not finished(c)]
    job = functools.partial(run_cell, audit=data.get("audit"))
    print(
        f"sweep {path}: {len(cells)} cells, {len(cells) - len(todo)} finished, "
        f"{len(todo)} to run ({backend})",
        flush=True,
    )
    if backend == "local":
        n = workers or int(data.get("workers", 1))
        if n <= 1 or len(todo) <= 1:
            for cell in todo:
                job(cell)
        else:
            with mp.get_context("spawn").Pool(min(n, len(todo)), _one_thread) as pool:
                for summary in pool.imap_unordered(job, todo):
                    print(
                        f"  done: {summary['task']} {summary['algorithm']}: "
                        f"R_T = {summary['R_T']:.4g}, V_T = {summary['V_T']:.4g}",
                        flush=True,
                    )
    elif backend == "submitit":
        import submitit

        folder = Path(data["out"]) / "submitit"
        executor = submitit.AutoExecutor(folder=folder, cluster=cluster)
        jobs = executor.map_array(run_cell_job, todo, [data.get("audit")] * len(todo))
        for job in jobs:
            job.result()
    else:
        raise ValueError(f"`backend` must be 'local' or 'submitit', got {backend!r}")
    return cells
