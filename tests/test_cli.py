import csv

from gp_rhc.cli import main
from gp_rhc.envs import TASKS


def test_envs_lists_every_task(capsys):
    assert main(["envs", "-v"]) == 0
    out = capsys.readouterr().out
    for name in TASKS:
        assert name in out
    assert "not Lipschitz" in out or "estimate" in out


def test_demo_writes_results_and_figure(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--n", "2"]) == 0
    with open(tmp_path / "summary.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["task"] for r in rows} == set(TASKS)
    assert (tmp_path / "figures" / "demo_trajectories.png").stat().st_size > 10_000
    assert (tmp_path / "config.json").exists()
