"""RHC-UCRL (Algorithm 1) and its baselines, on the same machinery.

Per episode t: play (pi_t, pibar_t) on the true task, add the H transitions to the GP,
compute beta from the schedule, then solve line 9 (the agent) and line 10 (the
adversary) for the next episode, warm-started from the previous solution. The baselines
change one thing each:

- ``rh_ucrl`` (Curi et al. 2021): no constraint, lam = 0;
- ``nominal`` (H-UCRL style): line 9 plans against no adversary (a zero push), the
  played adversary still comes from line 10;
- ``primal_dual``: one scalarised adversary on J_r + nu (J_u - b) in both lines, with
  dual ascent nu <- [nu + dual_lr (b - J_u)]_+ on the observed utility, from nu = 0;
- ``greedy``: plans on the mean model (beta = 0, no hallucination);
- ``pessimistic``: the agent plans on J^(p) (line 9's etas descend).
"""

from __future__ import annotations

import torch

from gp_rhc.bounds import lam_schedule
from gp_rhc.confidence import RecalibratedBeta, make_schedule
from gp_rhc.config import ALGORITHMS, RunConfig
from gp_rhc.envs import Task, Trajectory
from gp_rhc.hallucination import CommonNoise, HallucinatedModel
from gp_rhc.models import EnsembleModel, ExactGPModel, SparseGPModel
from gp_rhc.policies import adversary_policy, agent_policy, eta_policy
from gp_rhc.solvers import solve_line9, solve_line10

INIT_SCALE = 0.1


def build_model(task: Task, cfg: RunConfig):
    """The model of the config's [model] section over z = (s, a, abar) -> s' - s: an
    exact or sparse GP, or a probabilistic network ensemble."""
    m = cfg.model
    d = task.state_dim + task.action_dim + task.adversary_dim
    if m.kind == "ensemble":
        return EnsembleModel(
            d, task.state_dim, members=m.members, hidden=m.hidden, epochs=m.epochs, seed=cfg.seed
        )
    exact = m.kind == "exact"
    # a task's known prior mean (the RKHS world's -mean_decay s) is part of the model
    mean = {"mean": getattr(task, "mean_function", None)} if exact else {}
    return (ExactGPModel if exact else SparseGPModel)(
        d,
        task.state_dim,
        kernel=m.kernel,
        lengthscale=m.lengthscale,
        outputscale=m.outputscale,
        noise=m.noise,
        hyper=m.hyper,
        **mean,
    )


def build_schedule(task: Task, cfg: RunConfig):
    """The beta_t schedule of the config's [beta] section."""
    c = cfg.beta
    R = task.noise_std if c.R is None else c.R
    kw = {
        "rkhs": dict(B=c.B, R=R, delta=c.delta),
        "igp_ucb": dict(B=c.B, R=R, T=cfg.episodes * task.horizon, delta=c.delta),
        "constant": dict(value=c.value),
        "recalibrated": dict(target=c.target, value=c.value),
    }[c.schedule]
    return make_schedule(c.schedule, **kw)


class RHCUCRL:
    """Algorithm 1, or the baseline ``algorithm`` names (see the module docstring)."""

    def __init__(
        self,
        task: Task,
        cfg: RunConfig,
        b: float,
        algorithm: str = "rhc_ucrl",
        generator: torch.Generator | None = None,
    ) -> None:
        if algorithm not in ALGORITHMS:
            raise ValueError(f"`algorithm` must be one of {ALGORITHMS}, got {algorithm!r}")
        self.task, self.cfg, self.b, self.algorithm = task, cfg, b, algorithm
        lam = cfg.lam if cfg.lam_kappa is None else lam_schedule(cfg.episodes, cfg.lam_kappa)
        self.lam = 0.0 if algorithm == "rh_ucrl" else lam
        self.nu = 0.0  # the primal-dual multiplier
        self.model = build_model(task, cfg)
        self.schedule = build_schedule(task, cfg)
        self.policy = agent_policy(task, cfg.planner.policy)
        self.adversary = adversary_policy(task)
        self.no_adversary = adversary_policy(task)  # zero parameters: the box's centre
        joint = cfg.planner.eta_mode == "joint"
        names = ["eta"] if joint else ["eta_r", "eta_u"]
        self.etas_o = {k: eta_policy(task) for k in names}  # line 9's etas
        self.etas_p = {k: eta_policy(task) for k in names}  # line 10's etas
        # Small random initial parameters: all-zero policies sit on a saddle of symmetric
        # tasks (the upright pendulum with no push), where every gradient vanishes.
        gen = generator or torch.Generator().manual_seed(cfg.seed)
        for pol in (self.policy, self.adversary, *self.etas_o.values(), *self.etas_p.values()):
            pol.randomize(gen, INIT_SCALE)
        self.beta = 0.0 if algorithm == "greedy" else self.schedule(self.model)

    def observe(self, traj: Trajectory) -> None:
        """Line 8: add the episode's transitions to the model (and, for the primal-dual
        baseline, the dual step on the observed utility)."""
        Z = traj.inputs.reshape(-1, self.model.input_dim)
        Y = traj.targets.reshape(-1, self.task.state_dim)
        if isinstance(self.schedule, RecalibratedBeta):  # held out: not yet in the model
            self.schedule.fit(self.model, Z, Y)
        self.model.add_data(Z, Y)
        if self.algorithm == "primal_dual":
            J_u = float(traj.J_u.mean())
            self.nu = max(0.0, self.nu + self.cfg.planner.dual_lr * (self.b - J_u))

    def plan(self, generator: torch.Generator) -> dict:
        """beta_t from the schedule, then lines 9 and 10 for the next episode."""
        p, alg = self.cfg.planner, self.algorithm
        greedy = alg == "greedy"
        self.beta = 0.0 if greedy else self.schedule(self.model)
        noise = CommonNoise.draw(self.task, p.particles, generator)
        hm = HallucinatedModel(self.task, self.model, self.beta, noise, mean_only=greedy)
        kw = dict(
            eta_mode=p.eta_mode, iters=p.iters, lr=p.lr, restarts=p.restarts, generator=generator
        )
        weight = self.nu if alg == "primal_dual" else self.lam
        if alg == "primal_dual":
            kw["objective"] = "lagrangian"
        line9_adversary = self.no_adversary if alg == "nominal" else self.adversary
        r9 = solve_line9(
            hm,
            self.policy,
            line9_adversary,
            weight,
            self.b,
            etas=self.etas_o,
            fixed_adversary=alg == "nominal",
            eta_sense="pessimistic" if alg == "pessimistic" else None,
            **kw,
        )
        r10 = solve_line10(hm, self.policy, self.adversary, weight, self.b, etas=self.etas_p, **kw)
        return {
            "line9_iters": r9.iterations,
            "line9_L": r9.objective,
            "line10_iters": r10.iterations,
            "line10_L": r10.objective,
        }


def make_algorithm(
    task: Task, cfg: RunConfig, b: float, generator: torch.Generator | None = None
) -> RHCUCRL:
    """The algorithm named by ``cfg.algorithm``."""
    return RHCUCRL(task, cfg, b, cfg.algorithm, generator)
