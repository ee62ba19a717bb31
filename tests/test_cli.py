import csv
from pathlib import Path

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


def test_audit_and_plot_commands(tmp_path, capsys):
    from pathlib import Path

    theory = Path(__file__).parent / "fixtures" / "rkhs_theory.toml"
    out = tmp_path / "run"
    assert main(["run", str(theory), "--out", str(out)]) == 0
    assert main(["audit", str(out), "--particles", "4"]) == 0
    printed = capsys.readouterr().out
    assert "| calibration | 4 |" in printed and "beta_T =" in printed
    assert "audit run: episode 4/4" in printed  # progress, naming the run
    assert (out / "audit" / "lemmas.csv").exists()
    stamp = (out / "audit" / "constants.json").stat().st_mtime_ns
    assert main(["audit", str(out), "--particles", "4"]) == 0  # the same audit: reused
    again = capsys.readouterr().out
    assert "reusing the finished audit" in again
    assert again.split("reusing")[1].split("| lemma")[1] == printed.split("| lemma")[1]
    assert (out / "audit" / "constants.json").stat().st_mtime_ns == stamp
    assert main(["audit", str(out), "--particles", "2"]) == 0  # other options: recomputed
    assert (out / "audit" / "constants.json").stat().st_mtime_ns != stamp
    assert main(["plot", str(out)]) == 0
    assert (out / "figures" / "bounds.png").exists()
    assert main(["audit", str(tmp_path / "nothing")]) == 2
    assert "is not a run folder" in capsys.readouterr().err


def test_every_command_and_option_has_help_with_defaults(capsys):
    import argparse

    from gp_rhc.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert "testbed" in parser.format_help()
    for name, p in sub.choices.items():
        assert p.description, name
        for action in p._actions:
            if action.dest != "help":
                assert action.help, (name, action.dest)
        text = p.format_help()
        if name == "demo":
            assert "(default: 32)" in text


def test_every_command_runs_on_the_threads_it_is_given(capsys):
    """One torch thread by default (as the sweep's workers): two runs of two threads on two
    cores plan 12x slower than of one each (measured); --threads gives more."""
    import torch

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        assert main(["envs"]) == 0 and torch.get_num_threads() == 1
        assert main(["envs", "--threads", "3"]) == 0 and torch.get_num_threads() == 3
        assert main(["envs", "--threads", "0"]) == 2
        assert "--threads must be >= 1, got 0" in capsys.readouterr().err
    finally:
        torch.set_num_threads(before)


PENDULUM = """task = "pendulum"
algorithm = "rhc_ucrl"
episodes = 1
b = {b}
[task_options]
horizon = 10
s0 = [0.0, 0.0]
[ledger]
eval_particles = 2
br_iters = 2
br_restarts = 1
oracle_iters = 2
oracle_restarts = 1
"""


def test_check_grid_brackets_b_by_value_iteration(tmp_path, capsys):
    """u = sigmoid((cos th - 0.7) / 0.05) <= sigmoid(6) < 0.998 a step, so J_u < 9.98 and
    b = H = 10 is infeasible in every agent class; b = 0 is feasible against every
    adversary. Bad --grid values are refused before the oracle's solve."""
    cfg = tmp_path / "run.toml"
    cfg.write_text(PENDULUM.format(b=10.0))
    assert main(["check", str(cfg), "--grid", "16"]) == 1
    out = capsys.readouterr().out
    assert "value iteration (16 x 16 grid" in out
    assert "b = 10 is infeasible in every agent class" in out
    cfg.write_text(PENDULUM.format(b=0.0))
    assert main(["check", str(cfg), "--grid", "16"]) == 0
    assert "b = 0 is feasible against every adversary" in capsys.readouterr().out
    assert main(["check", str(cfg), "--grid", "4"]) == 2
    err = capsys.readouterr()
    assert "--grid" in err.err and "pi*" not in err.out  # refused before the solve
    tiny = tmp_path / "tiny.toml"
    tiny.write_text((Path(__file__).parent / "fixtures" / "tiny.toml").read_text())
    assert main(["check", str(tiny), "--grid", "16"]) == 2
    assert "two-dimensional Pendulum" in capsys.readouterr().err


def test_check_says_when_the_config_solves_no_oracle(tmp_path, capsys):
    """`check` exists to solve pi*; on a config whose runs solve none it says so, with
    the size of the solve it is about to make, and is silent where the runs use pi*."""
    cfg = tmp_path / "run.toml"
    cfg.write_text(PENDULUM.format(b=0.0))
    assert main(["check", str(cfg)]) == 0
    assert "ledger.oracle = false" not in capsys.readouterr().err
    cfg.write_text(PENDULUM.format(b=0.0) + "oracle = false\n")
    assert main(["check", str(cfg)]) == 0
    err = capsys.readouterr().err
    assert "sets ledger.oracle = false" in err and "1 x 1 starts x 2 steps over H = 10" in err
