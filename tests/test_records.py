"""Episode records: exact round trips, the model of any episode rebuilt from them, audits
and figures that need no pickled object, and a ledger that takes new diagnostics."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from gp_rhc.config import load_config
from gp_rhc.integrity import IntegrityError
from gp_rhc.records import EpisodeRecord, model_data, read_records
from gp_rhc.runner import run

TINY = Path(__file__).parent / "fixtures" / "tiny.toml"
FIXTURE = Path(__file__).parent / "fixtures" / "episode_record_v1.json"
FITTED = {"model": {"hyper": "fitted"}}  # hyperparameters that change: the records keep them


def cfg():
    return load_config(TINY, **FITTED)


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    out = tmp_path_factory.mktemp("records") / "run"
    run(cfg(), out)
    return out


def test_records_round_trip_to_the_same_bits(done):
    from gp_rhc.integrity import config_hash

    h = config_hash(cfg().to_dict())
    recs = read_records(done, 3, h)
    for rec in recs:
        again = EpisodeRecord.from_json(json.loads(json.dumps(rec.to_json())))
        for a, b in ((rec.policy, again.policy), (rec.adversary, again.adversary)):
            assert torch.equal(a.vector(), b.vector())
        assert torch.equal(rec.inputs, again.inputs) and rec.beta == again.beta
    # the last checkpoint's model holds exactly the records' data, in order
    algo = torch.load(done / "checkpoint.pt", weights_only=False)["algorithm"]
    Z, Y = model_data(recs)
    assert torch.equal(Z, algo.model.Z) and torch.equal(Y, algo.model.Y)
    assert recs[2].L_pi == recs[2].policy.lipschitz()
    # fitted hyperparameters: each record holds the ones before its episode's data
    assert not torch.equal(
        recs[0].hyperparameters["noise"], algo.model.hyperparameters()["noise"]
    ) or not all(
        torch.equal(v, algo.model.hyperparameters()[k]) for k, v in recs[0].hyperparameters.items()
    )
    assert set(recs[0].hallucination) == set(recs[1].hallucination) == {"line9", "line10"}


def test_a_rebuilt_model_predicts_as_the_live_one(done):
    from gp_rhc.audit import rebuild_model
    from gp_rhc.envs import make
    from gp_rhc.integrity import config_hash

    config = cfg()
    recs = read_records(done, 3, config_hash(config.to_dict()))
    algo = torch.load(done / "checkpoint.pt", weights_only=False)["algorithm"]
    task = make(config.task, **config.task_options)
    z = task.sample_box(50, torch.Generator().manual_seed(0))
    # the final model: all 15 transitions, with the final hyperparameters (a record of
    # "episode 4" would hold both); the live model is the checkpoint's
    final = {**recs[-1].__dict__, "n_data": 15, "hyperparameters": algo.model.hyperparameters()}
    model = rebuild_model(task, config, model_data(recs), EpisodeRecord(**final))
    wrong = rebuild_model(
        task,
        config,
        model_data(recs),
        EpisodeRecord(**{**final, "hyperparameters": recs[0].hyperparameters}),
    )
    assert not torch.allclose(wrong.predict(z)[1], algo.model.predict(z)[1], atol=1e-12)
    mu, sigma = model.predict(z)
    mu0, sigma0 = algo.model.predict(z)
    assert torch.allclose(mu, mu0, atol=1e-12) and torch.allclose(sigma, sigma0, atol=1e-12)


def test_audit_and_figures_need_no_pickle(done, tmp_path):
    import shutil

    from gp_rhc.audit import AuditOptions, audit_run
    from gp_rhc.plotting import plot_all

    copy = tmp_path / "run"
    shutil.copytree(done, copy)
    (copy / "checkpoint.pt").unlink()
    (copy / "oracle.pt").unlink()
    rows, constants = audit_run(copy, AuditOptions(particles=2, minmax_iters=3))
    assert constants["episodes"] == 3 and len({r["episode"] for r in rows}) == 3
    names = {p.stem for p in plot_all(copy)}
    assert {"bounds", "audit", "curves"} <= names


def test_plot_is_read_only(done, tmp_path):
    import shutil

    from gp_rhc.plotting import plot_all

    copy = tmp_path / "run"
    shutil.copytree(done, copy, ignore=shutil.ignore_patterns("audit"))
    names = {p.stem for p in plot_all(copy)}
    assert not (copy / "audit").exists()  # before: plotting audited the run first
    assert "bounds" not in names and "curves" in names


def test_a_record_of_another_run_or_a_newer_version_is_refused(done, tmp_path):
    with pytest.raises(IntegrityError, match="another config"):
        read_records(done, 1, "0" * 64)
    data = json.loads((done / "played" / "episode_0001.json").read_text())
    with pytest.raises(IntegrityError, match="newer than"):
        EpisodeRecord.from_json({**data, "version": 99})
    with pytest.raises(IntegrityError, match="not a gp-rhc episode record"):
        EpisodeRecord.from_json({"version": 1})
    with pytest.raises(FileNotFoundError, match="episode_0004.json is missing"):
        read_records(done, 4, data["config_hash"])


def test_the_committed_version_1_record_still_reads():
    """A record written by version 1 of the format (committed): the reader of today must
    read it to the same policy, whatever the classes became."""
    rec = EpisodeRecord.from_json(json.loads(FIXTURE.read_text()))
    s = torch.tensor([[0.3]], dtype=torch.float64)
    expected = json.loads(FIXTURE.with_suffix(".expected.json").read_text())
    assert rec.policy(s).item() == expected["policy_at_0.3"]
    assert rec.eta("line9", "u")(
        torch.tensor([[0.3, 0.1, -0.2]], dtype=torch.float64)
    ).item() == pytest.approx(expected["line9_eta_u_at"], abs=0)


def test_an_undeclared_diagnostic_becomes_a_column(tmp_path):
    from gp_rhc.metrics import COLUMNS, Ledger

    ledger = Ledger(tmp_path / "episodes.csv", columns=[*COLUMNS, "a"])
    row = {c: 0.0 for c in COLUMNS if c not in ("R_T", "V_T", "Gamma", "regret_negative")}
    ledger.append({**row, "Gamma_increment": 0.0, "regret": 1.0, "violation": 0.0, "a": 1})
    ledger.append({**row, "Gamma_increment": 0.0, "regret": 2.0, "violation": 0.0, "b": 7})
    rows = Ledger.read(tmp_path / "episodes.csv")
    assert [r["b"] for r in rows] == ["", "7"] and rows[1]["R_T"] == "3.0"
    assert ledger.columns[-2:] == ["a", "b"]
