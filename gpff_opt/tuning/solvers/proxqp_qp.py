"""ProxQP (proximal augmented Lagrangian, proxsuite; Bambade et al. 2022), dense backend: one
``QP`` object per problem sized to the announced row budget (``init`` once, ``update`` each
trial) and warm-started from the previous primal and dual answer.

Padding rows are −1 ≤ 0ᵀx ≤ 1 (inert). Bounds beyond ±1e20 are passed as ±1e20 (proxsuite's
"infinite"). Multipliers z follow OSQP's sign convention for l ≤ Cx ≤ u.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..qp import QuadraticProgram
from ..result import SolverOutput
from ..status import Status
from .base import QPSolver
from .cvxpy_qp import _capacity

__all__ = ["ProxQPSolver"]

_BIG = 1e20


class ProxQPSolver(QPSolver):
    """ProxQP dense: initialised once per (n, row budget), warm-started each trial."""

    name = "proxqp"
    REQUIRED_MODULES = ("proxsuite",)
    WARM_START = True
    TOLERANCE = 1e-6
    DEFAULT_OPTIONS = {"eps_abs": 1e-10, "eps_rel": 0.0, "max_iter": 10000, "verbose": False}

    @classmethod
    def valid_options(cls) -> tuple[str, ...] | None:
        try:
            import proxsuite
        except ImportError:
            return None
        st = proxsuite.proxqp.dense.QP(1, 0, 1).settings
        return tuple(sorted(a for a in dir(st) if not a.startswith("_")))

    def __init__(self, **options) -> None:
        self._set_options(options)
        self._qp: Any = None  # proxsuite.proxqp.dense.QP, built on first solve
        self._key: tuple[int, int] | None = None
        self._ready = False

    def _status_map(self):
        import proxsuite

        o = proxsuite.proxqp.QPSolverOutput
        return {o.PROXQP_SOLVED: Status.OPTIMAL, o.PROXQP_MAX_ITER_REACHED: Status.MAX_ITER,
                o.PROXQP_PRIMAL_INFEASIBLE: Status.INFEASIBLE, o.PROXQP_DUAL_INFEASIBLE: Status.UNBOUNDED,
                o.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: Status.INFEASIBLE, o.PROXQP_NOT_RUN: Status.SOLVER_ERROR}

    def prepare(self, n: int, capacity: int) -> None:
        """Allocate the dense workspace for ``n`` variables and ``capacity`` rows now."""
        self._allocate(n, _capacity(capacity, capacity))

    def _allocate(self, n: int, cap: int) -> None:
        import proxsuite

        if self._qp is None or self._key != (n, cap):
            self._qp = proxsuite.proxqp.dense.QP(n, 0, cap)
            for k, v in self.options.items():
                setattr(self._qp.settings, k, v)
            self._key = (n, cap)
            self._ready = False

    def solve(self, qp: QuadraticProgram, warm_start: SolverOutput | None = None) -> SolverOutput:
        import proxsuite

        n, m = qp.n, qp.m
        cap = _capacity(m, qp.capacity)
        t0 = time.perf_counter()
        self._allocate(n, cap)
        C = np.zeros((cap, n))
        C[:m] = qp.A
        lo, hi = -np.ones(cap), np.ones(cap)
        lo[:m], hi[:m] = np.clip(qp.l, -_BIG, _BIG), np.clip(qp.u, -_BIG, _BIG)
        P = np.ascontiguousarray(qp.P, dtype=float)
        if not self._ready:
            self._qp.init(P, qp.q, None, None, C, lo, hi)
            self._ready = True
        else:
            self._qp.update(H=P, g=qp.q, C=C, l=lo, u=hi)
        t_setup = time.perf_counter() - t0
        t1 = time.perf_counter()
        if warm_start is not None and warm_start.x is not None and warm_start.x.shape == (n,):
            self._qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START
            z0 = np.zeros(cap)
            if warm_start.y is not None and warm_start.y.shape[0] <= cap:
                z0[: warm_start.y.shape[0]] = warm_start.y
            self._qp.solve(np.asarray(warm_start.x, dtype=float), None, z0)
        else:
            self._qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.NO_INITIAL_GUESS
            self._qp.solve()
        seconds = time.perf_counter() - t1
        res = self._qp.results
        status = self._status_map().get(res.info.status, Status.SOLVER_ERROR)
        x = np.asarray(res.x, dtype=float).copy()
        y = np.asarray(res.z, dtype=float)[:m].copy()
        if not np.all(np.isfinite(x)) or status in (Status.INFEASIBLE, Status.UNBOUNDED, Status.SOLVER_ERROR):
            x = None
            if status is Status.OPTIMAL:
                status = Status.SOLVER_ERROR
        return SolverOutput(x, y if np.all(np.isfinite(y)) else None, status, iterations=int(res.info.iter),
                            seconds=seconds, raw_status=str(res.info.status).split(".")[-1],
                            info={"setup_time": t_setup})
