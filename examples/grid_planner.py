"""A new planner in one file: certainty-equivalent max-min over a parameter grid.

Lines 9 and 10 on the model's mean (no hallucination): every parameter vector of a grid
for the agent against every one for the adversary, J_r and J_u on the mean model, the
agent's row of largest minimum (line 9), then the adversary of that row's minimum (line 10).
"""

import itertools

import torch

from gp_rhc.hallucination import CommonNoise, HallucinatedModel
from gp_rhc.planners import PlanResult, register_planner
from gp_rhc.solvers import OBJECTIVE_FUNCTIONS


class GridMeanPlanner:
    diagnostic_columns = ("grid_value",)

    def __init__(self, task, config, generator, points: int = 3, span: float = 2.0):
        self.particles = config.particles
        self.values = torch.linspace(-span, span, points, dtype=torch.float64).tolist()

    def hallucination(self):
        return None  # no eta policies: the audit checks the lemmas with fixed etas

    def plan(self, problem, policy, adversary):
        task = problem.task
        noise = CommonNoise.draw(task, self.particles, problem.generator)
        mean = HallucinatedModel(task, problem.model, 0.0, noise, mean_only=True)
        no_eta = lambda z: torch.zeros(*z.shape[:-1], task.state_dim, dtype=z.dtype)  # noqa: E731
        combine = OBJECTIVE_FUNCTIONS[problem.variant.objective]
        grid = lambda pol: [  # noqa: E731
            torch.tensor(v) for v in itertools.product(self.values, repeat=pol.vector().numel())
        ]
        agents, adversaries = grid(policy), grid(adversary)
        L = torch.empty(len(agents), len(adversaries), dtype=torch.float64)
        with torch.no_grad():
            for i, pi in enumerate(agents):
                policy.set_vector(pi)
                for j, adv in enumerate(adversaries):
                    adversary.set_vector(adv)
                    J_r, J_u = mean.J(policy, adversary, no_eta)
                    L[i, j] = combine(J_r.value, J_u.value, problem.weight, problem.b)
        worst, worst_j = L.min(1)  # each agent's worst adversary
        i = int(worst.argmax())
        policy.set_vector(agents[i])
        adversary.set_vector(adversaries[int(worst_j[i])])
        return PlanResult(policy, adversary, None, {"grid_value": float(worst[i])})


register_planner("grid_mean", GridMeanPlanner)
