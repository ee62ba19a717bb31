"""RHC-UCRL (Algorithm 1) and its baselines, composed from parts.

Per episode t: play (pi_t, pibar_t) on the true task, add the H transitions to the model
(line 8), compute beta from the schedule, then let the planner solve line 9 (the agent)
and line 10 (the adversary) for the next episode, warm-started from the previous
solution. The parts: a dynamics model ([`DynamicsModel`][gp_rhc.models.base.DynamicsModel]),
a beta schedule ([`BetaSchedule`][gp_rhc.confidence.BetaSchedule]), a planner
([`Planner`][gp_rhc.planners.base.Planner]) and the variant record of the baseline
([`Variant`][gp_rhc.algorithms.variants.Variant]).
"""

from __future__ import annotations

import torch

from gp_rhc.algorithms.variants import Variant, variant
from gp_rhc.bounds import lam_schedule
from gp_rhc.confidence import RecalibratedBeta, ScaledBeta, make_schedule
from gp_rhc.envs import Task, Trajectory
from gp_rhc.models.base import build_model
from gp_rhc.planners import PlanningProblem, PlanResult, make_planner
from gp_rhc.policies import adversary_policy, agent_policy

INIT_SCALE = 0.1


def build_schedule(task: Task, cfg):
    """The beta_t schedule of the config's [beta] section (times ``scale`` where it is
    not 1: [`ScaledBeta`][gp_rhc.confidence.ScaledBeta])."""
    c = cfg.beta
    R = task.noise_std if c.R is None else c.R
    kw = {
        "rkhs": dict(B=c.B, R=R, delta=c.delta),
        "igp_ucb": dict(B=c.B, R=R, T=cfg.episodes * task.horizon, delta=c.delta),
        "constant": dict(value=c.value),
        "recalibrated": dict(target=c.target, value=c.value),
    }[c.schedule]
    schedule = make_schedule(c.schedule, **kw)
    return schedule if c.scale == 1.0 else ScaledBeta(schedule, c.scale)


class RHCUCRL:
    """Algorithm 1 with the parts given, changed as ``variant`` says.

    Args:
        task: the task.
        model: the dynamics model (line 8 adds each episode's data to it).
        schedule: beta_t from the model.
        planner: lines 9 and 10.
        variant: what the baseline changes.
        lam: the penalty weight (ignored by an unconstrained variant).
        b: the utility threshold.
        policy: pi_1, then each episode's pi_t.
        adversary: pibar_1, then each episode's pibar_t.
        dual_lr: the step of the multiplier of a dual variant.
    """

    def __init__(
        self,
        task: Task,
        model,
        schedule,
        planner,
        variant: Variant,
        lam: float,
        b: float,
        policy,
        adversary,
        dual_lr: float = 0.5,
    ) -> None:
        self.task, self.model, self.schedule, self.planner = task, model, schedule, planner
        self.variant, self.b, self.dual_lr = variant, b, dual_lr
        self.algorithm = variant.name
        self.lam = lam if variant.constrained else 0.0
        self.nu = 0.0  # the dual variant's multiplier
        self.policy, self.adversary = policy, adversary
        self.last_plan: PlanResult | None = None  # the solve that chose (policy, adversary)
        self.beta = self.current_beta()

    @property
    def weight(self) -> float:
        """The weight of the constraint term: nu for a dual variant, else lam."""
        return self.nu if self.variant.dual else self.lam

    def current_beta(self) -> float:
        """beta_t of the model as it is (0 for a variant that plans on the mean)."""
        return self.schedule(self.model) if self.variant.hallucinate else 0.0

    def add_transitions(self, traj: Trajectory) -> None:
        """Add a trajectory's transitions to the model (a recalibrated schedule first
        scores them held out, before the model holds them)."""
        Z = traj.inputs.reshape(-1, self.model.input_dim)
        Y = traj.targets.reshape(-1, self.task.state_dim)
        if isinstance(self.schedule, RecalibratedBeta):  # held out: not yet in the model
            self.schedule.fit(self.model, Z, Y)
        self.model.add_data(Z, Y)

    def warm_up(self, traj: Trajectory, generator: torch.Generator) -> PlanResult:
        """Data D_0 before episode 1 (theory/README.md choice 54): the warm-up's
        transitions join the model as line 8's do (no dual step: nobody played a policy),
        and lines 9 and 10 solved on them give pi_1 and pibar_1."""
        self.add_transitions(traj)
        return self.plan(generator)

    def observe(self, traj: Trajectory) -> None:
        """Line 8: add the episode's transitions to the model (and, for a dual variant,
        the dual step nu <- [nu + dual_lr (b - J_u)]_+ on the observed utility)."""
        self.add_transitions(traj)
        if self.variant.dual:
            J_u = float(traj.J_u.mean())
            self.nu = max(0.0, self.nu + self.dual_lr * (self.b - J_u))

    def plan(self, generator: torch.Generator) -> PlanResult:
        """beta_t from the schedule, then lines 9 and 10 for the next episode."""
        self.beta = self.current_beta()
        problem = PlanningProblem(
            self.task, self.model, self.beta, self.weight, self.b, self.variant, generator
        )
        self.last_plan = self.planner.plan(problem, self.policy, self.adversary)
        return self.last_plan


def penalty_weight(cfg) -> float:
    """The lam a run config's algorithm uses: the config's lam, or episodes^lam_kappa
    (thm:1), and 0 for an unconstrained variant (whose config may carry a lam it
    ignores)."""
    if not variant(cfg.algorithm).constrained:
        return 0.0
    return cfg.lam if cfg.lam_kappa is None else lam_schedule(cfg.episodes, cfg.lam_kappa)


def initial_agent(task: Task, cfg, generator: torch.Generator):
    """pi_1's small random initial parameters, in the class ``cfg.planner.policy``: the
    first draw of a run's ``generator`` (``make_algorithm``)."""
    return agent_policy(task, cfg.planner.policy).randomize(generator, INIT_SCALE)


def make_algorithm(task: Task, cfg, b: float, generator: torch.Generator | None = None) -> RHCUCRL:
    """The algorithm ``cfg.algorithm`` of a run config, its parts built from the registries.

    Small random initial parameters for pi_1 and pibar_1 (then the planner's own), drawn
    from ``generator`` (by default one seeded by ``cfg.seed``).
    """
    gen = generator or torch.Generator().manual_seed(cfg.seed)
    policy = initial_agent(task, cfg, gen)
    adversary = adversary_policy(task).randomize(gen, INIT_SCALE)
    return RHCUCRL(
        task,
        build_model(task, cfg.model, cfg.seed),
        build_schedule(task, cfg),
        make_planner(task, cfg.planner, gen),
        variant(cfg.algorithm),
        penalty_weight(cfg),
        b,
        policy,
        adversary,
        cfg.planner.dual_lr,
    )
