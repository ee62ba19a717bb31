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

Each cell runs into ``out/<task>_<algorithm>_lam<lam>_s<seed>``; a cell whose
``summary.json`` already reports all its episodes is skipped, an unfinished one resumes.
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

SWEEP_KEYS = ("base", "out", "seeds", "algorithms", "tasks", "lams", "workers")


@dataclass(frozen=True)
class Cell:
    """One run of the grid: its config overrides and its results folder."""

    base: str
    overrides: dict
    out: str

    @property
    def name(self) -> str:
        return Path(self.out).name


def load_sweep(path: str | Path) -> tuple[list[Cell], dict]:
    """The cells of a sweep file (validated), and the file's settings."""
    path = Path(path)
    with open(path, "rb") as fh:
        data = tomllib.load(fh)
    unknown = sorted(set(data) - set(SWEEP_KEYS))
    if unknown:
        raise ValueError(f"unknown sweep key(s) {unknown}; expected one of {list(SWEEP_KEYS)}")
    for key in ("base", "out", "seeds", "algorithms"):
        if key not in data:
            raise ValueError(f"sweep file {path} is missing the key `{key}`")
    base = str((path.parent / data["base"]).resolve())
    cfg = load_config(base)
    tasks = data.get("tasks", [cfg.task])
    lams = data.get("lams", [cfg.lam])
    cells = []
    for task, algorithm, lam, seed in itertools.product(
        tasks, data["algorithms"], lams, data["seeds"]
    ):
        overrides = {"task": task, "algorithm": algorithm, "lam": float(lam), "seed": int(seed)}
        load_config(base, **overrides)  # validate every cell before running any
        name = f"{task}_{algorithm}_lam{float(lam):g}_s{seed}"
        cells.append(Cell(base, overrides, str(Path(data["out"]) / name)))
    return cells, data


def finished(cell: Cell) -> bool:
    """True when the cell's summary reports every episode of its config."""
    summary = Path(cell.out) / "summary.json"
    if not summary.exists():
        return False
    episodes = load_config(cell.base, **cell.overrides).episodes
    return json.loads(summary.read_text()).get("episodes") == episodes


def run_cell(cell: Cell) -> dict:
    """Run one cell (pure in its inputs: the config file, the overrides, the folder)."""
    from gp_rhc.runner import run

    cfg = load_config(cell.base, **cell.overrides)
    resume = (Path(cell.out) / "config.json").exists()
    return run(cfg, cell.out, resume=resume)


def _one_thread() -> None:
    import torch

    torch.set_num_threads(1)


def run_cell_job(cell: Cell) -> dict:
    """A cell in a worker process of its own: one torch thread."""
    _one_thread()
    return run_cell(cell)


def run_sweep(
    path: str | Path, backend: str = "local", workers: int | None = None, cluster: str | None = None
) -> list[Cell]:
    """Run every unfinished cell of a sweep; returns all its cells."""
    cells, data = load_sweep(path)
    todo = [c for c in cells if not finished(c)]
    print(
        f"sweep {path}: {len(cells)} cells, {len(cells) - len(todo)} finished, "
        f"{len(todo)} to run ({backend})",
        flush=True,
    )
    if backend == "local":
        n = workers or int(data.get("workers", 1))
        if n <= 1 or len(todo) <= 1:
            for cell in todo:
                run_cell(cell)
        else:
            with mp.get_context("spawn").Pool(min(n, len(todo)), _one_thread) as pool:
                for summary in pool.imap_unordered(run_cell, todo):
                    print(
                        f"  done: {summary['task']} {summary['algorithm']}: "
                        f"R_T = {summary['R_T']:.4g}, V_T = {summary['V_T']:.4g}",
                        flush=True,
                    )
    elif backend == "submitit":
        import submitit

        folder = Path(data["out"]) / "submitit"
        executor = submitit.AutoExecutor(folder=folder, cluster=cluster)
        jobs = executor.map_array(run_cell_job, todo)
        for job in jobs:
            job.result()
    else:
        raise ValueError(f"`backend` must be 'local' or 'submitit', got {backend!r}")
    return cells
