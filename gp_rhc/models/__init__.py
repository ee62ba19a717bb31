"""Dynamics models: exact (cached Cholesky; in weight space for the linear kernel) and
sparse (SGPR) GPs, one per state dimension, and a probabilistic network ensemble (the
paper's experiments' model)."""

from gp_rhc.models.cholesky import JitterLog, NotPSDError
from gp_rhc.models.ensemble import EnsembleModel
from gp_rhc.models.exact import ExactGPModel
from gp_rhc.models.linear import LinearGPModel
from gp_rhc.models.sparse import SparseGPModel

__all__ = [
    "EnsembleModel",
    "ExactGPModel",
    "JitterLog",
    "LinearGPModel",
    "NotPSDError",
    "SparseGPModel",
]
