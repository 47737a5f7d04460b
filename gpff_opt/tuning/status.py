"""One status vocabulary shared by every tuning solver (as cvxpy's ``s.OPTIMAL`` …).

Each solver adapter maps its own codes into these values (its ``STATUS_MAP``); failures are a
status first, and the learner turns a failed status into an exception — never into zeros.

Two statuses are successes (:data:`SUCCESS_STATUSES`); both mean the returned θ is the optimum
of the QP, certified by gpff_opt's KKT check. They differ in what the *solver itself* achieved:

- ``optimal``: the solver claimed optimality and its own (raw, unpolished) answer was within the
  tolerance it promises (``QPSolver.TOLERANCE``) of the certified optimum, feasible to that
  tolerance. A real-time user who runs the same solver without gpff_opt's polish gets this accuracy.
- ``optimal_polished``: gpff_opt's active-set polish *rescued* the answer — the solver stopped early,
  claimed a non-optimal status, or returned a point (zeros, a perturbed optimum, an infeasible
  point) further than its tolerance from the optimum. θ is exact, but the solver alone was not;
  ``TuningResult.raw`` holds the solver's own answer and its error.
"""

from __future__ import annotations

from enum import Enum

__all__ = ["Status", "SUCCESS_STATUSES"]


class Status(str, Enum):
    """Outcome of one solve."""

    OPTIMAL = "optimal"
    """Certified optimum, and the solver's raw answer was within its promised tolerance of it."""
    OPTIMAL_POLISHED = "optimal_polished"
    """Certified optimum reached only by gpff_opt's polish: the solver's raw answer was not within
    its promised tolerance (or the solver did not claim optimality)."""
    OPTIMAL_INACCURATE = "optimal_inaccurate"
    """The solver claims a solution but the KKT check (or its own polish) failed."""
    INFEASIBLE = "infeasible"
    UNBOUNDED = "unbounded"
    MAX_ITER = "max_iter"
    TIME_LIMIT = "time_limit"
    SOLVER_ERROR = "solver_error"

    def __str__(self) -> str:  # pragma: no cover - cosmetic
        return self.value


SUCCESS_STATUSES = frozenset({Status.OPTIMAL, Status.OPTIMAL_POLISHED})
"""Statuses whose θ is a KKT-certified optimum (the learner uses it)."""
