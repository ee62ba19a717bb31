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
    # lam = 50: c R_max / lam = 2 * 5 / 50 = 0.2 < b = 2, so lem:opt_viol_bound can fail
    return audited(tmp_path_factory.mktemp("clean"), lam=50.0)


def test_clean_rkhs_run_passes_every_lemma_that_can_fail(clean):
    table, rows, constants = clean
    # the two lemmas with beta_T^H C^H on their right side cannot fail in this world: by
    # hand, C >= 1 + L_f = 2.6 and H = 5 make C^H > 100 > H and > b, so they are vacuous
    assert constants["C"] ** constants["H"] > max(constants["H"], constants["b"])
    vacuous = {"robust_viol_bound", "opt_pes_rew_util"}
    for lemma, r in table.items():
        assert r["holds"] == ("vacuous" if lemma in vacuous else "yes"), (lemma, r)
        assert r["episodes"] >= 3  # episode 1 is not counted for the algorithm's lemmas
        assert (r["vacuous"] == r["episodes"]) == (lemma in vacuous)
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


EXACT = {"kind": "exact", "options": {"points": 5, "state_points": 31, "action_points": 11}}


@pytest.mark.parametrize("beta", [None, 0.02])
def test_exact_planner_runs_are_audited_with_fixed_etas(tmp_path, beta):
    """The exact planner records no eta (its eta is a DP table): the binding lemmas are
    checked with eta = 0 and the corner etas instead of being left unknown. They hold on
    the calibrated run, and lem:state_bind fails with an understated beta (0.02)."""
    over = {} if beta is None else {"beta": {"schedule": "constant", "value": beta}}
    table, rows, _ = audited(tmp_path / "run", planner=EXACT, episodes=3, **over)
    binding = ("transition_bind", "reward_bind", "utility_bind", "state_bind")
    for lemma in (*binding, "opt_viol_bound"):
        assert table[lemma]["holds"] != "unknown", (lemma, table[lemma])
    notes = {r["note"] for r in rows if r["lemma"] == "state_bind"}
    assert all("eta = " in n for n in notes), notes
    if beta is None:
        assert all(table[lemma]["holds"] == "yes" for lemma in binding)
    else:
        assert table["state_bind"]["holds"].startswith("NO")


def test_a_right_side_above_the_largest_left_side_is_vacuous(tmp_path):
    """lem:opt_viol_bound's right side is c R_max / lam = 2 H / lam; its left side
    [b - J]_+ is at most b. With H = 5, lam = 5 and b = 2 the right side is 2 >= b: the
    row cannot fail and must not be reported as holding."""
    table, rows, _ = audited(tmp_path / "run", lam=5.0)
    assert table["opt_viol_bound"]["holds"] == "vacuous"
    assert table["opt_viol_bound"]["held"] == 0 and table["opt_viol_bound"]["vacuous"] == 3
    assert "| opt_viol_bound | 3 | 0 | 0 | 3 |" in format_table(list(table.values()))


def test_min_optimistic_utility_matches_an_exact_adversary_grid():
    """With beta ~ 0 the hallucinated J_u is the mean model's, whatever eta does, so
    min_pibar J_u^(o) is a minimum over the affine adversary's two parameters: compare the
    audit's gradient search with an exhaustive 33 x 33 grid on [-4, 4]."""
    import itertools

    from gp_rhc.audit import min_optimistic_utility
    from gp_rhc.hallucination import CommonNoise, HallucinatedModel
    from gp_rhc.policies import eta_policy

    from .planning_helpers import trained_model

    task = make("rkhs", horizon=5)
    model = trained_model(task, 60, lengthscale=0.5, outputscale=1.0)
    noise = CommonNoise.draw(task, 4, torch.Generator().manual_seed(0))
    hm = HallucinatedModel(task, model, 1e-9, noise)
    pi, eta = agent_policy(task), eta_policy(task)
    pi.set_vector(torch.tensor([-1.0, 0.5]))
    adv = adversary_policy(task)
    grid = []
    with torch.no_grad():
        for theta in itertools.product(torch.linspace(-4, 4, 33).tolist(), repeat=2):
            adv.set_vector(torch.tensor(theta))
            grid.append(float(hm.J(pi, adv, eta)[1].value))
    opts = AuditOptions(minmax_iters=60, minmax_restarts=4)
    found = min_optimistic_utility(
        hm, pi, adversary_policy(task), eta, opts, torch.Generator().manual_seed(1)
    )
    assert found <= min(grid) + 1e-3  # the search finds the grid's minimum
    assert found >= min(grid) - 0.05 * abs(min(grid))  # and nothing far below it


def test_state_bind_ratio_by_hand():
    # one particle, H = 2: D = [0, 0.1, 0.4], ||sigma|| = [0.5, 0.25], beta = 1, C_t = 2
    D = torch.tensor([[0.0, 0.1, 0.4]])
    sig = torch.tensor([[0.5, 0.25]])
    # h = 1: 0.1 / (2 * 0.5) = 0.1;  h = 2: 0.4 / (2 * 2 * 0.75) = 0.1333
    assert 10 ** _state_bind_ratio(D, sig, 1.0, 2.0) == pytest.approx(0.4 / 3.0)


def test_transition_ratio_by_hand():
    """The double integrator with constant policies: f(s) - f(s') = A (s - s') with
    A = [[1, 0.1], [0, 1]] (dt = 0.1), so for s - s' = (0.2, -0.6) the difference is
    (0.14, -0.6) and the ratio at L = 2 is |(0.14, -0.6)| / (2 |(0.2, -0.6)|), by hand."""
    task = make("linear", noise_std=0.0)
    assert torch.allclose(task.A, torch.tensor([[1.0, 0.1], [0.0, 1.0]], dtype=torch.float64))
    pi, pibar = agent_policy(task), adversary_policy(task)  # constant (zero-parameter) policies
    s, s2 = torch.tensor([[0.3, -0.2]]), torch.tensor([[0.1, 0.4]])
    expected = math.hypot(0.14, 0.6) / (2.0 * math.hypot(0.2, 0.6))
    assert 10 ** _pairwise_ratio(task, pi, pibar, s, s2, 2.0) == pytest.approx(expected)


def test_audit_needs_a_run_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="config.json is missing"):
        audit_run(tmp_path)


def test_audit_every_kth_episode_keeps_the_first_and_the_last():
    from gp_rhc.audit import AuditOptions

    opts = AuditOptions(every=50)
    assert [t for t in range(1, 131) if opts.audited(t, 130)] == [1, 50, 100, 130]
    assert all(AuditOptions().audited(t, 7) for t in range(1, 8))
    with pytest.raises(ValueError, match="every"):
        AuditOptions(every=0)
