"""The two-player task: dynamics s' = f(s, a, abar) + w, known reward and utility.

A task is a plain object: every attribute is fixed at construction, and every method is
a pure function of its arguments (random draws take an explicit generator). Sums over a
trajectory run over h = 0..H-1 for both reward and utility (see theory/README.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import torch

from gp_rhc.jacobian import max_jacobian_norm
from gp_rhc.validation import (
    BOX_TOLERANCE,
    box_excess,
    broadcast_batch,
    check_batch,
    check_in_box,
    require_float,
    require_int,
)

Policy = Callable[[torch.Tensor], torch.Tensor]


@dataclass(frozen=True)
class Lipschitz:
    """A Lipschitz constant (Euclidean norms on z = (s, a, abar)) and how it was obtained.

    ``value`` is None when the function is not Lipschitz (an indicator, say); ``method``
    starts with ``exact``, ``bound`` (a proven upper bound) or ``estimate`` (numerical).
    """

    value: float | None
    method: str


@dataclass(frozen=True)
class Trajectory:
    """n sampled episodes: states [n, H+1, p], actions [n, H, q], adversary [n, H, qbar]."""

    states: torch.Tensor
    actions: torch.Tensor
    adversary_actions: torch.Tensor
    rewards: torch.Tensor
    utilities: torch.Tensor

    @property
    def J_r(self) -> torch.Tensor:
        """Return per episode, sum_{h=0}^{H-1} r(s_h, a_h, abar_h) (eqn:reward_fn), shape [n]."""
        return self.rewards.sum(-1)

    @property
    def J_u(self) -> torch.Tensor:
        """Utility per episode, sum_{h=0}^{H-1} u(s_h, a_h, abar_h) (eqn:utility_fn), [n]."""
        return self.utilities.sum(-1)

    @property
    def inputs(self) -> torch.Tensor:
        """Model inputs z_h = (s_h, a_h, abar_h), shape [n, H, p + q + qbar]."""
        return torch.cat([self.states[:, :-1], self.actions, self.adversary_actions], -1)

    @property
    def targets(self) -> torch.Tensor:
        """State differences s_{h+1} - s_h that the GP learns, shape [n, H, p]."""
        return self.states[:, 1:] - self.states[:, :-1]


class Task:
    """Base class of the two-player tasks; subclasses implement ``f``, ``r`` and ``u``.

    Subclasses set, in ``__init__``, through `_setup`: dimensions, boxes, ``s0``,
    the initial-state box, ``horizon``, ``noise_std``, the default threshold ``b`` and
    the Lipschitz records. The state box is the operating region: it is where numerical
    Lipschitz estimates are taken and what the Gymnasium adapter reports.
    """

    name: str = "task"
    #: indices of the state components that are angles (2 pi-periodic in f, r and u);
    #: periodic RBF policies (``gp_rhc.policies.rbf_options``) and the periodic GP kernel
    #: (``model.kernel = "rbf_angles"``) read them
    angles: tuple[int, ...] = ()

    def _setup(
        self,
        *,
        state_low,
        state_high,
        action_low,
        action_high,
        adversary_low,
        adversary_high,
        s0,
        horizon: int,
        noise_std: float,
        b: float,
        init_low=None,
        init_high=None,
    ) -> None:
        f64 = torch.float64
        self.state_low = torch.as_tensor(state_low, dtype=f64)
        self.state_high = torch.as_tensor(state_high, dtype=f64)
        self.action_low = torch.as_tensor(action_low, dtype=f64)
        self.action_high = torch.as_tensor(action_high, dtype=f64)
        self.adversary_low = torch.as_tensor(adversary_low, dtype=f64)
        self.adversary_high = torch.as_tensor(adversary_high, dtype=f64)
        self.state_dim = self.state_low.numel()
        self.action_dim = self.action_low.numel()
        self.adversary_dim = self.adversary_low.numel()
        self.horizon = require_int("horizon", horizon)
        self.noise_std = require_float("noise_std", noise_std, low=0.0)
        self.b = require_float("b", b, low=0.0, high=float(self.horizon))
        self.s0 = torch.as_tensor(s0, dtype=f64).reshape(self.state_dim)
        self.init_low = self.s0 if init_low is None else torch.as_tensor(init_low, dtype=f64)
        self.init_high = self.s0 if init_high is None else torch.as_tensor(init_high, dtype=f64)
        check_batch(self.name, "s0", self.s0, self.state_dim)

    # -- the three functions of the task, checked at the boundary ---------------------

    def dynamics(self, s: torch.Tensor, a: torch.Tensor, abar: torch.Tensor) -> torch.Tensor:
        """The true mean transition f(s, a, abar) (eqn:transition without noise), [..., p]."""
        return self.f(*self.check_inputs("dynamics", s, a, abar))

    def reward(self, s: torch.Tensor, a: torch.Tensor, abar: torch.Tensor) -> torch.Tensor:
        """Per-step reward r(s, a, abar) in [0, 1], shape [...]."""
        return self.r(*self.check_inputs("reward", s, a, abar))

    def utility(self, s: torch.Tensor, a: torch.Tensor, abar: torch.Tensor) -> torch.Tensor:
        """Per-step utility u(s, a, abar) in [0, 1], shape [...]."""
        return self.u(*self.check_inputs("utility", s, a, abar))

    # -- the raw maps a task implements (batched, unchecked: the hot path) -------------

    def f(self, s: torch.Tensor, a: torch.Tensor, abar: torch.Tensor) -> torch.Tensor:
        """f(s, a, abar) [..., p] on broadcast inputs [..., p], [..., q], [..., qbar], unchecked."""
        raise NotImplementedError  # pragma: no cover - abstract

    def r(self, s: torch.Tensor, a: torch.Tensor, abar: torch.Tensor) -> torch.Tensor:
        """r(s, a, abar) in [0, 1], shape [...], unchecked."""
        raise NotImplementedError  # pragma: no cover - abstract

    def u(self, s: torch.Tensor, a: torch.Tensor, abar: torch.Tensor) -> torch.Tensor:
        """u(s, a, abar) in [0, 1], shape [...], unchecked."""
        raise NotImplementedError  # pragma: no cover - abstract

    #: Optional hook: a known prior mean m(z) [..., p] of f(z) - s that the exact GP uses
    #: (the RKHS world's -mean_decay s); None: zero.
    mean_function: Callable[[torch.Tensor], torch.Tensor] | None = None

    #: Optional hook: the state components the agent observes (an observation attack's
    #: agent sees only the shifted observation); None: the whole state.
    agent_features: tuple[int, ...] | None = None

    def true_difference(self, z: torch.Tensor) -> torch.Tensor:
        """f(s, a, abar) - s at z = (s, a, abar) [..., d]: what the model learns, [..., p]."""
        s, a, abar = self.split(z)
        return self.f(s, a, abar) - s

    def sample_box(self, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """n inputs z [n, d] uniform on the operating box of z = (s, a, abar)."""
        low, high = self.input_low, self.input_high
        u = torch.rand(require_int("n", n), low.shape[0], generator=generator, dtype=torch.float64)
        return low + (high - low) * u

    def check_inputs(
        self, where: str, s: torch.Tensor, a: torch.Tensor, abar: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Validate shapes, finiteness and action boxes; return broadcast (s, a, abar)."""
        where = f"{self.name}.{where}"
        check_batch(where, "s", s, self.state_dim)
        check_batch(where, "a", a, self.action_dim)
        check_batch(where, "abar", abar, self.adversary_dim)
        check_in_box(where, "a", a, self.action_low, self.action_high)
        check_in_box(where, "abar", abar, self.adversary_low, self.adversary_high)
        batch = broadcast_batch(where, [("s", s), ("a", a), ("abar", abar)])
        return (
            s.expand(*batch, self.state_dim),
            a.expand(*batch, self.action_dim),
            abar.expand(*batch, self.adversary_dim),
        )

    def inputs_pass(self, s: torch.Tensor, a: torch.Tensor, abar: torch.Tensor) -> bool:
        """Whether ``check_inputs`` would accept (s, a, abar) as they are, given shapes it
        has accepted before: floating tensors, s finite, the actions in their boxes (a
        non-finite action never is). One synchronisation instead of ``check_inputs``'s
        five, for a rollout's every step; where it says no, ``check_inputs`` names the
        fault.
        """
        if not all(isinstance(x, torch.Tensor) and x.is_floating_point() for x in (s, a, abar)):
            return False
        ok = torch.isfinite(s).all()
        for x, low, high in (
            (a, self.action_low, self.action_high),
            (abar, self.adversary_low, self.adversary_high),
        ):
            ok = ok & (box_excess(x, low, high) <= BOX_TOLERANCE).all()
        return bool(ok)

    # -- sampling ----------------------------------------------------------------------

    def initial_state(self, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """n initial states [n, p]: s0 repeated, or uniform on the initial box if it is wide."""
        require_int("n", n)
        width = self.init_high - self.init_low
        u = torch.rand(n, self.state_dim, generator=generator, dtype=torch.float64)
        return self.init_low + u * width

    def step(
        self,
        s: torch.Tensor,
        a: torch.Tensor,
        abar: torch.Tensor,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Sample s' = f(s, a, abar) + w with w ~ N(0, noise_std^2 I) (sigma-sub-Gaussian)."""
        return self._add_noise(self.dynamics(s, a, abar), generator)

    def _add_noise(self, mean: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        if self.noise_std == 0.0:
            return mean
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        return mean + self.noise_std * noise

    def rollout(
        self,
        policy: Policy,
        adversary: Policy,
        n: int = 1,
        generator: torch.Generator | None = None,
        s0: torch.Tensor | None = None,
    ) -> Trajectory:
        """Sample n true episodes of H steps, a_h = policy(s_h) and abar_h = adversary(s_h).

        ``s0`` ([n, p] or [p]) overrides the task's initial state; by default the
        episodes start from [`initial_state`][gp_rhc.envs.base.Task.initial_state]. The rollout is
        differentiable in the
        policies' parameters.
        """
        require_int("n", n)
        if s0 is None:
            s = self.initial_state(n, generator)
        else:
            s = check_batch(f"{self.name}.rollout", "s0", s0, self.state_dim).expand(
                n, self.state_dim
            )
        states, actions, advs, rewards, utils = [s], [], [], [], []
        for _ in range(self.horizon):
            a, abar = policy(s), adversary(s)
            s_, a, abar = self.check_inputs("rollout", s, a, abar)
            rewards.append(self.r(s_, a, abar))
            utils.append(self.u(s_, a, abar))
            s = self._add_noise(self.f(s_, a, abar), generator)
            states.append(s)
            actions.append(a)
            advs.append(abar)
        return Trajectory(
            torch.stack(states, 1),
            torch.stack(actions, 1),
            torch.stack(advs, 1),
            torch.stack(rewards, 1),
            torch.stack(utils, 1),
        )

    def random_rollout(self, n: int, generator: torch.Generator | None = None) -> Trajectory:
        """n true episodes under uniformly random actions: a_h and abar_h drawn i.i.d. per
        step and episode on their boxes, from the task's initial states (a warm-up's data
        D_0; theory/README.md choice 54). The initial states, actions and noise all come
        from ``generator``."""
        return self.rollout(
            uniform_policy(self.action_low, self.action_high, generator),
            uniform_policy(self.adversary_low, self.adversary_high, generator),
            n,
            generator,
        )

    # -- Lipschitz constants -----------------------------------------------------------

    @cached_property
    def lipschitz(self) -> dict[str, Lipschitz]:
        """The Lipschitz constants of f, r and u ({"f", "r", "u"}: :class:`Lipschitz`),
        computed on first use (:meth:`lipschitz_constants`), so that building a task, as
        validating a config does, costs no Jacobians (a numerical L_f: 0.2-0.6 s)."""
        return self.lipschitz_constants()

    def lipschitz_constants(self) -> dict[str, Lipschitz]:
        """The task's Lipschitz constants of f, r and u, each with how it was obtained."""
        raise NotImplementedError(
            f"task {type(self).__name__} defines no lipschitz_constants(): return "
            '{"f": Lipschitz(...), "r": ..., "u": ...} (value None where unknown)'
        )

    @property
    def L_f(self) -> float | None:
        """Lipschitz constant of f on z = (s, a, abar) (Assumption assume1)."""
        return self.lipschitz["f"].value

    @property
    def L_r(self) -> float | None:
        """Lipschitz constant of the reward r."""
        return self.lipschitz["r"].value

    @property
    def L_u(self) -> float | None:
        """Lipschitz constant of the utility u."""
        return self.lipschitz["u"].value

    @property
    def input_dim(self) -> int:
        """Dimension of the model input z = (s, a, abar)."""
        return self.state_dim + self.action_dim + self.adversary_dim

    @property
    def input_low(self) -> torch.Tensor:
        """Lower corner of the operating box of z = (s, a, abar)."""
        return torch.cat([self.state_low, self.action_low, self.adversary_low])

    @property
    def input_high(self) -> torch.Tensor:
        """Upper corner of the operating box of z = (s, a, abar)."""
        return torch.cat([self.state_high, self.action_high, self.adversary_high])

    def split(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Split z = (s, a, abar) [..., p+q+qbar] into its three parts."""
        p, q = self.state_dim, self.action_dim
        return z[..., :p], z[..., p : p + q], z[..., p + q :]

    def estimate_lipschitz(self, which: str, n: int = 20000, seed: int = 0) -> Lipschitz:
        """Numerical Lipschitz estimate of f, r or u over the operating box.

        The largest spectral norm of the Jacobian in z over ``n`` uniform samples of the
        box, times a 1.1 safety margin. It is an estimate, not a bound: a sharper peak
        between the samples would be missed.
        """
        fn = {"f": self.f, "r": self.r, "u": self.u}[which]
        g = torch.Generator().manual_seed(seed)
        low, high = self.input_low, self.input_high
        z = low + torch.rand(n, low.numel(), generator=g, dtype=torch.float64) * (high - low)
        peak = max_jacobian_norm(lambda x: fn(*self.split(x)), z)
        return Lipschitz(
            1.1 * peak,
            f"estimate: 1.1 x max Jacobian spectral norm over {n} uniform samples of the "
            "operating box (seed 0)",
        )

    def logged(self, trajectory: Trajectory) -> dict:
        """Task-specific episode metrics logged beside J_r and J_u (the published code's
        logged reward and cost, where a task has them), averaged over the episodes."""
        return {"logged_reward": math.nan, "logged_cost": math.nan}

    def describe(self) -> dict:
        """A JSON-ready summary: dimensions, horizon, noise, threshold and constants."""
        return {
            "name": self.name,
            "state_dim": self.state_dim,
            "action_dim": self.action_dim,
            "adversary_dim": self.adversary_dim,
            "horizon": self.horizon,
            "noise_std": self.noise_std,
            "b": self.b,
            "s0": self.s0.tolist(),
            "random_start": bool((self.init_high > self.init_low).any()),
            "lipschitz": {
                k: {"value": v.value, "method": v.method} for k, v in self.lipschitz.items()
            },
        }


def uniform_policy(low: torch.Tensor, high: torch.Tensor, generator: torch.Generator | None):
    """A policy that ignores the state: actions drawn i.i.d. uniformly on the box
    [low, high] (each [m]) for every state of a batch [..., p], from ``generator``."""

    def act(s: torch.Tensor) -> torch.Tensor:
        u = torch.rand(*s.shape[:-1], low.numel(), generator=generator, dtype=low.dtype)
        return low + (high - low) * u

    return act
