"""Per-solve wall time of Algorithm 1's lines 9 and 10 on Pendulum, and its parts.

Pendulum (swing-up), H = 20, a GP on n in {500, 1000} true transitions (episodes of
random affine agents and adversaries from s0), 8 common-noise particles, affine agent,
adversary and eta policies, 50 gradient-play iterations per solve. The parts are GP
prediction (the posterior calls inside the rollouts), the rest of the rollout forward,
and backward plus the optimiser steps (the remainder). The same line-9 solve with
gpytorch's own exact posterior in place of ours is timed in the same run, as the path
this library replaces. Targets (issue 4): under 10 s per line-9 solve and under 5 s per
line-10 solve on 2 cores. Run: ``python benchmarks/solvers.py`` (about 3 minutes).
"""

from __future__ import annotations

import time

import gpytorch
import torch

from gp_rhc.envs import make
from gp_rhc.hallucination import CommonNoise, HallucinatedModel
from gp_rhc.models import ExactGPModel
from gp_rhc.policies import adversary_policy, agent_policy
from gp_rhc.solvers import solve_line9, solve_line10

H, PARTICLES, ITERS, LAM = 20, 8, 50, 50.0


def pendulum_data(task, n: int, seed: int = 0) -> ExactGPModel:
    g = torch.Generator().manual_seed(seed)
    Z, Y = [], []
    while sum(len(z) for z in Z) < n:
        pi = agent_policy(task).randomize(g, 1.0)
        adv = adversary_policy(task).randomize(g, 1.0)
        with torch.no_grad():
            traj = task.rollout(pi, adv, n=1, generator=g)
        Z.append(traj.inputs[0])
        Y.append(traj.targets[0])
    Z, Y = torch.cat(Z)[:n], torch.cat(Y)[:n]
    model = ExactGPModel(5, 2, lengthscale=[1.0, 2.0, 1.0, 1.0, 1.0], outputscale=0.25, noise=1e-4)
    model.set_data(Z, Y)
    return model


class GPyTorchPosterior:
    """The same GP through gpytorch's default exact prediction (the replaced path)."""

    def __init__(self, model: ExactGPModel) -> None:
        self.model = model
        self.gp, _ = model.to_gpytorch()
        self.input_dim, self.output_dim, self.noise = model.input_dim, model.output_dim, model.noise

    def predict(self, z):
        zf = z.reshape(-1, self.input_dim)
        post = self.gp(zf.expand(self.output_dim, *zf.shape))
        mean = post.mean.T + self.model.prior_mean(zf)
        std = post.variance.clamp_min(1e-300).sqrt().T
        return mean.reshape(*z.shape[:-1], -1), std.reshape(*z.shape[:-1], -1)


def timed_solve(solve, hm, seed: int) -> dict:
    g = torch.Generator().manual_seed(seed)
    pi = agent_policy(hm.task).randomize(g, 0.5)
    adv = adversary_policy(hm.task).randomize(g, 0.5)
    hm.timings.seconds.clear()
    t0 = time.perf_counter()
    res = solve(hm, pi, adv, LAM, 0.3 * H, iters=ITERS, tol=0.0)
    total = time.perf_counter() - t0
    gp = hm.timings.seconds["gp_prediction"]
    rollout = hm.timings.seconds["rollout"]
    return {
        "total": total,
        "gp": gp,
        "rollout": rollout,
        "backward": total - gp - rollout,
        "iters": res.iterations,
        "L": res.objective,
    }


def main() -> None:
    task = make("pendulum", horizon=H)
    print(
        f"torch {torch.__version__}, gpytorch {gpytorch.__version__}, threads "
        f"{torch.get_num_threads()}; Pendulum H = {H}, {PARTICLES} particles, {ITERS} iterations"
    )
    print(
        f"{'n':>5} {'solve':>8} {'total s':>8} {'GP pred':>8} {'rollout':>8} {'backward':>9} "
        f"{'per iter':>9}"
    )
    for n in (500, 1000):
        model = pendulum_data(task, n)
        noise = CommonNoise.draw(task, PARTICLES, torch.Generator().manual_seed(1))
        hm = HallucinatedModel(task, model, beta=2.0, noise=noise)
        for name, solve in (("line 9", solve_line9), ("line 10", solve_line10)):
            r = timed_solve(solve, hm, seed=2)
            print(
                f"{n:>5} {name:>8} {r['total']:>8.2f} {r['gp']:>8.2f} {r['rollout']:>8.2f} "
                f"{r['backward']:>9.2f} {r['total'] / r['iters']:>9.3f}"
            )
        base = HallucinatedModel(task, GPyTorchPosterior(model), beta=2.0, noise=noise)
        with gpytorch.settings.fast_pred_var(False):
            r_base = timed_solve(solve_line9, base, seed=2)
        r_ours = timed_solve(solve_line9, hm, seed=2)
        print(
            f"{n:>5} {'line 9, gpytorch posterior':>8}: {r_base['total']:.2f} s "
            f"(GP prediction {r_base['gp']:.2f} s) vs ours {r_ours['total']:.2f} s: "
            f"{r_base['total'] / r_ours['total']:.1f}x"
        )


if __name__ == "__main__":
    main()
