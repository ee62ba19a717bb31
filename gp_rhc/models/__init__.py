"""GP dynamics models: exact (cached Cholesky) and sparse (SGPR), one GP per state dimension."""

from gp_rhc.models.cholesky import JitterLog, NotPSDError
from gp_rhc.models.exact import ExactGPModel
from gp_rhc.models.sparse import SparseGPModel

__all__ = ["ExactGPModel", "JitterLog", "NotPSDError", "SparseGPModel"]
