"""Antithetic evolution strategies: ranks, a planted optimum, and the batched objective."""

import itertools
import math

import pytest
import torch

from gp_rhc.envs import make
from gp_rhc.evolution import (
    centred_ranks,
    es_maximise,
    hallucinated_objective,
    rectified_objective,
)
from gp_rhc.hallucination import CommonNoise, true_J, true_step
from gp_rhc.policies import adversary_policy, agent_policy

TARGET = torch.tensor([1.5, -0.7, 0.3], dtype=torch.float64)


def planted(thetas: torch.Tensor) -> torch.Tensor:
    """-|theta - theta*|^2: the maximiser theta* is known."""
    return -(thetas - TARGET).pow(2).sum(-1)


def test_centred_ranks_by_hand():
    assert centred_ranks(torch.tensor([3.0, 1.0, 2.0])).tolist() == [0.5, -0.5, 0.0]


def test_es_finds_the_planted_maximiser_and_never_returns_a_worse_centre():
    g = torch.Generator().manual_seed(0)
    res = es_maximise(planted, torch.zeros(3), 400, g, pairs=8, sigma=0.1, lr=0.05)
    assert (res.theta - TARGET).abs().max() < 0.05
    assert res.value == max(res.history) >= res.history[0]
    assert math.isclose(res.value, float(planted(res.theta[None])[0]))


def test_es_depends_on_the_objective_through_its_ranks_only():
    """A monotone transform of the objective leaves every step unchanged (centred ranks)."""
    runs = []
    for f in (planted, lambda t: torch.exp(planted(t)) * 1e3 - 7.0):
        res = es_maximise(f, torch.zeros(3), 50, torch.Generator().manual_seed(1), pairs=4)
        runs.append(res.theta)
    assert torch.equal(runs[0], runs[1])


def test_es_rejects_bad_settings():
    with pytest.raises(ValueError, match="sigma"):
        es_maximise(planted, torch.zeros(3), 1, torch.Generator(), sigma=0.0)
    with pytest.raises(ValueError, match="pairs"):
        es_maximise(planted, torch.zeros(3), 1, torch.Generator(), pairs=0)


def test_rectified_objective_is_each_members_own_rollout():
    """Row k of the batched objective is J_r - lam [b - J_u]_+ of the policy at theta_k
    rolled out alone on the same noise (true_J)."""
    task = make("pendulum", variant="paper_code", smooth_cost=True, horizon=15, b=10.0)
    g = torch.Generator().manual_seed(2)
    policy, adversary = agent_policy(task, "rbf"), adversary_policy(task).randomize(g)
    noise = CommonNoise.draw(task, 5, g)
    lam, b = 3.0, 10.0
    objective = rectified_objective(
        task, policy, adversary, lambda nz: true_step(task, nz), noise, lam, b
    )
    thetas = torch.randn(4, policy.vector().numel(), generator=g, dtype=torch.float64)
    with torch.no_grad():
        batched = objective(thetas)
        for k in range(4):
            policy.set_vector(thetas[k])
            J_r, J_u = true_J(task, policy, adversary, noise)
            alone = J_r.value - lam * max(b - float(J_u.value), 0.0)
            assert math.isclose(float(batched[k]), float(alone), rel_tol=1e-12)
    with pytest.raises(TypeError, match="vectorised"):
        rectified_objective(task, agent_policy(task, "mlp"), adversary, None, noise, lam, b)


@pytest.mark.parametrize("case", ["separate", "joint", "mean model"])
def test_hallucinated_objective_is_each_members_own_pair_of_rollouts(case):
    """Row k of the batched L^(o) is program.combine of J_pair's (J_r with eta_r, J_u with
    eta_u) for the agent at theta_k alone: with two etas (2B rollouts), one joint eta
    and the mean model (B rollouts serve both halves)."""
    from gp_rhc.hallucination import HallucinatedModel
    from gp_rhc.policies import eta_policy
    from gp_rhc.solvers import line9
    from tests.test_exact_planner import world

    task, _, model = world()
    g = torch.Generator().manual_seed(5)
    policy, adversary = agent_policy(task), adversary_policy(task).randomize(g)
    eta_r = eta_policy(task).randomize(g, 2.0)
    eta_u = eta_r if case == "joint" else eta_policy(task).randomize(g, 2.0)
    hm = HallucinatedModel(
        task, model, 1.5, CommonNoise.draw(task, 3, g), mean_only=case == "mean model"
    )
    program = line9(5.0, 2.0, eta_mode="joint" if case == "joint" else "separate")
    thetas = torch.randn(4, policy.vector().numel(), generator=g, dtype=torch.float64)
    with torch.no_grad():
        batched = hallucinated_objective(hm, policy, adversary, eta_r, eta_u, program)(thetas)
        for k in range(4):
            policy.set_vector(thetas[k])
            J_r, J_u = hm.J_pair(policy, adversary, eta_r, eta_u)
            alone = program.combine(J_r.value, J_u.value)
            assert math.isclose(float(batched[k]), float(alone), rel_tol=1e-12)


def test_evolution_planner_climbs_line9_by_the_exact_dp_score():
    """Planted case with a known answer: on the tiny RKHS world the exact DP gives line 9's
    max-min over the affine class (2.61); from an agent it scores at -0.07, the ES
    planner's choice scores >= 2.0 (by the DP, not by the planner's own estimate) and
    at least what gradient play reaches with as many rounds. (Both stop short of 2.61 in
    this seed: their inner max over eta, a few gradient steps of affine etas, is weaker
    than the DP's exact one, so their internal objective has a local optimum at 2.11.)"""
    from gp_rhc.algorithms.variants import variant
    from gp_rhc.planners import PlanningProblem, make_planner
    from tests.test_exact_planner import FINE, world

    task, cfg, model = world()
    exact = make_planner(task, cfg.planner.__class__(kind="exact", options=FINE), None)
    tables = exact.fine.posterior(model)
    problem = PlanningProblem(task, model, 1.5, 5.0, 2.0, variant("rhc_ucrl"), torch.Generator())
    assert math.isclose(exact.solve(exact.fine, problem, tables)["line9_L"], 2.6065, abs_tol=1e-3)
    scores = {}
    for kind, options in (
        ("evolution", {"rounds": 40, "pairs": 4, "sigma": 0.3, "es_lr": 0.2}),
        ("gradient", {}),
    ):
        config = cfg.planner.__class__(kind=kind, particles=4, iters=40, options=options)
        planner = make_planner(task, config, torch.Generator().manual_seed(0))
        agent = agent_policy(task)
        agent.set_vector(torch.tensor([-1.0, -1.0], dtype=torch.float64))
        assert exact.line9_score(problem, agent, tables) < -0.05
        planner.plan(problem, agent, adversary_policy(task))
        scores[kind] = exact.line9_score(problem, agent, tables)
    assert scores["evolution"] >= 2.0 and scores["evolution"] >= scores["gradient"]


def test_keep_best_does_not_leave_a_better_warm_start_by_the_exact_dp_score():
    """Planted case: the warm start is line 9's exact max-min agent over the affine class
    (the DP's 2.61 on the tiny RKHS world); a reckless ES (sigma 5, Adam step 3) walks
    its last centre to an agent the DP scores at 2.11. With ``keep_best`` the plan keeps
    the warm start (candidate 0), so its DP score stays at the maximum."""
    from gp_rhc.algorithms.variants import variant
    from gp_rhc.planners import PlanningProblem, make_planner
    from tests.test_exact_planner import FINE, world

    task, cfg, model = world()
    exact = make_planner(task, cfg.planner.__class__(kind="exact", options=FINE), None)
    tables = exact.fine.posterior(model)
    problem = PlanningProblem(task, model, 1.5, 5.0, 2.0, variant("rhc_ucrl"), torch.Generator())
    best = exact.solve(exact.fine, problem, tables)
    scores, kept = {}, None
    for keep_best in (False, True):
        options = {"rounds": 10, "pairs": 1, "sigma": 5.0, "es_lr": 3.0, "keep_best": keep_best}
        config = cfg.planner.__class__(kind="evolution", particles=4, iters=40, options=options)
        planner = make_planner(task, config, torch.Generator().manual_seed(5))
        agent = agent_policy(task)
        agent.set_vector(best["agent"].clone())
        result = planner.plan(problem, agent, adversary_policy(task))
        scores[keep_best] = exact.line9_score(problem, agent, tables)
        kept = result.diagnostics.get("line9_kept")
    assert scores[False] < best["line9_L"] - 0.4  # the walk left the maximiser
    assert math.isclose(scores[True], best["line9_L"], abs_tol=1e-9)
    assert kept == 0.0  # the warm start won the rescoring


def test_fresh_noise_gives_each_round_its_own_draw_and_line_10_the_plans(monkeypatch):
    """With ``fresh_noise`` every ES round's objective reads a new draw of common noise
    (from the planner's generator), and line 9's reported value and line 10 the plan's
    own draw, reproduced here from the problem's generator seed; without it every round
    reads the plan's draw."""
    import gp_rhc.planners.evolution as evolution_planner
    import gp_rhc.planners.gradient as gradient_planner
    from gp_rhc.algorithms.variants import variant
    from gp_rhc.planners import PlanningProblem, make_planner
    from tests.test_exact_planner import world

    task, cfg, model = world()
    seen = {"line9": [], "line10": []}

    def spy(record, wrapped):
        def call(*args, **kwargs):
            hm = args[1] if record == "line10" else args[0]
            seen[record].append(hm.noise.steps.clone())
            return wrapped(*args, **kwargs)

        return call

    monkeypatch.setattr(
        evolution_planner,
        "hallucinated_objective",
        spy("line9", evolution_planner.hallucinated_objective),
    )
    monkeypatch.setattr(gradient_planner, "solve", spy("line10", gradient_planner.solve))
    plan_draw = CommonNoise.draw(task, 3, torch.Generator().manual_seed(8)).steps
    for fresh in (False, True):
        seen["line9"].clear(), seen["line10"].clear()
        options = {"rounds": 4, "pairs": 1, "inner_iters": 0, "fresh_noise": fresh}
        config = cfg.planner.__class__(kind="evolution", particles=3, iters=2, options=options)
        planner = make_planner(task, config, torch.Generator().manual_seed(5))
        generator = torch.Generator().manual_seed(8)
        problem = PlanningProblem(task, model, 1.5, 5.0, 2.0, variant("rhc_ucrl"), generator)
        planner.plan(problem, agent_policy(task), adversary_policy(task))
        *rounds, final = seen["line9"]  # one objective per ES round, then line 9's value
        assert len(rounds) == 4 and len(seen["line10"]) == 1
        assert torch.equal(final, plan_draw) and torch.equal(seen["line10"][0], plan_draw)
        if fresh:
            assert all(not torch.equal(a, b) for a, b in itertools.combinations(rounds, 2))
            assert all(not torch.equal(r, plan_draw) for r in rounds)
        else:
            assert all(torch.equal(r, plan_draw) for r in rounds)


def test_a_run_with_the_evolution_planner_records_its_columns_and_oracle(tmp_path):
    """End to end through the config: the ledger gets the planner's columns (ES rounds,
    ``first_rounds`` in the first plan only, line 9's value, time, kept candidate and eta
    resets, the subset posterior's size and the variance it leaves), and the oracle
    scored the evolution candidates among its own."""
    from pathlib import Path

    from gp_rhc.config import load_config
    from gp_rhc.metrics import Ledger
    from gp_rhc.runner import run

    tiny = Path(__file__).parent / "fixtures" / "tiny.toml"
    options = {"rounds": 3, "first_rounds": 5, "pairs": 2, "inner_iters": 1}
    options |= {"subset_size": 5, "subset_mean": True, "keep_best": True, "eta_floor": True}
    cfg = load_config(tiny, planner={"kind": "evolution", "options": options}, episodes=3)
    summary = run(cfg, tmp_path / "run")
    rows = Ledger.read(tmp_path / "run" / "episodes.csv")
    assert [r["line9_rounds"] for r in rows] == ["5", "3", "3"]  # the first plan's budget
    assert all(r["line9_kept"] in ("0.0", "1.0", "2.0") for r in rows)
    assert all(0 <= float(r["line9_eta_floored"]) <= 2 * 3 for r in rows)  # 2 etas, 3 rounds
    assert all(float(r["planning_subset"]) <= 5 for r in rows)
    assert all(0.0 <= float(r["planning_variance_left"]) <= 1.0 for r in rows)
    assert all(float(r["planning_mean_bound"]) > 0.0 for r in rows[1:])  # 5 of > 5 points
    assert summary["oracle_source"] in ("gradient", "grid", "evolution")


def test_the_evolution_planner_refuses_a_non_vectorised_agent_at_load_time():
    from pathlib import Path

    from gp_rhc.config import load_config

    tiny = Path(__file__).parent / "fixtures" / "tiny.toml"
    with pytest.raises(ValueError, match="planner.policy"):
        load_config(tiny, planner={"kind": "evolution", "policy": "mlp"})
    with pytest.raises(ValueError, match="subset_mean"):  # no subset to read it from
        load_config(tiny, planner={"kind": "evolution", "options": {"subset_mean": True}})
    for flag in ("keep_best", "fresh_noise", "eta_floor"):
        with pytest.raises(ValueError, match=f"planner.options.{flag}"):
            load_config(tiny, planner={"kind": "evolution", "options": {flag: "yes"}})


@pytest.mark.parametrize("kind", ["gradient", "evolution"])
def test_line9_zero_gap_is_the_planned_agent_over_the_zero_agent_at_line_9s_end(kind):
    """The ledger's ``line9_zero_gap``: program.combine of J_pair for the planned agent
    minus the same for the zero agent, with line 9's final adversary and etas on the
    plan's noise, as copied when line 9 returns (line 10 moves the adversary after it).
    Reference: the batched population objective on the copies, not J_pair's rollouts."""
    import copy

    from gp_rhc.algorithms.variants import variant
    from gp_rhc.planners import PlanningProblem, make_planner
    from tests.test_exact_planner import world

    task, cfg, model = world()
    options = {"rounds": 4, "pairs": 2} if kind == "evolution" else {}
    config = cfg.planner.__class__(kind=kind, particles=4, iters=10, options=options)
    planner = make_planner(task, config, torch.Generator().manual_seed(0))
    problem = PlanningProblem(task, model, 1.5, 5.0, 2.0, variant("rhc_ucrl"), torch.Generator())
    seen = {}
    solve9 = planner.line9

    def line9(program, hm, policy, opponent, budget):
        out = solve9(program, hm, policy, opponent, budget)
        seen.update(program=program, hm=hm, noise=hm.noise)
        seen["players"] = copy.deepcopy((policy, opponent, planner.etas["line9"]))
        return out

    planner.line9 = line9
    agent, adversary = agent_policy(task), adversary_policy(task)
    agent.set_vector(torch.tensor([-1.0, -1.0], dtype=torch.float64))
    result = planner.plan(problem, agent, adversary)
    policy, opponent, etas = seen["players"]
    assert not torch.equal(opponent.vector(), adversary.vector())  # line 10 moved it after
    hm = seen["hm"]
    hm.noise = seen["noise"]
    objective = hallucinated_objective(
        hm, policy, opponent, etas["eta_r"], etas["eta_u"], seen["program"]
    )
    theta = policy.vector()
    with torch.no_grad():
        L = [float(x) for x in objective(torch.stack([theta, torch.zeros_like(theta)]))]
    assert result.diagnostics["line9_zero_gap"] == pytest.approx(L[0] - L[1], abs=1e-9)
    assert abs(L[0] - L[1]) > 1e-3  # a case where the agent matters, so the sign is seen


def test_line9_zero_gap_is_recorded_for_a_non_vectorised_agent():
    """The MLP agent (gradient play only; the batched objective refuses it) gets its gap
    too: a finite number, and exactly 0 where the planned agent is the zero agent."""
    from gp_rhc.algorithms.variants import variant
    from gp_rhc.hallucination import HallucinatedModel
    from gp_rhc.planners import PlanningProblem, make_planner
    from tests.test_exact_planner import world

    task, cfg, model = world()
    config = cfg.planner.__class__(kind="gradient", particles=4, iters=3, policy="mlp")
    planner = make_planner(task, config, torch.Generator().manual_seed(0))
    problem = PlanningProblem(task, model, 1.5, 5.0, 2.0, variant("rhc_ucrl"), torch.Generator())
    agent = agent_policy(task, "mlp")
    result = planner.plan(problem, agent, adversary_policy(task))
    assert math.isfinite(result.diagnostics["line9_zero_gap"])
    agent.set_vector(torch.zeros_like(agent.vector()))
    program, opponent = planner.line9_program(problem, adversary_policy(task))
    hm = HallucinatedModel(task, model, 1.5, CommonNoise.draw(task, 4, torch.Generator()))
    assert planner.zero_gap(program, hm, agent, opponent) == 0.0


@pytest.mark.parametrize("kind", ["gradient", "evolution"])
def test_plan_seconds_is_the_whole_plan_line_10_included(kind, monkeypatch):
    """``plan_seconds`` times lines 9 and 10 together: with line 10's solve made to take
    0.3 s longer (a sleep), the plan's time exceeds line 9's by at least that, and it is
    no longer than the wall time of the call around it; it is a declared column."""
    import time

    import gp_rhc.planners.gradient as gradient_planner
    from gp_rhc.algorithms.variants import variant
    from gp_rhc.planners import PlanningProblem, make_planner
    from tests.test_exact_planner import world

    task, cfg, model = world()
    options = {"rounds": 2, "pairs": 1} if kind == "evolution" else {}
    config = cfg.planner.__class__(kind=kind, particles=2, iters=2, options=options)
    planner = make_planner(task, config, torch.Generator().manual_seed(0))
    problem = PlanningProblem(task, model, 1.5, 5.0, 2.0, variant("rhc_ucrl"), torch.Generator())
    solve, line9 = gradient_planner.solve, planner.line9
    spent = {}

    def slow_solve(*args, **kwargs):  # line 10's solve (line 9's ES calls its own import)
        time.sleep(0.3)
        return solve(*args, **kwargs)

    def timed_line9(*args):
        t0 = time.perf_counter()
        out = line9(*args)
        spent["line9"] = time.perf_counter() - t0
        return out

    monkeypatch.setattr(gradient_planner, "solve", slow_solve)
    planner.line9 = timed_line9
    t0 = time.perf_counter()
    result = planner.plan(problem, agent_policy(task), adversary_policy(task))
    wall = time.perf_counter() - t0
    assert "plan_seconds" in planner.diagnostic_columns
    assert spent["line9"] + 0.3 <= result.diagnostics["plan_seconds"] <= wall


def test_rescore_iters_sets_keep_bests_fresh_best_response(monkeypatch):
    """``rescore_iters`` is the step count of ``keep_best``'s fresh best responses
    (``select_restart``'s ``fresh_iters``); absent, line 10's ``iters``; refused at load
    time without ``keep_best`` and below 0."""
    from pathlib import Path

    import gp_rhc.planners.evolution as evolution_planner
    from gp_rhc.algorithms.variants import variant
    from gp_rhc.config import load_config
    from gp_rhc.planners import PlanningProblem, make_planner
    from tests.test_exact_planner import world

    task, cfg, model = world()
    seen = []
    select = evolution_planner.select_restart

    def spy(hm, runs, program, lr, fresh_iters):
        seen.append(fresh_iters)
        return select(hm, runs, program, lr, fresh_iters)

    monkeypatch.setattr(evolution_planner, "select_restart", spy)
    for extra, expected in (({}, 7), ({"rescore_iters": 3}, 3), ({"rescore_iters": 0}, 0)):
        options = {"rounds": 2, "pairs": 1, "keep_best": True, **extra}
        config = cfg.planner.__class__(kind="evolution", particles=2, iters=7, options=options)
        planner = make_planner(task, config, torch.Generator().manual_seed(0))
        gen = torch.Generator()
        problem = PlanningProblem(task, model, 1.5, 5.0, 2.0, variant("rhc_ucrl"), gen)
        planner.plan(problem, agent_policy(task), adversary_policy(task))
        assert seen[-1] == expected
    tiny = Path(__file__).parent / "fixtures" / "tiny.toml"
    with pytest.raises(ValueError, match="rescore_iters.*keep_best"):
        load_config(tiny, planner={"kind": "evolution", "options": {"rescore_iters": 3}})
    bad = {"keep_best": True, "rescore_iters": -1}
    with pytest.raises(ValueError, match="planner.options.rescore_iters"):
        load_config(tiny, planner={"kind": "evolution", "options": bad})
