"""One episode's planning on the 200-step paper-code Pendulum at n = 2,000: time and gain.

Issue 15's target: lines 9 and 10 of one episode in at most 60 s on one core with the GP
holding n = 2,000 transitions. The data: ten 200-step episodes of the true f under
uniformly random actions and adversary actions (trajectory data, as a run collects it).
The GP and the algorithm are those of ``experiments/pendulum_paper_code/evolution.toml``
(RBF GP, lengthscale 1, outputscale 0.25, noise 1e-4, beta = 1, lam = 50, b = 140, 8
particles, an RBF agent from zero parameters). Planners, each from the same start and
seed:

- ``gradient``: gradient play (``planner.kind = "gradient"``, ``iters`` steps per line);
- ``evolution, exact``: the evolution planner on the exact posterior;
- ``evolution, subset variance``: on the subset posterior (exact mean, the variance of
  at most 256 points; theory/README.md choice 50);
- ``evolution, subset mean``: the mean from the same subset too, its certified error
  folded into the width (choice 52).

Slow rows are run for a few line-9 rounds and their episode time projected to the
config's 40 rounds (line 9's time per round x 40, plus line 10); the subset-mean row runs
all 40 rounds. Every final agent is scored by one common scorer: line 9's L^(o) on the
**exact** posterior against that planner's own final adversary and line-9 etas (so a
wider planning set cannot inflate its own score), and the gain is that score minus the
same score at the start. The subset-mean row also reports its bound c and the measured
max |mu_S - mu| / sigma_S on the states of two held-out true episodes. The closing lines
are the ratios of gain per second, each evolution row over gradient play.

Run: ``python benchmarks/planning_time.py [n] [rounds of the slow rows]`` (defaults
2000 and 4; about 25 minutes on a shared core).
"""

from __future__ import annotations

import sys
import time
from types import SimpleNamespace

import torch

from gp_rhc.algorithms.variants import variant
from gp_rhc.config import PlannerConfig
from gp_rhc.envs import make
from gp_rhc.evolution import hallucinated_objective
from gp_rhc.hallucination import CommonNoise, HallucinatedModel
from gp_rhc.models import ExactGPModel
from gp_rhc.models.planning import SubsetPosterior
from gp_rhc.planners import PlanningProblem, make_planner
from gp_rhc.policies import adversary_policy, agent_policy
from gp_rhc.solvers import line9

LAM, B, BETA, ROUNDS, ITERS = 50.0, 140.0, 1.0, 40, 10  # ITERS: gradient steps per line


def transitions(task, episodes: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Inputs (s, a, abar) [N, 5] and differences s' - s [N, 2] of random-action episodes."""
    g = torch.Generator().manual_seed(seed)
    Z, Y = [], []
    for _ in range(episodes):
        s = task.initial_state(1, g)
        for _ in range(task.horizon):
            a = torch.rand(1, 1, generator=g, dtype=torch.float64) * 4 - 2
            abar = torch.rand(1, 2, generator=g, dtype=torch.float64) * 2 - 1
            s_next = task.f(s, a, abar)
            Z.append(torch.cat([s, a, abar], -1))
            Y.append(s_next - s)
            s = s_next
    return torch.cat(Z), torch.cat(Y)


def exact_score(task, model, result, seed: int = 7) -> float:
    """Line 9's L^(o) of ``result``'s agent on the exact posterior, against its own final
    adversary and line-9 etas, on 8 fixed noise draws."""
    noise = CommonNoise.draw(task, 8, torch.Generator().manual_seed(seed))
    hm = HallucinatedModel(task, model, BETA, noise)
    etas = result.hallucination["line9"]
    program = line9(LAM, B)
    objective = hallucinated_objective(
        hm, result.policy, result.adversary, etas["eta_r"], etas["eta_u"], program
    )
    with torch.no_grad():
        return float(objective(result.policy.vector()[None])[0])


def plan_once(task, model, kind: str, options: dict):
    """One planner's solve from zero parameters; the result and its wall time."""
    config = PlannerConfig(kind=kind, iters=ITERS, particles=8, policy="rbf", options=options)
    planner = make_planner(task, config, torch.Generator().manual_seed(0))
    problem = PlanningProblem(
        task, model, BETA, LAM, B, variant("rhc_ucrl"), torch.Generator().manual_seed(1)
    )
    agent, adversary = agent_policy(task, "rbf"), adversary_policy(task)
    t0 = time.perf_counter()
    result = planner.plan(problem, agent, adversary)
    return result, time.perf_counter() - t0


def main(n: int, slow_rounds: int) -> None:
    torch.set_num_threads(1)
    task = make("pendulum", variant="paper_code", smooth_cost=True)
    if n < task.horizon:
        raise SystemExit(f"n = {n}: the data are whole episodes, give n >= {task.horizon}")
    Z, Y = transitions(task, n // task.horizon, seed=0)
    model = ExactGPModel(5, 2, lengthscale=1.0, outputscale=0.25, noise=1e-4)
    model.set_data(Z, Y)
    evolution = {"pairs": 8, "inner_iters": 2}
    subset = {"subset_size": 256, **evolution}
    rows = [
        ("gradient (exact)", "gradient", {}),
        ("evolution, exact", "evolution", {"rounds": slow_rounds, **evolution}),
        ("evolution, subset variance", "evolution", {"rounds": slow_rounds, **subset}),
        ("evolution, subset mean", "evolution", {"rounds": ROUNDS, "subset_mean": True, **subset}),
    ]
    start = SimpleNamespace(  # the common start: zero agent, centred adversary, the etas'
        policy=agent_policy(task, "rbf"),
        adversary=adversary_policy(task),
        hallucination=make_planner(
            task, PlannerConfig(policy="rbf"), torch.Generator().manual_seed(0)
        ).hallucination(),
    )
    start_score = exact_score(task, model, start)
    print(f"n = {model.n}; start: exact L^(o) = {start_score:.1f}\n")
    print(
        "| planner | rounds run | line 9 s/round | episode s (40 rounds) | exact L^(o) | gain/s |"
    )
    print("|---|---|---|---|---|---|")
    gains = {}
    for label, kind, options in rows:
        rounds = options.get("rounds", 0)
        result, seconds = plan_once(task, model, kind, options)
        d = result.diagnostics
        score = exact_score(task, model, result)
        if kind == "evolution":
            per_round = d["line9_seconds"] / max(rounds, 1)
            episode = seconds + per_round * (ROUNDS - rounds)
            shown = f"{episode:.0f}" + (" (projected)" if rounds < ROUNDS else " (measured)")
            rounds_cell, round_cell = str(rounds), f"{per_round:.2f}"
        else:
            shown, rounds_cell, round_cell = f"{seconds:.0f} (measured)", f"{ITERS} iters", "-"
        gains[label] = (score - start_score) / seconds
        print(
            f"| {label} | {rounds_cell} | {round_cell} | {shown} | {score:.1f} | "
            f"{gains[label]:.2f} |"
        )
    Zq, _ = transitions(task, 2, seed=1)
    view = SubsetPosterior(model, 256, 1e-3, mean=True)  # beta = 0: sigma_S unscaled
    mu, _ = model.predict(Zq)
    mu_s, sd_s = view.predict(Zq)
    print(
        f"\nsubset: |S| = {len(view.subset)}, variance left {view.variance_left:.4f}, "
        f"mean bound c = {view.mean_bound:.4f}; on 400 held-out states max |mu_S - mu| = "
        f"{float((mu_s - mu).abs().max()):.2e}, max |mu_S - mu| / sigma_S = "
        f"{float(((mu_s - mu).abs() / sd_s).max()):.4f}"
    )
    for label in ("evolution, exact", "evolution, subset variance", "evolution, subset mean"):
        name = label.replace("evolution, ", "").replace(" ", "_")
        ratio = gains[label] / gains["gradient (exact)"]
        print(f"evolution_{name}_vs_gradient_gain_per_second={ratio:.2f}")


if __name__ == "__main__":
    args = sys.argv[1:]
    main(int(args[0]) if args else 2000, int(args[1]) if len(args) > 1 else 4)
