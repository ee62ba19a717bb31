"""Where one 200-step plan's time goes at n = 2,000, and the rollout paths it replaced.

Issue 15's target is one episode's planning (lines 9 and 10) of the 200-step Pendulum in
at most 60 s on one core with n = 2,000 transitions. The algorithm is that of
``experiments/pendulum_paper_code/observation_fresh_floor.toml`` (the published
observation attack, RHC-UCRL, beta = 0.1, the ES planner with ``keep_best``, fresh draws,
the eta floor and the 256-point subset posterior); its GP is given ten 200-step episodes
of random play (n = 2,000), and the planner plans once after a first plan (so the timed
plan is a later one, of ``rounds`` ES rounds, warm-started).

Each part of that plan is timed (the ES step of the agent, the inner solve of the
adversary and the etas, the eta floor, ``keep_best``'s rescoring ``select_restart``, and
the rest), and a 40-round plan is projected as 40 x (the per-round parts) + the rest. The
plan runs twice, alternately, on the rollout paths of today and on the paths they
replaced (2026-12-23), restored here for the comparison:

- every step validated by ``Task.check_inputs`` (now: the first step and wherever the
  one-synchronisation ``Task.inputs_pass`` fails);
- the prior variance by gpytorch's kernel diagonal (now: ``prior_variance``, the
  outputscale of a stationary kernel);
- the angle embedding as a loop over columns (now: one cos, one sin, one gather);
- the RBF policy's centre terms recomputed at every call (now: cached).

Both must give the same plan to the bit (the script checks the planned agent and line 9's
value). Closing line: ``plan_speedup`` (the replaced paths' projected plan over today's).

Run: ``python benchmarks/plan_breakdown.py [rounds] [repeats]`` (defaults 3 and 1; about
5 minutes on one core).
"""

from __future__ import annotations

import contextlib
import functools
import sys
import time
from pathlib import Path

import torch

import gp_rhc.evolution as evolution
import gp_rhc.models.exact as exact
import gp_rhc.planners.evolution as planner_module
from gp_rhc.algorithms.rhc_ucrl import make_algorithm
from gp_rhc.config import load_config
from gp_rhc.envs import make
from gp_rhc.envs.base import Task
from gp_rhc.models.kernels import AngleEmbedding, evaluate
from gp_rhc.policies import RBFPolicy

CONFIG = Path(__file__).parents[1] / "experiments/pendulum_paper_code/observation_fresh_floor.toml"
ROUNDS = 40  # the config's rounds of a later plan
PARTS = ("es step", "inner solve", "eta floor", "select_restart")


def _loop_embed(self, x: torch.Tensor) -> torch.Tensor:
    parts = []
    for k in range(x.shape[-1]):
        xk = x[..., k]
        parts += [torch.cos(xk), torch.sin(xk)] if k in self.angles else [xk]
    return torch.stack(parts, -1)


def _uncached_basis(self, x: torch.Tensor) -> torch.Tensor:
    y, c, w, a = x[..., self.seen], self.centers, self.inv_lengthscale.pow(2), self.angle
    F = torch.cat([torch.cos(y[..., a]), torch.sin(y[..., a]), y[..., ~a]], -1)
    G = torch.cat([torch.cos(c[:, a]), torch.sin(c[:, a]), c[:, ~a]], -1)
    b = -0.5 * (c[:, ~a].pow(2) * w[~a]).sum(-1) - w[a].sum()
    a_y = -0.5 * (y[..., ~a].pow(2) * w[~a]).sum(-1, keepdim=True)
    return torch.exp((a_y + b + (F * torch.cat([w[a], w[a], w[~a]])) @ G.T).clamp_max(0.0))


@contextlib.contextmanager
def replaced_paths():
    """The four rollout paths as they were before 2026-12-23 (module docstring)."""
    saved = (Task.inputs_pass, exact.prior_variance, AngleEmbedding.embed, RBFPolicy.basis)
    Task.inputs_pass = lambda self, s, a, abar: False
    exact.prior_variance = lambda kernel, z: evaluate(kernel, z, z, diag=True)
    AngleEmbedding.embed, RBFPolicy.basis = _loop_embed, _uncached_basis
    try:
        yield
    finally:
        Task.inputs_pass, exact.prior_variance, AngleEmbedding.embed, RBFPolicy.basis = saved


@contextlib.contextmanager
def timed_parts(seconds: dict):
    """Accumulate each part's seconds into ``seconds`` (wrapping the planner's calls)."""
    targets = [
        (evolution.ESAscent, "step", "es step"),
        (planner_module, "solve", "inner solve"),
        (planner_module, "floor_etas", "eta floor"),
        (planner_module, "select_restart", "select_restart"),
    ]
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in targets]

    def timer(f, part):
        @functools.wraps(f)
        def wrapped(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return f(*args, **kwargs)
            finally:
                seconds[part] = seconds.get(part, 0.0) + time.perf_counter() - t0

        return wrapped

    for (owner, name, part), (_, _, f) in zip(targets, saved, strict=True):
        setattr(owner, name, timer(f, part))
    try:
        yield
    finally:
        for owner, name, f in saved:
            setattr(owner, name, f)


def prepared(rounds: int | None, config: Path = CONFIG):
    """The algorithm of ``config`` given n = 2,000 random-play transitions, set to make a
    later plan (as after its first) of ``rounds`` rounds (None: the config's); a fresh
    copy each call, so every timed plan starts alike."""
    cfg = load_config(config)
    task = make(cfg.task, **cfg.task_options)
    algorithm = make_algorithm(task, cfg, cfg.b, torch.Generator().manual_seed(0))
    with torch.no_grad():
        algorithm.add_transitions(task.random_rollout(10, torch.Generator().manual_seed(0)))
    algorithm.planner.plans = 1  # a later, warm plan
    if rounds is not None:
        algorithm.planner.rounds = rounds
    return algorithm


def one_plan(rounds: int) -> tuple[dict, float, torch.Tensor, float]:
    """(seconds per part, the plan's seconds, the planned agent's parameters, line 9's L)."""
    algorithm, seconds = prepared(rounds), {}
    with timed_parts(seconds):
        t0 = time.perf_counter()
        result = algorithm.plan(torch.Generator().manual_seed(0))
        total = time.perf_counter() - t0
    return seconds, total, result.policy.vector().detach(), result.diagnostics["line9_L"]


def projected(seconds: dict, total: float, rounds: int) -> float:
    """A 40-round plan: 40 x the per-round parts + the rest (select_restart and line 10)."""
    per_round = sum(seconds.get(p, 0.0) for p in PARTS[:3]) / rounds
    return total - per_round * rounds + per_round * ROUNDS


def main(rounds: int, repeats: int) -> None:
    torch.set_num_threads(1)
    runs = {"today": [], "replaced": []}
    for _ in range(repeats):  # alternately, so a burst of load falls on both
        runs["today"].append(one_plan(rounds))
        with replaced_paths():
            runs["replaced"].append(one_plan(rounds))
    best = {k: min(v, key=lambda r: r[1]) for k, v in runs.items()}
    same = all(
        torch.equal(best["today"][2], r[2]) and best["today"][3] == r[3]
        for v in runs.values()
        for r in v
    )
    print(f"n = 2000, a later plan of {rounds} ES rounds, one thread, {repeats} repeat(s)\n")
    print("| part | today (s) | replaced paths (s) | replaced / today |")
    print("|---|---|---|---|")
    for part in PARTS:
        t, r = best["today"][0].get(part, 0.0), best["replaced"][0].get(part, 0.0)
        unit = "per round" if part != "select_restart" else "per plan"
        n = rounds if part != "select_restart" else 1
        print(f"| {part}, {unit} | {t / n:.3f} | {r / n:.3f} | {r / t:.2f}x |")
    plans = {k: projected(v[0], v[1], rounds) for k, v in best.items()}
    print(
        f"| the plan of {rounds} rounds | {best['today'][1]:.1f} | {best['replaced'][1]:.1f} | "
        f"{best['replaced'][1] / best['today'][1]:.2f}x |"
    )
    print(
        f"| a {ROUNDS}-round plan (projected) | {plans['today']:.0f} | {plans['replaced']:.0f} | "
        f"{plans['replaced'] / plans['today']:.2f}x |"
    )
    print(f"\nthe same plan to the bit on both paths (agent and line 9's L): {same}")
    print(f"target: 60 s a plan; today's projected {ROUNDS}-round plan is {plans['today']:.0f} s")
    print(f"plan_speedup={plans['replaced'] / plans['today']:.2f}")
    if not same:
        raise SystemExit("the two paths planned differently: the replacement is not exact")


if __name__ == "__main__":
    args = [int(a) for a in sys.argv[1:3]]
    main(*(args + [3, 1][len(args) :]))
