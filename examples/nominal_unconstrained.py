"""A new baseline in one file: H-UCRL without the constraint (nominal line 9, lam = 0)."""

from gp_rhc.algorithms import Variant, register_variant

register_variant(Variant("nominal_unconstrained", constrained=False, line9_adversary=False))
