"""The extending page's examples: each is one file plus its registration, shown verbatim
on the page, and each runs (and, with an exact GP, audits) as a plugin."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import pytest

from gp_rhc.audit import AuditOptions, audit_run, summarize
from gp_rhc.config import load_config
from gp_rhc.metrics import Ledger
from gp_rhc.runner import run

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
TINY = ROOT / "tests" / "fixtures" / "tiny.toml"
PAGE = (ROOT / "docs" / "extending.md").read_text()


@pytest.fixture
def plugin(monkeypatch):
    """Import (or re-import) an example module as a plugin, from the examples folder, with
    every registry restored afterwards: each test registers its example afresh."""
    from gp_rhc.algorithms import VARIANTS
    from gp_rhc.envs import TASKS
    from gp_rhc.models.base import MODELS
    from gp_rhc.planners import PLANNERS

    registries = (TASKS, PLANNERS, MODELS, VARIANTS)
    saved = [dict(r) for r in registries]
    monkeypatch.syspath_prepend(str(EXAMPLES))

    def load(name: str):
        for registry, names in zip(registries, EXAMPLE_NAMES, strict=True):
            for key in names:
                registry.pop(key, None)
        if name in sys.modules:  # imported by an earlier test: register afresh
            return importlib.reload(sys.modules[name])
        return importlib.import_module(name)

    yield load
    for registry, old in zip(registries, saved, strict=True):
        registry.clear()
        registry.update(old)


EXAMPLE_NAMES = (["drift"], ["grid_mean"], ["exact_task_noise"], ["nominal_unconstrained"])


@pytest.mark.parametrize(
    "name", ["drift_task", "grid_planner", "nominal_unconstrained", "task_noise_gp"]
)
def test_the_page_shows_each_example_verbatim(name):
    assert (EXAMPLES / f"{name}.py").read_text() in PAGE


def test_a_task_in_one_file(plugin, tmp_path):
    plugin("drift_task")
    cfg = load_config(
        TINY,
        task="drift",
        task_options={"horizon": 5, "b": 2.0},
        episodes=2,
        ledger={"oracle": False},
    )
    summary = run(cfg, tmp_path / "run")
    assert summary["complete"] and summary["task"] == "drift"


def test_a_planner_in_one_file_with_its_own_ledger_column_and_audit(plugin, tmp_path):
    plugin("grid_planner")
    cfg = load_config(
        TINY,
        planner={"kind": "grid_mean", "options": {"points": 2}},
        episodes=2,
        ledger={"oracle": False},
    )
    run(cfg, tmp_path / "run")
    rows = Ledger.read(tmp_path / "run" / "episodes.csv")
    assert "grid_value" in rows[0] and float(rows[0]["grid_value"]) == float(rows[0]["grid_value"])
    rows, _ = audit_run(tmp_path / "run", AuditOptions(particles=2, minmax_iters=3))
    table = {r["lemma"]: r for r in summarize(rows)}
    assert table["calibration"]["episodes"] == 2  # computed from the records alone
    # no etas: the binding lemmas are checked with eta = 0 and the corner etas
    assert table["reward_bind"]["holds"] in ("yes", "vacuous")
    notes = {r["note"] for r in rows if r["lemma"] == "reward_bind"}
    assert notes and all("eta = " in n for n in notes)
    with pytest.raises(ValueError, match="planner.options.*no option.*'bogus'"):
        load_config(TINY, planner={"kind": "grid_mean", "options": {"bogus": 1}})


def test_a_baseline_in_one_file(plugin, tmp_path):
    plugin("nominal_unconstrained")
    summary = run(
        load_config(TINY, algorithm="nominal_unconstrained", episodes=2, ledger={"oracle": False}),
        tmp_path / "r",
    )
    assert summary["algorithm"] == "nominal_unconstrained" and summary["lam"] == 0.0


def test_a_model_in_one_file(plugin, tmp_path):
    plugin("task_noise_gp")
    cfg = load_config(
        TINY, model={"kind": "exact_task_noise"}, episodes=2, ledger={"oracle": False}
    )
    run(cfg, tmp_path / "run")
    import json

    assert json.loads((tmp_path / "run" / "config.json").read_text())["model"]["kind"] == (
        "exact_task_noise"
    )


def test_every_command_honours_plugins_in_fresh_processes(tmp_path):
    """A planner, a model and a baseline from modules of their own (GP_RHC_PLUGINS), in one
    config, through `check`, `run`, `--resume`, `audit`, `plot` and a 2-worker `sweep`
    (fresh processes); without the variable the config is refused by name."""
    import os
    import subprocess
    import sys

    env = {
        **os.environ,
        "PYTHONPATH": str(EXAMPLES),
        "GP_RHC_PLUGINS": "grid_planner,task_noise_gp,nominal_unconstrained",
    }
    cfg = tmp_path / "plugins.toml"
    cfg.write_text(
        TINY.read_text()
        .replace('algorithm = "rhc_ucrl"', 'algorithm = "nominal_unconstrained"')
        .replace("episodes = 3", "episodes = 2")
        .replace("[model]\n", '[model]\nkind = "exact_task_noise"\n')
        .replace("[planner]\n", '[planner]\nkind = "grid_mean"\noptions = {points = 2}\n')
        .replace("[ledger]\n", "[ledger]\noracle = false\n")
    )
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        f'base = "{cfg}"\nout = "{tmp_path / "out"}"\nseeds = [0, 1]\n'
        'algorithms = ["nominal_unconstrained"]\nworkers = 2\n'
        "audit = {particles = 2, minmax_iters = 3, lsigma_points = 50}\n"
    )
    one = tmp_path / "one"
    cli = [sys.executable, "-m", "gp_rhc.cli"]
    for argv in (
        ["check", str(cfg)],
        ["run", str(cfg), "--out", str(one)],
        ["run", "--resume", str(one)],
        ["audit", str(one), "--particles", "2"],
        ["plot", str(one)],
        ["sweep", str(sweep)],
    ):
        done = subprocess.run([*cli, *argv], env=env, capture_output=True, text=True)
        assert done.returncode in (0, 1), (argv, done.stderr[-2000:])  # check: 1 = infeasible
    assert "grid_value" in (one / "episodes.csv").read_text().splitlines()[0]
    assert len(list((tmp_path / "out").glob("*/audit/constants.json"))) == 2
    bare = {k: v for k, v in env.items() if k != "GP_RHC_PLUGINS"}
    done = subprocess.run([*cli, "run", str(cfg)], env=bare, capture_output=True, text=True)
    assert done.returncode == 2 and "nominal_unconstrained" in done.stderr
