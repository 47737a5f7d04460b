"""Gaussian-process regression of one feedforward parameter over position (paper Section III-B).

Training data are the feedforward parameters θ(P) learned at the training positions P
(eq. (4)–(5)), possibly several trials per position; the estimate at test positions P* is the
posterior mean and covariance of eq. (8), computed through a Cholesky factorisation.

Example
-------
>>> import numpy as np
>>> from gpff_opt.gp import GaussianProcess, ConstantKernel, SquaredExponential
>>> rho = np.repeat(np.linspace(0.0, 0.3, 7), 8)                  # 7 positions × 8 trials
>>> mass = 2.0 + 0.1 * np.sin(10 * rho) + 1e-3 * np.random.default_rng(0).standard_normal(rho.size)
>>> gp = GaussianProcess(ConstantKernel(1.0) * SquaredExponential(0.1, (1e-3, 1e1)),
...                      fitter="casadi-ipopt", n_restarts=4).fit(rho, mass)
>>> m, s = gp.predict([0.05, 0.15], return_std=True)              # kg, kg
"""

from __future__ import annotations

import copy
import inspect
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import scipy.linalg as sla

from ..errors import FitError, InputError, InputTypeError, ShapeError
from .._validation import check_int, check_positive
from .fitters import get_fitter
from .fitters.base import SKIPPED, Fitter, GPFitResult, make_starts, run_multistart
from .kernels import (ConstantKernel, Kernel, SquaredExponential, as_positions, as_targets, check_log_range,
                      check_position_range, check_value_range, kernel_from_dict)
from .likelihood import LMLProblem, ReducedData, _NotPositiveDefinite, reduce_observations
from .mean import MeanFunction, ZeroMean, mean_from_dict
from .sklearn_interop import from_sklearn, is_sklearn_kernel, not_fitted_error, sklearn_tags
from .threads import check_n_threads, limit_blas

__all__ = ["GaussianProcess"]

_FORMAT = "gpff_opt.gp.GaussianProcess"


class GaussianProcess:
    """GP regression over positions ρ ∈ R^{n_pos} with fitted hyperparameters.

    A scikit-learn-compatible regressor (without depending on scikit-learn): the constructor
    only stores its arguments, :meth:`get_params`/:meth:`set_params`, :meth:`fit`,
    :meth:`predict` (``return_std``/``return_cov``) and :meth:`score` (R²) follow scikit-learn's
    conventions, so ``sklearn.base.clone``, ``cross_val_score`` and ``GridSearchCV`` work.
    Arguments are validated when :meth:`fit` starts (before any work).

    Parameters
    ----------
    kernel : Kernel or scikit-learn kernel, optional
        Covariance function (its values are the initial hyperparameters). Default
        ``ConstantKernel(1.0) * SquaredExponential(1.0)`` (the paper's squared exponential).
        A ``sklearn.gaussian_process.kernels`` kernel is converted by
        :func:`~gpff_opt.gp.sklearn_interop.from_sklearn`; a ``WhiteKernel`` summand then gives
        the noise variance and its bounds (``noise_variance``/``noise_variance_bounds`` must
        keep their defaults).
    mean : MeanFunction, optional
        Prior mean (default :class:`ZeroMean`, as in the paper; see :mod:`gpff_opt.gp.mean`
        for what each choice does to extrapolation).
    noise_variance : float
        Initial (or fixed) observation noise variance σ_n² of eq. (5)–(6), in the units the
        GP works in (normalised data if ``normalize_y``).
    noise_variance_bounds : (float, float) or "fixed"
        Within [1e-100, 1e100] (see *Numerical range*).
    fitter : str, Fitter, callable or None
        ``"casadi-ipopt"`` (default), ``"scipy-lbfgsb"``, a :class:`Fitter`, a
        scikit-learn-style ``optimizer(obj_func, initial_theta, bounds) -> (theta, f_min)``,
        or None to keep the given hyperparameters.
    fitter_options : dict, optional
        Constructor options of a named fitter (e.g. ``{"max_iter": 100}``).
    n_restarts : int
        Starts in addition to the initial value, spread over the bounds (Latin hypercube);
        a periodic kernel also gets a start from the spectrum of the data.
    n_agree : int or None
        Stop the multi-start once this many starts have reached the best LML found so far
        (the optimum confirmed from that many different starts; a better start restarts the
        count), so ``n_restarts`` is a maximum. Default 3. None: run every start.
    normalize_y : bool
        Divide the data by ``y_scale`` = RMS of (data − initial mean function) before fitting
        (feedforward parameters span 1e-9 to 10); predictions are returned in physical units.
        The data are *not* shifted, so the mean function keeps its meaning (a ZeroMean GP still
        extrapolates to 0; use :class:`ConstantMean` to extrapolate to the data level). The
        kernel amplitude, σ_n² and the reported hyperparameters are in normalised units.
    seed : int or None
        Seed of the multi-start points.
    raise_on_failure : bool
        If every start fails: raise :class:`~gpff_opt.errors.FitError` (default) or keep
        ``fit_result_.status == "failed"`` and refuse to predict.
    n_threads : int or None
        BLAS threads for this GP's fits, predictions and likelihood evaluations (a scoped
        ``threadpoolctl`` limit; the caller's settings are restored afterwards). None: the
        library default — 1 thread, or the count of an enclosing
        ``with gpff_opt.gp.blas_threads(n):`` block (see :mod:`gpff_opt.gp.threads`).
    warm_start : bool
        If True and the GP is already fitted with the same hyperparameter layout, :meth:`fit`
        starts once from the previously fitted hyperparameters instead of the multi-start
        (``n_restarts`` is not used): a cheap refit after adding a few positions. The result
        is the local optimum nearest the previous one; refit cold if the data changed much.

    Attributes
    ----------
    kernel_ : Kernel
        Kernel with the fitted hyperparameters (a gpff_opt kernel, also when ``kernel`` was a
        scikit-learn one; :func:`~gpff_opt.gp.sklearn_interop.to_sklearn` converts back).
    noise_variance_ : float
    mean_ : MeanFunction
        Mean with fitted parameters (physical units).
    theta_ : ndarray
        Fitted optimisation vector (names in ``hyperparameter_names_``).
    log_marginal_likelihood_value_ : float
        LML at ``theta_`` (normalised units, as ``fit_result_.lml``).
    fit_result_ : GPFitResult
    X_train_ : ndarray, shape (l, n_pos)
        Distinct training positions.
    y_train_ : ndarray, shape (l,)
        Mean observation at each position (physical units).
    counts_ : ndarray, shape (l,)
        Observations per position.
    n_features_in_ : int
        Position dimensions n_pos.
    y_scale_ : float

    Notes
    -----
    *Numerical range.* Rejected up front with the reason (:class:`~gpff_opt.errors.InputError`
    naming the argument): |y| (and the prior mean at the training positions) above 1e100,
    whose squares would overflow in the likelihood; positions whose span exceeds 1e25 times
    the smallest admissible length scale or period (scaled distances overflow in the
    derivatives); hyperparameter bounds outside [1e-100, 1e100] (e.g. (1e-300, 1e300): 1/ℓ²
    overflows, and L-BFGS-B has been seen to stop "optimal" on the flat likelihood at
    ℓ = 3e-40). A user fitter's output (type, shape, finiteness, status) is checked before
    use; malformed outputs count as failed starts, so no non-finite hyperparameter is stored.

    *scikit-learn's estimator checks* (``tests/test_gp_sklearn.py`` runs them all) pass except:

    - ``check_fit1d``: a 1-D ``X`` of length n is accepted as n positions on a one-dimensional
      operating range (the common case for a feedforward parameter over position) instead of
      being refused.

    Not supported (so their checks do not apply): sample weights in :meth:`fit` (repeated
    observations are given as repeated rows of ``X``), multi-output ``y`` (one GP per
    feedforward parameter; a column vector y is raveled with scikit-learn's
    ``DataConversionWarning``), sparse ``X`` (refused with a message saying so), NaN inputs.
    The class does not inherit ``sklearn.base.BaseEstimator`` (scikit-learn is optional),
    so the checks warn about that.
    """

    _estimator_type = "regressor"  # scikit-learn < 1.6 reads this; newer versions the tags
    # fitted attributes (annotations only: set by fit())
    theta_: np.ndarray
    hyperparameter_names_: list[str]
    n_features_in_: int

    def __init__(
        self,
        kernel: Any = None,
        mean: MeanFunction | None = None,
        noise_variance: float = 1e-2,
        noise_variance_bounds: Any = (1e-10, 1e1),
        fitter: str | Fitter | Callable | None = "casadi-ipopt",
        fitter_options: dict | None = None,
        n_restarts: int = 8,
        n_agree: int | None = 3,
        normalize_y: bool = True,
        seed: int | None = 0,
        raise_on_failure: bool = True,
        n_threads: int | None = None,
        warm_start: bool = False,
    ):
        # scikit-learn convention: store the arguments as given; validate in fit()
        self.kernel = kernel
        self.mean = mean
        self.noise_variance = noise_variance
        self.noise_variance_bounds = noise_variance_bounds
        self.fitter = fitter
        self.fitter_options = fitter_options
        self.n_restarts = n_restarts
        self.n_agree = n_agree
        self.normalize_y = normalize_y
        self.seed = seed
        self.raise_on_failure = raise_on_failure
        self.n_threads = n_threads
        self.warm_start = warm_start

    # -- scikit-learn parameter protocol ---------------------------------------------------
    @classmethod
    def _get_param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [p.name for p in sig.parameters.values() if p.name != "self" and p.kind != p.VAR_KEYWORD]

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """Constructor arguments by name (scikit-learn convention).

        Parameters
        ----------
        deep : bool
            Also return the parameters of arguments that have ``get_params`` (e.g. a
            scikit-learn kernel: ``kernel__length_scale``).

        Returns
        -------
        dict of str to object
            Argument name → value as stored (nested ``kernel__…`` entries when ``deep``).
        """
        out: dict[str, Any] = {}
        for key in self._get_param_names():
            value = getattr(self, key)
            if deep and hasattr(value, "get_params") and not isinstance(value, type):
                out.update((f"{key}__{k}", v) for k, v in value.get_params().items())
            out[key] = value
        return out

    def set_params(self, **params: Any) -> "GaussianProcess":
        """Set constructor arguments (``name=value``, nested ``kernel__length_scale=...``).

        Values are stored as given and validated by the next :meth:`fit`.

        Parameters
        ----------
        **params
            Constructor arguments by name, or nested ``<argument>__<name>`` of an argument that has
            ``set_params``.

        Returns
        -------
        GaussianProcess
            ``self``.

        Raises
        ------
        InputError
            Unknown parameter name.
        """
        if not params:
            return self
        valid = self.get_params(deep=True)
        nested: dict[str, dict[str, Any]] = {}
        for key, value in params.items():
            head, delim, sub = key.partition("__")
            if head not in valid:
                raise InputError(
                    f"set_params: invalid parameter {head!r} for GaussianProcess; valid: {self._get_param_names()}"
                )
            if delim:
                nested.setdefault(head, {})[sub] = value
            else:
                setattr(self, head, value)
                valid[head] = value
        for head, sub_params in nested.items():
            target = valid[head]
            if not hasattr(target, "set_params"):
                raise InputError(f"set_params: {head} ({type(target).__name__}) has no nested parameters {list(sub_params)}")
            target.set_params(**sub_params)
        return self

    def __sklearn_tags__(self):
        return sklearn_tags(self)

    def __sklearn_is_fitted__(self) -> bool:
        return bool(getattr(self, "_fitted", False))

    # -- validation ------------------------------------------------------------------------
    def _settings(self) -> _Settings:
        """Validate the constructor arguments (each error names its argument)."""
        defaults = {p.name: p.default for p in inspect.signature(type(self).__init__).parameters.values()
                    if p.name != "self"}
        kernel = self.kernel
        noise, noise_b = self.noise_variance, self.noise_variance_bounds
        if kernel is None:
            kernel = ConstantKernel(1.0) * SquaredExponential(1.0)
        elif is_sklearn_kernel(kernel):
            kernel, white, white_b = from_sklearn(kernel, return_noise=True)
            if white is not None:
                changed = [n for n in ("noise_variance", "noise_variance_bounds")
                           if not _same(getattr(self, n), defaults[n])]
                if changed:
                    raise InputError(
                        f"kernel: its WhiteKernel gives the noise variance, and {', '.join(changed)} "
                        "was set as well; keep one of them"
                    )
                noise, noise_b = white, white_b
        elif isinstance(kernel, Kernel):
            kernel = copy.deepcopy(kernel)
        else:
            raise InputTypeError(
                f"kernel: expected a gpff_opt.gp Kernel or a scikit-learn kernel, got {type(kernel).__name__}"
            )
        mean = ZeroMean() if self.mean is None else self.mean
        if not isinstance(mean, MeanFunction):
            raise InputTypeError(f"mean: expected a MeanFunction, got {type(mean).__name__}")
        noise = check_positive(noise, "noise_variance")
        if isinstance(noise_b, str):
            if noise_b != "fixed":
                raise InputError(f"noise_variance_bounds: expected (low, high) or 'fixed', got {noise_b!r}")
        else:
            try:
                b = np.asarray(noise_b, dtype=float).reshape(-1)
            except (TypeError, ValueError) as exc:
                raise InputTypeError(f"noise_variance_bounds: expected (low, high) or 'fixed', got {noise_b!r}") from exc
            if b.shape != (2,) or not np.all(np.isfinite(b)) or b[0] <= 0 or b[0] >= b[1]:
                raise InputError(f"noise_variance_bounds: expected finite 0 < low < high, got {b.tolist()}")
            check_log_range(b, "noise_variance_bounds")
            if not b[0] <= noise <= b[1]:
                raise InputError(
                    f"noise_variance: initial value {noise} lies outside noise_variance_bounds {b.tolist()}"
                )
            noise_b = (float(b[0]), float(b[1]))
        if self.fitter_options is not None and not isinstance(self.fitter_options, dict):
            raise InputTypeError(f"fitter_options: expected a dict or None, got {type(self.fitter_options).__name__}")
        options = dict(self.fitter_options or {})
        fitter = None if self.fitter is None else get_fitter(self.fitter, **options)
        n_restarts = check_int(self.n_restarts, "n_restarts", minimum=0)
        n_agree = None if self.n_agree is None else check_int(self.n_agree, "n_agree", minimum=1)
        seed = None if self.seed is None else check_int(self.seed, "seed", minimum=0)
        flags = {}
        for name in ("normalize_y", "raise_on_failure", "warm_start"):
            v = getattr(self, name)
            if not isinstance(v, (bool, np.bool_)):
                raise InputTypeError(f"{name}: expected True or False, got {v!r}")
            flags[name] = bool(v)
        return _Settings(kernel, mean, noise, noise_b, fitter, options, n_restarts, flags["normalize_y"], seed,
                         flags["raise_on_failure"], check_n_threads(self.n_threads), flags["warm_start"], n_agree)

    # ------------------------------------------------------------------------------------------
    def _build_problem(self, data: ReducedData, st: _Settings, scale: float | None = None) -> tuple[LMLProblem, float]:
        """Normalise the data and set up the likelihood (x0 = the given hyperparameters).

        ``scale`` overrides the computed ``y_scale`` (used when restoring a stored GP)."""
        st.kernel._check_dims(data.X.shape[1])
        check_position_range(st.kernel, data.X)
        mean = st.mean
        fixed = np.asarray(mean.fixed_values(data.X), float)
        check_value_range(fixed, "mean", "the prior mean at the training positions")
        H = mean.basis(data.X)
        beta0 = mean.initial_params(data.y_mean, data.counts, fixed)
        bnds = mean.param_bounds(data.y_mean, fixed)
        s = 1.0
        if scale is not None:
            s = float(scale)
        elif st.normalize_y:
            resid = data.y_mean - fixed - H @ beta0
            # RMS about the mean function, scaled by max |.| first so that no square overflows
            m = max(float(np.max(np.abs(resid))), float(np.sqrt(data.scatter / data.n_obs)))
            if m > 0:
                ms = (float(np.sum(data.counts * (resid / m) ** 2)) + data.scatter / m**2) / data.n_obs
                s = m * float(np.sqrt(ms))
            if not (np.isfinite(s) and s > 0):  # cannot happen within the checked ranges
                raise InputError(f"y: the scale of the data about the mean function is {s!r}; rescale y")
        nd = data.scaled(s)
        noise_b = None if st.noise_variance_bounds == "fixed" else np.asarray(st.noise_variance_bounds)
        problem = LMLProblem(
            copy.deepcopy(st.kernel), nd, st.noise_variance, noise_b, fixed / s, H, beta0 / s, bnds / s,
            mean.param_names,
        )
        lo, hi = problem.bounds[:, 0], problem.bounds[:, 1]
        bad = [n for n, v, a, b in zip(problem.names, problem.x0, lo, hi) if not (a <= v <= b)]
        if bad:
            raise InputError(f"initial hyperparameters outside their bounds: {bad}")
        return problem, s

    def fit(self, X: Any, y: Any) -> "GaussianProcess":
        """Fit the hyperparameters and condition the GP on the data.

        Parameters
        ----------
        X : array_like, shape (N, n_pos) or (N,)
            Training positions; identical rows are repeated observations at one position
            (e.g. trials 13–20 of ILCBF at each training position).
        y : array_like, shape (N,)
            Observed values of one feedforward parameter (physical units).

        Returns
        -------
        self

        Raises
        ------
        ShapeError, NonFiniteError, InputError, InputTypeError
            Invalid constructor arguments, mismatched lengths/dimensions, NaN, fewer than two
            distinct positions, values beyond the numerical range (class notes), initial
            hyperparameters outside their bounds.
        FitError
            Every start failed (unless ``raise_on_failure=False``), or ``K_y`` is not positive
            definite at the final hyperparameters.
        """
        st = self._settings()
        with limit_blas(st.n_threads):
            return self._fit(st, X, y)

    def _fit(self, st: _Settings, X: Any, y: Any) -> "GaussianProcess":
        data = reduce_observations(X, y)
        problem, s = self._build_problem(data, st)
        previous: np.ndarray | None = None
        if st.warm_start and self.__sklearn_is_fitted__() and self.hyperparameter_names_ == list(problem.names):
            previous = self.theta_
        self._fitted = False
        self._st = st
        self._data, self._problem, self.y_scale_ = data, problem, s
        self.X_train_, self.y_train_, self.counts_ = data.X, data.y_mean, data.counts
        self.n_obs_ = data.n_obs
        self.n_features_in_ = int(data.X.shape[1])
        x: np.ndarray | None
        if st.fitter is None:
            x = problem.x0.copy()
            lml = problem.lml(x)
            res = GPFitResult(
                theta=x, lml=lml, status=SKIPPED, solver_status="none", n_starts=0, n_failed_starts=0,
                at_bound=[], seconds=0.0, hyperparameters={}, names=list(problem.names),
                bounds=problem.bounds.copy(), fitter="none", message="hyperparameters kept (fitter=None)",
            )
        else:
            if previous is not None:
                starts = np.clip(previous, problem.bounds[:, 0], problem.bounds[:, 1])[None, :]
            else:
                starts = make_starts(problem, st.n_restarts, st.seed)
            res, x = run_multistart(st.fitter, problem, starts, raise_on_failure=st.raise_on_failure,
                                    n_agree=st.n_agree)
            if previous is not None:
                res.message += " (warm start from the previous fit)"
        res.y_scale = s
        self.fit_result_ = res
        if x is None:  # every start failed, raise_on_failure=False: refuse to predict
            res.lml_physical = float("nan")
            return self
        self._finalise(x)
        return self

    def _finalise(self, x: np.ndarray) -> None:
        problem, s, st = self._problem, self.y_scale_, self._st
        x = np.asarray(x, float)
        if x.shape != (problem.n_params,) or not np.all(np.isfinite(x)):
            raise FitError(f"GaussianProcess: the fitter returned hyperparameters {x.tolist()} "
                           f"(expected {problem.n_params} finite values); nothing stored")
        th, s2, beta = problem.unpack(x)
        try:
            L, alpha = problem.posterior_factor(x)
        except _NotPositiveDefinite as exc:
            raise FitError(
                "K_y = K + σ_n² diag(1/n_p) is not positive definite at the hyperparameters "
                f"{problem.natural(x)}; raise the lower bound of noise_variance ({exc})"
            ) from exc
        if not np.all(np.isfinite(alpha)):
            raise FitError(f"GaussianProcess: K_y⁻¹ y is not finite at the hyperparameters {problem.natural(x)}")
        self.kernel_ = st.kernel.clone_with_theta(th)
        self.noise_variance_ = s2
        self.mean_ = st.mean.with_params(beta * s)
        self._beta = np.asarray(beta, float)
        self.theta_ = x.copy()
        self.bounds_ = problem.bounds.copy()
        self.hyperparameter_names_ = list(problem.names)
        self.L_, self.alpha_ = L, alpha
        res = self.fit_result_
        hp = self.kernel_.hyperparameters()
        hp["noise_variance"] = s2
        for name, b in zip(st.mean.param_names, beta):
            hp[name] = float(b)
        res.hyperparameters = hp
        res.lml = problem.lml(x)
        res.lml_physical = res.lml - self._data.n_obs * np.log(s)
        self.log_marginal_likelihood_value_ = float(res.lml)
        self._fitted = True

    @property
    def lml_problem_(self) -> LMLProblem:
        """The likelihood this GP maximises (after :meth:`fit`): ``bounds``, ``names``, ``x0``,
        ``n_params``, ``unpack(x)`` — for joint fits of several GPs (e.g. a shared kernel)."""
        if getattr(self, "_data", None) is None:
            raise not_fitted_error("GaussianProcess: call fit(X, y) first")
        return self._problem

    # ------------------------------------------------------------------------------------------
    def _check_fitted(self, method: str = "predict"):
        if not self.__sklearn_is_fitted__():
            res = getattr(self, "fit_result_", None)
            if res is not None and res.status == "failed":
                raise FitError(f"GaussianProcess: the fit failed, no {method} ({res.message})")
            raise not_fitted_error(
                f"This GaussianProcess instance is not fitted yet. Call 'fit' with appropriate arguments before {method}."
            )

    def _test_positions(self, X: Any) -> np.ndarray:
        Xs = as_positions(X, "X")
        n = self.n_features_in_
        if Xs.shape[1] != n and np.ndim(X) == 1:
            raise ShapeError(
                f"X: a 1-D X is read as {Xs.shape[0]} positions on a one-dimensional range, but GaussianProcess "
                f"is expecting {n} features as input (position dimensions). Reshape your data: one position "
                "as X.reshape(1, -1)"
            )
        if Xs.shape[1] != n:
            raise ShapeError(
                f"X: X has {Xs.shape[1]} features, but GaussianProcess is expecting {n} features as input "
                "(the position dimensions of the training data)"
            )
        return Xs

    def _limit(self):
        st = getattr(self, "_st", None)
        return limit_blas(st.n_threads if st is not None else check_n_threads(self.n_threads))

    def predict(
        self,
        X: Any,
        return_std: bool = False,
        return_cov: bool = False,
        include_noise: bool = False,
    ):
        """Posterior mean (and standard deviation or covariance) at test positions, eq. (8).

        Parameters
        ----------
        X : array_like, shape (m, n_pos) or (m,)
            Test positions P*.
        return_std : bool
            Also return the posterior standard deviation, shape (m,).
        return_cov : bool
            Also return the posterior covariance, shape (m, m).
        include_noise : bool
            Add σ_n² (the variance of a new single observation) to the latent variance.

        Returns
        -------
        mean : ndarray, shape (m,)
            θ̄(P*) in the physical units of the data.
        std or cov : ndarray
            If requested.

        Raises
        ------
        NotFittedError
            Before a successful :meth:`fit` (a FitError; also scikit-learn's NotFittedError).
        ShapeError, NonFiniteError, InputError
            Positions of the wrong dimension, NaN, both ``return_std`` and ``return_cov``.
        """
        self._check_fitted("predict")
        if return_std and return_cov:
            raise InputError("return_std and return_cov: ask for at most one of them")
        Xs = self._test_positions(X)
        with self._limit():
            return self._predict(Xs, return_std, return_cov, include_noise)

    def _predict(self, Xs, return_std, return_cov, include_noise):
        s = self.y_scale_
        Ks = self.kernel_(self.X_train_, Xs)  # K_* = K(P, P*), (l, m)
        m_star = self.mean_(Xs)  # prior mean at P*
        # eq. (8): θ̄(P*) = m(P*) + K_*ᵀ K_y⁻¹ (θ(P) − m(P)), with K_y⁻¹(θ(P) − m(P)) = α (Alg. 2.1)
        mean = m_star + s * (Ks.T @ self.alpha_)
        if not (return_std or return_cov):
            return mean
        v = sla.solve_triangular(self.L_, Ks, lower=True, check_finite=False)  # v = L \ K_*
        extra = self.noise_variance_ if include_noise else 0.0
        if return_cov:
            # eq. (8): cov = K_** − K_*ᵀ K_y⁻¹ K_* = K_** − vᵀ v
            cov = self.kernel_(Xs) - v.T @ v
            if extra:
                cov = cov + extra * np.eye(Xs.shape[0])
            return mean, s**2 * cov
        var = self.kernel_.diag(Xs) - np.einsum("ij,ij->j", v, v) + extra
        # round-off can make var slightly negative where the posterior is (nearly) exact
        return mean, s * np.sqrt(np.maximum(var, 0.0))

    def score(self, X: Any, y: Any, sample_weight: Any = None) -> float:
        """Coefficient of determination R² of :meth:`predict` on (X, y), as scikit-learn's regressors.

        ``R² = 1 − Σ w (y − ŷ)² / Σ w (y − ȳ_w)²`` (1 is perfect, 0 is the weighted mean of y;
        it can be negative). If y is constant: 1.0 for a perfect prediction, else 0.0
        (scikit-learn's ``r2_score`` with ``force_finite=True``).

        Parameters
        ----------
        X : array_like, shape (m, n_pos) or (m,)
        y : array_like, shape (m,)
        sample_weight : array_like, shape (m,), optional
            Non-negative weights.

        Returns
        -------
        float
        """
        y_pred = self.predict(X)
        yt = as_targets(y, "y")
        if yt.shape[0] != y_pred.shape[0]:
            raise ShapeError(f"X and y: {y_pred.shape[0]} positions but {yt.shape[0]} observations")
        if sample_weight is None:
            w = np.ones_like(yt)
        else:
            w = as_targets(sample_weight, "sample_weight")
            if w.shape != yt.shape or np.any(w < 0):
                raise InputError(f"sample_weight: expected {yt.shape[0]} non-negative weights, got shape {w.shape}")
        num = float(np.sum(w * (yt - y_pred) ** 2))
        ybar = float(np.sum(w * yt) / np.sum(w)) if np.sum(w) > 0 else 0.0
        den = float(np.sum(w * (yt - ybar) ** 2))
        if den == 0.0:
            return 1.0 if num == 0.0 else 0.0
        return 1.0 - num / den

    def log_marginal_likelihood(
        self, theta: Any = None, eval_gradient: bool = False, eval_hessian: bool = False
    ):
        """Log marginal likelihood of the training data (normalised units) at ``theta``.

        Parameters
        ----------
        theta : array_like, shape (n_params,), optional
            Optimisation vector (``hyperparameter_names_``: kernel log θ, log σ_n², mean
            parameters); default the fitted one.
        eval_gradient, eval_hessian : bool
            Also return the gradient (n_params,) and Hessian (n_params, n_params).

        Returns
        -------
        lml : float
            ``−inf`` where ``K_y`` is not positive definite (gradient and Hessian NaN then).
        """
        if getattr(self, "_data", None) is None:
            raise not_fitted_error("GaussianProcess: call fit(X, y) first (the LML needs training data)")
        x = getattr(self, "theta_", self._problem.x0) if theta is None else np.asarray(theta, float).reshape(-1)
        order = 2 if eval_hessian else (1 if eval_gradient else 0)
        with self._limit():
            try:
                f, g, H = self._problem.evaluate(x, order)
                out = [-f]
                if eval_gradient:
                    out.append(-g)
                if eval_hessian:
                    out.append(-H)
            except _NotPositiveDefinite:
                n = self._problem.n_params
                out = [-np.inf] + ([np.full(n, np.nan)] if eval_gradient else []) + (
                    [np.full((n, n), np.nan)] if eval_hessian else [])
        return out[0] if len(out) == 1 else tuple(out)

    # ------------------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON-compatible state; :meth:`from_dict` restores identical predictions.

        Floats are stored as Python floats (``json`` writes their shortest round-trip repr, so
        they come back bit-for-bit). A :class:`FixedMean` with a callable and a callable
        fitter cannot be stored; pass them to :meth:`from_dict`. A scikit-learn kernel is
        stored as its gpff_opt conversion (and its WhiteKernel as the noise variance).
        ``n_threads`` and ``warm_start`` are run-time settings and not stored.

        Returns
        -------
        dict
            Format name and version, kernel (initial and fitted), mean, noise settings, fitter and
            its options, the training data (per-position means, counts and scatter), ``y_scale``,
            ``theta`` and the fit result.
        """
        self._check_fitted("to_dict")
        d, st = self._data, self._st
        fitter = self.fitter if isinstance(self.fitter, str) or self.fitter is None else None
        return {
            "format": _FORMAT,
            "version": 1,
            "kernel": st.kernel.to_dict(),
            "kernel_fitted": self.kernel_.to_dict(),
            "mean": st.mean.to_dict(),
            "noise_variance": float(st.noise_variance),
            "noise_variance_bounds": st.noise_variance_bounds if isinstance(st.noise_variance_bounds, str)
            else [float(v) for v in st.noise_variance_bounds],
            "fitter": fitter,
            "fitter_options": st.fitter_options if fitter is not None else {},
            "n_restarts": int(st.n_restarts),
            "n_agree": st.n_agree,
            "normalize_y": bool(st.normalize_y),
            "seed": st.seed,
            "raise_on_failure": bool(st.raise_on_failure),
            "train": {
                "X": d.X.tolist(),
                "y_mean": [float(v) for v in d.y_mean],
                "counts": [int(c) for c in d.counts],
                "scatter": float(d.scatter),
                "n_obs": int(d.n_obs),
            },
            "y_scale": float(self.y_scale_),
            "theta": [float(v) for v in self.theta_],
            "fit_result": self.fit_result_.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict, mean: MeanFunction | None = None, fitter: Any = None) -> "GaussianProcess":
        """Rebuild a fitted GP from :meth:`to_dict` output (no refit; identical predictions).

        Parameters
        ----------
        d : dict
        mean : MeanFunction, optional
            Required if the GP used a :class:`FixedMean` with a callable.
        fitter : optional
            Fitter for later refits if the stored one was a callable.

        Returns
        -------
        GaussianProcess
            Fitted; predictions are bit-identical to those of the GP that wrote ``d``.
        """
        if not isinstance(d, dict) or d.get("format") != _FORMAT:
            raise InputError(f"from_dict: expected a dict written by GaussianProcess.to_dict (format {_FORMAT!r})")
        if d.get("version") != 1:
            raise InputError(f"from_dict: unsupported version {d.get('version')!r}")
        nb = d["noise_variance_bounds"]
        gp = cls(
            kernel=kernel_from_dict(d["kernel"]),
            mean=mean_from_dict(d["mean"], mean),
            noise_variance=d["noise_variance"],
            noise_variance_bounds=nb if isinstance(nb, str) else tuple(nb),
            fitter=fitter if fitter is not None else d["fitter"],
            fitter_options=d.get("fitter_options") if fitter is None else None,
            n_restarts=d["n_restarts"],
            n_agree=d.get("n_agree"),  # absent in files written before it existed: every start ran
            normalize_y=d["normalize_y"],
            seed=d["seed"],
            raise_on_failure=d["raise_on_failure"],
        )
        st = gp._settings()
        t = d["train"]
        data = ReducedData(
            np.asarray(t["X"], float).reshape(len(t["counts"]), -1),
            np.asarray(t["y_mean"], float),
            np.asarray(t["counts"], int),
            float(t["scatter"]),
            int(t["n_obs"]),
        )
        with limit_blas(st.n_threads):
            problem, s = gp._build_problem(data, st, scale=float(d["y_scale"]))
            gp._st = st
            gp._data, gp._problem, gp.y_scale_ = data, problem, s
            gp.X_train_, gp.y_train_, gp.counts_, gp.n_obs_ = data.X, data.y_mean, data.counts, data.n_obs
            gp.n_features_in_ = int(data.X.shape[1])
            gp.fit_result_ = GPFitResult.from_dict(d["fit_result"])
            theta = np.asarray(d["theta"], float)
            if theta.shape != (problem.n_params,) or not np.all(np.isfinite(theta)):
                raise InputError(f"from_dict: field 'theta': expected {problem.n_params} finite "
                                 f"hyperparameters, got {theta.tolist()}")
            gp._finalise(theta)
        gp.fit_result_.seconds = float(d["fit_result"]["seconds"])
        return gp

    def __repr__(self):
        state = "fitted" if self.__sklearn_is_fitted__() else "unfitted"
        return f"GaussianProcess(kernel={self.kernel!r}, mean={self.mean!r}, fitter={self.fitter!r}, {state})"


@dataclass
class _Settings:
    """The validated constructor arguments (what :meth:`GaussianProcess.fit` works with)."""

    kernel: Kernel
    mean: MeanFunction
    noise_variance: float
    noise_variance_bounds: Any
    fitter: Fitter | None
    fitter_options: dict
    n_restarts: int
    normalize_y: bool
    seed: int | None
    raise_on_failure: bool
    n_threads: int | None
    warm_start: bool
    n_agree: int | None = None


def _same(a: Any, b: Any) -> bool:
    """Equality of two argument values (tuples/arrays/floats) without raising."""
    try:
        return bool(np.array_equal(np.asarray(a, dtype=object), np.asarray(b, dtype=object)))
    except Exception:
        return a is b
