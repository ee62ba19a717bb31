"""Is line 9's optimistic objective flat in the agent? A probe of finished runs.

From a run's ``checkpoint.pt`` (the model on all its data, the planner's etas, the final
agent pi and adversary pibar), line 9's objective L^(o)(pi', pibar, eta_r, eta_u) of
eqn:opt_def is evaluated for several agents pi' on one draw of 8 common-noise particles:
the run's planned agent, the zero agent (the policy's parameters at 0: no torque or
force for the RBF class, a constant action for the affine one) and six random agents
(parameters N(0, 0.3^2)), on the posterior the planner plans on, with the run's beta and
with beta = 0 (the mean model). The verdicts, with ``tol`` times H:

- **flat**: a probe agent (zero or random) scores within ``tol`` H of the planned agent
  with the run's beta. The hallucinated control does the work and line 9 cannot tell
  agents apart: its maximiser is arbitrary.
- **beaten**: a probe agent scores more than ``tol`` H above the planned one: on this
  draw the planner's agent is not line 9's maximiser even among 7 others (a solve
  failure, or the fit to its own plan's draw).
- **below the zero agent on the mean model**: at beta = 0 the planned agent scores less
  than doing nothing: what line 9 chose is worse than the zero agent on the GP's mean.

With ``--draws``, each run's planned agent alone, with each beta, is also scored on 10
further draws of 8 starts (median, min, max: how much one plan's draw decides) and on one
draw of 200 (the expectation line 9 stands for). With the run's beta it should be at
least the beta = 0 value, since eta = 0 is among the etas (eqn:opt_def); below it, the
planner's etas are not optimistic (theory/README.md, choice 58).

Run: ``python experiments/line9_flatness.py FOLDER [FOLDER ...] [--tol 0.02] [--draws]``
(a run folder, or a sweep's ``out``: each ended run in it; CartPole at n = 1,000 about
10 s a run, the paper-code Pendulum at n = 2,000 under a minute).
"""

from __future__ import annotations

import argparse
import statistics
from dataclasses import dataclass
from pathlib import Path

import torch

from gp_rhc.evolution import hallucinated_objective
from gp_rhc.hallucination import CommonNoise, HallucinatedModel
from gp_rhc.planners import PlanningProblem
from gp_rhc.plotting import load_runs, series_of
from gp_rhc.runner import load_ended_run

RANDOM_AGENTS, RANDOM_SCALE = 6, 0.3


@dataclass
class Probe:
    """Line 9's objective for the planned, zero and random agents of one run.

    ``values`` are at the run's beta, ``mean_values`` at beta = 0, each in the order
    planned, zero, random agents.
    """

    run: str
    n: int
    beta: float
    horizon: int
    values: list[float]
    mean_values: list[float]

    def best_other(self) -> float:
        """The best probe agent's (zero or random) value at the run's beta."""
        return max(self.values[1:])

    def flat(self, tol: float) -> bool:
        """A probe agent scores within ``tol`` H of the planned agent (or above it)."""
        return self.best_other() >= self.values[0] - tol * self.horizon

    def beaten(self, tol: float) -> bool:
        """A probe agent scores more than ``tol`` H above the planned agent."""
        return self.best_other() > self.values[0] + tol * self.horizon

    def below_zero_on_mean(self) -> bool:
        """At beta = 0 the planned agent scores less than the zero agent."""
        return self.mean_values[0] < self.mean_values[1]


class Line9:
    """Line 9's objective of a finished run, on its planning posterior, for given agents.

    Args:
        folder: the run folder (its ``checkpoint.pt``).
    """

    def __init__(self, folder: Path) -> None:
        self.algo = algo = load_ended_run(folder)[0]
        planner = algo.planner
        problem = PlanningProblem(
            algo.task,
            algo.model,
            algo.beta,
            algo.weight,
            algo.b,
            algo.variant,
            torch.Generator().manual_seed(5),
        )
        self.posterior = planner.posterior(problem)
        self.etas = planner.etas["line9"]
        self.program, self.opponent = planner.line9_program(problem, algo.adversary)

    def values(self, agents: torch.Tensor, beta: float, noise: CommonNoise) -> list[float]:
        """L^(o) of each agent ([k, p] parameter vectors) on ``noise`` at ``beta``."""
        algo = self.algo
        hm = HallucinatedModel(algo.task, self.posterior, beta, noise, mean_only=beta == 0.0)
        eta_r, eta_u = self.program.eta_pair(self.etas)
        objective = hallucinated_objective(
            hm, algo.policy, self.opponent, eta_r, eta_u, self.program
        )
        with torch.no_grad():
            return [float(x) for x in objective(agents)]


def probe(folder: Path) -> tuple[Probe, Line9]:
    """The planned, zero and random agents' line 9 values of the run in ``folder``."""
    line9 = Line9(folder)
    algo = line9.algo
    theta = algo.policy.vector()
    draws = torch.Generator().manual_seed(3)
    agents = torch.stack(
        [theta, torch.zeros_like(theta)]
        + [
            RANDOM_SCALE * torch.randn(theta.shape, generator=draws, dtype=theta.dtype)
            for _ in range(RANDOM_AGENTS)
        ]
    )
    noise = CommonNoise.draw(algo.task, 8, torch.Generator().manual_seed(5))
    values, mean_values = (line9.values(agents, beta, noise) for beta in (algo.beta, 0.0))
    result = Probe(
        folder.name, algo.model.n, float(algo.beta), algo.task.horizon, values, mean_values
    )
    return result, line9


def print_draws(line9: Line9) -> None:
    """The planned agent's value on 10 draws of 8 starts and on one of 200, each beta."""
    algo = line9.algo
    theta = algo.policy.vector()[None]
    for beta in (algo.beta, 0.0):
        values = [
            line9.values(
                theta, beta, CommonNoise.draw(algo.task, n, torch.Generator().manual_seed(s))
            )[0]
            for n, s in [(8, 100 + k) for k in range(10)] + [(200, 99)]
        ]
        small = torch.tensor(values[:-1])
        print(
            f"beta = {beta:g}, planned agent: 10 draws of 8 starts median "
            f"{float(small.median()):.1f} (min {float(small.min()):.1f}, max "
            f"{float(small.max()):.1f}); 200 starts {values[-1]:.1f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folders", type=Path, nargs="+", help="run folders or sweeps' out")
    parser.add_argument("--tol", type=float, default=0.02, help="flatness tolerance, times H")
    parser.add_argument("--draws", action="store_true", help="also the planned agent's draws")
    args = parser.parse_args()
    torch.set_num_threads(1)
    probes, skipped = [], []
    for path in args.folders:
        for run in load_runs(path):
            if not run.ended:
                skipped.append(f"{run.progress}, not ended")
                continue
            try:
                result, line9 = probe(run.folder)
            except TypeError as err:  # an agent class the batched objective cannot vary
                skipped.append(f"{run.folder.name} ({err})")
                continue
            probes.append(result)
            others = ", ".join(f"{x:.1f}" for x in result.values[2:])
            mean_others = ", ".join(f"{x:.1f}" for x in result.mean_values[2:])
            print(
                f"{run.folder}: n = {result.n}, beta = {result.beta:g}, lam = {line9.algo.weight}"
            )
            print(
                f"beta = {result.beta:g}: planned agent {result.values[0]:.1f}, zero agent "
                f"{result.values[1]:.1f}, random agents {others}"
            )
            print(
                f"beta = 0: planned agent {result.mean_values[0]:.1f}, zero agent "
                f"{result.mean_values[1]:.1f}, random agents {mean_others}"
            )
            if args.draws:
                print_draws(line9)
    if not probes:
        raise SystemExit(f"no run to probe (skipped: {', '.join(skipped) or 'none'})")
    tol = args.tol
    print(
        f"\n| series | runs | line 9 flat (a probe agent within {tol:g} H) | planned agent "
        "beaten | below the zero agent on the mean model | planned minus best probe, median |"
    )
    print("|---|---|---|---|---|---|")
    for name in sorted({series_of(p.run) for p in probes}):
        group = [p for p in probes if series_of(p.run) == name]
        k = len(group)
        gap = statistics.median(p.values[0] - p.best_other() for p in group)
        print(
            f"| {name} | {k} | {sum(p.flat(tol) for p in group)}/{k} | "
            f"{sum(p.beaten(tol) for p in group)}/{k} | "
            f"{sum(p.below_zero_on_mean() for p in group)}/{k} | {gap:.2f} |"
        )
    if skipped:
        print(f"\nNot probed: {', '.join(skipped)}")


if __name__ == "__main__":
    main()
