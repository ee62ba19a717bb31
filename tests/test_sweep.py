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


def test_grid_has_every_combination_and_names_the_lam_used(tmp_path):
    cells, _ = load_sweep(sweep_file(tmp_path, lams="[1.0, 5.0]"))
    # rhc_ucrl under each lam; rh_ucrl runs with lam = 0 whatever the grid says: once
    assert len(cells) == 2 * (2 + 1) and len({c.out for c in cells}) == 6
    rh = [c for c in cells if c.overrides["algorithm"] == "rh_ucrl"]
    assert {c.overrides["lam"] for c in rh} == {0.0} and all("_lam0_" in c.name for c in rh)
    labels = {c.overrides["label"] for c in cells}  # one curve per lam in the figures
    assert labels == {"rhc_ucrl, lam=1", "rhc_ucrl, lam=5", "rh_ucrl, lam=0"}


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


def test_submitit_local_executor_runs_the_same_cells(tmp_path, monkeypatch):
    """The jobs get the sweep's time limit (24 hours by default), not submitit's own 2
    minutes locally or 5 on Slurm, which killed these cells on a loaded machine."""
    submitit = pytest.importorskip("submitit")
    limits = []

    class Spy(submitit.AutoExecutor):
        def update_parameters(self, **kwargs):
            limits.append(kwargs.get("timeout_min"))
            super().update_parameters(**kwargs)

    monkeypatch.setattr(submitit, "AutoExecutor", Spy)
    path = sweep_file(tmp_path)
    cells = run_sweep(path, backend="submitit", cluster="local")
    assert all(finished(c) for c in cells)
    assert limits == [24 * 60]
    (tmp_path / "bad").mkdir()
    with pytest.raises(ValueError, match="`timeout_min` must be an integer >= 1, got 0"):
        run_sweep(sweep_file(tmp_path / "bad"), backend="submitit", timeout_min=0)
    assert not (tmp_path / "bad" / "out").exists()  # refused before any folder is written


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


def test_variants_merge_into_the_base_and_label_their_runs(tmp_path):
    path = sweep_file(tmp_path)
    path.write_text(
        path.read_text()
        + '[variants.theory]\nbeta = {schedule = "rkhs", B = 0.3}\n'
        + "[variants.kappa]\nlam_kappa = 0.25\n"
    )
    cells, _ = load_sweep(path)
    assert len(cells) == 2 * 2 * 2
    theory = [c for c in cells if c.name.endswith("theory_s0")]
    assert theory and all(c.overrides["label"].endswith(", theory") for c in theory)
    from gp_rhc.config import load_config

    cfg = load_config(theory[0].base, **theory[0].overrides)
    assert (cfg.beta.schedule, cfg.beta.B, cfg.beta.value) == ("rkhs", 0.3, 1.0)  # merged
    kappa = next(c for c in cells if c.name.endswith("kappa_s1"))
    from gp_rhc.algorithms import make_algorithm
    from gp_rhc.envs import make

    cfg = load_config(kappa.base, **kappa.overrides)
    algo = make_algorithm(make(cfg.task, **cfg.task_options), cfg, 2.0)
    expected = 0.0 if cfg.algorithm == "rh_ucrl" else cfg.episodes**0.25
    assert algo.lam == pytest.approx(expected)
    path.write_text(path.read_text() + "[variants.bad]\nlam_kappa = 0.7\n")
    with pytest.raises(ValueError, match=r"`lam_kappa` must be a finite number in \(0, 0.5\)"):
        load_sweep(path)


def test_anchors_are_read_with_their_transitions(tmp_path):
    from gp_rhc.sweep import anchors_of

    (tmp_path / "a.csv").write_text("episode,Reward,Cost\n0,10,1\n1,30,2\n")
    path = sweep_file(tmp_path)
    path.write_text(
        path.read_text()
        + '[[anchors]]\nfile = "a.csv"\nlabel = "steps"\nsteps = 200\n'
        + '[[anchors]]\nfile = "a.csv"\nlabel = "by reward"\nsteps = "reward"\n'
    )
    anchors = anchors_of(path)
    assert list(anchors["steps"][0]) == [200, 400]
    assert list(anchors["by reward"][0]) == [10, 40]
    assert list(anchors["steps"][1]) == [10 / 200, 30 / 200]  # per step
    assert list(anchors["by reward"][2]) == [1 / 10, 2 / 30]
    path.write_text(
        path.read_text() + '[[anchors]]\nfile = "a.csv"\nlabel = "s"\nsteps = 100\nsmooth = 2\n'
    )
    x, reward, cost = anchors_of(path)["s"]
    assert list(x) == [200] and list(reward) == [0.2] and list(cost) == [0.015]


def test_audit_options_of_a_sweep_are_checked(tmp_path):
    path = sweep_file(tmp_path, audit="{particles = 4}")
    assert load_sweep(path)[1]["audit"] == {"particles": 4}
    path = sweep_file(tmp_path, audit="{bogus = 4}")
    with pytest.raises(ValueError, match="sweep key `audit`"):
        load_sweep(path)


def test_a_variant_can_start_from_its_own_base_with_its_own_seeds_and_label(tmp_path):
    other = tmp_path / "other.toml"
    other.write_text(
        TINY.read_text()
        .replace('task = "rkhs"', 'task = "misaligned"')
        .replace("lam = 5.0", "lam = 3.0")
        .replace("[task_options]\nhorizon = 5\n", "[task_options]\n")
    )
    path = sweep_file(tmp_path)
    path.write_text(
        path.read_text()
        + f'[variants.elsewhere]\nbase = "{other.name}"\nseeds = [7]\nlabel = "mine"\n'
        + "[variants.here]\n"
    )
    cells, _ = load_sweep(path)
    mine = [c for c in cells if "elsewhere" in c.name]
    # its own base's task and lam, its own seeds; the sweep's other cells keep theirs
    assert {c.name for c in mine} == {
        "misaligned_rhc_ucrl_lam3_elsewhere_s7",
        "misaligned_rh_ucrl_lam0_elsewhere_s7",
    }
    assert all(c.base == str(other.resolve()) and c.overrides["label"] == "mine" for c in mine)
    here = [c for c in cells if "_here_s" in c.name]
    assert {c.overrides["seed"] for c in here} == {0, 1} and all(c.base == str(TINY) for c in here)
