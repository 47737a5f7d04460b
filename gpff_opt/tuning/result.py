"""The result types of tuning: what a solver adapter returns, and what a caller receives."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .status import SUCCESS_STATUSES, Status

__all__ = ["SolverOutput", "ActiveConstraint", "RawAccuracy", "TuningResult"]


@dataclass
class SolverOutput:
    """Raw answer of a QP solver adapter, in the scaled coordinates of the QP it was given.

    Attributes
    ----------
    x : ndarray, shape (n,)
        Primal solution (None when the solver produced none).
    y : ndarray, shape (m,)
        Multipliers of the rows ``l ≤ A x ≤ u`` in OSQP's sign convention (y > 0: upper bound
        active, y < 0: lower bound active); zeros length m when the solver gives none.
    status : Status
    iterations : int
    seconds : float
        Wall time of the solve (setup excluded where the solver separates it).
    raw_status : str
        The solver's own status text.
    info : dict
        Solver-specific extras (polish status, setup time, …).
    """

    x: np.ndarray | None
    y: np.ndarray | None
    status: Status
    iterations: int = 0
    seconds: float = 0.0
    raw_status: str = ""
    info: dict = field(default_factory=dict)


@dataclass(frozen=True)
class ActiveConstraint:
    """A constraint active at the solution.

    ``kind`` is ``"force"`` (|f_input(sample)| = f_max) or ``"bound"`` (θ_parameter at a bound);
    ``side`` is ``"upper"`` or ``"lower"``; ``multiplier`` is the Lagrange multiplier in the
    scaled problem (its magnitude says how hard the constraint pushes).
    """

    kind: str
    side: str
    input: int | None = None
    sample: int | None = None
    parameter: int | None = None
    multiplier: float = 0.0


@dataclass(frozen=True)
class RawAccuracy:
    """The solver's own answer of the last constraint-generation round, before gpff_opt's polish,
    and its accuracy against the KKT-certified (polished) optimum of the same QP.

    All residuals are those of the *scaled* QP the solver was given (unit-diagonal Hessian,
    force rows divided by f_max, so 1e-6 means 1e-6 of the limit / of the unconstrained step).

    Attributes
    ----------
    theta : ndarray, shape (n_theta,) or None
        The solver's θ in physical units (None when it returned no point).
    solver_status : Status
        What the solver itself claimed (before gpff_opt's verdict).
    raw_status : str
        The solver's own status text.
    tolerance : float
        The accuracy the solver promises (``QPSolver.TOLERANCE``), relative, scaled coordinates.
    stationarity, primal, dual, complementarity : float
        KKT residuals of the solver's (x, y): ‖Px + q + Aᵀy‖∞/(1 + ‖q‖∞); max bound violation of
        the rows; multipliers pushing on a missing side (dual infeasibility); max |y_i|·gap_i.
        Computed with y = 0 when the solver gave no multipliers (``has_multipliers`` False).
    has_multipliers : bool
    objective_gap : float
        (J(x_raw) − J(x*)) / max(1, |J(x*)|) with J the QP objective; negative only for an
        infeasible raw point.
    x_deviation : float
        ‖x_raw − x*‖∞ / max(1, ‖x*‖∞) in scaled coordinates — compared with ``tolerance``.
    theta_deviation : float
        ‖θ_raw − θ*‖₂ / ‖θ*‖₂ in physical units (inf when θ* = 0 and θ_raw ≠ 0).
    max_force_violation : float
        max over inputs and all N samples of (|Ψθ_raw| − f_max)/f_max (0 without force limit).
    within_tolerance : bool
        The solver claimed a solution (``optimal`` or ``optimal_inaccurate``; not ``max_iter`` /
        ``time_limit``) and ``x_deviation`` and ``primal`` are ≤ ``tolerance``.
    certified : bool
        x* was verified by the KKT check (when False the deviations are NaN).
    """

    theta: np.ndarray | None
    solver_status: Status
    raw_status: str
    tolerance: float
    stationarity: float
    primal: float
    dual: float
    complementarity: float
    has_multipliers: bool
    objective_gap: float
    x_deviation: float
    theta_deviation: float
    max_force_violation: float
    within_tolerance: bool
    certified: bool

    @property
    def kkt_worst(self) -> float:
        """Largest of the four KKT residuals of the raw answer."""
        return max(self.stationarity, self.primal, self.dual, self.complementarity)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dictionary."""
        d = {k: getattr(self, k) for k in (
            "raw_status", "tolerance", "stationarity", "primal", "dual", "complementarity", "has_multipliers",
            "objective_gap", "x_deviation", "theta_deviation", "max_force_violation", "within_tolerance",
            "certified")}
        d["theta"] = None if self.theta is None else self.theta.tolist()
        d["solver_status"] = self.solver_status.value
        return d


POLISH_CHANGE_FLOOR = 1e-12
"""A polish that moved the answer by more than this (x_deviation) counts as a change."""


@dataclass(frozen=True)
class TuningResult:
    """Result of one tuning update — the same type for every solver and every tuner.

    Attributes
    ----------
    theta : ndarray, shape (n_theta,)
        Updated feedforward parameters θ_{j+1} in physical units (as ordered by the basis);
        ``None`` when the update failed (never zeros or NaNs).
    cost : float
        Criterion (9) at θ_{j+1}, as predicted by the model (10) (m², weighted).
    status : Status
    solver : str
        Name of the solver that produced θ.
    iterations : int
        Solver iterations summed over constraint-generation rounds.
    solve_time : float
        Seconds spent in the solver (summed over rounds).
    total_time : float
        Seconds for the whole update (forming the QP, rounds, checks).
    active_constraints : tuple of ActiveConstraint
    constraint_rounds : int
        Number of solver calls of the constraint generation (1 without force limits).
    max_force_violation : float
        max over inputs and all N samples of (|f| − f_max)/f_max after solving (≤ 0 is
        feasible; 0 when there is no force limit).
    kkt_residual : float
        Largest KKT residual of the scaled QP at the returned point (stationarity, primal
        feasibility, dual feasibility, complementarity).
    raw : RawAccuracy or None
        The solver's own answer before the polish and its accuracy (None when the update
        failed before any answer, e.g. a solver error).
    polish_changed : bool
        The polish moved the solver's answer by more than :data:`POLISH_CHANGE_FLOOR`
        (``raw.x_deviation`` says by how much).
    message : str
    info : dict
    """

    theta: np.ndarray | None
    cost: float
    status: Status
    solver: str
    iterations: int = 0
    solve_time: float = 0.0
    total_time: float = 0.0
    active_constraints: tuple[ActiveConstraint, ...] = ()
    constraint_rounds: int = 1
    max_force_violation: float = 0.0
    kkt_residual: float = 0.0
    raw: RawAccuracy | None = None
    polish_changed: bool = False
    message: str = ""
    info: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        """True when θ is a certified optimum: status ``optimal`` or ``optimal_polished``."""
        return self.status in SUCCESS_STATUSES

    def summary(self) -> str:
        """One line for logs.

        Returns
        -------
        str
            Solver, status, cost, iterations, solve time (ms), number of active constraints,
            constraint-generation rounds and, when known, the raw answer's deviation.
        """
        return (f"{self.solver}: {self.status.value}, cost {self.cost:.6g}, {self.iterations} it, "
                f"{self.solve_time * 1e3:.2f} ms solve, {len(self.active_constraints)} active, "
                f"{self.constraint_rounds} round(s)"
                + ("" if self.raw is None or not np.isfinite(self.raw.x_deviation)
                   else f", raw error {self.raw.x_deviation:.1e}"))

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dictionary.

        Returns
        -------
        dict
            Every attribute under its name: ``theta`` as a list (or None), ``status`` as its
            string value, times in seconds, ``active_constraints`` as dicts and ``raw`` as
            :meth:`RawAccuracy.to_dict` (or None).
        """
        return {
            "theta": None if self.theta is None else self.theta.tolist(), "cost": self.cost, "status": self.status.value,
            "solver": self.solver, "iterations": self.iterations, "solve_time": self.solve_time,
            "total_time": self.total_time, "constraint_rounds": self.constraint_rounds,
            "max_force_violation": self.max_force_violation, "kkt_residual": self.kkt_residual,
            "active_constraints": [vars(a) for a in self.active_constraints], "message": self.message,
            "raw": None if self.raw is None else self.raw.to_dict(), "polish_changed": self.polish_changed,
        }
