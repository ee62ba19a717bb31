"""Sweeps: the grid of cells, skipping finished cells, the local pool and submitit."""

import json
from pathlib import Path

import pytest

from gp_rhc.sweep import finished, load_sweep, run_sweep

TINY = Path(__file__).parent / "fixtures" / "tiny.toml"


def sweep_file(tmp_path, **extra):
    lines = [
        f'base = "{TINY}"',
        f'out = "{tmp_path / "out"}"',
        "seeds = [0, 1]",
        'algorithms = ["rhc_ucrl", "rh_ucrl"]',
        "workers = 2",
    ]
    lines += [f"{k} = {v}" for k, v in extra.items()]
    path = tmp_path / "sweep.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_grid_has_every_combination(tmp_path):
    cells, _ = load_sweep(sweep_file(tmp_path, lams="[0.0, 5.0]"))
    assert len(cells) == 2 * 2 * 2
    assert len({c.out for c in cells}) == 8
    assert {c.overrides["lam"] for c in cells} == {0.0, 5.0}


def test_local_pool_runs_then_skips_finished_cells(tmp_path, capsys):
    path = sweep_file(tmp_path)
    cells = run_sweep(path)
    assert all(finished(c) for c in cells)
    stamps = [Path(c.out, "summary.json").stat().st_mtime_ns for c in cells]
    run_sweep(path)
    assert "4 finished, 0 to run" in capsys.readouterr().out
    assert stamps == [Path(c.out, "summary.json").stat().st_mtime_ns for c in cells]
    seeds = {json.loads(Path(c.out, "config.json").read_text())["seed"] for c in cells}
    assert seeds == {0, 1}


def test_submitit_local_executor_runs_the_same_cells(tmp_path):
    pytest.importorskip("submitit")
    path = sweep_file(tmp_path)
    cells = run_sweep(path, backend="submitit", cluster="local")
    assert all(finished(c) for c in cells)


@pytest.mark.parametrize(
    ("text", "message"),
    [("seeds = [0]\n", "missing the key `base`"), ("bogus = 1\n", r"unknown sweep key\(s\)")],
)
def test_bad_sweep_files(tmp_path, text, message):
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        load_sweep(path)


def test_plot_command_draws_a_sweep_folder_and_saves_its_data(tmp_path, capsys):
    import csv

    from gp_rhc.cli import main

    run_sweep(sweep_file(tmp_path))
    assert main(["plot", str(tmp_path / "out")]) == 0
    fig = tmp_path / "out" / "figures"
    assert (fig / "curves.png").stat().st_size > 10_000 and (fig / "curves.svg").exists()
    with open(fig / "curves.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["label"] for r in rows if r["series"] == "J_r"} == {"rhc_ucrl", "rh_ucrl"}
    assert {r["series"] for r in rows} == {"J_r", "robust_J_r", "J_u", "robust_J_u"}
    with open(fig / "bounds.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["series"] for r in rows} >= {"R_T", "V_T", "log10_bound_R_T"}
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["plot", str(empty)]) == 2
    assert "gp-rhc plot: no run folder" in capsys.readouterr().err
