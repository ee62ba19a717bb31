"""Lines 9 and 10 of Algorithm 1: players, directions, diagnostics, and bad input."""

import copy
import dataclasses

import pytest
import torch

from gp_rhc.envs import make
from gp_rhc.policies import adversary_policy, agent_policy, eta_policy
from gp_rhc.solvers import Player, gradient_play, solve_line9, solve_line10

from .planning_helpers import hallucinated

LAM = 5.0


@pytest.fixture(scope="module")
def setup():
    task = make("linear")
    return task, hallucinated(task, n_data=80, beta=1.0, n=8)


def values(hm, pi, adv, etas, b):
    J_r, _ = hm.J(pi, adv, etas["eta_r"])
    _, J_u = hm.J(pi, adv, etas["eta_u"])
    return (
        float(J_r.value),
        float(J_u.value),
        float(J_r.value - LAM * max(0.0, b - float(J_u.value))),
    )


def fresh(task, seed):
    g = torch.Generator().manual_seed(seed)
    pi = agent_policy(task).randomize(g)
    adv = adversary_policy(task).randomize(g)
    etas = {
        "eta_r": eta_policy(task).randomize(g, 0.1),
        "eta_u": eta_policy(task).randomize(g, 0.1),
    }
    return pi, adv, etas


@pytest.mark.parametrize("line", [9, 10])
@pytest.mark.parametrize("mover", ["policy", "adversary", "eta_r", "eta_u"])
def test_each_player_moves_its_own_objective_the_right_way(setup, line, mover):
    """One small step of one player alone: line 9's policy and etas ascend, its adversary
    descends; line 10's adversary and etas descend; line 10's policy does not move."""
    task, hm = setup
    b = 25.0  # active constraint: the penalty term matters
    pi, adv, etas = fresh(task, 3)
    before = values(hm, pi, adv, etas, b)
    solve = solve_line9 if line == 9 else solve_line10
    frozen = {"policy": pi, "adversary": adv, **etas}
    saved = {k: copy.deepcopy(v.state_dict()) for k, v in frozen.items()}
    solve(hm, pi, adv, LAM, b, etas=etas, iters=1, lr=1e-3)
    for name, pol in frozen.items():  # undo every move but the mover's
        if name != mover:
            pol.load_state_dict(saved[name])
    moved = any(not torch.equal(a, saved[mover][k]) for k, a in frozen[mover].state_dict().items())
    after = values(hm, pi, adv, etas, b)
    index = {"policy": 2, "adversary": 2, "eta_r": 0, "eta_u": 1}[mover]
    direction = +1 if line == 9 and mover != "adversary" else -1
    if line == 10 and mover == "policy":
        assert not moved
        return
    assert moved
    assert direction * (after[index] - before[index]) > 0, (before, after)


def test_eta_u_follows_J_u_even_when_the_penalty_is_off(setup):
    """With lam = 0 the program's objective ignores J_u, yet eta_u still ascends J_u: its
    gradient comes from its own objective, not from the program's."""
    task, hm = setup
    pi, adv, etas = fresh(task, 4)
    before = float(hm.J(pi, adv, etas["eta_u"])[1].value)
    solve_line9(hm, pi, adv, 0.0, 10.0, etas=etas, iters=5, lr=0.05)
    assert float(hm.J(pi, adv, etas["eta_u"])[1].value) > before


def test_line9_reports_iterations_objective_and_gap(setup):
    task, hm = setup
    pi, adv, etas = fresh(task, 5)
    res = solve_line9(hm, pi, adv, LAM, 20.0, etas=etas, iters=30, gap_iters=15)
    assert 1 <= res.iterations <= 30 and len(res.history) == res.iterations
    assert set(res.values) == {"J_r", "J_u", "L"} and res.values["J_r"]["se"] > 0
    assert res.gap is not None and res.gap > -0.5  # best responses of each side, roughly >= 0
    print(f"line 9: {res.iterations} iterations, L = {res.objective:.3f}, gap {res.gap:.3f}")


def test_joint_eta_mode_uses_one_eta(setup):
    task, hm = setup
    pi, adv, _ = fresh(task, 6)
    eta = eta_policy(task)
    res = solve_line10(hm, pi, adv, LAM, 20.0, etas={"eta": eta}, eta_mode="joint", iters=5)
    assert res.iterations == 5 and eta.vector().abs().sum() > 0


def test_stopping_rule_stops_a_converged_play():
    x = torch.nn.Parameter(torch.tensor([3.0], dtype=torch.float64))

    class P(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.x = x

    hist, its, converged = gradient_play(
        [Player("x", P(), "f", -1, lr=0.5)],
        lambda: {"f": (x**2).sum()},
        "f",
        iters=500,
        tol=1e-8,
        window=5,
    )
    assert converged and its < 500 and hist[-1] < 1e-6


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        (dict(lam=-1.0), r"`lam` must be a finite number in \[0.0"),
        (dict(b=31.0), r"`b` must be a finite number in \[0.0, 30.0\]"),
        (dict(eta_mode="shared"), "`eta_mode` must be one of"),
        (dict(etas={"eta": None}), r"`etas` must have the keys \['eta_r', 'eta_u'\]"),
    ],
)
def test_bad_program_input(setup, kw, message):
    task, hm = setup
    pi, adv, _ = fresh(task, 7)
    args = dict(lam=1.0, b=10.0) | kw
    with pytest.raises(ValueError, match=message):
        solve_line9(hm, pi, adv, args.pop("lam"), args.pop("b"), iters=1, **args)


def test_mismatched_policy_dimensions(setup):
    task, hm = setup
    pend = make("pendulum")
    with pytest.raises(ValueError, match=r"adversary maps 2 -> 2, but task 'linear' needs 2 -> 1"):
        solve_line10(hm, agent_policy(task), adversary_policy(pend), 1.0, 10.0, iters=1)


@pytest.mark.parametrize("b", [5.0, 29.0], ids=["constraint-slack", "constraint-violated"])
def test_linear_objective_gradient_equals_direct_gradient(setup, b):
    """L = J_r - lam [b - J_u]_+ is declared J_r + w J_u; its chain-rule gradient is exact."""
    from gp_rhc.solvers import LINEAR, evaluator, line9, objectives_of

    task, hm = setup
    pi, adv, etas = fresh(task, 8)
    program = line9(LAM, b)
    vals = objectives_of(evaluator(hm, pi, adv, etas, program), program)()
    params = list(adv.parameters()) + list(pi.parameters())
    direct = torch.autograd.grad(vals["L"], params, retain_graph=True)
    w = vals[LINEAR]["L"]
    g_r = torch.autograd.grad(vals["J_r"], params, retain_graph=True)
    g_u = torch.autograd.grad(vals["J_u"], params, retain_graph=True)
    assert w["J_u"] == (LAM if b > float(vals["J_u"]) else 0.0)
    for d, r, u in zip(direct, g_r, g_u, strict=True):
        assert torch.allclose(d, w["J_r"] * r + w["J_u"] * u, atol=1e-12)


def test_line9_restart_selection_is_max_min_over_all_adversaries(setup):
    """A planted case: restart A ends with an adversary that is weak against its policy,
    so "the largest final L, each restart against its own adversary" picks A. The
    selection must be the brute-force max over the restarts' policies of the min over
    every restart's adversary."""
    import itertools

    from gp_rhc.solvers import SolveResult, line9, select_restart, union_value

    task, hm = setup
    pis, advs, etas = zip(*(fresh(task, seed) for seed in range(6)), strict=True)
    g = torch.Generator().manual_seed(7)
    for pol in (*pis, *advs):
        pol.randomize(g, 2.0)
    program = line9(LAM, 20.0)
    pool = [etas[0]]  # both restarts share one eta set: own values are matrix entries
    M = [[union_value(hm, pi, adv, pool, program) for adv in advs] for pi in pis]
    planted = None
    for a, b_, ja, jb in itertools.product(range(6), range(6), range(6), range(6)):
        own_a, own_b = M[a][ja], M[b_][jb]  # what each restart reports against its own
        worst_a, worst_b = min(M[a][ja], M[a][jb]), min(M[b_][ja], M[b_][jb])
        if a != b_ and ja != jb and own_a > own_b and worst_a < worst_b:
            planted = (a, b_, ja, jb)
            break
    assert planted is not None, "no separating case among the draws"
    a, b_, ja, jb = planted
    runs = [
        (SolveResult(M[k][j], {}, 1, True, 0.0), (pis[k], advs[j], etas[0]))
        for k, j in ((a, ja), (b_, jb))
    ]
    result, (pi, _, _) = select_restart(hm, runs, program, fresh_iters=0)
    assert pi is pis[b_]  # not A, whose own adversary was the weak one
    assert result.objective == pytest.approx(min(M[b_][ja], M[b_][jb]))
    # a fresh best response in the model can only lower the chosen value
    fresh_result, _ = select_restart(hm, runs, program, fresh_iters=10)
    assert fresh_result.objective <= result.objective + 1e-9


def test_restarts_load_the_winner_and_line10_never_moves_the_agent(setup):
    task, hm = setup
    pi, adv, etas = fresh(task, 9)
    res = solve_line9(hm, pi, adv, LAM, 20.0, etas=etas, iters=10, restarts=3)
    assert res.restarts == 3
    before = pi.vector()
    solve_line10(hm, pi, adv, LAM, 20.0, etas=etas, iters=5, restarts=2)
    assert torch.equal(pi.vector(), before)  # line 10 never moves the agent


def test_a_single_start_solve_reports_the_values_at_the_players_it_leaves(setup):
    """What the evolution planner's eta floor reuses instead of evaluating again:
    ``SolveResult.values`` of line 9's inner steps (the line-10 program, one start) are
    J_r, J_u at the adversary and etas the solve leaves, as a fresh rollout scores them,
    and the floor given them resets the same etas as the floor that evaluates."""
    import dataclasses

    from gp_rhc.solvers import floor_etas, line9, solve

    task, hm = setup
    g = torch.Generator().manual_seed(7)
    pi, adv = agent_policy(task).randomize(g), adversary_policy(task).randomize(g)
    etas = {k: eta_policy(task).randomize(g, 3.0) for k in ("eta_r", "eta_u")}
    program = line9(LAM, 20.0)
    res = solve(dataclasses.replace(program, line=10), hm, pi, adv, etas, iters=3, tol=0.0)
    assert res.iterations == 3
    with torch.no_grad():
        J_r = hm.J(pi, adv, etas["eta_r"])[0]
        J_u = hm.J(pi, adv, etas["eta_u"])[1]
    assert res.values["J_r"]["value"] == pytest.approx(float(J_r.value), abs=1e-12)
    assert res.values["J_u"]["value"] == pytest.approx(float(J_u.value), abs=1e-12)
    given, evaluated = copy.deepcopy(etas), copy.deepcopy(etas)
    n = floor_etas(hm, pi, adv, given, program, res.values)
    assert n == floor_etas(hm, pi, adv, evaluated, program)
    for k in etas:
        assert torch.equal(given[k].vector(), evaluated[k].vector())


def test_floor_etas_resets_exactly_the_etas_that_do_worse_than_the_mean_model(setup):
    """eta = 0 is the mean model (read here from a beta = 0 model, not from zero
    parameters): an optimistic eta whose J is below the mean model's is reset to it, one
    above is left as it was; a pessimistic eta the other way round. Over six random agents
    and large random etas both cases occur for both senses."""
    from gp_rhc.hallucination import HallucinatedModel
    from gp_rhc.solvers import floor_etas, line9, line10

    task, hm = setup
    mean = HallucinatedModel(task, hm.model, 1.0, hm.noise, mean_only=True)
    outcomes = set()
    for seed in range(6):
        g = torch.Generator().manual_seed(100 + seed)
        pi, adv = agent_policy(task).randomize(g), adversary_policy(task).randomize(g)
        etas = {k: eta_policy(task).randomize(g, 3.0) for k in ("eta_r", "eta_u")}
        J0 = dict(zip(("eta_r", "eta_u"), mean.J(pi, adv, etas["eta_r"]), strict=True))
        for program in (line9(LAM, 0.0), line10(LAM, 0.0)):
            moved = copy.deepcopy(etas)
            floor_etas(hm, pi, adv, moved, program)
            for k, index in (("eta_r", 0), ("eta_u", 1)):
                before = float(hm.J(pi, adv, etas[k])[index].value)
                after = float(hm.J(pi, adv, moved[k])[index].value)
                mean_value = float(J0[k].value)
                worse = program.eta_sign * (mean_value - before) > 0
                outcomes.add((program.line, worse))
                if worse:
                    assert after == pytest.approx(mean_value, abs=1e-10)
                else:
                    assert torch.equal(moved[k].vector(), etas[k].vector())
    assert outcomes == {(9, True), (9, False), (10, True), (10, False)}


@pytest.mark.parametrize("line", [9, 10])
@pytest.mark.parametrize("kind", ["affine", "rbf", "mlp"])
def test_one_backward_pass_gives_each_objectives_gradient(line, kind):
    """J_r and J_u come from the two halves of one rollout; one pass of J_r + J_u through
    per-half parameter views must give every player's gradient of J_r and of J_u as one
    autograd pass per objective through the policies' own parameters does (the
    reference), for the agent, the adversary and both etas. An MLP agent (no vectorised
    form, so no view) on line 9 must make play_round fall back to one pass each."""
    from gp_rhc.solvers import (
        _split_gradients,
        evaluator,
        line9,
        line10,
        objectives_of,
        players_of,
    )

    task = make("pendulum", variant="paper_code", smooth_cost=True, horizon=20, b=14.0)
    hm = hallucinated(task, n_data=60, beta=1.0, n=4)
    g = torch.Generator().manual_seed(5)
    pi = agent_policy(task, kind).randomize(g, 0.3)
    adv, (eta_r, eta_u) = adversary_policy(task).randomize(g), (eta_policy(task) for _ in "ru")
    eta_r.randomize(g, 0.3), eta_u.randomize(g, 0.3)
    etas = {"eta_r": eta_r, "eta_u": eta_u}
    program = (line9 if line == 9 else line10)(50.0, 14.0)  # violated: w = lam
    players = players_of(program, pi, adv, etas, 0.05)  # as `solve` plays them
    evaluate = evaluator(hm, pi, adv, etas, program)
    vals = objectives_of(evaluate, program)()
    needs = {"J_r": {}, "J_u": {}}
    split = _split_gradients(players, needs, vals)
    if kind == "mlp" and line == 9:  # a player on both halves without a view: fall back
        assert split is None
        return
    assert split is not None  # the split is taken, not the per-objective fallback
    per_objective = dataclasses.replace(program, one_pass=False)
    reference = objectives_of(evaluate, per_objective)()
    for pl in players:
        params = list(pl.policy.parameters())
        for base in ("J_r", "J_u"):
            want = torch.autograd.grad(
                reference[base], params, retain_graph=True, allow_unused=True
            )
            for p, w in zip(params, want, strict=True):
                got = split[base][id(p)]
                w = torch.zeros_like(p) if w is None else w
                got = torch.zeros_like(p) if got is None else got
                assert torch.allclose(got, w, rtol=1e-9, atol=1e-12), (pl.name, base)
    assert any(split["J_u"][id(p)].abs().max() > 0 for p in adv.parameters())
