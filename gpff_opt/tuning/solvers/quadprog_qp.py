"""quadprog (Goldfarb–Idnani dual active-set, the R/Fortran code of Berwin Turlach) as a solver.

quadprog solves min ½xᵀGx − aᵀx s.t. Cᵀx ≥ b and keeps no state: every call factorises the
nθ×nθ Hessian afresh (microseconds) and starts from the unconstrained minimiser — there is no
warm start. Two-sided rows l ≤ aᵀx ≤ u become aᵀx ≥ l and −aᵀx ≥ −u (infinite sides dropped); the
multipliers are mapped back to OSQP's convention y = λ_upper − λ_lower.
"""

from __future__ import annotations

import time
from typing import ClassVar

import numpy as np

from ..qp import QuadraticProgram
from ..result import SolverOutput
from ..status import Status
from .base import QPSolver

__all__ = ["QuadprogSolver"]


class QuadprogSolver(QPSolver):
    """quadprog: exact (active-set) strictly convex dense QPs; stateless, no settings."""

    name = "quadprog"
    REQUIRED_MODULES = ("quadprog",)
    TOLERANCE = 1e-9
    DEFAULT_OPTIONS: ClassVar[dict] = {}

    def prepare(self, n: int, capacity: int) -> None:
        """Import the extension module now, so that the first update does not pay for it."""
        import quadprog  # noqa: F401

    def solve(self, qp: QuadraticProgram, warm_start: SolverOutput | None = None) -> SolverOutput:
        import quadprog

        n, m = qp.n, qp.m
        up = np.flatnonzero(np.isfinite(qp.u))
        lo = np.flatnonzero(np.isfinite(qp.l))
        C: np.ndarray | None
        b: np.ndarray | None
        if up.size + lo.size:
            C = np.ascontiguousarray(np.vstack([-qp.A[up], qp.A[lo]]).T)
            b = np.concatenate([-qp.u[up], qp.l[lo]])
        else:  # no finite side: quadprog takes no constraint matrix
            C = b = None
        t0 = time.perf_counter()
        try:
            x, _, _, it, lagr, _ = quadprog.solve_qp(np.array(qp.P, dtype=float), -np.asarray(qp.q, dtype=float),
                                                     C, b, 0)
        except ValueError as exc:
            seconds = time.perf_counter() - t0
            text = str(exc)
            status = Status.INFEASIBLE if "inconsistent" in text else Status.SOLVER_ERROR
            return SolverOutput(None, None, status, seconds=seconds, raw_status=f"quadprog: {text}")
        seconds = time.perf_counter() - t0
        y = np.zeros(m)
        if m:
            np.add.at(y, up, lagr[:up.size])
            np.add.at(y, lo, -lagr[up.size:])
        return SolverOutput(np.asarray(x, dtype=float).copy(), y, Status.OPTIMAL, iterations=int(it[0]),
                            seconds=seconds, raw_status="solved")
