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
from gp_rhc.planners import PlanningProblem, make_planner
from gp_rhc.planners import gradient as gradient_module
from gp_rhc.policies import adversary_policy, agent_policy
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
