"""gp-rhc: a testbed that makes the theory of RHC-UCRL checkable with GP dynamics."""

__version__ = "0.1.0"
