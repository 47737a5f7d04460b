"""OSQP called directly: set up once per problem shape, then ``update`` and warm start.

The QP data are dense and small (nθ columns, at most a few dozen rows); the sparsity pattern
is kept fixed (all entries, rows padded to a capacity) so each trial only calls
``update(q=, l=, u=, Px=, Ax=)``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..qp import QuadraticProgram
from ..result import SolverOutput
from ..status import Status
from .base import QPSolver
from .cvxpy_qp import OSQP_SETTINGS, _capacity

__all__ = ["OSQPDirectSolver"]


class OSQPDirectSolver(QPSolver):
    """Direct OSQP interface (osqp ≥ 1.0)."""

    name = "osqp"
    REQUIRED_MODULES = ("osqp",)
    WARM_START = True
    TOLERANCE = 1e-6
    DEFAULT_OPTIONS = {"eps_abs": 1e-8, "eps_rel": 1e-8, "polishing": True, "max_iter": 10000,
                       "verbose": False}
    # OSQP 1.x status_val codes
    STATUS_MAP = {1: Status.OPTIMAL, 2: Status.OPTIMAL_INACCURATE, 3: Status.INFEASIBLE,
                  4: Status.INFEASIBLE, 5: Status.UNBOUNDED, 6: Status.UNBOUNDED,
                  7: Status.MAX_ITER, 8: Status.TIME_LIMIT, 9: Status.SOLVER_ERROR,
                  10: Status.SOLVER_ERROR, 11: Status.SOLVER_ERROR}

    @classmethod
    def valid_options(cls) -> tuple[str, ...]:
        return OSQP_SETTINGS

    def __init__(self, **options) -> None:
        self._set_options(options)
        self._model: Any = None  # osqp.OSQP, built on first solve
        self._key: tuple[int, int] | None = None

    def prepare(self, n: int, capacity: int) -> None:
        """Set OSQP up now for ``n`` variables and ``capacity`` rows (one solve of an inert problem:
        P = I, q = 0, padding rows −1 ≤ 0 ≤ 1), so that the first update only calls ``update``
        like every later one — the set-up (allocation, KKT factorisation) is not in its time."""
        cap = _capacity(capacity, capacity)
        if self._model is not None and self._key == (n, cap):
            return
        self.solve(QuadraticProgram(np.eye(n), np.zeros(n), np.zeros((0, n)), np.zeros(0), np.zeros(0), capacity=cap))

    def solve(self, qp: QuadraticProgram, warm_start: SolverOutput | None = None) -> SolverOutput:
        import osqp

        n, m = qp.n, qp.m
        cap = _capacity(m, qp.capacity)
        inf = osqp.constant("OSQP_INFTY")
        Pu = np.triu(qp.P)
        Pu_pattern = np.triu(np.ones((n, n)))
        Av = np.zeros((cap, n))
        Av[:m] = qp.A
        lv, uv = -np.ones(cap), np.ones(cap)
        lv[:m] = np.clip(qp.l, -inf, inf)
        uv[:m] = np.clip(qp.u, -inf, inf)
        # fixed dense pattern: CSC of the all-ones pattern, values filled in column order
        P_csc = sp.csc_matrix(Pu_pattern)
        P_csc.data = Pu.T[np.triu(np.ones((n, n))).T.astype(bool)]
        A_csc = sp.csc_matrix(np.ones((cap, n)))
        A_csc.data = Av.T.reshape(-1)
        # OSQP prints "Polishing not needed" on stdout whenever no row is active; polish only when
        # the unconstrained minimiser violates a row (then some row is active at the optimum)
        try:
            x_unc = -np.linalg.solve(qp.P, qp.q)
            need_polish = bool(m) and bool(np.any((qp.A @ x_unc > qp.u) | (qp.A @ x_unc < qp.l)))
        except np.linalg.LinAlgError:
            need_polish = True
        polishing = bool(self.options.get("polishing", True)) and need_polish
        opts = dict(self.options, polishing=polishing)
        t_setup = 0.0
        if self._model is None or self._key != (n, cap):
            t0 = time.perf_counter()
            self._model = osqp.OSQP()
            self._model.setup(P=P_csc, q=qp.q, A=A_csc, l=lv, u=uv, **opts)
            self._key = (n, cap)
            t_setup = time.perf_counter() - t0
        else:
            self._model.update(q=qp.q, l=lv, u=uv, Px=P_csc.data, Ax=A_csc.data)
            self._model.update_settings(polishing=polishing)
            if warm_start is not None and warm_start.x is not None and warm_start.x.shape == (n,):
                y0 = np.zeros(cap)
                if warm_start.y is not None and warm_start.y.shape[0] <= cap:
                    y0[: warm_start.y.shape[0]] = warm_start.y
                self._model.warm_start(x=warm_start.x, y=y0)
        t0 = time.perf_counter()
        res = self._model.solve(raise_error=False)
        seconds = time.perf_counter() - t0
        status = self.map_status(int(res.info.status_val))
        info = {"status_polish": int(res.info.status_polish), "setup_time": t_setup}
        # solved, but polishing was asked for and failed: ~1e-4 accurate (2 = no active set found)
        if status is Status.OPTIMAL and polishing and int(res.info.status_polish) not in (1, 2):
            status = Status.OPTIMAL_INACCURATE
        x = None if res.x is None or np.any(~np.isfinite(res.x)) else np.asarray(res.x, float).copy()
        y = None if res.y is None or np.any(~np.isfinite(res.y)) else np.asarray(res.y, float)[:m].copy()
        if x is None and status is Status.OPTIMAL:
            status = Status.SOLVER_ERROR
        return SolverOutput(x, y, status, iterations=int(res.info.iter), seconds=seconds,
                            raw_status=str(res.info.status), info=info)
