"""DAQP (dual active-set, Arnström et al. 2022) through ``daqp.Model``: set up once per QP shape,
then ``update`` — the previous active set is reused as the warm start.

DAQP's multipliers follow OSQP's sign convention for l ≤ Ax ≤ u (λ > 0: upper bound active).
Its set-up for the ILCBF QP (nθ ≤ a few dozen, ≤ 100 rows) takes microseconds, so a change of the
number of rows (a new constraint-generation round) re-runs ``setup`` rather than padding rows
(DAQP normalises rows, so inert all-zero padding rows are not an option).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..qp import QuadraticProgram
from ..result import SolverOutput
from ..status import Status
from .base import QPSolver

__all__ = ["DAQPSolver"]

_BIG = 1e30  # DAQP's own "infinite" bound magnitude


class DAQPSolver(QPSolver):
    """DAQP: exact (active-set) small dense QPs, warm-started from the last active set."""

    name = "daqp"
    REQUIRED_MODULES = ("daqp",)
    WARM_START = True
    TOLERANCE = 1e-9
    DEFAULT_OPTIONS = {"primal_tol": 1e-10, "dual_tol": 1e-12, "iter_limit": 1000}
    # exitflags (https://darnstrom.github.io/daqp/parameters)
    STATUS_MAP = {1: Status.OPTIMAL, 2: Status.OPTIMAL, -1: Status.INFEASIBLE, -2: Status.SOLVER_ERROR,
                  -3: Status.UNBOUNDED, -4: Status.MAX_ITER, -5: Status.SOLVER_ERROR, -6: Status.SOLVER_ERROR,
                  -7: Status.TIME_LIMIT}

    @classmethod
    def valid_options(cls) -> tuple[str, ...]:
        return ("abs_subopt", "cycle_tol", "dual_tol", "eps_prox", "eq_reduction", "eta_prox", "fval_bound",
                "iter_limit", "pivot_tol", "presolve", "primal_tol", "progress_tol", "refactor_tol",
                "rel_subopt", "rho_soft", "sing_tol", "time_limit", "w_soft", "zero_tol")

    def __init__(self, **options) -> None:
        self._set_options(options)
        self._model: Any = None  # daqp.DAQP, built by prepare()
        self._key: tuple[int, int] | None = None

    def prepare(self, n: int, capacity: int) -> None:
        """Import the extension module now, so that the first update does not pay for it."""
        import daqp  # noqa: F401

    def solve(self, qp: QuadraticProgram, warm_start: SolverOutput | None = None) -> SolverOutput:
        import daqp

        n, m = qp.n, qp.m
        H = np.ascontiguousarray(qp.P, dtype=float)
        f = np.ascontiguousarray(qp.q, dtype=float)
        A = np.ascontiguousarray(qp.A, dtype=float) if m else np.zeros((0, n))
        bu = np.ascontiguousarray(np.clip(qp.u, -_BIG, _BIG), dtype=float)
        bl = np.ascontiguousarray(np.clip(qp.l, -_BIG, _BIG), dtype=float)
        sense = np.zeros(m, dtype=np.intc)
        t_setup = 0.0
        t0 = time.perf_counter()
        if self._model is None or self._key != (n, m) or m == 0:  # daqp's update needs ≥ 1 row
            self._model = daqp.Model()
            flag, _ = self._model.setup(H, f, A, bu, bl, sense)
            if flag < 0:
                return SolverOutput(None, None, Status.SOLVER_ERROR, seconds=time.perf_counter() - t0,
                                    raw_status=f"daqp setup failed (exitflag {flag})")
            self._model.settings = dict(self.options)
            self._key = (n, m)
            t_setup = time.perf_counter() - t0
        else:
            flag = self._model.update(H, f, A, bu, bl)
            if flag < 0:
                return SolverOutput(None, None, Status.SOLVER_ERROR, seconds=time.perf_counter() - t0,
                                    raw_status=f"daqp update failed (exitflag {flag})")
        t1 = time.perf_counter()
        x, _, exitflag, info = self._model.solve()
        seconds = time.perf_counter() - t1
        status = self.map_status(int(exitflag))
        x = np.asarray(x, dtype=float).copy() if x is not None else None
        lam = np.asarray(info.get("lam", np.zeros(m)), dtype=float).reshape(-1)[:m].copy()
        if status is not Status.OPTIMAL or x is None or not np.all(np.isfinite(x)):
            x = x if status is Status.MAX_ITER else None
        return SolverOutput(x, lam if lam.shape == (m,) else None, status, iterations=int(info.get("iterations", 0)),
                            seconds=seconds, raw_status=f"exitflag {int(exitflag)}",
                            info={"setup_time": t_setup})
