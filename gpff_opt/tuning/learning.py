"""Trial-to-trial learning at one fixed position: the tuner interface, ILCBF, and the loop.

A *tuner* turns a measured trial into the next parameters: ``tuner.update(record) ->
TuningResult``. :class:`ILCBF` is the paper's tuner (Section III-C); other approaches —
instrumental-variable iterative tuning, one-shot least squares — implement the same two
members and plug into :func:`learn` unchanged.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np

from .._validation import as_vector, check_int
from ..errors import InfeasibleError, InputTypeError, SolverError
from ..plant.trial import TrialRecord, as_trial
from .ilcbf import ILCBFProblem
from .registry import get_solver
from .result import TuningResult
from .status import SUCCESS_STATUSES, Status

__all__ = ["Tuner", "ILCBF", "LearningHistory", "learn", "check_result"]

logger = logging.getLogger(__name__)


@runtime_checkable
class Tuner(Protocol):
    """Anything that learns feedforward parameters from trials.

    Attributes
    ----------
    theta : ndarray, shape (n_theta,)
        Parameters to use in the next trial.
    basis_matrix : BasisMatrix
        Ψ(r), so that the loop can form f = Ψθ.
    """

    theta: np.ndarray

    def update(self, record: TrialRecord) -> TuningResult:  # pragma: no cover - protocol
        ...


class ILCBF:
    """ILC with basis functions: θ_{j+1} = argmin V(θ) of criterion (9), update (11).

    Parameters
    ----------
    problem : ILCBFProblem
        Criterion (9) at this position.
    theta0 : array_like, shape (n_theta,), optional
        Parameters of the first trial (default zeros: no feedforward).
    solver : str, QPSolver or callable, optional
        Default: the closed form (12) for an unconstrained problem, ``"cvxpy-osqp"`` with
        force limits or bounds. The instance is kept for the whole run (set-up once, warm
        start each trial).
    accept_inaccurate : bool
        If False (default) an ``optimal_inaccurate`` update raises :class:`SolverError`; if True
        its (finite) θ is used. A non-finite θ is never stored. ``optimal_polished`` updates (the
        certified optimum, reached by gpff_opt's polish) are always used and logged.
    solver_options : dict, optional
        Passed to the solver's constructor.
    """

    def __init__(self, problem: ILCBFProblem, theta0: Any = None, solver: Any = None,
                 accept_inaccurate: bool = False, solver_options: dict | None = None) -> None:
        if not isinstance(problem, ILCBFProblem):
            raise InputTypeError(f"problem: expected an ILCBFProblem, got {type(problem).__name__}")
        self.problem = problem
        self.basis_matrix = problem.psi
        n = problem.n_theta
        self.theta = np.zeros(n) if theta0 is None else as_vector(theta0, "theta0", length=n)
        self.solver = get_solver(problem.default_solver() if solver is None else solver,
                                 **(solver_options or {}))
        self.accept_inaccurate = bool(accept_inaccurate)
        # a new learner starts cold: drop a warm start a dead learner left under the same id()
        problem._warm.pop(id(self), None)
        # set up once per problem (compile / allocate for the fixed row budget) before trial 1
        if problem.has_constraints:
            self.solver.prepare(n, problem.row_budget)

    def update(self, record: TrialRecord) -> TuningResult:
        """Learn from trial j (its error and θ_j) and return θ_{j+1} (also stored in ``theta``).

        Parameters
        ----------
        record : TrialRecord
            Trial j: its error ``record.e`` (m, shape (N, n_outputs)) and the parameters
            ``record.theta`` it used (``None``: the learner's current ``theta``).

        Returns
        -------
        TuningResult
            The update; ``result.theta`` is θ_{j+1}, now also in ``self.theta``.

        Raises
        ------
        InfeasibleError
            If the constraints admit no θ.
        SolverError
            If the solver failed, returned a non-finite θ, or (without ``accept_inaccurate``)
            an ``optimal_inaccurate`` one.
        """
        theta_j = record.theta if record.theta is not None else self.theta
        res = self.problem.solve(record.e, theta_j, solver=self.solver, warm_key=id(self))
        check_result(res, self.accept_inaccurate)
        if res.status is Status.OPTIMAL_POLISHED:
            logger.info("ILCBF update: %s", res.message)
        self.theta = np.array(res.theta, dtype=float)
        return res


def check_result(res: TuningResult, accept_inaccurate: bool = False) -> None:
    """Raise for a failed update: InfeasibleError, or SolverError naming the status.

    Passes ``optimal`` and ``optimal_polished`` (certified θ), and ``optimal_inaccurate`` when
    ``accept_inaccurate``; in every case θ must be present and finite.
    """
    finite = res.theta is not None and bool(np.all(np.isfinite(res.theta)))
    if res.theta is not None and not finite:
        raise SolverError(f"ILCBF update ({res.solver}, status '{res.status.value}') returned a non-finite θ "
                          f"{np.asarray(res.theta).tolist()}; it is not used")
    if res.status in SUCCESS_STATUSES and finite:
        return
    if res.status is Status.OPTIMAL_INACCURATE and accept_inaccurate and finite:
        return
    if res.status is Status.INFEASIBLE:
        raise InfeasibleError(res.message)
    raise SolverError(f"ILCBF update failed with status '{res.status.value}' ({res.solver}): {res.message}")


@dataclass
class LearningHistory:
    """The course of a learning run at one position.

    Attributes
    ----------
    theta : ndarray, shape (n_trials + 1, n_theta)
        θ_0 … θ_n; trial j used ``theta[j]``.
    error_2norm : ndarray, shape (n_trials, n_outputs)
        ‖e_j‖₂ per trial and output axis (m).
    results : list of TuningResult, length n_trials
    records : list of TrialRecord
        Kept when ``keep_records=True`` (memory N per trial).
    names : tuple of str
        Parameter names.
    seconds : dict
        Wall time split into ``"trials"`` (running trials) and ``"updates"`` (tuning).
    """

    theta: np.ndarray
    error_2norm: np.ndarray
    results: list
    records: list = field(default_factory=list)
    names: tuple = ()
    seconds: dict = field(default_factory=dict)

    @property
    def n_trials(self) -> int:
        return self.error_2norm.shape[0]

    @property
    def theta_final(self) -> np.ndarray:
        return self.theta[-1]

    def theta_of_trials(self, first: int, last: int) -> np.ndarray:
        """θ used in trials ``first … last`` (1-based, inclusive, as the paper counts: 13–20).

        Parameters
        ----------
        first : int
            First trial, 1-based.
        last : int
            Last trial, inclusive; at most ``n_trials + 1`` (the row after the last trial is
            the θ the run ended with).

        Raises
        ------
        ValueError
            Unless ``1 <= first <= last <= n_trials + 1``.

        Returns
        -------
        ndarray, shape (last − first + 1, n_theta)
        """
        if not 1 <= first <= last <= self.theta.shape[0]:
            raise ValueError(f"trials: expected 1 <= first <= last <= {self.theta.shape[0]}, got {first}..{last}")
        return self.theta[first - 1:last]

    def plot(self, ax=None, normalize: bool = True):
        """Fig. 5-style convergence plot: error 2-norm per trial (normalised to trial 1).

        Parameters
        ----------
        ax : matplotlib.axes.Axes, optional
            Draw into these axes; by default a new :func:`gpff_opt.report.new_figure` figure
            (no pyplot state touched; ``ax.figure`` is the figure, e.g. for ``savefig``).
        normalize : bool
            Divide by trial 1's error 2-norm.

        Returns
        -------
        matplotlib.axes.Axes
        """
        if ax is None:
            from ..report import new_figure

            ax = new_figure(figsize=(5, 3.2)).subplots()
        en = self.error_2norm / (self.error_2norm[:1] if normalize else 1.0)
        for o in range(en.shape[1]):
            ax.semilogy(np.arange(1, en.shape[0] + 1), en[:, o], "o-", label=f"y{o + 1}")
        ax.set_xlabel("trial")
        ax.set_ylabel("‖e‖₂ / ‖e₁‖₂" if normalize else "‖e‖₂ [m]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        return ax


def learn(trial: Any, tuner: Tuner, n_trials: int, keep_records: bool = False,
          progress: bool | Callable[[int, TrialRecord, TuningResult], None] = False,
          stream=None) -> LearningHistory:
    """Run ``n_trials`` trials, updating the parameters after each (the loop of Section III-C).

    Trial j applies f_j = Ψ θ_j, measures e_j, and the tuner computes θ_{j+1}.

    Parameters
    ----------
    trial : Trial or callable
        A simulator of :mod:`gpff_opt.plant` or a :class:`~gpff_opt.plant.trial.CallableTrial`
        running the real machine.
    tuner : Tuner
        E.g. :class:`ILCBF`.
    n_trials : int
        Number of trials (≥ 1).
    keep_records : bool
        Keep every TrialRecord in the history.
    progress : bool or callable
        True logs one line per trial (logger ``gpff_opt.tuning.learning``, level INFO; or prints it to ``stream`` if given); a callable is called as
        ``progress(j, record, result)``.
    stream : file-like, optional
        With ``progress=True``: print the per-trial lines to this stream (e.g. ``sys.stdout``)
        instead of logging them.

    Returns
    -------
    LearningHistory
        θ_0 … θ_n, the error 2-norm per trial and output (m), the tuning results, the records
        (if kept) and the wall time (s) spent in trials and in updates.

    Raises
    ------
    InputTypeError
        If ``tuner`` is not a Tuner with ``theta``, ``basis_matrix`` and ``update``.
    """
    n_trials = check_int(n_trials, "n_trials", minimum=1)
    trial = as_trial(trial)
    if not isinstance(tuner, Tuner) or not hasattr(tuner, "basis_matrix"):
        raise InputTypeError("tuner: expected a Tuner with .theta, .basis_matrix and .update(record)")
    psi = tuner.basis_matrix
    thetas = [np.array(tuner.theta, dtype=float)]
    norms, results, records = [], [], []
    t_trials = t_updates = 0.0
    for j in range(n_trials):
        theta_j = np.array(tuner.theta, dtype=float)
        f = psi.force(theta_j)
        t0 = time.perf_counter()
        rec = trial(f, theta=theta_j)
        t1 = time.perf_counter()
        res = tuner.update(rec if rec.theta is not None else rec.with_(theta=theta_j))
        t2 = time.perf_counter()
        t_trials += t1 - t0
        t_updates += t2 - t1
        norms.append(rec.error_2norm())
        results.append(res)
        thetas.append(np.array(tuner.theta, dtype=float))
        if keep_records:
            records.append(rec)
        if callable(progress):
            progress(j + 1, rec, res)
        elif progress:
            en = ", ".join(f"{v:.3e}" for v in norms[-1])
            line = f"trial {j + 1:3d}/{n_trials}: ‖e‖₂ = [{en}] m, {res.summary()}"
            if stream is None:
                logger.info(line)
            else:
                print("  " + line, file=stream)
    return LearningHistory(theta=np.array(thetas), error_2norm=np.array(norms), results=results,
                           records=records, names=tuple(psi.names),
                           seconds={"trials": t_trials, "updates": t_updates})
