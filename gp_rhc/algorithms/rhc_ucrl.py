"""RHC-UCRL (Algorithm 1) and RH-UCRL (Curi et al. 2021: the same with lam = 0).

Per episode t: play (pi_t, pibar_t) on the true task, add the H transitions to the GP,
compute beta from the schedule, then solve line 9 (the agent, optimistic) and line 10
(the adversary, pessimistic) for the next episode. Policies and etas are warm-started
from the previous episode's solution.
"""

from __future__ import annotations

import torch

from gp_rhc.confidence import make_schedule
from gp_rhc.config import RunConfig
from gp_rhc.envs import Task, Trajectory
from gp_rhc.hallucination import CommonNoise, HallucinatedModel
from gp_rhc.models import ExactGPModel, SparseGPModel
from gp_rhc.policies import adversary_policy, agent_policy, eta_policy
from gp_rhc.solvers import solve_line9, solve_line10

INIT_SCALE = 0.1


def build_model(task: Task, cfg: RunConfig):
    """The GP of the config's [model] section over z = (s, a, abar) -> s' - s."""
    m = cfg.model
    d = task.state_dim + task.action_dim + task.adversary_dim
    cls = ExactGPModel if m.kind == "exact" else SparseGPModel
    return cls(
        d,
        task.state_dim,
        kernel=m.kernel,
        lengthscale=m.lengthscale,
        outputscale=m.outputscale,
        noise=m.noise,
        hyper=m.hyper,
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
    """Algorithm 1. ``constrained=False`` is RH-UCRL: the same programs with lam = 0."""

    def __init__(
        self,
        task: Task,
        cfg: RunConfig,
        b: float,
        constrained: bool = True,
        generator: torch.Generator | None = None,
    ) -> None:
        self.task, self.cfg, self.b = task, cfg, b
        self.lam = cfg.lam if constrained else 0.0
        self.model = build_model(task, cfg)
        self.schedule = build_schedule(task, cfg)
        self.policy, self.adversary = agent_policy(task), adversary_policy(task)
        joint = cfg.planner.eta_mode == "joint"
        names = ["eta"] if joint else ["eta_r", "eta_u"]
        self.etas_o = {k: eta_policy(task) for k in names}  # line 9's optimistic etas
        self.etas_p = {k: eta_policy(task) for k in names}  # line 10's pessimistic etas
        # Small random initial parameters: all-zero policies sit on a saddle of symmetric
        # tasks (the upright pendulum with no push), where every gradient vanishes.
        gen = generator or torch.Generator().manual_seed(cfg.seed)
        for pol in (self.policy, self.adversary, *self.etas_o.values(), *self.etas_p.values()):
            pol.randomize(gen, INIT_SCALE)
        self.beta = self.schedule(self.model)

    def observe(self, traj: Trajectory) -> None:
        """Line 8: add the episode's transitions to the model."""
        d = self.model.input_dim
        self.model.add_data(
            traj.inputs.reshape(-1, d), traj.targets.reshape(-1, self.task.state_dim)
        )

    def plan(self, generator: torch.Generator) -> dict:
        """beta_t from the schedule, then lines 9 and 10 for the next episode."""
        p = self.cfg.planner
        self.beta = self.schedule(self.model)
        noise = CommonNoise.draw(self.task, p.particles, generator)
        hm = HallucinatedModel(self.task, self.model, self.beta, noise)
        kw = dict(
            eta_mode=p.eta_mode, iters=p.iters, lr=p.lr, restarts=p.restarts, generator=generator
        )
        r9 = solve_line9(hm, self.policy, self.adversary, self.lam, self.b, etas=self.etas_o, **kw)
        r10 = solve_line10(
            hm, self.policy, self.adversary, self.lam, self.b, etas=self.etas_p, **kw
        )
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
    if cfg.algorithm == "rhc_ucrl":
        return RHCUCRL(task, cfg, b, constrained=True, generator=generator)
    if cfg.algorithm == "rh_ucrl":
        return RHCUCRL(task, cfg, b, constrained=False, generator=generator)
    raise ValueError(f"algorithm {cfg.algorithm!r} is not implemented")
