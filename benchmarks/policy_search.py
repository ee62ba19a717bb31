"""Policy search on the paper-code Pendulum's true f: evolution strategies vs autograd.

The problem a swing-up planner (issue 15) and the oracle both have to solve, with the GP
out of the picture: maximise J_r - lam [b - J_u]_+ (eqn:surrogate, lam = 50, b = 140) over
an RBF policy (100 centres, periodic in the angle; ``policies.rbf_options``) on the true
f of Pendulum-v1, 200 steps, the adversary at the centre of its box, the cost 1[|th| >
0.5] smoothed by a sigmoid of temperature 0.05 (``smooth_cost = true``), on 32 fixed
random starts (common random numbers). Both optimisers start from the same parameters,
get the same wall time, and report their best iterate:

- ``gradient``: Adam on the autograd gradient of the objective (what gradient play does
  for the agent);
- ``es``: antithetic evolution strategies (``gp_rhc.evolution.es_maximise``, 16 pairs);
- ``es, GP mean``: the same ES on the mean of an exact GP (``rbf_angles``, the
  evolution config's hyperparameters) fitted to ``MODEL_EPISODES`` episodes of uniformly
  random torques and pushes from random starts (1,000 true transitions), the greedy
  planner's model, on ``MODEL_STARTS`` of the training starts (the evolution config's
  8 particles: each step reads kernel rows of all 1,000 points): is the GP's mean good
  enough for a swing-up found in it to work on the true f? Its "best L" is the best
  iterate's value on the true f (all training starts).

The best iterate is scored on 64 held-out starts in the published code's units (logged
reward, 20 * sum(-c / 50); logged cost, steps with |th| > 0.5; published runs plateau at
about -60 and 26). The closing line is the ratio of the two objective improvements per
second. Run: ``python benchmarks/policy_search.py [seconds]`` (default 200 s per
optimiser, about 7 minutes in all).
"""

from __future__ import annotations

import sys
import time

import torch

from gp_rhc.envs import make
from gp_rhc.evolution import es_maximise, rectified_objective
from gp_rhc.hallucination import CommonNoise, HallucinatedModel, rollout_path, true_step
from gp_rhc.models.exact import ExactGPModel
from gp_rhc.models.planning import SubsetPosterior
from gp_rhc.policies import adversary_policy, agent_policy, eta_policy

LAM, B, STARTS, HELD_OUT, MODEL_EPISODES, MODEL_STARTS = 50.0, 140.0, 32, 64, 5, 8


def adam_ascent(objective, theta, seconds: float, lr: float = 0.03):
    """Adam on the autograd gradient of ``objective`` at one parameter vector; the best
    iterate seen, its value, and the iterations done in ``seconds``."""
    theta = theta.clone().requires_grad_(True)
    opt = torch.optim.Adam([theta], lr=lr, maximize=True)
    best, best_value, it, t0 = theta.detach().clone(), -float("inf"), 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        value = objective(theta[None])[0]
        if float(value.detach()) > best_value:
            best, best_value = theta.detach().clone(), float(value.detach())
        opt.zero_grad()
        value.backward()
        torch.nn.utils.clip_grad_norm_([theta], 10.0)
        opt.step()
        it += 1
    return best, best_value, it


def random_data_model(task, episodes: int, g: torch.Generator) -> ExactGPModel:
    """The exact GP (``rbf_angles``, lengthscale 1, outputscale 0.25, noise 1e-4) of
    ``episodes`` true episodes under uniformly random torques and pushes."""
    s = task.initial_state(episodes, g)
    Z, Y = [], []
    for _ in range(task.horizon):
        _, a, abar = task.split(task.sample_box(episodes, g))  # uniform on the boxes
        nxt = task.f(s, a, abar)
        Z.append(torch.cat([s, a, abar], -1))
        Y.append(nxt - s)
        s = nxt
    model = ExactGPModel(
        task.input_dim, task.state_dim, "rbf_angles", 1.0, 0.25, 1e-4, angles=task.angles
    )
    model.set_data(torch.cat(Z), torch.cat(Y))
    return model


def held_out(task, policy, adversary, theta) -> tuple[float, float]:
    """Logged reward and cost of the policy at ``theta`` on the held-out starts."""
    policy.set_vector(theta)
    noise = CommonNoise.draw(task, HELD_OUT, torch.Generator().manual_seed(99))
    with torch.no_grad():
        path = rollout_path(task, policy, adversary, true_step(task, noise), noise)
    logged = task.logged(path)
    return logged["logged_reward"], logged["logged_cost"]


def main(seconds: float) -> None:
    torch.set_num_threads(1)
    task = make("pendulum", variant="paper_code", smooth_cost=True)
    g = torch.Generator().manual_seed(0)
    policy, adversary = agent_policy(task, "rbf").randomize(g, 0.3), adversary_policy(task)
    for p in adversary.parameters():
        p.requires_grad_(False)
    noise = CommonNoise.draw(task, STARTS, g)
    objective = rectified_objective(
        task, policy, adversary, lambda nz: true_step(task, nz), noise, LAM, B
    )
    theta0 = policy.vector()
    with torch.no_grad():
        start = float(objective(theta0[None])[0])
    rows = {}
    t0 = time.perf_counter()
    best, value, iters = adam_ascent(objective, theta0, seconds)
    rows["gradient"] = (iters, time.perf_counter() - t0, value, best)
    res = es_maximise(objective, theta0, 10**9, g, pairs=16, seconds=seconds)
    rows["es"] = (res.iterations, res.seconds, res.value, res.theta)
    posterior = SubsetPosterior(random_data_model(task, MODEL_EPISODES, g), 64)
    few = CommonNoise(noise.s0[:MODEL_STARTS], noise.steps[:MODEL_STARTS])
    greedy = HallucinatedModel(task, posterior, 1.0, few, mean_only=True)  # s' = s + mu
    eta = eta_policy(task)  # read, but multiplied by beta = 0

    def mean_step(nz: CommonNoise):
        return greedy.step(eta, nz)

    in_model = rectified_objective(task, policy, adversary, mean_step, few, LAM, B)
    res = es_maximise(in_model, theta0, 10**9, g, pairs=16, seconds=seconds)
    with torch.no_grad():
        on_f = float(objective(res.theta[None])[0])
    rows["es, GP mean"] = (res.iterations, res.seconds, on_f, res.theta)
    print(f"start: L = {start:.1f} on the {STARTS} training starts; {seconds:.0f} s each\n")
    print(
        "| optimiser | iterations | seconds | best L | L gain / s "
        "| held-out logged reward | held-out logged cost |"
    )
    print("|---|---|---|---|---|---|---|")
    gain = {}
    for name, (it, secs, val, theta) in rows.items():
        gain[name] = (val - start) / secs
        reward, cost = held_out(task, policy, adversary, theta)
        cells = [name, it, f"{secs:.0f}", f"{val:.1f}", f"{gain[name]:.2f}"]
        cells += [f"{reward:.1f}", f"{cost:.1f}"]
        print("| " + " | ".join(map(str, cells)) + " |")
    ratio = gain["es"] / gain["gradient"] if gain["gradient"] > 0 else float("inf")
    print(f"\nes_vs_gradient_gain_per_second={ratio:.2f}")
    print(f"gp_mean_vs_true_f_gain_per_second={gain['es, GP mean'] / gain['es']:.2f}")


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 200.0)
