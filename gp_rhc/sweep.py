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
labels its runs in the figures; a variant's ``base`` names another run config to start
from, relative to the sweep file, whose task and lam it takes unless the sweep lists
``tasks`` or ``lams``: one sweep over several worlds; its ``seeds`` replace the
sweep's), ``figures`` (the figures' folder, relative to the working directory;
``out/figures`` by default), ``anchors`` (published curves for the paper-style figure:
``[[anchors]] file = "...", label = "...", steps = 200``), ``audit`` (a table of
[`AuditOptions`][gp_rhc.audit.AuditOptions] fields, e.g. ``audit = {particles = 8,
minmax_iters = 30}`` for a cheaper audit of long horizons, or ``every = 25`` to audit
every 25th episode of a long run) and ``trajectory = true`` (write the worst-case
trajectory of the first RHC-UCRL cell, lowest seed, for the trajectory figure:
[`worst_case_trajectory`][gp_rhc.audit.worst_case_trajectory]).

Each cell runs into ``out/<task>_<algorithm>_lam<lam>[_<variant>]_s<seed>`` and is
audited there (exact models). Its oracle pi* is solved once per set of oracle inputs
and kept in ``out/oracles`` (``runner.oracle_inputs``): cells that differ only in the
algorithm, lam, the model or beta share it, and with ``ledger.oracle_seed`` set the
seeds share it too (one comparator for the sweep). A cell is finished when its folder
holds the complete, audited results of the cell's current config (the config hash in
``summary.json`` and ``audit/constants.json``); an unfinished one resumes; a stale one
(its folder holds another config, e.g. after the base file changed) is cleared and
rerun, or refused with ``keep_stale``. The sweep's figures draw its own cells only.
``backend="submitit"`` sends the same cells as a Slurm array (or, with ``cluster="local"``,
runs them through submitit's local executor), each job with a time limit of
``timeout_min`` minutes (24 hours by default: submitit's own defaults, 2 minutes locally
and 5 on Slurm, would kill any real cell; a killed cell resumes when the sweep is rerun).
"""

from __future__ import annotations

import itertools
import json
import multiprocessing as mp
from dataclasses import dataclass
from pathlib import Path

from gp_rhc.algorithms.variants import VARIANTS, Variant
from gp_rhc.audit import auditable
from gp_rhc.config import RunConfig, load_config, read_toml
from gp_rhc.integrity import LOCK_NAME, IntegrityError, config_hash
from gp_rhc.runner import config_differences, read_run_config
from gp_rhc.validation import require_int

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
    "trajectory",
)


@dataclass(frozen=True)
class Cell:
    """One run of the grid: its config overrides and its results folder."""

    base: str
    overrides: dict
    out: str

    @property
    def name(self) -> str:
        """The cell's folder name."""
        return Path(self.out).name

    def config(self) -> RunConfig:
        """The cell's validated run config."""
        return load_config(self.base, **self.overrides)


def read_sweep(path: str | Path) -> dict:
    """A sweep file's settings, with its keys checked (the grid is not built)."""
    data = read_toml(path, "sweep file")
    unknown = sorted(set(data) - set(SWEEP_KEYS))
    if unknown:
        raise ValueError(f"unknown sweep key(s) {unknown}; expected one of {list(SWEEP_KEYS)}")
    return data


def _list_of(data: dict, key: str, kind, path: Path, default=None) -> list:
    """The sweep key ``key`` as a non-empty list of distinct ``kind`` values."""
    value = data.get(key, default)
    names = {int: "integers", str: "strings"}
    if (
        not isinstance(value, list)
        or not value
        or not all(isinstance(v, kind) and not isinstance(v, bool) for v in value)
    ):
        raise ValueError(
            f"sweep file {path}: key `{key}` must be a non-empty list of "
            f"{names.get(kind, 'numbers')}, got {value!r}"
        )
    if len(set(value)) != len(value):
        raise ValueError(f"sweep file {path}: key `{key}` repeats a value: {value!r}")
    return value


def load_sweep(path: str | Path) -> tuple[list[Cell], dict]:
    """The cells of a sweep file (validated), and the file's settings."""
    path = Path(path)
    data = read_sweep(path)
    for key in ("base", "out", "seeds", "algorithms"):
        if key not in data:
            raise ValueError(f"sweep file {path} is missing the key `{key}`")
    base = str((path.parent / data["base"]).resolve())
    cfg = load_config(base)
    seeds = _list_of(data, "seeds", int, path)
    algorithms = _list_of(data, "algorithms", str, path)
    tasks = _list_of(data, "tasks", str, path, [cfg.task])
    lams = [float(x) for x in _list_of(data, "lams", (int, float), path, [cfg.lam])]
    workers = data.get("workers", 1)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(
            f"sweep file {path}: key `workers` must be an integer >= 1, got {workers!r}"
        )
    if not isinstance(data.get("trajectory", False), bool):
        raise ValueError(f"sweep file {path}: key `trajectory` must be true or false")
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
    for variant, extra in variants.items():
        # a variant may start from its own run config (``base``, relative to the sweep
        # file); its task and lam are then that file's unless the sweep lists them
        extra = dict(extra)
        vbase = str((path.parent / extra.pop("base")).resolve()) if "base" in extra else base
        vcfg = load_config(vbase) if vbase != base else cfg
        vseeds = _list_of(extra, "seeds", int, path) if "seeds" in extra else seeds
        extra.pop("seeds", None)  # a cell's seed is its own override
        vtasks = tasks if "tasks" in data else [vcfg.task]
        vlams = lams if "lams" in data else [vcfg.lam]
        for task, algorithm, lam, seed in itertools.product(vtasks, algorithms, vlams, vseeds):
            # the lam the algorithm uses: RH-UCRL has no penalty, whatever the grid says
            used = lam if VARIANTS.get(algorithm, Variant(algorithm)).constrained else 0.0
            overrides = {"task": task, "algorithm": algorithm, "lam": used, "seed": seed}
            parts = (
                [algorithm]
                + ([f"lam={used:g}"] if len(vlams) > 1 else [])
                + [variant] * bool(variant)
            )
            if len(parts) > 1:  # one curve per lam and per variant
                overrides["label"] = ", ".join(parts)
            if variant:
                overrides.update({"label": overrides["label"], **extra})  # its own label wins
            load_config(vbase, **overrides)  # validate every cell before running any
            name = f"{task}_{algorithm}_lam{used:g}{'_' + variant if variant else ''}_s{seed}"
            if any(c.out.endswith("/" + name) for c in cells):  # rh_ucrl under several lams
                continue
            cells.append(Cell(vbase, overrides, str(Path(data["out"]) / name)))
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


def cell_state(cell: Cell) -> str:
    """Where a cell stands against the sweep's current config for it.

    Returns:
        ``"new"`` (no results yet), ``"finished"`` (every episode of this very config,
        and, for an exact GP, its audit), ``"unfinished"`` (this config, not yet complete
        or not audited: it continues) or ``"stale"`` (the folder holds another config, say
        after the base file's ``b`` changed: its results are not this sweep's).
    """
    out = Path(cell.out)
    if not out.is_dir() or not [p for p in out.iterdir() if p.name != LOCK_NAME]:
        return "new"
    cfg = cell.config()
    try:
        saved = read_run_config(out)
    except IntegrityError:
        return "stale"
    if saved != json.loads(json.dumps(cfg.to_dict())):
        return "stale"
    run_hash = config_hash(cfg.to_dict())
    summary = _read_json(out / "summary.json")
    if summary.get("config_hash") != run_hash or not summary.get("complete"):
        return "unfinished"
    if auditable(cfg):  # the audit of this config, over every episode
        constants = _read_json(out / "audit" / "constants.json")
        if constants.get("config_hash") != run_hash or constants.get("episodes") != cfg.episodes:
            return "unfinished"
    return "finished"


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def finished(cell: Cell) -> bool:
    """True when the cell's results are complete, audited and made with its current config."""
    return cell_state(cell) == "finished"


def run_cell(cell: Cell, audit: dict | None = None, overwrite: bool = False) -> dict:
    """Run one cell (pure in its inputs: the config file, the overrides, the folder) and
    audit it; ``audit`` holds [`AuditOptions`][gp_rhc.audit.AuditOptions] fields; ``overwrite``
    clears a stale folder first."""
    from gp_rhc.audit import AuditOptions, audit_run
    from gp_rhc.runner import run

    cfg = cell.config()
    shared = Path(cell.out).parent / "oracles"  # one pi* per set of oracle inputs
    summary = run(cfg, cell.out, overwrite=overwrite, progress=True, shared_oracles=shared)
    if auditable(cfg):  # audit in the worker: the figures need its constants
        audit_run(cell.out, AuditOptions(**(audit or {})), force=False, progress=True)
    return {**summary, "cell": cell.name}


def _watch_parent(parent: int) -> None:
    """End this worker as soon as the process that started it is gone (a killed sweep
    must not leave workers writing into its folders)."""
    import os
    import threading
    import time

    def watch() -> None:
        while True:
            if os.getppid() != parent:
                os._exit(1)
            time.sleep(0.2)

    threading.Thread(target=watch, daemon=True, name="watch-parent").start()


def _worker_init(parent: int) -> None:
    _one_thread()
    _watch_parent(parent)


def _one_thread() -> None:
    import torch

    torch.set_num_threads(1)


def run_cell_job(cell: Cell, audit: dict | None = None, overwrite: bool = False) -> dict:
    """A cell in a worker process of its own: one torch thread."""
    _one_thread()
    return run_cell(cell, audit, overwrite)


def _done_line(summary: dict, k: int, n: int) -> str:
    return (
        f"  [{k}/{n}] done: {summary['cell']}: R_T = {summary['R_T']:.4g}, "
        f"V_T = {summary['V_T']:.4g}"
    )


def run_sweep(
    path: str | Path,
    backend: str = "local",
    workers: int | None = None,
    cluster: str | None = None,
    keep_stale: bool = False,
    timeout_min: int = 24 * 60,
) -> list[Cell]:
    """Run every cell of a sweep that is not finished; returns all its cells.

    Args:
        path: the sweep file.
        backend: ``"local"`` (a process pool) or ``"submitit"``.
        workers: local processes (the file's ``workers`` by default).
        cluster: submitit's cluster (``"slurm"``, or ``"local"``).
        keep_stale: refuse to run when a cell's folder holds results of another config,
            instead of clearing and rerunning it.
        timeout_min: each submitit job's time limit in minutes (``backend="submitit"``).

    Raises:
        IntegrityError: ``keep_stale`` and some cells are stale (each is named).
    """
    import functools
    import os

    if backend not in ("local", "submitit"):
        raise ValueError(f"`backend` must be 'local' or 'submitit', got {backend!r}")
    require_int("timeout_min", timeout_min)
    cells, data = load_sweep(path)
    states = {c.out: cell_state(c) for c in cells}
    stale = [c for c in cells if states[c.out] == "stale"]
    for c in stale:
        saved = _read_json(Path(c.out) / "config.json")
        diff = "; ".join(config_differences(saved, c.config().to_dict())[:3]) or "unreadable"
        print(f"  stale: {c.name} holds another config ({diff})", flush=True)
    if stale and keep_stale:
        raise IntegrityError(
            f"{len(stale)} cell(s) hold results of another config (listed above); rerun "
            "without --keep-stale to replace them, or move them away"
        )
    todo = [c for c in cells if states[c.out] != "finished"]
    print(
        f"sweep {path}: {len(cells)} cells, {len(cells) - len(todo)} finished, "
        f"{len(todo)} to run ({len(stale)} stale) ({backend})",
        flush=True,
    )
    audit = data.get("audit")
    jobs = [(c, states[c.out] == "stale") for c in todo]
    if backend == "local":
        n = workers or int(data.get("workers", 1))
        if n <= 1 or len(todo) <= 1:
            for k, (cell, overwrite) in enumerate(jobs, start=1):
                print(_done_line(run_cell(cell, audit, overwrite), k, len(jobs)), flush=True)
        else:
            job = functools.partial(_run_job, audit=audit)
            ctx = mp.get_context("spawn")
            with ctx.Pool(min(n, len(todo)), _worker_init, (os.getpid(),)) as pool:
                for k, summary in enumerate(pool.imap_unordered(job, jobs), start=1):
                    print(_done_line(summary, k, len(jobs)), flush=True)
    else:
        import submitit

        folder = Path(data["out"]) / "submitit"
        executor = submitit.AutoExecutor(folder=folder, cluster=cluster)
        executor.update_parameters(timeout_min=timeout_min)
        futures = executor.map_array(
            run_cell_job, [c for c, _ in jobs], [audit] * len(jobs), [o for _, o in jobs]
        )
        for k, future in enumerate(futures, start=1):
            print(_done_line(future.result(), k, len(jobs)), flush=True)
    if data.get("trajectory"):
        from gp_rhc.audit import worst_case_trajectory

        first = min(
            cells, key=lambda c: (c.overrides["algorithm"] != "rhc_ucrl", c.overrides["seed"])
        )
        print(f"  trajectory: {worst_case_trajectory(first.out)}", flush=True)
    return cells


def _run_job(job: tuple, audit: dict | None) -> dict:
    cell, overwrite = job
    return run_cell(cell, audit, overwrite)
