"""Tuning at a fixed position: criterion (9) as a QP, swappable solvers, the learning loop."""

from .filtered import FilteredBasis, filter_basis, filter_basis_blocks
from .ilcbf import ILCBFProblem
from .learning import ILCBF, LearningHistory, Tuner, check_result, learn
from .qp import KKTResiduals, QuadraticProgram, is_feasible, kkt_residuals, polish_active_set
from .registry import DEFAULT_SOLVER, available_solvers, get_solver, register_solver, registered_solvers
from .result import ActiveConstraint, RawAccuracy, SolverOutput, TuningResult
from .solvers.base import QPSolver
from .status import SUCCESS_STATUSES, Status
from .weights import ILCBFWeights

__all__ = [
    "ILCBFProblem", "filter_basis", "filter_basis_blocks", "FilteredBasis", "ILCBF", "LearningHistory", "Tuner", "check_result", "learn",
    "KKTResiduals", "QuadraticProgram", "kkt_residuals", "polish_active_set", "is_feasible", "DEFAULT_SOLVER",
    "available_solvers", "get_solver", "register_solver", "registered_solvers", "ActiveConstraint", "RawAccuracy",
    "SolverOutput", "TuningResult", "QPSolver", "Status", "SUCCESS_STATUSES", "ILCBFWeights",
]
