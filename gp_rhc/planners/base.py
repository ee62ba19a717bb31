"""The planner contract: what Algorithm 1's lines 9 and 10 take and give back.

A planner is any object with [`plan`][gp_rhc.planners.base.Planner.plan]: given the
episode's [`PlanningProblem`][gp_rhc.planners.base.PlanningProblem] (the model, beta_t,
the weight, b, the variant) and the played pair to warm-start from, it chooses pi_t (line
9) and pibar_t (line 10) and returns a [`PlanResult`][gp_rhc.planners.base.PlanResult].
Its diagnostics become ledger columns; its hallucination policies, if it has any, go into
the episode record for the audits.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import torch

from gp_rhc.policies import BoxPolicy

if TYPE_CHECKING:  # pragma: no cover
    from gp_rhc.algorithms.variants import Variant


@dataclass(frozen=True)
class PlanningProblem:
    """One episode's planning problem.

    Attributes:
        task: the task (its reward, utility, boxes and horizon; not its true f).
        model: the dynamics model after the episode's data
            ([`DynamicsModel`][gp_rhc.models.base.DynamicsModel]).
        beta: beta_t of the confidence set M_t (0 for a variant that does not hallucinate).
        weight: lam of the rectified objective, or the multiplier nu of the Lagrangian.
        b: the utility threshold.
        variant: what the algorithm changes ([`Variant`][gp_rhc.algorithms.variants.Variant]).
        generator: every random draw of the solve comes from it.
    """

    task: object
    model: object
    beta: float
    weight: float
    b: float
    variant: Variant
    generator: torch.Generator


@dataclass
class PlanResult:
    """What a planner chose.

    Attributes:
        policy: pi_t (line 9).
        adversary: pibar_t (line 10).
        hallucination: the eta policies of each line, ``{"line9": {name: eta}, "line10":
            {...}}`` with names ``eta_r`` / ``eta_u`` (or one ``eta``), or None for a
            planner without them; the audits start their eta searches from these.
        diagnostics: numbers for the ledger (one column each, named by the key).
    """

    policy: BoxPolicy
    adversary: BoxPolicy
    hallucination: dict[str, dict[str, BoxPolicy]] | None = None
    diagnostics: dict[str, float] = field(default_factory=dict)


@runtime_checkable
class Planner(Protocol):
    """Solves lines 9 and 10.

    Attributes:
        diagnostic_columns: the keys its ``PlanResult.diagnostics`` hold (the ledger's
            extra columns, declared up front; a key not declared is added when it appears).

    A planner that searches a finite class of agents may also declare ``policy_class``
    (their parameter vectors [N, P]): the oracle pi* is then the best of that class, so
    regret is measured in the class the algorithm optimises over.
    """

    diagnostic_columns: tuple[str, ...]

    def hallucination(self) -> dict[str, dict[str, BoxPolicy]] | None:
        """The planner's current eta policies, as in ``PlanResult.hallucination`` (the
        warm starts of its next solve; before the first, its initial ones), or None."""
        ...  # pragma: no cover - protocol

    def plan(self, problem: PlanningProblem, policy: BoxPolicy, adversary: BoxPolicy) -> PlanResult:
        """Choose (pi_t, pibar_t), warm-started from (and written into) ``policy`` and
        ``adversary``."""
        ...  # pragma: no cover - protocol
