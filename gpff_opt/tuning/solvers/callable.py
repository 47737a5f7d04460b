"""Wrap a user function as a tuning solver (the escape hatch, like scipy's callable method)."""

from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np

from ...errors import InputTypeError, ShapeError
from ..qp import QuadraticProgram
from ..result import SolverOutput
from ..status import Status
from .base import QPSolver

__all__ = ["CallableSolver"]


class CallableSolver(QPSolver):
    """A user function ``fn(qp) -> x`` or ``-> (x, y)`` or ``-> SolverOutput``.

    ``x`` must minimise ½xᵀPx + qᵀx s.t. l ≤ Ax ≤ u of the :class:`QuadraticProgram` given
    (shape (qp.n,)); ``y`` (optional, shape (qp.m,)) are its multipliers in OSQP's sign
    convention. A plain ``x`` or ``(x, y)`` is taken as the function's claim that x is optimal;
    gpff_opt checks (and polishes) it like any other solver's answer, so a wrong answer ends
    ``optimal_polished`` (with its raw error in ``TuningResult.raw``) or ``optimal_inaccurate``,
    never as a silently wrong θ and never as a plain ``optimal``.

    Raises
    ------
    InputTypeError
        The function returned something that is not an array, a pair or a SolverOutput (a
        string, a dict, None, …) — a programming error, named with the solver.
    ShapeError
        x (or y) has the wrong length.

    A non-finite x (NaN, inf) is a failed solve: status ``solver_error``, never a NaN θ. An
    exception raised inside the function is reported the same way (its text in ``raw_status``).
    """

    SUPPORTS_CONSTRAINTS = True
    TOLERANCE = 1e-6

    def __init__(self, fn: Callable[[QuadraticProgram], Any], name: str | None = None,
                 supports_constraints: bool = True) -> None:
        if not callable(fn):
            raise InputTypeError(f"solver: expected a callable qp -> x, got {type(fn).__name__}")
        self.fn = fn
        self.name = name or getattr(fn, "__name__", "user-callable")  # type: ignore[misc, assignment]  # per-instance name shadows the class default; always a str
        self.options = {}
        self.SUPPORTS_CONSTRAINTS = bool(supports_constraints)  # type: ignore[misc]  # per-instance capability shadows the class default

    def _vector(self, v: Any, what: str, length: int) -> np.ndarray:
        expected = f"an array of {length} floats ({what})"
        if isinstance(v, (str, bytes, dict)) or v is None:
            raise InputTypeError(f"solver '{self.name}': returned {type(v).__name__} {v!r:.60} for {what}; "
                                 f"expected {expected}, a pair (x, y) or a SolverOutput")
        try:
            arr = np.asarray(v, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InputTypeError(f"solver '{self.name}': returned {type(v).__name__} for {what}, not numeric "
                                 f"({exc}); expected {expected}") from None
        if arr.size != length or arr.ndim > 2 or (arr.ndim == 2 and 1 not in arr.shape):
            raise ShapeError(f"solver '{self.name}': returned {what} of shape {arr.shape}; expected shape "
                             f"({length},) for this QP")
        return arr.reshape(-1)

    def solve(self, qp: QuadraticProgram, warm_start: SolverOutput | None = None) -> SolverOutput:
        t0 = time.perf_counter()
        try:
            out = self.fn(qp)
        except Exception as exc:  # the user's solver failed: report, don't crash the loop
            return SolverOutput(None, None, Status.SOLVER_ERROR, seconds=time.perf_counter() - t0,
                                raw_status=f"{type(exc).__name__}: {exc}")
        seconds = time.perf_counter() - t0
        if isinstance(out, SolverOutput):
            if not isinstance(out.status, Status):
                raise InputTypeError(f"solver '{self.name}': SolverOutput.status is {out.status!r}; expected a "
                                     "gpff_opt.tuning.Status")
            x = None if out.x is None else self._vector(out.x, "SolverOutput.x", qp.n)
            y = None if out.y is None else self._vector(out.y, "SolverOutput.y", qp.m)
            status, raw, it, info = out.status, out.raw_status, int(out.iterations), dict(out.info)
            seconds = float(out.seconds) if out.seconds else seconds
        else:
            if isinstance(out, tuple) and len(out) == 2:
                x, y = out
                y = None if y is None else self._vector(y, "y", qp.m)
            else:
                x, y = out, None
            x = self._vector(x, "x", qp.n)
            status, raw, it, info = Status.OPTIMAL, "returned by user callable", 0, {}
        if x is not None and not np.all(np.isfinite(x)):
            return SolverOutput(None, None, Status.SOLVER_ERROR, iterations=it, seconds=seconds,
                                raw_status=f"solver '{self.name}' returned a non-finite x {x.tolist()} "
                                           f"(claimed {getattr(status, 'value', status)!r}: {raw})", info=info)
        if y is not None and not np.all(np.isfinite(y)):
            info["dropped_multipliers"] = "non-finite"
            y = None
        if x is None and status in (Status.OPTIMAL, Status.OPTIMAL_POLISHED, Status.OPTIMAL_INACCURATE):
            status, raw = Status.SOLVER_ERROR, f"claimed {status.value!r} but returned no x ({raw})"
        # the user's claim is verified by gpff_opt's KKT check afterwards
        return SolverOutput(x, y, status, iterations=it, seconds=seconds, raw_status=raw, info=info)
