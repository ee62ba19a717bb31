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


def test_bad_config_is_reported_without_a_traceback(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('task = "rkhs"\nalgorithm = "rhc_ucrl"\nepisodes = 2\nlamda = 1.0\n')
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "unknown config key(s) ['lamda']" in capsys.readouterr().err
