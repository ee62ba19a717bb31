"""Learning algorithms on the shared machinery: RHC-UCRL (Algorithm 1) and its baselines."""

from gp_rhc.algorithms.rhc_ucrl import RHCUCRL, make_algorithm

__all__ = ["RHCUCRL", "make_algorithm"]
