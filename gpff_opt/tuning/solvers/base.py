"""The solver seam: an adapter turns a :class:`~gpff_opt.tuning.qp.QuadraticProgram` into solver
data, runs the solver and maps its answer back (cvxpy's problem/solver separation).

Capability flags let the registry pick or refuse a solver without importing it:
``REQUIRED_MODULES`` (import names), ``SUPPORTS_CONSTRAINTS``, ``WARM_START`` (the adapter
warm-starts from the previous answer). ``TOLERANCE`` is the accuracy the solver's *own*
(unpolished) answer promises at the adapter's default settings — ‖x − x*‖∞ ≤ TOLERANCE·max(1,
‖x*‖∞) and row violations ≤ TOLERANCE in the scaled QP; an update is reported ``optimal`` only
when the raw answer keeps that promise (else ``optimal_polished``, see
:mod:`gpff_opt.tuning.status`). ``STATUS_MAP`` maps the solver's own status codes to
:class:`~gpff_opt.tuning.status.Status`.

Options passed to a constructor are checked against :meth:`QPSolver.valid_options`, so a misspelt
setting is a named :class:`~gpff_opt.errors.InputTypeError`, not the backend's own error at the
first solve.
"""

from __future__ import annotations

import importlib.util
from abc import ABC, abstractmethod
from typing import Any, ClassVar

from ...errors import InputTypeError
from ..qp import QuadraticProgram
from ..result import SolverOutput
from ..status import Status

__all__ = ["QPSolver"]


class QPSolver(ABC):
    """Base class of tuning solvers. Instances may keep state between solves (set-up once,
    update each trial); create one instance per problem."""

    name: ClassVar[str] = "abstract"
    REQUIRED_MODULES: ClassVar[tuple[str, ...]] = ()
    SUPPORTS_CONSTRAINTS: ClassVar[bool] = True
    WARM_START: ClassVar[bool] = False
    TOLERANCE: ClassVar[float] = 1e-6
    STATUS_MAP: ClassVar[dict] = {}
    DEFAULT_OPTIONS: ClassVar[dict] = {}

    def __init__(self, **options: Any) -> None:
        self._set_options(options)

    @classmethod
    def is_installed(cls) -> bool:
        """True when every module in ``REQUIRED_MODULES`` can be imported."""
        return all(importlib.util.find_spec(m) is not None for m in cls.REQUIRED_MODULES)

    @classmethod
    def valid_options(cls) -> tuple[str, ...] | None:
        """Names of the settings the constructor accepts (None: not checked)."""
        return tuple(sorted(cls.DEFAULT_OPTIONS))

    def _set_options(self, options: dict[str, Any]) -> None:
        """Check ``options`` against :meth:`valid_options` and merge them into the defaults."""
        valid = self.valid_options()
        if valid is not None:
            bad = sorted(k for k in options if k not in valid)
            if bad:
                raise InputTypeError(
                    f"solver '{self.name}': unknown setting(s) {bad}; valid settings: {', '.join(valid) or '(none)'}")
        self.options = dict(self.DEFAULT_OPTIONS)
        self.options.update(options)

    def map_status(self, raw) -> Status:
        """Map the solver's own status to the shared vocabulary (unknown → solver_error)."""
        return self.STATUS_MAP.get(raw, Status.SOLVER_ERROR)

    def prepare(self, n: int, capacity: int) -> None:
        """Set up for a sequence of QPs with ``n`` variables and up to ``capacity`` rows, before
        the first solve (compile, allocate). Optional; the default does nothing."""

    @abstractmethod
    def solve(self, qp: QuadraticProgram, warm_start: SolverOutput | None = None) -> SolverOutput:
        """Solve ``qp``; ``warm_start`` is the previous answer for a problem of the same shape."""

    def __repr__(self) -> str:
        return f"<{type(self).__name__} '{self.name}'>"
