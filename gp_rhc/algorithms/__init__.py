"""Learning algorithms on the shared machinery: RHC-UCRL (Algorithm 1) and its baselines,
one [`Variant`][gp_rhc.algorithms.variants.Variant] record each."""

from gp_rhc.algorithms.rhc_ucrl import RHCUCRL, make_algorithm, penalty_weight
from gp_rhc.algorithms.variants import ALGORITHMS, VARIANTS, Variant, register_variant

__all__ = [
    "ALGORITHMS",
    "RHCUCRL",
    "VARIANTS",
    "Variant",
    "make_algorithm",
    "penalty_weight",
    "register_variant",
]
