"""The fitter seam: how the hyperparameters of a GP are found.

A *fitter* maximises the log marginal likelihood (:class:`~gpff_opt.gp.likelihood.LMLProblem`)
from one start; the multi-start loop, the choice of starts, the solver-independent checks
(final point inside the bounds, LML re-evaluated in numpy, which hyperparameters sit at a
bound) and the result type :class:`GPFitResult` are shared by all fitters and live here.

Shared status vocabulary (each adapter maps its solver's codes into it):
``optimal``, ``optimal_inaccurate``, ``max_iter``, ``time_limit``, ``infeasible``, ``failed``
(and ``skipped`` when no optimisation was asked for). A start counts as successful when its
status is ``optimal`` or ``optimal_inaccurate``.

A user callable with scikit-learn's signature
``optimizer(obj_func, initial_theta, bounds) -> (theta_opt, func_min)`` — where
``obj_func(theta, eval_gradient=True)`` returns ``(−LML, −∂LML/∂θ)`` — is wrapped by
:class:`CallableFitter`.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, ClassVar

import numpy as np

from ...errors import FitError, InputError
from ..likelihood import LMLProblem

__all__ = [
    "OPTIMAL",
    "OPTIMAL_INACCURATE",
    "MAX_ITER",
    "TIME_LIMIT",
    "INFEASIBLE",
    "FAILED",
    "SKIPPED",
    "SUCCESS_STATUSES",
    "StartOutcome",
    "GPFitResult",
    "Fitter",
    "CallableFitter",
    "make_starts",
    "spectral_period",
    "run_multistart",
    "projected_gradient_norm",
]

OPTIMAL = "optimal"
OPTIMAL_INACCURATE = "optimal_inaccurate"
MAX_ITER = "max_iter"
TIME_LIMIT = "time_limit"
INFEASIBLE = "infeasible"
FAILED = "failed"
SKIPPED = "skipped"
SUCCESS_STATUSES = frozenset({OPTIMAL, OPTIMAL_INACCURATE})
_KNOWN_STATUSES = frozenset({OPTIMAL, OPTIMAL_INACCURATE, MAX_ITER, TIME_LIMIT, INFEASIBLE, FAILED})

#: log-space distance to a bound below which a hyperparameter is reported "at a bound" (0.1 %)
AT_BOUND_TOL = 1e-3


@dataclass
class StartOutcome:
    """Result of one start of a fitter.

    ``x`` is the final point (clipped into the bounds), ``lml`` the log marginal likelihood
    re-evaluated there by numpy (−inf if ``K_y`` is not positive definite).

    Attributes
    ----------
    x0 : ndarray, shape (n_params,)
        Start point.
    x : ndarray, shape (n_params,)
        Final point.
    lml : float
        Log marginal likelihood at ``x``.
    status : str
        Shared status vocabulary (``optimal``, ``optimal_inaccurate``, ``failed`` …).
    solver_status : str
        The solver's own status.
    message : str
    n_iter : int or None
        Iterations, when the solver reports them.
    seconds : float
        Wall time of this start.
    """

    x0: np.ndarray
    x: np.ndarray
    lml: float
    status: str
    solver_status: str
    message: str = ""
    n_iter: int | None = None
    seconds: float = 0.0

    @property
    def success(self) -> bool:
        return self.status in SUCCESS_STATUSES and bool(np.isfinite(self.lml))


@dataclass
class GPFitResult:
    """Outcome of a hyperparameter fit (all fitters, all starts).

    Attributes
    ----------
    theta : ndarray, shape (n_params,)
        Optimisation vector at the best successful start: kernel ``theta`` (log), then
        ``log σ_n²`` (unless fixed), then mean parameters (normalised units).
    lml : float
        Log marginal likelihood at ``theta`` of the data the GP works on (normalised if
        ``normalize_y``; the convention of scikit-learn's ``log_marginal_likelihood_value_``).
    lml_physical : float
        The same in the physical units of the data: ``lml − N log(y_scale)``.
    status : str
        Shared vocabulary (``optimal``, ``optimal_inaccurate``, ``failed``, ``skipped`` …).
    solver_status : str
        The solver's own status of the best start (IPOPT's ``return_status``, scipy's
        message, …) or a summary of the failures.
    n_starts, n_failed_starts : int
        Starts run (fewer than planned if the multi-start stopped early, ``n_agree``) and failed.
    at_bound : list of str
        Free hyperparameters within 0.1 % (log distance 1e-3) of a bound, e.g. a noise
        variance at its lower bound; each name is followed by ``" (lower)"``/``" (upper)"``
        in :attr:`bound_sides`.
    bound_sides : dict of str to str
        Name in ``at_bound`` → ``"lower"`` or ``"upper"``.
    seconds : float
        Wall time of the fit (including building/compiling the solver).
    hyperparameters : dict
        Name → value in natural units (free and fixed kernel hyperparameters,
        ``noise_variance`` and mean parameters; normalised units if ``normalize_y``).
    names : list of str
        Names of the entries of ``theta``.
    bounds : ndarray, shape (n_params, 2)
    fitter : str
    message : str
    y_scale : float
    starts : list of StartOutcome
    """

    theta: np.ndarray
    lml: float
    status: str
    solver_status: str
    n_starts: int
    n_failed_starts: int
    at_bound: list[str]
    seconds: float
    hyperparameters: dict[str, float]
    names: list[str] = field(default_factory=list)
    bounds: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    fitter: str = ""
    message: str = ""
    y_scale: float = 1.0
    lml_physical: float = float("nan")
    bound_sides: dict[str, str] = field(default_factory=dict)
    starts: list[StartOutcome] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return self.status in SUCCESS_STATUSES or self.status == SKIPPED

    def to_dict(self) -> dict:
        """JSON-compatible summary (without the per-start details).

        Returns
        -------
        dict
            The attributes above except ``starts``, as JSON numbers, strings and lists.
        """
        return {
            "theta": [float(v) for v in self.theta],
            "lml": float(self.lml),
            "lml_physical": float(self.lml_physical),
            "status": self.status,
            "solver_status": self.solver_status,
            "n_starts": int(self.n_starts),
            "n_failed_starts": int(self.n_failed_starts),
            "at_bound": list(self.at_bound),
            "bound_sides": dict(self.bound_sides),
            "seconds": float(self.seconds),
            "hyperparameters": {k: float(v) for k, v in self.hyperparameters.items()},
            "names": list(self.names),
            "bounds": np.asarray(self.bounds, float).tolist(),
            "fitter": self.fitter,
            "message": self.message,
            "y_scale": float(self.y_scale),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "GPFitResult":
        """Rebuild a result from :meth:`to_dict` output.

        Parameters
        ----------
        d : dict
            As written by :meth:`to_dict`.

        Returns
        -------
        GPFitResult
            Without per-start details (``starts`` is empty).
        """
        return cls(
            theta=np.asarray(d["theta"], float),
            lml=float(d["lml"]),
            status=d["status"],
            solver_status=d["solver_status"],
            n_starts=int(d["n_starts"]),
            n_failed_starts=int(d["n_failed_starts"]),
            at_bound=list(d["at_bound"]),
            seconds=float(d["seconds"]),
            hyperparameters=dict(d["hyperparameters"]),
            names=list(d["names"]),
            bounds=np.asarray(d["bounds"], float).reshape(-1, 2),
            fitter=d.get("fitter", ""),
            message=d.get("message", ""),
            y_scale=float(d.get("y_scale", 1.0)),
            lml_physical=float(d.get("lml_physical", float("nan"))),
            bound_sides=dict(d.get("bound_sides", {})),
        )


class Fitter(ABC):
    """Maximises the log marginal likelihood from one start.

    Subclasses set ``name`` and ``REQUIRED_MODULES`` and implement :meth:`solve`;
    :meth:`prepare` may build (and cache) a solver once per problem structure.
    """

    name: str = "fitter"  # a class attribute; CallableFitter names each instance after its optimizer
    REQUIRED_MODULES: ClassVar[tuple[str, ...]] = ()

    def prepare(self, problem: LMLProblem) -> None:
        """Build whatever is reused by all starts on ``problem`` (default: nothing).

        Parameters
        ----------
        problem : LMLProblem
            The marginal-likelihood problem of one GP (data, kernel, bounds).
        """

    @abstractmethod
    def solve(self, problem: LMLProblem, x0: np.ndarray) -> StartOutcome:
        """Run the solver from ``x0``; return the raw outcome (``lml`` may be filled in later).

        Parameters
        ----------
        problem : LMLProblem
            The marginal-likelihood problem of one GP.
        x0 : ndarray, shape (n_params,)
            Start point in the optimisation vector's (log) units, inside ``problem.bounds``.

        Returns
        -------
        StartOutcome
            Final point, status and the solver's own status of this start.
        """

    def __repr__(self):
        return f"{type(self).__name__}()"


def projected_gradient_norm(problem: LMLProblem, x: np.ndarray) -> float:
    """∞-norm of the gradient of −LML projected on the box (a solver-independent KKT check)."""
    f, g = problem.negative_lml_and_grad(x)
    if not np.isfinite(f):
        return np.inf
    lo, hi = problem.bounds[:, 0], problem.bounds[:, 1]
    pg = np.clip(x - g, lo, hi) - x
    return float(np.max(np.abs(pg))) if pg.size else 0.0


class CallableFitter(Fitter):
    """Wraps a scikit-learn-style optimizer callable.

    ``optimizer(obj_func, initial_theta, bounds) -> (theta_opt, func_min)`` with
    ``obj_func(theta, eval_gradient=True) -> (−LML, −grad)`` (``+inf`` where ``K_y`` is not
    positive definite). The status is decided by a projected-gradient check at the returned
    point: ``optimal`` if its ∞-norm is ≤ ``kkt_tol·max(1, |LML|)``, else
    ``optimal_inaccurate``; a non-finite or out-of-bounds answer is ``failed``.

    Parameters
    ----------
    optimizer : callable
        ``optimizer(obj_func, initial_theta, bounds) -> (theta_opt, func_min)``.
    kkt_tol : float
        Relative tolerance of the projected-gradient check.
    """

    name = "callable"

    def __init__(self, optimizer: Callable, kkt_tol: float = 1e-4):
        if not callable(optimizer):
            raise InputError(f"fitter: expected a callable optimizer, got {type(optimizer).__name__}")
        self.optimizer = optimizer
        self.kkt_tol = float(kkt_tol)
        self.name = getattr(optimizer, "__name__", "callable")

    def solve(self, problem, x0):
        def obj_func(theta, eval_gradient=True):
            if eval_gradient:
                return problem.negative_lml_and_grad(theta)
            return problem.negative_lml(theta)

        t0 = time.perf_counter()
        try:
            out = self.optimizer(obj_func, np.array(x0, float), problem.bounds.copy())
            theta, fmin = out
            theta = np.asarray(theta, float).reshape(-1)
        except Exception as exc:  # a user callable may raise anything; report, don't crash
            return StartOutcome(x0, np.array(x0, float), -np.inf, FAILED, "exception", f"{type(exc).__name__}: {exc}",
                                None, time.perf_counter() - t0)
        dt = time.perf_counter() - t0
        if theta.shape != (problem.n_params,) or not np.all(np.isfinite(theta)):
            return StartOutcome(x0, np.array(x0, float), -np.inf, FAILED, "invalid_output",
                                f"optimizer returned theta of shape {theta.shape} or non-finite values", None, dt)
        lo, hi = problem.bounds[:, 0], problem.bounds[:, 1]
        if np.any(theta < lo - 1e-9 * (1 + np.abs(lo))) or np.any(theta > hi + 1e-9 * (1 + np.abs(hi))):
            return StartOutcome(x0, theta, -np.inf, FAILED, "out_of_bounds", "optimizer returned theta outside the bounds",
                                None, dt)
        theta = np.clip(theta, lo, hi)
        lml = problem.lml(theta)
        pg = projected_gradient_norm(problem, theta)
        ok = pg <= self.kkt_tol * max(1.0, abs(lml)) if np.isfinite(lml) else False
        msg = f"projected gradient {pg:.2e}; reported f_min {float(np.asarray(fmin).reshape(-1)[0]):.10g}"
        return StartOutcome(x0, theta, lml, OPTIMAL if ok else (OPTIMAL_INACCURATE if np.isfinite(lml) else FAILED),
                            "callable", msg, None, dt)


# ----------------------------------------------------------------------------------------------
# starts
# ----------------------------------------------------------------------------------------------
def spectral_period(positions: np.ndarray, values: np.ndarray, period_bounds: tuple[float, float]) -> float | None:
    """Dominant period of unevenly spaced data by the Lomb–Scargle periodogram.

    Parameters
    ----------
    positions : ndarray, shape (l,)
    values : ndarray, shape (l,)
    period_bounds : (float, float)
        Natural-unit range of admissible periods.

    Returns
    -------
    float or None
        The period (position units) of the highest peak, or None if the data are too few
        (< 4 points) or the admissible range contains no resolvable period.
    """
    from scipy.signal import lombscargle

    x = np.asarray(positions, float)
    y = np.asarray(values, float)
    if x.size < 4:
        return None
    order = np.argsort(x)
    x, y = x[order], y[order]
    dx = np.diff(x)
    dx = dx[dx > 0]
    if dx.size == 0:
        return None
    span = x[-1] - x[0]
    # admissible periods: from twice the finest spacing (Nyquist-like for uneven data) to the span
    p_min = max(period_bounds[0], 2.0 * float(np.min(dx)))
    p_max = min(period_bounds[1], span)
    if not p_min < p_max:
        return None
    n_freq = int(min(20000, max(500, 20 * span / float(np.median(dx)))))
    freqs = np.linspace(1.0 / p_max, 1.0 / p_min, n_freq)
    y = y - np.mean(y)
    if not np.any(y):
        return None
    power = lombscargle(x, y, 2 * np.pi * freqs)
    return float(1.0 / freqs[int(np.argmax(power))])


def make_starts(
    problem: LMLProblem,
    n_restarts: int,
    seed: int | None,
    x0: np.ndarray | None = None,
) -> np.ndarray:
    """Starting points: the initial value, a spectral period start, then Latin-hypercube points.

    Parameters
    ----------
    problem : LMLProblem
    n_restarts : int
        Number of additional starts spread over the bounds (Latin hypercube in the log /
        natural coordinates of ``x``, seeded).
    seed : int or None
    x0 : ndarray, optional
        Initial value (default ``problem.x0``).

    Returns
    -------
    ndarray, shape (n_starts, n_params)
        Row 0 is ``x0``. If the kernel has free periods, row 1 is ``x0`` with each period set
        from the Lomb–Scargle spectrum of the data (see :func:`spectral_period`), and every
        second Latin-hypercube start also takes the spectral period (the period is the hard
        direction of a periodic kernel's likelihood).
    """
    from scipy.stats import qmc

    x0 = problem.x0 if x0 is None else np.asarray(x0, float)
    lo, hi = problem.bounds[:, 0], problem.bounds[:, 1]
    starts = [x0.copy()]
    spectral: dict[int, float] = {}
    for idx, dims in problem.kernel.period_indices():
        X = problem.data.X
        cand = []
        use_dims = range(X.shape[1]) if dims is None else dims
        resid = problem.data.y_mean - problem.mean_fixed
        for k in use_dims:
            p = spectral_period(X[:, k], resid, (float(np.exp(lo[idx])), float(np.exp(hi[idx]))))
            if p is not None:
                cand.append(p)
        if cand:
            spectral[idx] = float(np.log(cand[0]))
    if spectral:
        s = x0.copy()
        for idx, lp in spectral.items():
            s[idx] = np.clip(lp, lo[idx], hi[idx])
        starts.append(s)
    if n_restarts > 0 and problem.n_params > 0:
        sampler = qmc.LatinHypercube(d=problem.n_params, rng=np.random.default_rng(seed))
        U = sampler.random(n_restarts)
        pts = lo + U * (hi - lo)
        for i, s in enumerate(pts):
            if spectral and i % 2 == 0:
                for idx, lp in spectral.items():
                    s[idx] = np.clip(lp, lo[idx], hi[idx])
            starts.append(s)
    return np.vstack(starts)


# ----------------------------------------------------------------------------------------------
# multi-start loop
# ----------------------------------------------------------------------------------------------
def _at_bound(problem: LMLProblem, x: np.ndarray) -> tuple[list[str], dict[str, str]]:
    names, sides = [], {}
    for name, v, (lo, hi), lg in zip(problem.names, x, problem.bounds, problem.log_mask):
        tol = AT_BOUND_TOL if lg else AT_BOUND_TOL * max(hi - lo, 1e-300)
        if v - lo <= tol:
            names.append(name)
            sides[name] = "lower"
        elif hi - v <= tol:
            names.append(name)
            sides[name] = "upper"
    return names, sides


def _checked_outcome(fitter: Fitter, problem: LMLProblem, x0: np.ndarray) -> StartOutcome:
    """Run one start and check the fitter's answer before anything uses it.

    A fitter (built in or user-supplied) that raises, returns something other than a
    :class:`StartOutcome`, a point of the wrong shape, non-finite values or a status outside
    the shared vocabulary gives a *failed* start with a message saying which — never a
    stored NaN or a crash deep inside numpy.
    """
    t0 = time.perf_counter()

    def failed(solver_status, msg):
        return StartOutcome(x0.copy(), x0.copy(), -np.inf, FAILED, solver_status, f"{fitter.name}: {msg}", None,
                            time.perf_counter() - t0)

    try:
        out = fitter.solve(problem, x0.copy())
    except Exception as exc:  # a user fitter may raise anything: a failed start, reported
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
        return failed("exception", f"solve raised {type(exc).__name__}: {exc}")
    if not isinstance(out, StartOutcome):
        return failed("invalid_output", f"solve returned {type(out).__name__}, expected a StartOutcome")
    try:
        x = np.asarray(out.x, dtype=float)
    except (TypeError, ValueError):
        return failed("invalid_output", f"solve returned x of type {type(out.x).__name__}, expected {problem.n_params} floats")
    if x.shape != (problem.n_params,):
        return failed("invalid_output", f"solve returned x of shape {x.shape}, expected ({problem.n_params},)")
    if not np.all(np.isfinite(x)):
        return failed("invalid_output", f"solve returned non-finite hyperparameters {x.tolist()}")
    if not isinstance(out.status, str) or out.status not in _KNOWN_STATUSES:
        return failed("invalid_output", f"solve returned status {out.status!r}, expected one of {sorted(_KNOWN_STATUSES)}")
    out.x = x.copy()
    return out


#: two starts "reached the same optimum" if their LMLs differ by at most this (relative to max(1, |LML|))
AGREE_RTOL = 1e-6


def run_multistart(
    fitter: Fitter,
    problem: LMLProblem,
    starts: np.ndarray,
    raise_on_failure: bool = True,
    n_agree: int | None = None,
) -> tuple[GPFitResult, np.ndarray | None]:
    """Run ``fitter`` from the starts in order and keep the best LML among the successful starts.

    Parameters
    ----------
    fitter : Fitter
    problem : LMLProblem
    starts : ndarray, shape (n_starts, n_params)
        In the order they are tried (:func:`make_starts`: the initial value, a spectral period
        start, then Latin-hypercube points).
    raise_on_failure : bool
    n_agree : int, optional
        Stop early once ``n_agree`` successful starts have reached the best LML found so far
        (within :data:`AGREE_RTOL`): the optimum has then been confirmed from that many
        different starts and further starts rarely find a better one. A start that improves on
        the best restarts the count. None (default): run every start.

    Returns
    -------
    result : GPFitResult
    x_best : ndarray or None
        Best point, None if every start failed.

    Raises
    ------
    FitError
        If every start failed and ``raise_on_failure`` (the message lists the statuses).
    """
    t0 = time.perf_counter()
    lo, hi = problem.bounds[:, 0], problem.bounds[:, 1]
    outcomes: list[StartOutcome] = []
    prep_error = None
    problem.n_starts_planned = len(starts)  # a hint for fitters that build a solver per structure
    try:
        fitter.prepare(problem)
    except Exception as exc:  # a failed build is a failed fit, reported below
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
        prep_error = f"{type(exc).__name__}: {exc}"
    stopped_early = False
    if prep_error is None:
        best_lml, n_at_best = -np.inf, 0
        for k, s in enumerate(starts):
            out = _checked_outcome(fitter, problem, np.asarray(s, float))
            if out.status != FAILED:
                x = np.clip(out.x, lo, hi)
                out.x = x
                out.lml = problem.lml(x)  # solver-independent value (−inf if K_y is not positive definite)
            outcomes.append(out)
            if n_agree is None or not (out.success and np.isfinite(out.lml)):
                continue
            tol = AGREE_RTOL * max(1.0, abs(out.lml))
            if out.lml > best_lml + tol:
                best_lml, n_at_best = out.lml, 1
            elif out.lml >= best_lml - tol:
                best_lml, n_at_best = max(best_lml, out.lml), n_at_best + 1
            if n_at_best >= n_agree and k + 1 < len(starts):
                stopped_early = True
                break
    n_run = len(outcomes) if prep_error is None else len(starts)
    ok = [o for o in outcomes if o.success]
    n_failed = n_run - len(ok)
    seconds = time.perf_counter() - t0
    if not ok:
        counts = Counter(o.solver_status for o in outcomes)
        reason = prep_error or ", ".join(f"{k} ×{v}" for k, v in counts.items())
        first = next((o.message for o in outcomes if o.message), "")
        msg = (
            f"fitter {fitter.name!r}: all {len(starts)} start(s) failed ({reason})"
            + (f"; first message: {first}" if first else "")
        )
        if raise_on_failure:
            raise FitError(msg)
        x_ref = np.asarray(starts[0], float)
        res = GPFitResult(
            theta=x_ref, lml=problem.lml(x_ref), status=FAILED, solver_status=reason,
            n_starts=n_run, n_failed_starts=n_failed, at_bound=[], seconds=seconds,
            hyperparameters=problem.natural(x_ref), names=list(problem.names), bounds=problem.bounds.copy(),
            fitter=fitter.name, message=msg, starts=outcomes,
        )
        return res, None
    best = max(ok, key=lambda o: o.lml)
    names, sides = _at_bound(problem, best.x)
    msg = f"best of {len(ok)}/{n_run} successful start(s)"
    if stopped_early:
        msg += f" (stopped after {n_run} of {len(starts)} planned: {n_agree} starts reached the best LML)"
    if names:
        msg += "; at a bound: " + ", ".join(f"{n} ({sides[n]})" for n in names)
    res = GPFitResult(
        theta=best.x.copy(), lml=best.lml, status=best.status, solver_status=best.solver_status,
        n_starts=n_run, n_failed_starts=n_failed, at_bound=names, seconds=seconds,
        hyperparameters=problem.natural(best.x), names=list(problem.names), bounds=problem.bounds.copy(),
        fitter=fitter.name, message=msg, bound_sides=sides, starts=outcomes,
    )
    return res, best.x.copy()
