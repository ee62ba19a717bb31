"""Line 9's ties broken by the mean model (``planner.options.tie_break``; theory/README.md
choice 61): the rule against planted scores, the candidate's independence of beta, and
the option's errors."""

from __future__ import annotations

import copy
import io
import math

import pytest
import torch

from gp_rhc.algorithms.variants import variant
from gp_rhc.hallucination import CommonNoise, HallucinatedModel
from gp_rhc.oracles import grid_candidates, mean_model_task, score_candidates
from gp_rhc.planners import PlanningProblem, make_planner
from gp_rhc.planners import gradient as gradient_module
from gp_rhc.policies import adversary_policy, agent_policy, eta_policy
from tests.test_exact_planner import world


def plan_once(planner, task, model, beta=1.5, name="rhc_ucrl"):
    """One plan from the agent (-1, -1) on a fixed generator: (result, agent)."""
    problem = PlanningProblem(
        task, model, beta, 5.0, 2.0, variant(name), torch.Generator().manual_seed(1)
    )
    agent, adversary = agent_policy(task), adversary_policy(task)
    agent.set_vector(torch.tensor([-1.0, -1.0], dtype=torch.float64))
    return planner.plan(problem, agent, adversary), agent


def planner_for(cfg, task, tie_break: float):
    options = {"tie_break": tie_break} if tie_break else {}
    config = cfg.planner.__class__(kind="gradient", particles=4, iters=30, options=options)
    return make_planner(task, config, torch.Generator().manual_seed(0))


@pytest.fixture
def planted(monkeypatch):
    """Replace the scoring with planted gaps; record the agents it was handed."""
    seen = {"gaps": []}

    def scores(hm, states, program, lr, fresh_iters):
        seen["line9"], seen["candidate"] = (s[0].vector().clone() for s in states)
        seen["states"] = states
        gap = seen["gaps"].pop(0)
        return [(10.0, states[0][1]), (10.0 - gap, copy.deepcopy(states[1][1]))]

    monkeypatch.setattr(gradient_module, "restart_scores", scores)
    return seen


def test_the_mean_model_agent_is_played_within_tie_break_h_over_sqrt_t(planted):
    """H = 3, tie_break = 0.1: plan t's tolerance is 0.3 / sqrt(t) (0.3, 0.212, 0.173,
    0.15). Gaps just inside it play the candidate, just outside keep line 9's agent;
    line 10 holds the agent, so the plan's agent is the one chosen."""
    task, cfg, model = world()
    planner = planner_for(cfg, task, 0.1)
    cases = [(0.29, True), (0.22, False), (0.17, True), (0.16, False)]
    planted["gaps"] = [gap for gap, _ in cases]
    for t, (gap, played) in enumerate(cases, start=1):
        result, agent = plan_once(planner, task, model)
        d = result.diagnostics
        assert d["line9_tie_tol"] == pytest.approx(0.3 / math.sqrt(t))
        assert d["line9_tie_gap"] == pytest.approx(gap)
        assert d["line9_tie_break"] == float(played)
        expected = planted["candidate"] if played else planted["line9"]
        assert torch.equal(agent.vector(), expected)
        assert not torch.equal(planted["candidate"], planted["line9"])  # the choice is seen


def test_the_candidate_solves_line_9_on_the_mean_model(planted):
    """The candidate does not depend on beta (the mean model has none), while line 9's
    agent does; and it starts from the warm start, not from line 9's solution."""
    task, cfg, model = world()
    planted["gaps"] = [0.0, 0.0]
    line9, candidate = [], []
    for beta in (1.5, 5.0):
        plan_once(planner_for(cfg, task, 0.1), task, model, beta)
        line9.append(planted["line9"])
        candidate.append(planted["candidate"])
    assert not torch.allclose(line9[0], line9[1], atol=1e-3)
    assert torch.equal(candidate[0], candidate[1])
    off, agent = plan_once(planner_for(cfg, task, 0.0), task, model)
    assert "line9_tie_break" not in off.diagnostics
    assert torch.equal(agent.vector(), line9[0])  # line 9 itself is untouched by the option


def test_a_plan_on_the_mean_model_has_nothing_to_break():
    task, cfg, model = world()
    result, _ = plan_once(planner_for(cfg, task, 0.1), task, model, name="greedy")
    assert all(math.isnan(result.diagnostics[k]) for k in gradient_module.TIE_COLUMNS)


def test_tie_break_errors_name_the_key():
    task, cfg, _ = world()
    with pytest.raises(ValueError, match="planner.options.tie_break"):
        planner_for(cfg, task, -0.1)
    config = cfg.planner.__class__(kind="evolution", options={"tie_break": 0.1})
    with pytest.raises(ValueError, match=r"planner.options.*tie_break"):
        make_planner(task, config, torch.Generator().manual_seed(0))


@pytest.fixture
def candidate_solves(planted, monkeypatch):
    """Record each mean-model solve of the candidate: (its starting agent, its iters)."""
    starts = []
    solve = gradient_module.solve

    def spy(program, hm, policy, adversary, etas=None, **budget):
        if hm.mean_only:
            starts.append((policy.vector().clone(), budget["iters"]))
        return solve(program, hm, policy, adversary, etas, **budget)

    monkeypatch.setattr(gradient_module, "solve", spy)
    return starts


def test_a_carried_candidate_starts_from_its_own_last_solution(planted, candidate_solves):
    """With ``tie_break_carry`` plan 2's candidate starts where plan 1's ended (also
    after a round trip through a checkpoint), without it from the warm start (-1, -1)
    that every plan here is handed; ``tie_break_iters`` is the candidate's budget, line
    9's stays at ``iters`` = 30."""
    task, cfg, model = world()
    warm = torch.tensor([-1.0, -1.0], dtype=torch.float64)
    for carry in (True, False):
        candidate_solves.clear()
        planted["gaps"] = [1.0, 1.0]  # outside the tolerance: line 9's agent is played
        config = cfg.planner.__class__(
            kind="gradient",
            particles=4,
            iters=30,
            options={"tie_break": 0.1, "tie_break_iters": 45, "tie_break_carry": carry},
        )
        planner = make_planner(task, config, torch.Generator().manual_seed(0))
        plan_once(planner, task, model)
        first = planted["candidate"]
        buffer = io.BytesIO()
        torch.save(planner, buffer)
        buffer.seek(0)
        plan_once(torch.load(buffer, weights_only=False), task, model)
        (start1, iters1), (start2, iters2) = candidate_solves
        assert torch.equal(start1, warm) and iters1 == iters2 == 45
        assert not torch.equal(first, warm)  # the candidate moved in plan 1
        assert torch.equal(start2, first if carry else warm)


def test_the_candidate_options_need_the_tie_break():
    task, cfg, _ = world()
    for options, key in [
        ({"tie_break_iters": 50}, "tie_break_iters"),
        ({"tie_break_carry": True}, "tie_break_carry"),
        ({"tie_break": 0.1, "tie_break_carry": 1}, "planner.options.tie_break_carry"),
        ({"tie_break": 0.1, "tie_break_iters": -1}, "planner.options.tie_break_iters"),
    ]:
        config = cfg.planner.__class__(kind="gradient", options=options)
        with pytest.raises(ValueError, match=key):
            make_planner(task, config, torch.Generator().manual_seed(0))


@pytest.mark.parametrize("weight, start", [(5.0, (-1.0, -1.0)), (0.0, (1.0, 1.0))])
def test_the_oracle_method_candidate_finds_the_mean_models_grid_optimum(planted, weight, start):
    """``tie_break_method = "oracle"``: the candidate solves eqn:opt on the GP's mean
    (``weight`` > 0; b = 0.4 binds on the mean, whose largest robust utility is about
    0.5) or the reward alone (``weight`` = 0, RH-UCRL's line 9).
    The reference is the exact parameter grid on the mean-model task (both players on a
    17-point grid per parameter, refined), scored by the same best responses: the
    candidate is within 0.05 of it, and feasible where the constraint counts. From a
    warm start far from the optimum: (-1, -1) has nearly the best reward on the mean
    (1.865) and robust utility 0.23 < b; (1, 1) is feasible with reward 1.68."""
    task, cfg, model = world()
    planted["gaps"] = [1.0]
    options = {"tie_break": 0.1, "tie_break_iters": 100, "tie_break_method": "oracle"}
    options["tie_break_restarts"] = 8
    config = cfg.planner.__class__(
        kind="gradient", particles=4, iters=30, restarts=2, options=options
    )
    planner = make_planner(task, config, torch.Generator().manual_seed(0))
    b = 0.4
    problem = PlanningProblem(
        task, model, 1.5, weight, b, variant("rhc_ucrl"), torch.Generator().manual_seed(1)
    )
    agent, adversary = agent_policy(task), adversary_policy(task)
    agent.set_vector(torch.tensor(start, dtype=torch.float64))
    planner.plan(problem, agent, adversary)
    twin = mean_model_task(task, model)
    noise = CommonNoise.draw(task, 4, torch.Generator().manual_seed(2))
    b_ref = b if weight else 0.0
    grid = grid_candidates(twin, agent_policy(task), adversary_policy(task), b_ref, noise)
    members = []
    for theta in [planted["candidate"], *grid]:
        member = agent_policy(task)
        member.set_vector(theta)
        members.append(member)
    g = torch.Generator().manual_seed(4)
    reference = score_candidates(
        twin, members[1:], adversary_policy(task), b_ref, noise, generator=g
    )
    g = torch.Generator().manual_seed(4)
    found = score_candidates(twin, members[:1], adversary_policy(task), b_ref, noise, generator=g)
    assert reference.feasible and found.feasible
    if weight:  # the constraint binds: the reward alone would pick another agent
        assert reference.unconstrained_reward > float(reference.robust_reward.value) + 0.05
    assert float(found.robust_reward.value) >= float(reference.robust_reward.value) - 0.05
    assert not torch.allclose(planted["candidate"], agent.vector())  # not line 9's agent


def test_the_oracle_method_needs_a_model_with_a_posterior_mean():
    """An ensemble has no posterior mean to plan on: the error names what is needed."""
    task, cfg, model = world()

    class NoMean:
        pass

    with pytest.raises(ValueError, match="posterior_mean"):
        mean_model_task(task, NoMean())


def test_mean_etas_score_the_candidate_on_the_model_it_was_solved_on(planted):
    """``tie_break_etas = "mean"``: the candidate brings zero etas to the scoring, under
    which the hallucinated model's J is the mean model's (so its score is at least its
    value there: J^(o) >= J at eta = 0); by default it brings copies of line 9's etas."""
    task, cfg, model = world()
    for etas in ("mean", "line9"):
        planted["gaps"] = [1.0]
        options = {"tie_break": 0.1, "tie_break_etas": etas}
        config = cfg.planner.__class__(kind="gradient", particles=4, iters=30, options=options)
        planner = make_planner(task, config, torch.Generator().manual_seed(0))
        plan_once(planner, task, model)
        (_, _, line9_etas), (candidate, adversary, brought) = planted["states"]
        for k, eta in brought.items():
            reference = torch.zeros_like(eta.vector()) if etas == "mean" else line9_etas[k].vector()
            assert torch.equal(eta.vector(), reference)
        assert any(e.vector().abs().max() > 0 for e in line9_etas.values())
    noise = CommonNoise.draw(task, 4, torch.Generator().manual_seed(2))
    hm = HallucinatedModel(task, model, 1.5, noise)
    mean = HallucinatedModel(task, model, 1.5, noise, mean_only=True)
    zero = {k: eta_policy(task) for k in brought}
    with torch.no_grad():
        J_hm = hm.J_pair(candidate, adversary, zero["eta_r"], zero["eta_u"])
        J_mean = mean.J_pair(candidate, adversary, zero["eta_r"], zero["eta_u"])
    for a, b in zip(J_hm, J_mean, strict=True):
        assert float(a.value) == pytest.approx(float(b.value), abs=1e-9)


def test_tie_break_etas_errors_name_the_key():
    task, cfg, _ = world()
    for options in ({"tie_break_etas": "mean"}, {"tie_break": 0.1, "tie_break_etas": "zero"}):
        config = cfg.planner.__class__(kind="gradient", options=options)
        with pytest.raises(ValueError, match="tie_break_etas"):
            make_planner(task, config, torch.Generator().manual_seed(0))
