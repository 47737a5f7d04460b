"""cvxpy adapters (OSQP — the default — and Clarabel), compiled once and re-solved each trial.

The problem is posed on the nθ×nθ data only: objective ½‖F x‖² + qᵀx with F the Cholesky
factor of P (so the problem is DPP: F, q, A, l, u are cvxpy ``Parameter`` objects), and the
constraint rows padded to a fixed capacity (padding rows are 0 ≤ 1). The capacity is the row
budget the ILCBF problem announces (``QuadraticProgram.capacity``, fixed per problem), so the
problem is compiled once — in :meth:`prepare`, before the first trial — and every update,
whatever its number of constraint-generation rows, only sets parameter values and warm-starts.
"""

from __future__ import annotations

import time
from typing import ClassVar

import numpy as np
import scipy.linalg as sla

from ..qp import QuadraticProgram
from ..result import SolverOutput
from ..status import Status
from .base import QPSolver

__all__ = ["CvxpyOSQPSolver", "CvxpyClarabelSolver"]

_BIG = 1e20  # stands for ±inf in cvxpy parameter values (variables are O(1) after scaling)


def _capacity(m: int, hint: int = 0) -> int:
    """Rows to allocate for a QP with ``m`` rows: the announced budget ``hint`` when it holds them,
    else the next power of two ≥ max(8, m) (a rebuild, only when the budget was exceeded)."""
    if hint >= m and hint > 0:
        return int(hint)
    cap = 8
    while cap < m:
        cap *= 2
    return cap


# OSQP 1.x settings (osqp.OSQP().settings), accepted by the direct and the cvxpy adapter
OSQP_SETTINGS = ("adaptive_rho", "adaptive_rho_fraction", "adaptive_rho_interval", "adaptive_rho_tolerance",
                 "alpha", "cg_max_iter", "cg_precond", "cg_tol_fraction", "cg_tol_reduction", "check_dualgap",
                 "check_termination", "delta", "eps_abs", "eps_dual_inf", "eps_prim_inf", "eps_rel",
                 "linsys_solver", "max_iter", "polish_refine_iter", "polishing", "rho", "scaled_termination",
                 "scaling", "sigma", "time_limit", "verbose", "warm_starting")


class _CvxpyQPSolver(QPSolver):
    BACKEND = ""
    BIG = _BIG  # finite stand-in for a missing side (a parameter cannot be inf)
    REQUIRED_MODULES: ClassVar[tuple[str, ...]] = ("cvxpy",)
    WARM_START = True

    def __init__(self, **options) -> None:
        self._set_options(options)
        self._cache: dict[tuple[int, int], tuple] = {}

    def prepare(self, n: int, capacity: int) -> None:
        """Compile the parameterised problem for ``n`` variables and ``capacity`` rows now: cvxpy
        compiles on the first ``solve``, so one solve of an inert problem (P = I, q = 0, rows
        −1 ≤ 0 ≤ 1) is run; every later solve only refills the parameters."""
        cap = _capacity(capacity, capacity)
        if (n, cap) in self._cache:
            return
        inert = QuadraticProgram(np.eye(n), np.zeros(n), np.zeros((0, n)), np.zeros(0), np.zeros(0), capacity=cap)
        self.solve(inert)

    def _compiled(self, n: int, cap: int):
        key = (n, cap)
        if key not in self._cache:
            import cvxpy as cp

            x = cp.Variable(n)
            F = cp.Parameter((n, n))
            q = cp.Parameter(n)
            A = cp.Parameter((cap, n))
            lo = cp.Parameter(cap)
            hi = cp.Parameter(cap)
            cons = [A @ x <= hi, A @ x >= lo]
            prob = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(F @ x) + q @ x), cons)
            self._cache[key] = (prob, x, F, q, A, lo, hi, cons)
        return self._cache[key]

    def solve(self, qp: QuadraticProgram, warm_start: SolverOutput | None = None) -> SolverOutput:
        import cvxpy as cp

        n, m = qp.n, qp.m
        cap = _capacity(m, qp.capacity)
        prob, x, F, q, A, lo, hi, cons = self._compiled(n, cap)
        try:
            L = sla.cholesky(qp.P, lower=True)
        except np.linalg.LinAlgError as exc:
            return SolverOutput(None, None, Status.SOLVER_ERROR, raw_status=f"P not positive definite: {exc}")
        F.value = L.T
        q.value = qp.q
        Av = np.zeros((cap, n))
        Av[:m] = qp.A
        lv = -np.ones(cap)
        uv = np.ones(cap)
        lv[:m] = np.clip(qp.l, -self.BIG, self.BIG)
        uv[:m] = np.clip(qp.u, -self.BIG, self.BIG)
        A.value, lo.value, hi.value = Av, lv, uv
        if warm_start is not None and warm_start.x is not None and warm_start.x.shape == (n,):
            x.value = warm_start.x
        t0 = time.perf_counter()
        try:
            prob.solve(solver=self.BACKEND, warm_start=True, **self.options)
        except cp.error.SolverError as exc:
            return SolverOutput(None, None, Status.SOLVER_ERROR, seconds=time.perf_counter() - t0,
                                raw_status=f"{self.BACKEND} failed: {exc}")
        seconds = time.perf_counter() - t0
        status = self.map_status(prob.status)
        info = {}
        stats = prob.solver_stats
        extra = getattr(stats, "extra_stats", None)
        polish = getattr(getattr(extra, "info", None), "status_polish", None)
        if polish is not None:
            info["status_polish"] = int(polish)
            # OSQP's polish failed: cvxpy still says "optimal" at ~1e-4 accuracy — don't trust it
            if status is Status.OPTIMAL and int(polish) not in (1, 2):  # 2: no active set found
                status = Status.OPTIMAL_INACCURATE
        if x.value is None:
            return SolverOutput(None, None, status if status is not Status.OPTIMAL else Status.SOLVER_ERROR,
                                iterations=int(stats.num_iters or 0), seconds=seconds, raw_status=str(prob.status),
                                info=info)
        # OSQP convention: y = y_upper − y_lower on rows l ≤ Ax ≤ u
        y_hi = np.asarray(cons[0].dual_value, dtype=float).reshape(-1)[:m] if m else np.zeros(0)
        y_lo = np.asarray(cons[1].dual_value, dtype=float).reshape(-1)[:m] if m else np.zeros(0)
        return SolverOutput(np.asarray(x.value, dtype=float).copy(), y_hi - y_lo, status,
                            iterations=int(stats.num_iters or 0), seconds=seconds,
                            raw_status=str(prob.status), info=info)


# cvxpy's status constants are plain strings (cvxpy.settings); mapped without importing cvxpy
_CVXPY_STATUS_MAP = {
    "optimal": Status.OPTIMAL,
    "optimal_inaccurate": Status.OPTIMAL_INACCURATE,
    "infeasible": Status.INFEASIBLE,
    "infeasible_inaccurate": Status.INFEASIBLE,
    "unbounded": Status.UNBOUNDED,
    "unbounded_inaccurate": Status.UNBOUNDED,
    "user_limit": Status.MAX_ITER,
    "solver_error": Status.SOLVER_ERROR,
}


class CvxpyOSQPSolver(_CvxpyQPSolver):
    """cvxpy + OSQP (the default): DPP-compiled once, warm-started, polish status checked."""

    name = "cvxpy-osqp"
    BACKEND = "OSQP"
    REQUIRED_MODULES = ("cvxpy", "osqp")
    TOLERANCE = 1e-6
    STATUS_MAP = _CVXPY_STATUS_MAP
    DEFAULT_OPTIONS = {"eps_abs": 1e-8, "eps_rel": 1e-8, "polishing": True, "max_iter": 10000,
                       "verbose": False}

    @classmethod
    def valid_options(cls) -> tuple[str, ...]:
        return OSQP_SETTINGS


class CvxpyClarabelSolver(_CvxpyQPSolver):
    """cvxpy + Clarabel (interior point)."""

    name = "cvxpy-clarabel"
    BACKEND = "CLARABEL"
    # an interior-point method sees a 1e20 bound as a real (badly scaled) constraint and stalls
    # ("unbounded"/"solver_error" on one-sided θ bounds); in the scaled QP x and Ax are O(1), so
    # 1e6 is far outside any optimum — and the polish and KKT check use the true ±inf rows
    BIG = 1e6
    REQUIRED_MODULES = ("cvxpy", "clarabel")
    TOLERANCE = 1e-6
    STATUS_MAP = _CVXPY_STATUS_MAP
    DEFAULT_OPTIONS = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10, "verbose": False}

    @classmethod
    def valid_options(cls) -> tuple[str, ...] | None:
        try:
            import clarabel
        except ImportError:  # pragma: no cover - clarabel is a core dependency
            return None
        return tuple(sorted(a for a in dir(clarabel.DefaultSettings()) if not a.startswith("_") and a != "default"))
