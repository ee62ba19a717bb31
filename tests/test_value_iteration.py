"""Value iteration on the Pendulum grid against brute force over every action sequence.

On a short horizon with a few action levels the game max_a min_abar can be solved
exactly by enumerating the tree on the true f (no grid); the grid's values must agree up
to interpolation (bilinear on a 256 x 256 grid: below 0.01 here for the sharp sigmoid
utility, far less for the reward), and a policy's rollout against a fixed adversary can
never beat that adversary's value.
"""

import itertools
import math

import pytest
import torch

from gp_rhc.envs import make
from gp_rhc.envs.pendulum import angle_normalize
from gp_rhc.hallucination import CommonNoise, rollout_sums, true_step
from gp_rhc.policies import adversary_policy
from gp_rhc.value_iteration import (
    feasibility_verdict,
    fixed_adversary_value,
    game_value,
    speed_adversary,
    tightest_speed_adversary,
)

H = 3
STARTS = torch.tensor(
    [[0.3, 0.5], [-0.6, -2.0], [0.45, -0.2], [0.5, 1.5], [2.5, 1.0], [-2.0, 7.9]],
    dtype=torch.float64,
)
TORQUES = torch.linspace(-2.0, 2.0, 3, dtype=torch.float64)
PUSHES = torch.cartesian_prod(*[torch.tensor([-1.0, 1.0], dtype=torch.float64)] * 2)


@pytest.fixture(scope="module")
def task():
    return make("pendulum", variant="paper_code", smooth_cost=True)


def stage(task, objective):
    return task.u if objective == "J_u" else task.r


def game_tree(task, s, h, objective):
    """max_a min_abar [g + V(f)] by enumeration on the true f (s [1, 2])."""
    if h == H:
        return 0.0
    g = stage(task, objective)
    best = -math.inf
    for a in TORQUES:
        a = a.reshape(1, 1)
        worst = math.inf
        for abar in PUSHES:
            abar = abar.reshape(1, 2)
            value = float(g(s, a, abar)[0]) + game_tree(task, task.f(s, a, abar), h + 1, objective)
            worst = min(worst, value)
        best = max(best, worst)
    return best


@pytest.mark.parametrize("objective,tol", [("J_u", 0.01), ("J_r", 1e-3)])
def test_the_game_value_matches_the_enumerated_game_tree(task, objective, tol):
    v = game_value(task, objective, 256, 256, torques=3, adversary_levels=2, horizon=H)
    got = v.at(STARTS)
    want = torch.tensor([game_tree(task, s[None], 0, objective) for s in STARTS])
    assert (got - want).abs().max() < tol


def test_the_adversary_lowers_the_game_value_where_it_can_push_the_pendulum_out(task):
    v = game_value(task, "J_u", 256, 256, torques=3, adversary_levels=2, horizon=H)
    calm = fixed_adversary_value(task, speed_adversary(task), "J_u", 256, 256, 3, horizon=H)
    # at |th| = 0.45 moving out, two pushes of 0.05 leave the band: the game loses utility
    s = torch.tensor([[0.45, 1.0]], dtype=torch.float64)
    assert float(v.at(s)[0]) < float(calm.at(s)[0]) - 0.3


def test_a_fixed_adversary_value_is_the_best_action_sequence(task):
    adv = speed_adversary(task, weight=-10.0)
    levels = torch.linspace(-2.0, 2.0, 5, dtype=torch.float64)
    v = fixed_adversary_value(task, adv, "J_u", 256, 256, torques=5, horizon=H)
    for s0 in STARTS:
        best = -math.inf
        for seq in itertools.product(levels.tolist(), repeat=H):  # open loop = closed loop
            s, total = s0[None], 0.0
            for a in seq:
                a = torch.tensor([[a]], dtype=torch.float64)
                abar = adv(s).detach()
                total += float(task.u(s, a, abar)[0])
                s = task.f(s, a, abar)
            best = max(best, total)
        assert abs(float(v.at(s0[None])[0]) - best) < 0.01


def swing_up(s):
    """A hand-written controller: PD near the top, pumping with the motion below."""
    w, v = angle_normalize(s[..., 0]), s[..., 1]
    near = (-10 * w - 2 * v).clamp(-2.0, 2.0)
    return torch.where(w.abs() < 1.0, near, 2.0 * torch.sign(v + 1e-9))[..., None]


def test_no_policy_beats_the_fixed_adversary_value():
    """50-step rollouts of a swing-up controller against the adversary stay below the
    value from every start, and reach it where holding the top is all there is to do."""
    task = make("pendulum", variant="paper_code", smooth_cost=True, horizon=50, b=10.0)
    adv = speed_adversary(task, weight=-10.0)
    v = fixed_adversary_value(task, adv, "J_u", 128, 128)
    noise = CommonNoise.draw(task, 64, torch.Generator().manual_seed(3))
    with torch.no_grad():
        _, J_u = rollout_sums(task, swing_up, adv, true_step(task, noise), noise)
    gap = v.at(noise.s0) - J_u
    assert gap.min() > -0.05 and gap.min() < 0.05 and float(J_u.mean()) > 10.0


def test_the_mean_over_starts_is_the_midpoint_rule(task):
    v = game_value(task, "J_r", 32, 32, torques=3, adversary_levels=2, horizon=2)
    starts = task.initial_state(200_000, torch.Generator().manual_seed(0))
    assert abs(v.expected(task) - float(v.at(starts).mean())) < 0.01


def test_what_the_grid_cannot_represent_is_refused(task):
    with pytest.raises(ValueError, match="Pendulum"):
        game_value(make("linear"), horizon=1)
    with pytest.raises(ValueError, match="noise_std"):
        game_value(make("pendulum"), horizon=1)
    with pytest.raises(ValueError, match="2 pi"):
        angle_push = adversary_policy(task)
        with torch.no_grad():
            angle_push.W.fill_(1.0)
        fixed_adversary_value(task, angle_push, horizon=1)
    with pytest.raises(ValueError, match="objective"):
        game_value(task, "J", 8, 8, horizon=1)
    with pytest.raises(ValueError, match="adversary_levels"):
        game_value(task, "J_u", 8, 8, adversary_levels=1, horizon=1)


@pytest.mark.parametrize(
    "b,word", [(19.0, "is feasible"), (21.0, "infeasible in every"), (20.5, "open")]
)
def test_the_verdict_reads_the_bracket(b, word):
    assert word in feasibility_verdict(b, game_u=20.0, upper_u=20.8)


def test_a_speed_adversary_takes_one_weight_and_bias_per_component(task):
    adv = speed_adversary(task, weight=[2.0, -3.0], bias=[0.5, 0.0])
    s = torch.tensor([[1.0, 0.25], [-4.0, -1.0]], dtype=torch.float64)  # the angle is unused
    want = torch.stack([torch.tanh(2.0 * s[:, 1] + 0.5), torch.tanh(-3.0 * s[:, 1])], -1)
    torch.testing.assert_close(adv(s).detach(), want)


def test_the_tightest_speed_adversary_beats_every_member_of_its_grid(task):
    weights, horizon = (-1.0, 0.0, 1.0), 10
    adv, v = tightest_speed_adversary(task, "J_u", 32, weights, 30, horizon=horizon)
    again = fixed_adversary_value(task, adv, "J_u", 32, 32, horizon=horizon).expected(task)
    assert again == pytest.approx(v, abs=1e-12)  # the value returned is the adversary's
    grid = [
        fixed_adversary_value(
            task, speed_adversary(task, [w0, w1]), "J_u", 32, 32, horizon=horizon
        ).expected(task)
        for w0 in weights
        for w1 in weights
    ]
    assert v < min(grid) - 0.01  # Nelder-Mead improved on the best member (1.479 < 1.499)
