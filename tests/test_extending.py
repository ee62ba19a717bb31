"""The extending page's examples: each is one file plus its registration, shown verbatim
on the page, and each runs (and, with an exact GP, audits) as a plugin."""

from __future__ import annotations

import importlib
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
    """Import an example module as a plugin (from the examples folder)."""
    monkeypatch.syspath_prepend(str(EXAMPLES))

    def load(name: str):
        return importlib.import_module(name)

    return load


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
    # no etas: the rows that need them say so instead of guessing
    assert table["reward_bind"]["holds"] == "unknown"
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
