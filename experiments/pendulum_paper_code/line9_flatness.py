"""Is line 9's optimistic objective flat in the agent? A probe of a finished run.

From a run's ``checkpoint.pt`` (the model on all its data, the planner's etas, the final
agent pi and adversary pibar), line 9's objective L^(o)(pi', pibar, eta_r, eta_u) of
eqn:opt_def is evaluated for several agents pi' on one draw of 8 common-noise particles:
the run's planned agent, the zero agent (no torque: the RBF policy's parameters at 0) and
six random agents (parameters N(0, 0.3^2)), on the posterior the planner plans on (the
subset posterior of the evolution config), with the run's beta and with beta = 0 (the
mean model). If the planned, zero and random agents score alike with the run's beta, the
hallucinated control does the work and line 9 cannot tell agents apart.

Then the planned agent alone, with each beta: its value on 10 further draws of 8 starts
(median, min, max: how much one plan's draw decides) and on one draw of 200 (the
expectation line 9 stands for). With the run's beta it should be at least the beta = 0
value, since eta = 0 is among the etas (eqn:opt_def); below it, the planner's etas are
not optimistic (theory/README.md, choice 58).

Run: ``python experiments/pendulum_paper_code/line9_flatness.py RESULTS_FOLDER``
(under a minute at n = 2,000 on one core).
"""

from __future__ import annotations

import sys

import torch

from gp_rhc.evolution import hallucinated_objective
from gp_rhc.hallucination import CommonNoise, HallucinatedModel
from gp_rhc.planners import PlanningProblem


def main(folder: str) -> None:
    torch.set_num_threads(1)
    algo = torch.load(f"{folder}/checkpoint.pt", weights_only=False)["algorithm"]
    planner = algo.planner
    g = torch.Generator().manual_seed(5)
    problem = PlanningProblem(
        algo.task, algo.model, algo.beta, algo.weight, algo.b, algo.variant, g
    )
    posterior = planner.posterior(problem)
    noise = CommonNoise.draw(algo.task, 8, g)
    etas = planner.etas["line9"]
    program, opponent = planner.line9_program(problem, algo.adversary)
    theta = algo.policy.vector()
    draws = torch.Generator().manual_seed(3)
    agents = torch.stack(
        [theta, torch.zeros_like(theta)]
        + [0.3 * torch.randn(theta.shape, generator=draws, dtype=theta.dtype) for _ in range(6)]
    )
    print(f"{folder}: n = {algo.model.n}, beta = {algo.beta}, lam = {algo.weight}")
    for beta in (algo.beta, 0.0):
        hm = HallucinatedModel(algo.task, posterior, beta, noise, mean_only=beta == 0.0)
        objective = hallucinated_objective(
            hm, algo.policy, opponent, etas["eta_r"], etas["eta_u"], program
        )
        with torch.no_grad():
            values = objective(agents)
        others = ", ".join(f"{float(x):.1f}" for x in values[2:])
        print(
            f"beta = {beta:g}: planned agent {float(values[0]):.1f}, zero agent "
            f"{float(values[1]):.1f}, random agents {others}"
        )
    for beta in (algo.beta, 0.0):
        values = []
        for n, seed in [(8, 100 + k) for k in range(10)] + [(200, 99)]:
            draw = CommonNoise.draw(algo.task, n, torch.Generator().manual_seed(seed))
            hm = HallucinatedModel(algo.task, posterior, beta, draw, mean_only=beta == 0.0)
            objective = hallucinated_objective(
                hm, algo.policy, opponent, etas["eta_r"], etas["eta_u"], program
            )
            with torch.no_grad():
                values.append(float(objective(theta[None])[0]))
        small = torch.tensor(values[:-1])
        print(
            f"beta = {beta:g}, planned agent: 10 draws of 8 starts median "
            f"{float(small.median()):.1f} (min {float(small.min()):.1f}, max "
            f"{float(small.max()):.1f}); 200 starts {values[-1]:.1f}"
        )


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit("usage: python experiments/pendulum_paper_code/line9_flatness.py FOLDER")
    main(sys.argv[1])
