"""Lemma audits: a clean RKHS-world run passes every lemma; an understated beta is caught."""

import math
from pathlib import Path

import pytest
import torch

from gp_rhc.audit import (
    AuditOptions,
    _pairwise_ratio,
    _state_bind_ratio,
    audit_run,
    format_table,
    summarize,
)
from gp_rhc.config import load_config
from gp_rhc.envs import make
from gp_rhc.policies import adversary_policy, agent_policy
from gp_rhc.runner import run

THEORY = Path(__file__).parent / "fixtures" / "rkhs_theory.toml"
OPTS = AuditOptions(particles=8, minmax_iters=30, minmax_restarts=2, lsigma_points=500)


def audited(folder, **overrides):
    run(load_config(THEORY, **overrides), folder)
    rows, constants = audit_run(folder, OPTS)
    return {r["lemma"]: r for r in summarize(rows)}, rows, constants


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    return audited(tmp_path_factory.mktemp("clean"))


def test_clean_rkhs_run_passes_every_lemma(clean):
    table, rows, constants = clean
    for lemma, r in table.items():
        assert r["holds"] == "yes", (lemma, r)
        assert r["episodes"] >= 3  # episode 1 is not counted for the algorithm's lemmas
    # the algorithm's lemmas skip episode 1 (its policy is the random initial one)
    first = [r for r in rows if r["episode"] == 1 and r["lemma"] == "opt_viol_bound"]
    assert first and not first[0]["counted"]
    assert constants["C"] == pytest.approx(
        (1 + constants["L_f"] + 2 * constants["L_sigma_max"])
        * math.sqrt(1 + constants["L_pi"] ** 2 + constants["L_pibar"] ** 2)
    )
    assert "| calibration |" in format_table(list(table.values()))


def test_understated_beta_is_flagged(tmp_path):
    """A planted violation: beta = 0.02 (the RKHS bound is ~0.9 here) breaks the
    calibration event, and with it lem:state_bind, whose proof needs f in M_t."""
    config = THEORY.read_text().replace('schedule = "rkhs"', 'schedule = "constant"\nvalue = 0.02')
    path = tmp_path / "planted.toml"
    path.write_text(config)
    run(load_config(path), tmp_path / "run")
    table = {r["lemma"]: r for r in summarize(audit_run(tmp_path / "run", OPTS)[0])}
    assert table["calibration"]["holds"].startswith("NO")
    assert table["calibration"]["worst_ratio"] > 1.5
    assert table["state_bind"]["holds"].startswith("NO")
    # the Lipschitz lemmas do not need calibration: they still hold
    for lemma in ("transition_bind", "reward_bind", "utility_bind"):
        assert table[lemma]["holds"] == "yes"


def test_state_bind_ratio_by_hand():
    # one particle, H = 2: D = [0, 0.1, 0.4], ||sigma|| = [0.5, 0.25], beta = 1, C_t = 2
    D = torch.tensor([[0.0, 0.1, 0.4]])
    sig = torch.tensor([[0.5, 0.25]])
    # h = 1: 0.1 / (2 * 0.5) = 0.1;  h = 2: 0.4 / (2 * 2 * 0.75) = 0.1333
    assert 10 ** _state_bind_ratio(D, sig, 1.0, 2.0) == pytest.approx(0.4 / 3.0)


def test_transition_ratio_by_hand():
    """On the linear task f is affine, so the ratio is ||A_cl (s - s')|| / (L ||s - s'||)."""
    task = make("linear", noise_std=0.0)
    pi, pibar = agent_policy(task), adversary_policy(task)  # constant (zero-parameter) policies
    s, s2 = torch.tensor([[0.3, -0.2]]), torch.tensor([[0.1, 0.4]])
    with torch.no_grad():
        diff = task._f(s, pi(s), pibar(s)) - task._f(s2, pi(s2), pibar(s2))
    expected = float(diff.norm() / (2.0 * (s - s2).norm()))
    assert 10 ** _pairwise_ratio(task, pi, pibar, s, s2, 2.0) == pytest.approx(expected)


def test_audit_needs_a_run_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="config.json is missing"):
        audit_run(tmp_path)
