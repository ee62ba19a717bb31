"""The exact planner against brute force: on a noise-free world from one start, the DP
over the hallucination equals the best eta sequence found by search with exact posterior
predictions (no grid), and its line 9 / line 10 choices are the class's max-min / min."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest
import torch

from gp_rhc.algorithms.variants import variant
from gp_rhc.config import load_config
from gp_rhc.envs import make
from gp_rhc.models.base import build_model
from gp_rhc.planners import PlanningProblem, make_planner
from gp_rhc.policies import adversary_policy, agent_policy
from gp_rhc.solvers import rectified

TINY = Path(__file__).parent / "fixtures" / "tiny.toml"
BETA, LAM, B = 1.5, 2.0, 1.2
FINE = {"points": 3, "state_points": 401, "action_points": 81, "quadrature": 1}


def world():
    """A 3-step noise-free RKHS world, a GP fitted to 12 true transitions, the config."""
    task = make("rkhs", horizon=3, noise_std=0.0, hazard=0.3, b=B)
    cfg = load_config(TINY, task_options={"horizon": 3, "noise_std": 0.0, "hazard": 0.3, "b": B})
    model = build_model(task, cfg.model, 0)
    g = torch.Generator().manual_seed(3)
    Z = task.sample_box(12, g)
    model.add_data(Z, task.true_difference(Z))
    return task, cfg, model


def brute_force(task, model, agent, adversary, sense: int) -> tuple[float, float]:
    """max (sense +1) or min over eta sequences in [-1, 1]^(H-1) of J_r and of J_u from s0
    (each on its own), with exact predictions along the path: the best of a 21-point grid
    per eta, refined by L-BFGS-B. Noise-free and from one start, open-loop sequences are
    as good as any feedback eta."""
    from scipy.optimize import minimize

    pi, pibar = agent_policy(task), adversary_policy(task)
    pi.set_vector(agent)
    pibar.set_vector(adversary)

    def J(etas: torch.Tensor) -> torch.Tensor:  # etas [M, H-1] -> (J_r, J_u) [2, M]
        s = task.s0.expand(etas.shape[0], 1)
        total = torch.zeros(2, etas.shape[0], dtype=torch.float64)
        with torch.no_grad():
            for h in range(task.horizon):
                a, abar = pi(s), pibar(s)
                total += torch.stack([task.r(s, a, abar), task.u(s, a, abar)])
                if h < task.horizon - 1:
                    mu, sigma = model.predict(torch.cat([s, a, abar], -1))
                    s = s + mu + BETA * etas[:, h : h + 1] * sigma
        return total

    values = torch.linspace(-1.0, 1.0, 21, dtype=torch.float64).tolist()
    grid = torch.tensor(list(itertools.product(values, repeat=task.horizon - 1)))
    out = []
    for g, row in enumerate(J(grid)):
        k = int(row.argmax() if sense > 0 else row.argmin())
        res = minimize(
            lambda e, g=g: -sense * float(J(torch.tensor(e)[None])[g, 0]),
            grid[k].numpy(),
            bounds=[(-1.0, 1.0)] * (task.horizon - 1),
            method="L-BFGS-B",
        )
        out.append(max(float(row[k]) * sense, -res.fun) * sense)
    return out[0], out[1]


def problem(task, model, name="rhc_ucrl"):
    return PlanningProblem(task, model, BETA, LAM, B, variant(name), torch.Generator())


def test_dp_values_equal_enumeration_of_eta_sequences():
    task, cfg, model = world()
    planner = make_planner(task, cfg.planner.__class__(kind="exact", options=FINE), None)
    grid = planner.fine
    pairs = [
        (torch.tensor([1.0, -0.5]), torch.tensor([-2.0, 0.5])),
        (torch.zeros(2), torch.zeros(2)),
    ]
    for agent, adversary in pairs:
        for sense in (1, -1):
            tables = grid.posterior(model)
            J_r, J_u, _ = planner.values(
                grid, problem(task, model), tables, agent[None], adversary[None], sense
            )
            ref_r, ref_u = brute_force(task, model, agent, adversary, sense)
            assert float(J_r) == pytest.approx(ref_r, abs=2e-3)
            assert float(J_u) == pytest.approx(ref_u, abs=2e-3)


def test_line9_is_the_max_min_and_line10_the_min_of_the_class():
    task, cfg, model = world()
    options = {**FINE, "state_points": 201, "action_points": 41, "certify": False}
    planner = make_planner(task, cfg.planner.__class__(kind="exact", options=options), None)
    pi, pibar = agent_policy(task), adversary_policy(task)
    result = planner.plan(problem(task, model), pi, pibar)
    L = {
        (i, j): float(rectified(*map(torch.tensor, brute_force(task, model, a, b, 1)), LAM, B))
        for i, a in enumerate(planner.agents)
        for j, b in enumerate(planner.adversaries)
    }
    n = len(planner.agents)
    maxmin = max(min(L[i, j] for j in range(n)) for i in range(n))
    chosen = next(i for i in range(n) if torch.equal(planner.agents[i], pi.vector().detach()))
    assert min(L[chosen, j] for j in range(n)) == pytest.approx(maxmin, abs=5e-3)
    assert result.diagnostics["line9_L"] == pytest.approx(maxmin, abs=5e-3)
    agent = pi.vector().detach()
    pess = [
        float(rectified(*map(torch.tensor, brute_force(task, model, agent, b, -1)), LAM, B))
        for b in planner.adversaries
    ]
    assert result.diagnostics["line10_L"] == pytest.approx(min(pess), abs=5e-3)
    assert result.hallucination is None
    assert set(result.diagnostics) == set(planner.diagnostic_columns)


def test_the_dp_is_optimistic_over_the_affine_eta_class():
    """J^(o) of the DP is a max over time-varying etas, which contain every affine eta:
    it is at least the gradient-play eta's value (Monte Carlo, on 64 particles)."""
    from gp_rhc.hallucination import CommonNoise, HallucinatedModel
    from gp_rhc.solvers import hallucinated_value

    task = make("rkhs", horizon=4, noise_std=0.02, hazard=0.3, b=B)
    cfg = load_config(TINY, task_options={"horizon": 4, "noise_std": 0.02, "hazard": 0.3, "b": B})
    model = build_model(task, cfg.model, 0)
    Z = task.sample_box(12, torch.Generator().manual_seed(4))
    model.add_data(Z, task.true_difference(Z))
    options = {"points": 3, "state_points": 201, "action_points": 41, "quadrature": 5}
    planner = make_planner(task, cfg.planner.__class__(kind="exact", options=options), None)
    agent, adversary = torch.tensor([0.5, 1.0]), torch.tensor([-1.0, 0.0])
    tables = planner.fine.posterior(model)
    J_r, J_u, _ = planner.values(
        planner.fine, problem(task, model), tables, agent[None], adversary[None], 1
    )
    pi, pibar = agent_policy(task), adversary_policy(task)
    pi.set_vector(agent)
    pibar.set_vector(adversary)
    noise = CommonNoise.draw(task, 64, torch.Generator().manual_seed(0))
    hm = HallucinatedModel(task, model, BETA, noise)
    for g, J in (("J_r", J_r), ("J_u", J_u)):
        est, _ = hallucinated_value(hm, pi, pibar, g, "optimistic", iters=150)
        assert float(J) >= float(est.value) - 3 * est.se - 2e-3


def test_the_exact_planner_refuses_what_it_cannot_solve():
    with pytest.raises(ValueError, match="one state, action and adversary dimension"):
        load_config(TINY, task="pendulum", task_options={}, b=None, planner={"kind": "exact"})
    with pytest.raises(ValueError, match="`planner.policy`"):
        load_config(TINY, planner={"kind": "exact", "policy": "mlp"})
    with pytest.raises(ValueError, match="`points` must be at least 2"):
        load_config(TINY, planner={"kind": "exact", "options": {"points": 1}})


def test_a_run_with_the_exact_planner_records_its_certificate(tmp_path):
    from gp_rhc.metrics import Ledger
    from gp_rhc.runner import run

    options = {"points": 3, "state_points": 21, "action_points": 5}
    cfg = load_config(TINY, planner={"kind": "exact", "options": options}, episodes=2)
    summary = run(cfg, tmp_path / "run")
    rows = Ledger.read(tmp_path / "run" / "episodes.csv")
    for column in ("line9_L", "line10_L", "resolution_gap", "grid_exit"):
        assert all(r[column] not in ("", "nan") for r in rows), column
    # regret is against the best agent of the planner's own (finite) class
    assert summary["oracle_source"] == "planner's class"
    oracle = torch.load(tmp_path / "run" / "oracle.pt", weights_only=False)["policy"]
    theta = torch.cat([oracle["W"].reshape(-1), oracle["c"]])
    planner = make_planner(make("rkhs", horizon=5), cfg.planner, None)
    assert any(torch.equal(theta, row) for row in planner.policy_class)


def test_gradient_plays_solve_error_is_measured_by_the_exact_dp(tmp_path):
    from gp_rhc.metrics import Ledger
    from gp_rhc.runner import run

    small = {"points": 3, "state_points": 21, "action_points": 5, "certify": False}
    cfg = load_config(
        TINY, planner={"options": {"exact_every": 2, "exact_options": small}}, episodes=3
    )
    run(cfg, tmp_path / "run")
    errors = [r["line9_solve_error"] for r in Ledger.read(tmp_path / "run" / "episodes.csv")]
    assert errors[0] == "nan" and errors[2] == "nan" and float(errors[1]) == float(errors[1])
    # the exact planner's own choice has no solve error by its own measure
    task, cfg, model = world()
    planner = make_planner(task, cfg.planner.__class__(kind="exact", options=small), None)
    pi, pibar = agent_policy(task), adversary_policy(task)
    result = planner.plan(problem(task, model), pi, pibar)
    assert planner.line9_score(problem(task, model), pi) == result.diagnostics["line9_L"]


@pytest.mark.parametrize("sense", [1, -1])
def test_range_best_equals_the_best_over_each_range(sense):
    from gp_rhc.planners.exact import RangeBest

    g = torch.Generator().manual_seed(0)
    K, S, M = 5, 37, 40
    W = torch.randn(K, S, generator=g, dtype=torch.float64)
    first = torch.randint(-3, S + 3, (K, M), generator=g)
    last = first + torch.randint(-2, 20, (K, M), generator=g)
    got = RangeBest(K, S, first, last, sense)(W)
    for k in range(K):
        for m in range(M):
            a, b = max(int(first[k, m]), 0), min(int(last[k, m]), S - 1)
            if first[k, m] > last[k, m]:
                assert got[k, m] == (-math.inf if sense > 0 else math.inf)
            else:  # beyond the ends: the end node (the values are constant there)
                a, b = min(a, S - 1), max(b, 0)
                part = W[k, a : b + 1]
                assert got[k, m] == (part.max() if sense > 0 else part.min())


@pytest.mark.parametrize("n", [0, 12, 60])
def test_branch_and_bound_line9_equals_enumerating_every_pair(n):
    """The pruned max-min returns the enumeration's first maximiser and value, also where
    many agents tie (n = 0: the prior)."""
    task = make("rkhs", horizon=4, hazard=0.3, b=B)
    cfg = load_config(TINY, task_options={"horizon": 4, "hazard": 0.3, "b": B})
    model = build_model(task, cfg.model, 0)
    if n:
        Z = task.sample_box(n, torch.Generator().manual_seed(n))
        model.add_data(Z, task.true_difference(Z))
    options = {"points": 5, "state_points": 21, "action_points": 5, "certify": False}
    planner = make_planner(task, cfg.planner.__class__(kind="exact", options=options), None)
    for name in ("rhc_ucrl", "rh_ucrl", "nominal"):  # nominal: one adversary, the centre
        p = problem(task, model, name)
        tables = planner.fine.posterior(model)
        worst, _, exits = planner.line9_values(planner.fine, p, tables, planner.agents)
        i, value, exit9, pairs = planner.line9_argmax(planner.fine, p, tables, batch=2)
        assert i == int(worst.argmax())
        assert value == float(worst[i]) and exit9 == float(exits[i])
        assert pairs <= len(planner.agents) * len(planner.adversaries)
