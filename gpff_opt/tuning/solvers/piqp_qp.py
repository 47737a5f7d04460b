"""PIQP (proximal interior point, Schwan et al. 2023) through its dense interface: ``setup`` once
per problem with the rows padded to the announced row budget, then ``update`` each trial.

Interior-point methods do not warm-start (PIQP has no warm-start call), so ``WARM_START`` is
False; the set-up (allocation, factorisation structure) is what is reused. Padding rows are
−1 ≤ 0ᵀx ≤ 1, inert for an interior-point method. Multipliers y = z_u − z_l (OSQP's convention).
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

__all__ = ["PIQPSolver"]


class PIQPSolver(QPSolver):
    """PIQP dense: set up once per (n, row budget), updated each trial."""

    name = "piqp"
    REQUIRED_MODULES = ("piqp",)
    TOLERANCE = 1e-6
    DEFAULT_OPTIONS = {"eps_abs": 1e-10, "eps_rel": 1e-10, "eps_duality_gap_abs": 1e-10,
                       "eps_duality_gap_rel": 1e-10, "max_iter": 250, "verbose": False}

    @classmethod
    def valid_options(cls) -> tuple[str, ...] | None:
        try:
            import piqp
        except ImportError:
            return None
        return tuple(sorted(a for a in dir(piqp.DenseSolver().settings) if not a.startswith("_")))

    def __init__(self, **options) -> None:
        self._set_options(options)
        self._solver: Any = None  # piqp.DenseSolver, built on first solve
        self._key: tuple[int, int] | None = None

    def _status_map(self):
        import piqp

        return {piqp.PIQP_SOLVED: Status.OPTIMAL, piqp.PIQP_MAX_ITER_REACHED: Status.MAX_ITER,
                piqp.PIQP_PRIMAL_INFEASIBLE: Status.INFEASIBLE, piqp.PIQP_DUAL_INFEASIBLE: Status.UNBOUNDED,
                piqp.PIQP_NUMERICS: Status.SOLVER_ERROR, piqp.PIQP_UNSOLVED: Status.SOLVER_ERROR,
                piqp.PIQP_INVALID_SETTINGS: Status.SOLVER_ERROR}

    def prepare(self, n: int, capacity: int) -> None:
        """Allocate for ``n`` variables and ``capacity`` rows now (a dummy problem)."""
        P = np.eye(n)
        self._setup(n, _capacity(capacity, capacity), P, np.zeros(n), np.zeros((0, n)), np.zeros(0), np.zeros(0))

    def _setup(self, n, cap, P, q, A, l, u):
        import piqp

        G = np.zeros((cap, n), order="F")
        G[: A.shape[0]] = A
        hl, hu = -np.ones(cap), np.ones(cap)
        hl[: A.shape[0]], hu[: A.shape[0]] = l, u
        t0 = time.perf_counter()
        if self._solver is None or self._key != (n, cap):
            self._solver = piqp.DenseSolver()
            for k, v in self.options.items():
                setattr(self._solver.settings, k, v)
            self._solver.setup(np.asfortranarray(P), q, None, None, G, hl, hu)
            self._key = (n, cap)
        else:
            self._solver.update(P=np.asfortranarray(P), c=q, G=G, h_l=hl, h_u=hu)
        return time.perf_counter() - t0

    def solve(self, qp: QuadraticProgram, warm_start: SolverOutput | None = None) -> SolverOutput:
        n, m = qp.n, qp.m
        cap = _capacity(m, qp.capacity)
        t_setup = self._setup(n, cap, qp.P, qp.q, qp.A, qp.l, qp.u)
        t0 = time.perf_counter()
        raw = self._solver.solve()
        seconds = time.perf_counter() - t0
        status = self._status_map().get(raw, Status.SOLVER_ERROR)
        res = self._solver.result
        x = np.asarray(res.x, dtype=float).copy()
        y = (np.asarray(res.z_u, dtype=float) - np.asarray(res.z_l, dtype=float))[:m].copy()
        if not np.all(np.isfinite(x)):
            x, status = None, Status.SOLVER_ERROR if status is Status.OPTIMAL else status
        if status in (Status.INFEASIBLE, Status.UNBOUNDED, Status.SOLVER_ERROR):
            x = None
        return SolverOutput(x, y if np.all(np.isfinite(y)) else None, status, iterations=int(res.info.iter),
                            seconds=seconds, raw_status=str(raw).replace("Status.", ""),
                            info={"setup_time": t_setup})
