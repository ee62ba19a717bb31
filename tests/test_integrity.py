"""Fault injection: results folders that were reused, shared, edited, truncated or made
stale are refused with a message naming the file and the fix, or repaired where the
repair is exact. Each case failed (or silently gave wrong numbers) before the folder
had an owner and an identity."""

import json
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import torch

from gp_rhc.algorithms import ALGORITHMS
from gp_rhc.cli import main
from gp_rhc.config import load_config
from gp_rhc.integrity import FolderLock, IntegrityError
from gp_rhc.metrics import WALL_CLOCK_COLUMNS, Ledger
from gp_rhc.runner import run

TINY = Path(__file__).parent / "fixtures" / "tiny.toml"


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished 3-episode run of the tiny config, copied afresh for each test."""
    out = tmp_path_factory.mktemp("finished") / "run"
    run(load_config(TINY), out)
    return out


@pytest.fixture
def done(finished_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(finished_run, out)
    return out


def csv_text(out):
    return (out / "episodes.csv").read_text()


# -- one owner, one identity ------------------------------------------------------------


def test_reused_folder_of_another_config_is_refused_then_overwritten(done, tmp_path):
    before = csv_text(done)
    linear = load_config(TINY, task="linear")
    with pytest.raises(IntegrityError, match=r"differs from this config \(.*task: 'rkhs' -> "):
        run(linear, done)
    with pytest.raises(IntegrityError, match=r"seed: 0 -> 1"):  # a new seed is a new run
        run(load_config(TINY, seed=1), done)
    assert csv_text(done) == before  # nothing was touched
    replaced = run(linear, done, overwrite=True)
    fresh = run(linear, tmp_path / "fresh")
    assert (
        replaced["R_T"] == fresh["R_T"]
        and replaced["oracle_robust_reward"] == (fresh["oracle_robust_reward"])
    )
    assert csv_text(done).splitlines()[1:] != before.splitlines()[1:]


def test_the_reading_scripts_load_a_run_only_when_its_files_belong_together(done, tmp_path):
    """``load_ended_run`` and ``load_pi_star`` give a finished run's model and pi*; a
    folder whose config.json was swapped for another run's, one stopped before its first
    checkpoint, and one without an oracle are refused with the folder named."""
    from gp_rhc.runner import load_ended_run, load_pi_star

    algo, cfg = load_ended_run(done)
    assert algo.model.n == 15 and cfg.seed == 0
    want = torch.load(done / "oracle.pt", weights_only=False)["policy"]
    star = load_pi_star(done, algo.task, cfg)
    assert all(torch.equal(star.state_dict()[k], v) for k, v in want.items())
    mixed = tmp_path / "mixed"
    shutil.copytree(done, mixed)
    saved = json.loads((mixed / "config.json").read_text())
    (mixed / "config.json").write_text(json.dumps({**saved, "seed": 1}))
    with pytest.raises(IntegrityError, match="checkpoint.pt .* belongs to another configuration"):
        load_ended_run(mixed)
    with pytest.raises(IntegrityError, match="oracle.pt .* belongs to another configuration"):
        load_pi_star(mixed, algo.task, load_config(TINY, seed=1))
    (done / "checkpoint.pt").unlink()
    (done / "oracle.pt").unlink()
    with pytest.raises(IntegrityError, match=f"{done} holds no checkpoint.pt"):
        load_ended_run(done)
    with pytest.raises(IntegrityError, match="holds no oracle.pt"):
        load_pi_star(done, algo.task, cfg)
    with pytest.raises(IntegrityError, match="no config.json"):
        load_ended_run(tmp_path / "nothing")


def test_a_folder_without_a_run_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(IntegrityError, match="holds no gp-rhc run"):
        run(load_config(TINY), tmp_path)


def test_own_folder_continues_without_rerunning(done):
    before = csv_text(done)
    summary = run(load_config(TINY), done)  # same config, no flag: nothing to do
    assert csv_text(done) == before and summary["complete"]


def test_a_live_owner_locks_the_folder_and_a_stale_lock_is_taken_over(done, tmp_path):
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from gp_rhc.integrity import FolderLock; "
            f"FolderLock({str(done)!r}).acquire(); print('held', flush=True); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(IntegrityError, match=rf"in use by pid {holder.pid}"):
            run(load_config(TINY), done, resume=True)
    finally:
        holder.kill()
        holder.wait()
    # its owner is gone: the lock is stale, and the next run takes it over
    assert json.loads((done / ".lock").read_text())["pid"] == holder.pid
    assert run(load_config(TINY), done, resume=True)["complete"]
    assert not (done / ".lock").exists()


def test_two_writers_at_once_one_is_refused(tmp_path):
    out = tmp_path / "run"
    cfg = TINY.read_text().replace("episodes = 3", "episodes = 6")
    (tmp_path / "run.toml").write_text(cfg)
    cli = [sys.executable, "-m", "gp_rhc.cli", "run", str(tmp_path / "run.toml"), "--out", str(out)]
    first = subprocess.Popen(cli, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 60
        while not (out / ".lock").exists() and time.time() < deadline:
            time.sleep(0.01)
        second = subprocess.run(cli, capture_output=True, text=True)
    finally:
        first.wait(timeout=120)
    assert second.returncode == 2 and "in use by pid" in second.stderr
    episodes = [int(r["episode"]) for r in Ledger.read(out / "episodes.csv")]
    assert episodes == [1, 2, 3, 4, 5, 6]


# -- resume verifies what it continues --------------------------------------------------


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda p: p.unlink(), "is missing, but the checkpoint covers 3 episodes"),
        (lambda p: p.write_text(""), "has no ledger header"),
        (lambda p: p.write_text("\n".join(p.read_text().split("\n")[:3]) + "\n"), "has 2 rows"),
        (lambda p: p.write_text(p.read_text().replace("\n2,", "\n7,", 1)), "episode 2 differs"),
        (lambda p: p.write_text(p.read_text() * 2), "no ledger header|differs|more than"),
    ],
    ids=["deleted", "emptied", "shortened", "edited", "doubled"],
)
def test_resume_refuses_a_damaged_ledger(done, damage, message):
    damage(done / "episodes.csv")
    with pytest.raises(IntegrityError, match=message):
        run(load_config(TINY), done, resume=True)


def test_a_torn_last_row_is_repaired_from_the_checkpoint(done, capsys):
    before = csv_text(done)
    (done / "episodes.csv").write_text(before[:-25])  # the last row's write was cut
    run(load_config(TINY), done, resume=True)
    assert csv_text(done) == before
    assert "repaired the torn row of episode 3" in capsys.readouterr().out


def test_an_edited_config_json_is_refused_on_resume(done, capsys):
    path = done / "config.json"
    path.write_text(path.read_text().replace('"b": 2.0', '"b": 3.0'))
    assert main(["run", "--resume", str(done)]) == 2
    err = capsys.readouterr().err
    assert "checkpoint.pt was made with another config" in err and "b: 2.0 -> 3.0" in err


def test_a_foreign_or_longer_checkpoint_is_refused(done, tmp_path):
    longer = tmp_path / "longer"
    run(load_config(TINY, episodes=4), longer)
    shutil.copy(longer / "checkpoint.pt", done / "checkpoint.pt")
    with pytest.raises(IntegrityError, match=r"another config .*episodes: 4 -> 3"):
        run(load_config(TINY), done, resume=True)


@pytest.mark.parametrize("name", ["checkpoint.pt", "oracle.pt"])
@pytest.mark.parametrize("how", ["truncated", "garbage"])
def test_corrupt_checkpoint_and_oracle_name_the_file(done, name, how):
    path = done / name
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2] if how == "truncated" else b"not a pickle")
    with pytest.raises(
        IntegrityError, match=rf"{name} \(.*\) is corrupt or truncated.*--overwrite"
    ):
        run(load_config(TINY), done, resume=True)


def test_a_cached_oracle_of_another_config_is_refused(done, tmp_path):
    other = tmp_path / "other"
    run(load_config(TINY, b=1.0, episodes=1), other)
    (done / "checkpoint.pt").unlink()  # restart in place: the cached oracle is reused
    (done / "episodes.csv").write_text(csv_text(done).split("\n")[0] + "\n")
    shutil.copy(other / "oracle.pt", done / "oracle.pt")
    with pytest.raises(IntegrityError, match=r"oracle.pt \(the cached oracle\) belongs to another"):
        run(load_config(TINY), done)


def test_a_kill_during_the_resume_rewrite_loses_no_row(finished_run, tmp_path, monkeypatch):
    import gp_rhc.runner as runner

    out = tmp_path / "run"
    original = runner.atomic_save

    def die_at_checkpoint_3(obj, path):
        if Path(path).name == "checkpoint.pt" and obj["episode"] == 3:
            raise KeyboardInterrupt  # killed after row 3 was written, before its checkpoint
        original(obj, path)

    monkeypatch.setattr(runner, "atomic_save", die_at_checkpoint_3)
    with pytest.raises(KeyboardInterrupt):
        run(load_config(TINY), out)
    monkeypatch.undo()
    before = csv_text(out)
    assert len(before.splitlines()) == 4  # header, rows 1-3; the checkpoint covers 2

    def killed(*args):
        raise KeyboardInterrupt  # the resume dies while it rewrites the ledger

    with monkeypatch.context() as m:
        m.setattr("gp_rhc.integrity.os.replace", killed)
        with pytest.raises(KeyboardInterrupt):
            run(load_config(TINY), out, resume=True)
    assert csv_text(out) == before  # the old rows are all there, untouched
    run(load_config(TINY), out, resume=True)
    assert _same_but_wall_clock(csv_text(out), csv_text(finished_run))  # = uninterrupted


def _same_but_wall_clock(a: str, b: str) -> bool:
    """Two ledgers equal in every column but the wall-clock ones (``seconds``,
    ``plan_seconds``, ...)."""
    import csv
    import io

    def rows(text):
        return [
            {k: v for k, v in r.items() if k not in WALL_CLOCK_COLUMNS}
            for r in csv.DictReader(io.StringIO(text))
        ]

    return rows(a) == rows(b)


def interrupt_at(monkeypatch, episode):
    """Stop the run just after it wrote the record of ``episode`` (its ledger row and
    checkpoint are not written yet)."""
    import gp_rhc.runner as runner

    original = runner.write_record

    def save_then_die(out, record):
        original(out, record)
        if record.episode == episode:
            raise KeyboardInterrupt

    monkeypatch.setattr(runner, "write_record", save_then_die)


def test_an_interrupted_run_audits_and_plots_what_its_checkpoint_covers(tmp_path, monkeypatch):
    from gp_rhc.audit import AuditOptions, audit_run
    from gp_rhc.plotting import plot_all

    out = tmp_path / "run"
    interrupt_at(monkeypatch, 3)
    with pytest.raises(KeyboardInterrupt):
        run(load_config(TINY), out)
    assert (out / "played" / "episode_0003.json").exists()  # before the fix: KeyError: 3
    _, constants = audit_run(out, AuditOptions(particles=2, minmax_iters=5, lsigma_points=50))
    assert constants["episodes"] == 2
    assert plot_all(out)
    monkeypatch.undo()
    assert run(load_config(TINY), out)["complete"]  # and it still finishes


# -- sweeps know what finished means ------------------------------------------------------


def write_sweep(tmp_path, base, **extra):
    lines = [f'base = "{base}"', f'out = "{tmp_path / "out"}"', 'algorithms = ["rhc_ucrl"]']
    lines += [f"{k} = {v}" for k, v in {"seeds": "[0]", **extra}.items()]
    path = tmp_path / "sweep.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_stale_cell_is_rerun_or_refused_and_foreign_cells_are_not_plotted(tmp_path, capsys):
    from gp_rhc.plotting import plot_all
    from gp_rhc.sweep import cell_state, load_sweep, run_sweep

    base = tmp_path / "run.toml"
    base.write_text(TINY.read_text().replace("episodes = 3", "episodes = 2"))
    path = write_sweep(tmp_path, base, audit="{particles = 2, minmax_iters = 5}")
    (cell,) = run_sweep(path)
    assert cell_state(cell) == "finished"
    base.write_text(base.read_text().replace("b = 2.0", "b = 1.5"))  # the base changed
    (cell,), _ = load_sweep(path)
    assert cell_state(cell) == "stale"
    with pytest.raises(IntegrityError, match="1 cell"):
        run_sweep(path, keep_stale=True)
    assert "stale: " in capsys.readouterr().out
    run_sweep(path)
    assert cell_state(cell) == "finished"
    assert json.loads(Path(cell.out, "config.json").read_text())["b"] == 1.5
    # a folder of an earlier sweep's grid, left in out/, stays out of this sweep's figures
    shutil.copytree(cell.out, tmp_path / "out" / "rkhs_rhc_ucrl_lam5_s9")
    cfg = json.loads((tmp_path / "out" / "rkhs_rhc_ucrl_lam5_s9" / "config.json").read_text())
    cfg["label"] = "left over"
    (tmp_path / "out" / "rkhs_rhc_ucrl_lam5_s9" / "config.json").write_text(json.dumps(cfg))
    plot_all(tmp_path / "out", tmp_path / "fig", folders=[cell.out])
    assert "left over" not in (tmp_path / "fig" / "curves.csv").read_text()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ({"seeds": "[]"}, r"`seeds` must be a non-empty list of integers"),
        ({"seeds": '"10"'}, r"`seeds` must be a non-empty list of integers, got '10'"),
        ({"seeds": "[0, 0]"}, r"`seeds` repeats a value"),
        ({"lams": "[1.0, nan]"}, r"config key `lam` must be a finite number"),
        ({"workers": "0"}, r"`workers` must be an integer >= 1"),
    ],
)
def test_sweep_lists_are_validated(tmp_path, extra, message):
    from gp_rhc.sweep import load_sweep

    with pytest.raises(ValueError, match=message):
        load_sweep(write_sweep(tmp_path, TINY, **extra))


def test_a_dead_parent_stops_its_workers(tmp_path):
    script = textwrap.dedent(
        f"""
        import multiprocessing as mp, os, time
        from gp_rhc.sweep import _worker_init

        def work(path):
            open(path, "w").write(str(os.getpid()))
            time.sleep(60)

        if __name__ == "__main__":
            pool = mp.get_context("spawn").Pool(1, _worker_init, (os.getpid(),))
            pool.apply_async(work, ({str(tmp_path / "pid")!r},))
            while not os.path.exists({str(tmp_path / "pid")!r}):
                time.sleep(0.05)
            os._exit(0)  # the parent dies without closing its pool
        """
    )
    (tmp_path / "parent.py").write_text(script)
    subprocess.run([sys.executable, str(tmp_path / "parent.py")], check=True, timeout=60)
    pid = int((tmp_path / "pid").read_text())
    deadline = time.time() + 5
    while time.time() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.05)
    os.kill(pid, 9)
    pytest.fail("the worker outlived its parent by more than 5 s")


# -- paths on the command line ----------------------------------------------------------


def test_command_line_path_errors_are_one_line(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    (tmp_path / "latin1.toml").write_bytes('label = "caf\xe9"\n'.encode("latin-1"))
    (tmp_path / "folder.toml").mkdir()
    cases = [
        (["run", str(TINY), "--out", str(tmp_path / "file")], "is a file; choose another --out"),
        (["run", str(TINY), "--out", str(tmp_path / "file" / "x")], "cannot write the results"),
        (["run", str(tmp_path / "latin1.toml")], "latin1.toml is not UTF-8 text"),
        (["run", str(tmp_path / "folder.toml")], "folder.toml is not a file"),
        (["run", "--resume", str(tmp_path / "nothing")], "is not a results folder"),
    ]
    for argv, message in cases:
        code = main(argv) if argv[1] != "--resume" else None
        if code is None:
            with pytest.raises(SystemExit, match=message):
                main(argv)
            continue
        err = capsys.readouterr().err
        assert code == 2 and message in err and "Traceback" not in err, (argv, err)
        assert len(err.strip().splitlines()) == 1


# -- the Gymnasium adapter ----------------------------------------------------------------


def test_gym_adapter_refuses_batched_actions_and_steps_past_the_horizon():
    import numpy as np

    from gp_rhc.envs.gym_adapter import make_env

    env = make_env("rkhs", horizon=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"`agent_action` must have shape \(1,\).*a batch"):
        env.step((np.zeros((1, 1)), np.zeros(1)))
    for _ in range(2):
        obs, *_, truncated, _ = env.step((np.zeros(1), np.zeros(1)))
        assert env.observation_space.contains(obs)
    assert truncated
    with pytest.raises(RuntimeError, match="call reset"):
        env.step((np.zeros(1), np.zeros(1)))
    env.reset(seed=1)
    env.step((np.zeros(1), np.zeros(1)))


def test_torch_records_carry_the_config_hash(done):
    from gp_rhc.integrity import config_hash

    h = config_hash(load_config(TINY).to_dict())
    for name in ("checkpoint.pt", "oracle.pt"):
        assert torch.load(done / name, weights_only=False)["config_hash"] == h
    assert json.loads((done / "played" / "episode_0002.json").read_text())["config_hash"] == h
    assert json.loads((done / "summary.json").read_text())["config_hash"] == h


def test_folder_lock_is_exclusive_within_a_process(tmp_path):
    with FolderLock(tmp_path), pytest.raises(IntegrityError, match="in use by pid"):
        FolderLock(tmp_path).acquire()
    with FolderLock(tmp_path):
        pass


# -- every algorithm through every command ------------------------------------------------


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_every_algorithm_runs_audits_and_plots(tmp_path, algorithm, capsys):
    cfg = tmp_path / "run.toml"
    text = TINY.read_text().replace("episodes = 3", "episodes = 2")
    cfg.write_text(text.replace('algorithm = "rhc_ucrl"', f'algorithm = "{algorithm}"'))
    out = tmp_path / "run"
    assert main(["run", str(cfg), "--out", str(out)]) == 0
    assert main(["audit", str(out), "--particles", "2"]) == 0
    printed = capsys.readouterr().out
    if algorithm == "greedy":  # beta = 0: no confidence set, every lemma "unknown"
        assert "| calibration | 0 | 0 | 0 | 0 | unknown |" in printed
    assert main(["plot", str(out)]) == 0
    figures = {p.stem for p in (out / "figures").glob("*.png")}
    assert {"curves", "paper_style", "audit"} <= figures
    bounds = (out / "figures" / "bounds.csv").read_text()
    assert ("log10_bound_R_T" in bounds) == (algorithm != "greedy")  # not defined at beta = 0


# -- tasks registered from outside the package ----------------------------------------


DRIFT = (Path(__file__).resolve().parents[1] / "examples" / "drift_task.py").read_text()


@pytest.mark.parametrize("how", ["entry_point", "env_var"])
def test_a_task_registered_outside_the_package_works_in_every_command(tmp_path, how):
    """A task in a module of its own, registered by an installed entry point (a
    dist-info folder on the path, as pip writes it) or by GP_RHC_PLUGINS, runs through
    `run`, `--resume`, `sweep` (fresh worker processes), `audit` and `plot`."""
    plugins = tmp_path / "site"
    plugins.mkdir()
    (plugins / "drift_plugin.py").write_text(DRIFT)  # the extending page's example
    env = {**os.environ, "PYTHONPATH": str(plugins)}
    if how == "entry_point":
        info = plugins / "drift_plugin-0.1.dist-info"
        info.mkdir()
        (info / "METADATA").write_text("Metadata-Version: 2.1\nName: drift-plugin\nVersion: 0.1\n")
        (info / "entry_points.txt").write_text("[gp_rhc.tasks]\ndrift = drift_plugin:Drift\n")
    else:
        env["GP_RHC_PLUGINS"] = "drift_plugin"
    cfg = tmp_path / "drift.toml"
    text = TINY.read_text().replace('task = "rkhs"', 'task = "drift"')
    cfg.write_text(text.replace("horizon = 5\n", "horizon = 4\nb = 2.0\n"))
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        f'base = "{cfg}"\nout = "{tmp_path / "out"}"\nseeds = [0, 1]\nalgorithms = ["rhc_ucrl"]\n'
        "workers = 2\naudit = {particles = 2, minmax_iters = 5, lsigma_points = 50}\n"
    )
    cli = [sys.executable, "-m", "gp_rhc.cli"]
    commands = [
        ["run", str(cfg), "--out", str(tmp_path / "one")],
        ["run", "--resume", str(tmp_path / "one")],
        ["audit", str(tmp_path / "one"), "--particles", "2"],
        ["plot", str(tmp_path / "one")],
    ]
    if how == "entry_point":  # worker processes load plugins the same way
        commands.append(["sweep", str(sweep)])
    for argv in commands:
        done = subprocess.run([*cli, *argv], env=env, capture_output=True, text=True)
        assert done.returncode == 0, (argv, done.stderr[-2000:])
    if how == "entry_point":
        assert len(list((tmp_path / "out").glob("drift_rhc_ucrl_*/summary.json"))) == 2
    no_plugin = {k: v for k, v in env.items() if k not in ("PYTHONPATH", "GP_RHC_PLUGINS")}
    done = subprocess.run([*cli, "run", str(cfg)], env=no_plugin, capture_output=True, text=True)
    assert done.returncode == 2 and "unknown task 'drift'" in done.stderr
