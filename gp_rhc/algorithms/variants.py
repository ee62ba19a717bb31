"""The algorithm variants: RHC-UCRL (Algorithm 1) and the baselines, one record each.

Every variant runs the same loop (play, observe, plan lines 9 and 10); a
[`Variant`][gp_rhc.algorithms.variants.Variant] says what it changes. A new baseline is a
new record, registered with [`register_variant`][gp_rhc.algorithms.variants.register_variant]:

- ``rhc_ucrl``: Algorithm 1 as written;
- ``rh_ucrl`` (Curi et al. 2021): no constraint, lam = 0;
- ``nominal`` (H-UCRL style): line 9 plans against no adversary (a zero push), the
  played adversary still comes from line 10;
- ``primal_dual``: one scalarised adversary on J_r + nu (J_u - b) in both lines, with
  dual ascent nu <- [nu + dual_lr (b - J_u)]_+ on the observed utility, from nu = 0;
- ``greedy``: plans on the mean model (beta = 0, no hallucination);
- ``pessimistic``: the agent plans on J^(p) (line 9's etas descend).
"""

from __future__ import annotations

from dataclasses import dataclass

from gp_rhc.solvers import ETA_SENSES, OBJECTIVES
from gp_rhc.validation import require_choice


@dataclass(frozen=True)
class Variant:
    """What one algorithm changes in Algorithm 1.

    Attributes:
        name: the config's ``algorithm`` value.
        constrained: False: the penalty weight is 0 (the config's lam is ignored).
        objective: ``"rectified"`` (J_r - w [b - J_u]_+, eqn:surrogate) or
            ``"lagrangian"`` (J_r + w (J_u - b), one adversary for both terms).
        dual: the weight is a multiplier nu updated by dual ascent on the observed utility
            (``objective`` should then be ``"lagrangian"``).
        line9_adversary: False: line 9 plans against no adversary (the box's centre), not
            against a minimising one.
        line9_eta_sense: ``"optimistic"`` (J^(o), eqn:opt_def) or ``"pessimistic"``
            (J^(p), eqn:pes_def) for the agent's program.
        hallucinate: False: plan on the mean model with beta = 0.
    """

    name: str
    constrained: bool = True
    objective: str = "rectified"
    dual: bool = False
    line9_adversary: bool = True
    line9_eta_sense: str = "optimistic"
    hallucinate: bool = True

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise ValueError(
                f"variant {self.name!r}: `objective` must be 'rectified' or 'lagrangian', "
                f"got {self.objective!r}"
            )
        if self.line9_eta_sense not in ETA_SENSES:
            raise ValueError(
                f"variant {self.name!r}: `line9_eta_sense` must be 'optimistic' or "
                f"'pessimistic', got {self.line9_eta_sense!r}"
            )


VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        Variant("rhc_ucrl"),
        Variant("rh_ucrl", constrained=False),
        Variant("nominal", line9_adversary=False),
        Variant("primal_dual", objective="lagrangian", dual=True),
        Variant("greedy", hallucinate=False),
        Variant("pessimistic", line9_eta_sense="pessimistic"),
    )
}
ALGORITHMS = tuple(VARIANTS)  # the built-in names, in this order


def register_variant(variant: Variant) -> Variant:
    """Register a baseline under ``variant.name`` (what configs call it).

    Args:
        variant: the record; a built-in name cannot be replaced.

    Returns:
        ``variant``.

    Raises:
        ValueError: the name is taken by another record.
    """
    if variant.name in VARIANTS and VARIANTS[variant.name] != variant:
        raise ValueError(f"algorithm name {variant.name!r} is taken")
    VARIANTS[variant.name] = variant
    return variant


def variant(name: str) -> Variant:
    """The registered variant ``name``, or a ValueError listing the names."""
    return VARIANTS[require_choice("algorithm", name, tuple(VARIANTS))]
