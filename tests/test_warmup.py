"""The warm-up: data D_0 of uniformly random play before episode 1 (theory/README.md
choice 54), and config fields added without changing earlier runs' identity."""

import csv

import pytest
import torch

from gp_rhc.algorithms import make_algorithm
from gp_rhc.audit import AuditOptions, audit_run
from gp_rhc.config import load_config
from gp_rhc.envs import make
from gp_rhc.integrity import IntegrityError, config_hash
from gp_rhc.plotting import load_runs, plot_paper_style
from gp_rhc.records import read_records, read_warmup, warmup_path
from gp_rhc.runner import run
from gp_rhc.seeding import INIT_STREAM, WARMUP_STREAM, generator

from .test_runner import TINY, rows, summarize_module

# config_hash(load_config(TINY).to_dict()) as gp-rhc computed it before the
# warmup_episodes field existed (commit fe9aa73): folders written then keep their identity
TINY_HASH_BEFORE_WARMUP = "74309a22f97324c8755beefb15308f07ea8975e722add0c75e424b94e3500333"


def ks_uniform(x: torch.Tensor, low: float, high: float) -> float:
    """Kolmogorov-Smirnov distance of the sample x [n] to the uniform law on [low, high]."""
    u = ((x - low) / (high - low)).sort().values
    n = u.numel()
    above = torch.arange(1, n + 1, dtype=u.dtype) / n - u
    below = u - torch.arange(n, dtype=u.dtype) / n
    return float(torch.maximum(above, below).max())


def test_random_rollout_draws_both_players_uniformly_whatever_the_state():
    task = make("pendulum", horizon=20, s0=[0.0, 0.0])  # one fixed start for all episodes
    traj = task.random_rollout(100, torch.Generator().manual_seed(0))
    for x, low, high in (
        (traj.actions, task.action_low, task.action_high),
        (traj.adversary_actions, task.adversary_low, task.adversary_high),
    ):
        for j in range(x.shape[-1]):
            # n = 2,000 draws: the 1% critical value of the KS distance is 1.63 / sqrt(n)
            assert ks_uniform(x[..., j].reshape(-1), float(low[j]), float(high[j])) < 0.036
        # from the same start, the first actions differ across episodes (no state feedback)
        assert x[:, 0].std(0).min() > 0.2 * float((high - low).min())
    assert torch.equal(traj.states[:, 0], torch.zeros(100, 2, dtype=torch.float64))


def test_a_warmup_is_the_data_of_pi_1_and_of_the_audit(tmp_path):
    cfg = load_config(TINY, warmup_episodes=2)
    task = make(cfg.task, **cfg.task_options)
    H = task.horizon
    summary = run(cfg, tmp_path)
    assert summary["warmup_transitions"] == 2 * H
    assert len(rows(tmp_path)) == cfg.episodes  # no ledger row for the warm-up
    run_hash = config_hash(cfg.to_dict())
    records = read_records(tmp_path, cfg.episodes, run_hash)
    assert [r.n_data for r in records] == [2 * H, 3 * H, 4 * H]
    # the reference: the warm-up stream's random play and line 9 on it, by hand
    gen = generator(cfg.seed, WARMUP_STREAM)
    ref = task.random_rollout(2, gen)
    Z, Y = read_warmup(tmp_path, 2 * H, run_hash)
    torch.testing.assert_close(Z, ref.inputs.reshape(-1, task.input_dim))
    torch.testing.assert_close(Y, ref.targets.reshape(-1, task.state_dim))
    algo = make_algorithm(task, cfg, cfg.b, generator(cfg.seed, INIT_STREAM))
    algo.model.add_data(Z, Y)
    algo.plan(gen)
    torch.testing.assert_close(records[0].policy.vector(), algo.policy.vector())
    torch.testing.assert_close(records[0].adversary.vector(), algo.adversary.vector())
    # the paper-style figure draws episode t at the transitions spent by its end
    plot_paper_style(load_runs(tmp_path), tmp_path / "figures")
    with open(tmp_path / "figures" / "paper_style.csv") as fh:
        x = sorted({float(r["x"]) for r in csv.DictReader(fh)})
    assert x == [3.0 * H, 4.0 * H, 5.0 * H]
    table = summarize_module().summarize(tmp_path)
    assert "(1 runs of 3 episodes after 10 warm-up transitions;" in table
    # the audit rebuilds each episode's model on D_0 and the played data
    opts = AuditOptions(particles=4, minmax_iters=5, minmax_restarts=1, lsigma_points=50)
    audit_rows, _ = audit_run(tmp_path, opts)
    assert {r["episode"] for r in audit_rows} == {1, 2, 3}
    warmup_path(tmp_path).unlink()
    with pytest.raises(FileNotFoundError, match="warmup.json"):
        audit_run(tmp_path, opts)


def test_a_field_at_its_default_keeps_an_earlier_runs_identity():
    cfg = load_config(TINY)
    assert "warmup_episodes" not in cfg.to_dict()
    assert config_hash(cfg.to_dict()) == TINY_HASH_BEFORE_WARMUP
    assert config_hash(load_config(TINY, warmup_episodes=1).to_dict()) != TINY_HASH_BEFORE_WARMUP


def test_the_warmup_of_another_run_is_refused(tmp_path):
    cfg = load_config(TINY, warmup_episodes=1, episodes=1)
    run(cfg, tmp_path)
    with pytest.raises(IntegrityError, match="another config"):
        read_warmup(tmp_path, 5, "0" * 64)
    with pytest.raises(IntegrityError, match="holds 5 transitions"):
        read_warmup(tmp_path, 10, config_hash(cfg.to_dict()))


def test_warmup_episodes_is_range_checked_on_load():
    with pytest.raises(ValueError, match="config key `warmup_episodes`"):
        load_config(TINY, warmup_episodes=-1)
