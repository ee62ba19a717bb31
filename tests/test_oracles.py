"""Ground-truth oracles against exact grid solutions (noise-free tasks: J is exact).

Tolerances: best responses within 0.01 of the grid minimum (grid step 0.1 in the
adversary's parameter, |d tanh| <= 0.1 per step); the oracle's robust reward within 0.05
of the grid's pi* (grid optimum interior; grid step 0.075 in one parameter, 0.4 in two).
"""

import copy

import pytest
import torch

from gp_rhc.envs import make
from gp_rhc.hallucination import CommonNoise, Estimate
from gp_rhc.oracles import Oracle, best_of_solves, grid_solution, oracle_pi_star, parameter_grid
from gp_rhc.policies import adversary_policy, agent_policy
from gp_rhc.solvers import best_response

ADV_GRID = torch.linspace(-6, 6, 121)


def setting(name, agent_features, **overrides):
    task = make(name, noise_std=0.0, **overrides)
    pi = agent_policy(task, features=agent_features)
    adv = adversary_policy(task, features=[])  # a constant push: one parameter
    noise = CommonNoise.draw(task, 1, torch.Generator().manual_seed(0))
    return task, pi, adv, noise


@pytest.mark.parametrize("name", ["linear", "misaligned", "rkhs"])
@pytest.mark.parametrize("objective", ["J_r", "J_u"])
def test_best_response_matches_the_grid(name, objective):
    task, pi, adv, noise = setting(name, [0])
    pi.randomize(torch.Generator().manual_seed(1), scale=1.0)
    est, _ = best_response(task, pi, adv, objective, noise)
    grid = grid_solution(task, pi, adv, pi.vector()[None], parameter_grid(adv, ADV_GRID), noise)
    J = grid.J_r if objective == "J_r" else grid.J_u
    print(f"{name} {objective}: gradient {float(est.value):.4f}, grid {float(J.min()):.4f}")
    assert float(est.value) == pytest.approx(float(J.min()), abs=0.01)


def test_oracle_matches_the_grid_on_the_rkhs_world():
    task, pi, adv, noise = setting("rkhs", [])
    b = 4.49
    grid = grid_solution(
        task,
        pi,
        adv,
        parameter_grid(pi, torch.linspace(-6, 6, 161)),
        parameter_grid(adv, ADV_GRID),
        noise,
    )
    i, R_grid, U_grid, feasible = grid.oracle(b)
    assert feasible and abs(float(grid.agent_thetas[i, 0])) < 5  # interior optimum
    oracle = oracle_pi_star(task, pi, adv, b, noise)
    print(
        f"rkhs: grid R* {R_grid:.4f} (U {U_grid:.4f}), gradient R "
        f"{float(oracle.robust_reward.value):.4f} (U {float(oracle.robust_utility.value):.4f})"
    )
    assert oracle.feasible
    assert float(oracle.robust_reward.value) == pytest.approx(R_grid, abs=0.05)


def test_oracle_with_two_agent_parameters_reaches_the_grid_optimum():
    task, pi, adv, noise = setting("linear", [0], horizon=15, b=0.0)
    b = 12.0
    grid = grid_solution(
        task,
        pi,
        adv,
        parameter_grid(pi, torch.linspace(-12, 12, 61)),
        parameter_grid(adv, ADV_GRID),
        noise,
    )
    i, R_grid, _, feasible = grid.oracle(b)
    assert feasible and float(grid.robust_reward.max()) > R_grid + 0.5  # the constraint binds
    assert grid.agent_thetas[i].abs().max() < 12  # interior optimum
    oracle = oracle_pi_star(task, pi, adv, b, noise)
    print(f"linear: grid R* {R_grid:.4f}, gradient R {float(oracle.robust_reward.value):.4f}")
    assert oracle.feasible
    assert float(oracle.robust_reward.value) == pytest.approx(R_grid, abs=0.05)


def test_misaligned_task_needs_two_adversaries_at_the_oracle():
    """At the oracle's policy the reward-worst and utility-worst adversaries differ."""
    task, pi, adv, noise = setting("misaligned", [0], horizon=15, b=0.0)
    oracle = oracle_pi_star(task, pi, adv, 12.0, noise, iters=60, restarts=8)
    grid = grid_solution(
        task, pi, adv, oracle.policy.vector()[None], parameter_grid(adv, ADV_GRID), noise
    )
    push_r = float(ADV_GRID[grid.J_r[0].argmin()])
    push_u = float(ADV_GRID[grid.J_u[0].argmin()])
    assert push_r < 0 < push_u


def test_oracle_bad_input():
    task, pi, adv, noise = setting("rkhs", [])
    with pytest.raises(ValueError, match=r"`b` must be a finite number in \[0.0, 10.0\]"):
        oracle_pi_star(task, pi, adv, 11.0, noise)
    with pytest.raises(ValueError, match="grid solutions are for 1-2 parameter classes"):
        parameter_grid(agent_policy(make("linear")), ADV_GRID)


def binding_world():
    """The 3-step RKHS world where b = 0.4 binds, on 4 noise sequences, with its exact grid
    solution (robust reward 1.66; the unconstrained optimum 1.86): (task, noise, agent,
    adversary, grid pi*)."""
    task = make("rkhs", horizon=3, noise_std=0.0, hazard=0.3, b=0.4)
    noise = CommonNoise.draw(task, 4, torch.Generator().manual_seed(0))
    pol, adv = agent_policy(task), adversary_policy(task)
    grid = oracle_pi_star(task, pol, adv, 0.4, noise, iters=1, restarts=1, grid_points=17)
    assert grid.source == "grid" and grid.feasible
    assert grid.unconstrained_reward > float(grid.robust_reward.value) + 0.15  # binding
    return task, noise, pol, adv, grid


def test_es_oracle_candidates_reach_the_exact_grid_solution_of_a_binding_world():
    """Known answer: on a 3-step RKHS world where the constraint binds (b = 0.4: the
    grid's pi* has robust reward 1.66, the unconstrained optimum 1.86), the candidates of
    evolution strategies on the true f, scored by the same best responses, are feasible
    and within 0.01 of the exact grid solution's robust reward (seed 1; a local method:
    seed 0 stops at 1.59)."""
    from gp_rhc.oracles import _with_vector, es_candidates, score_candidates

    task, noise, pol, adv, grid = binding_world()
    gen = torch.Generator().manual_seed(1)
    thetas = es_candidates(task, pol, adv, 0.4, noise, 5.0, 50, generator=gen)
    es = score_candidates(
        task, [_with_vector(pol, th) for th in thetas], adv, 0.4, noise, None, 4, torch.Generator()
    )
    assert es.feasible
    assert abs(float(es.robust_reward.value) - float(grid.robust_reward.value)) < 0.01


def test_best_of_solves_rescores_the_answers_and_ignores_their_own_values():
    """Three planted solves of the binding linear world whose own values lie: the best of
    them is the feasible answer of largest robust reward on the grid (agent gain -12,
    robust J_r 1.711), not the answer recorded best (gain -10, bias 2: robust J_r 3.44
    but J_u 9.68 < b), nor the feasible one recorded second (gain -4: J_r 1.477)."""
    task, pi, adv, noise = setting("linear", [0], horizon=15, b=0.0)
    b = 12.0
    thetas = torch.tensor([[-10.0, 2.0], [-4.0, 0.0], [-12.0, 0.0]], dtype=torch.float64)
    grid = grid_solution(task, pi, adv, thetas, parameter_grid(adv, ADV_GRID), noise)
    R, U = grid.robust_reward, grid.robust_utility
    assert U[0] < b <= U[1] and U[2] >= b and R[2] > R[1] + 0.2 and R[0] > R[2]
    solves = []
    for theta, recorded, candidates in zip(thetas, (100.0, 50.0, 0.0), (3, 4, 5), strict=True):
        policy = copy.deepcopy(pi)
        policy.set_vector(theta)
        value = Estimate(torch.tensor(recorded, dtype=torch.float64), 0.0)
        solves.append(Oracle(policy, value, value, True, b, candidates=candidates))
    best = best_of_solves(task, solves, ["planted C", "planted B", "planted A"], adv, b, noise)
    assert best.source == "planted A" and torch.equal(best.policy.vector(), thetas[2])
    assert best.feasible
    assert float(best.robust_reward.value) == pytest.approx(float(R[2]), abs=0.01)
    assert float(best.robust_utility.value) == pytest.approx(float(U[2]), abs=0.01)
    assert best.candidates == 12


def test_the_mean_model_task_steps_by_the_gp_mean_and_keeps_the_rest():
    """Where the GP interpolates noise-free data of the true f, the twin's f equals the
    true f at the data (to the GP's noise); away from the data it is the GP's own guess,
    not the true f; reward and utility are the task's."""
    from gp_rhc.oracles import mean_model_task
    from tests.test_exact_planner import world

    task, _, model = world()
    twin = mean_model_task(task, model)
    g = torch.Generator().manual_seed(3)  # world()'s own 12 data points
    Z = task.sample_box(12, g)
    s, a, abar = task.split(Z)
    assert torch.allclose(twin.f(s, a, abar), task.f(s, a, abar), atol=1e-3)
    far = task.sample_box(50, torch.Generator().manual_seed(11))
    s, a, abar = task.split(far)
    assert (twin.f(s, a, abar) - task.f(s, a, abar)).abs().max() > 1e-2
    assert torch.equal(twin.r(s, a, abar), task.r(s, a, abar))


def test_polish_margin_keeps_robust_utility_standard_errors_above_a_binding_b():
    """The binding 3-step RKHS world with noise (std 0.2, 16 sequences, b = 0.4): without
    a margin the polish ends on b (robust J_u within 2 se of it); with margin 2 its answer
    keeps J_u - 2 se >= b on the polish noise, and its flag is plain feasibility."""
    from gp_rhc.oracles import polish_pi_star, score_candidates

    task = make("rkhs", horizon=3, noise_std=0.2, hazard=0.3, b=0.4)
    noise = CommonNoise.draw(task, 16, torch.Generator().manual_seed(0))
    pol, adv = agent_policy(task), adversary_policy(task)
    ends = {}
    for margin in (0.0, 2.0):
        gen = torch.Generator().manual_seed(0)
        start = score_candidates(task, [pol], adv, 0.4, noise, ["zero"], 4, gen)
        ends[margin] = polish_pi_star(
            task, start, adv, noise, 6, br_iters=50, generator=gen, margin=margin
        )
    u0, se0 = float(ends[0.0].robust_utility.value), ends[0.0].robust_utility.se
    u2, se2 = float(ends[2.0].robust_utility.value), ends[2.0].robust_utility.se
    assert ends[0.0].feasible and 0.4 <= u0 < 0.4 + 2 * se0  # on b, by the polish draw
    assert ends[2.0].feasible and u2 - 2 * se2 >= 0.4
    # the margin-free answer, not feasible by the margin, is still flagged feasible
    again = polish_pi_star(task, ends[0.0], adv, noise, 0, br_iters=50, margin=2.0)
    assert again.feasible and float(again.robust_utility.value) < 0.4 + 2 * se0
    with pytest.raises(ValueError, match="margin"):
        score_candidates(task, [pol], adv, 0.4, noise, margin=-1.0)


def test_polish_climbs_from_an_infeasible_start_to_the_exact_grid_solution():
    """Known answer: the binding 3-step RKHS world of the test above (b = 0.4: the grid's
    pi* has robust reward 1.66, the unconstrained optimum 1.86). From the zero agent,
    robustly infeasible (robust J_u 0.26), the polish (local search on the ledger's robust
    objective) ends feasible and within 0.02 of the exact grid solution's robust reward."""
    from gp_rhc.oracles import polish_pi_star, score_candidates

    task, noise, pol, adv, grid = binding_world()
    gen = torch.Generator().manual_seed(0)
    start = score_candidates(task, [pol], adv, 0.4, noise, ["zero"], 4, gen)
    assert not start.feasible
    polished = polish_pi_star(task, start, adv, noise, 12, br_iters=50, generator=gen)
    print(
        f"start {float(start.robust_reward.value):.4f} / {float(start.robust_utility.value):.4f}"
        f", polished {float(polished.robust_reward.value):.4f} / "
        f"{float(polished.robust_utility.value):.4f}, grid {float(grid.robust_reward.value):.4f}"
    )
    assert polished.feasible and polished.source == "zero, polished"
    assert abs(float(polished.robust_reward.value) - float(grid.robust_reward.value)) < 0.02
    assert 0 < polished.candidates - start.candidates <= 12 * 16
