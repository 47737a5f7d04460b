"""Prior mean functions m(ρ) of the GP (paper eq. (2)–(3); the paper uses m = 0, eq. (6)).

A mean function is written as ``m(ρ) = m_fix(ρ) + h(ρ)ᵀ β``: a fixed part (in the physical
units of the data) plus an optional linear part with parameters β that are fitted together
with the kernel hyperparameters by maximising the marginal likelihood (β in natural units,
not log — a mean may be negative).

What the mean does to extrapolation
-----------------------------------
Far from the training positions (distances ≫ the length scales) the posterior mean of
eq. (8) returns to the prior mean and the posterior variance to the prior variance:

* :class:`ZeroMean` (the paper's choice) — the estimate decays to **0**: a mass or a
  friction coefficient is pulled towards 0 kg / 0 N s/m outside the operating range that was
  learned, which is physically wrong; fine inside the training range.
* :class:`ConstantMean` — the estimate returns to a constant fitted to the data (about
  their average): a neutral extrapolation that keeps the learned level.
* :class:`FixedMean` — the estimate returns to a fixed function, typically the nominal
  model's value of the parameter (e.g. the nominal moving mass); the GP then only learns the
  position-dependent deviation from the nominal model.
* :class:`MultilinearMean` — a fitted trend, the tensor product of linear functions of each
  position coordinate (1-D: a line; 2-D: 1, ρ1, ρ2, ρ1ρ2, the bilinear interpolant of the four
  corners of a rectangle): outside the data the estimate follows the trend, and inside the
  kernel only has to learn the deviation from it (universal kriging).

Interaction with ``normalize_y`` (see :class:`~gpff_opt.gp.GaussianProcess`): the data are
*divided* by a scale ``s`` (the RMS of the data about the initial mean function) but never
shifted, so each mean function keeps its meaning — a zero mean really is 0 in physical units.
"""

from __future__ import annotations

import itertools
from typing import Any, Callable

import numpy as np

from ..errors import InputError, InputTypeError, ShapeError
from .._validation import as_float_array

__all__ = ["MeanFunction", "ZeroMean", "ConstantMean", "FixedMean", "MultilinearMean", "mean_from_dict"]


class MeanFunction:
    """Base class: ``m(ρ) = m_fix(ρ) + h(ρ)ᵀ β``."""

    #: names of the fitted linear parameters β
    param_names: tuple[str, ...] = ()

    @property
    def n_params(self) -> int:
        """Number of fitted mean parameters."""
        return len(self.param_names)

    def fixed_values(self, X: np.ndarray) -> np.ndarray:
        """Fixed part ``m_fix(ρ)`` at positions ``X`` (n, n_pos), shape (n,), physical units.

        Parameters
        ----------
        X : ndarray, shape (n, n_pos)
            Positions (m).

        Returns
        -------
        ndarray, shape (n,)
        """
        return np.zeros(X.shape[0])

    def basis(self, X: np.ndarray) -> np.ndarray:
        """Basis ``h(ρ)ᵀ`` of the linear part, shape (n, n_params).

        Parameters
        ----------
        X : ndarray, shape (n, n_pos)
            Positions (m).

        Returns
        -------
        ndarray, shape (n, n_params)
        """
        return np.zeros((X.shape[0], 0))

    def initial_params(self, y_mean: np.ndarray, counts: np.ndarray, fixed: np.ndarray) -> np.ndarray:
        """Starting value of β (physical units) from the per-position means.

        Parameters
        ----------
        y_mean : ndarray, shape (l,)
            Mean of the observations at each distinct position.
        counts : ndarray of int, shape (l,)
            Observations per position.
        fixed : ndarray, shape (l,)
            :meth:`fixed_values` at the positions.

        Returns
        -------
        ndarray, shape (n_params,)
        """
        return np.zeros(0)

    def param_bounds(self, y_mean: np.ndarray, fixed: np.ndarray) -> np.ndarray:
        """Bounds of β, shape (n_params, 2), physical units.

        Parameters
        ----------
        y_mean : ndarray, shape (l,)
            Mean of the observations at each distinct position.
        fixed : ndarray, shape (l,)
            :meth:`fixed_values` at the positions.

        Returns
        -------
        ndarray, shape (n_params, 2)
        """
        return np.zeros((0, 2))

    def with_params(self, beta: np.ndarray) -> "MeanFunction":
        """A copy with the fitted parameters β (physical units).

        Parameters
        ----------
        beta : ndarray, shape (n_params,)

        Returns
        -------
        MeanFunction
            ``self`` when there are no fitted parameters.
        """
        return self

    def __call__(self, X: np.ndarray, beta: np.ndarray | None = None) -> np.ndarray:
        """``m(ρ)`` at ``X`` (physical units).

        Parameters
        ----------
        X : array_like, shape (n, n_pos) or (n,)
            Positions (m).
        beta : ndarray, shape (n_params,), optional
            Linear parameters; the current ones when omitted.

        Returns
        -------
        ndarray, shape (n,)
        """
        X = np.asarray(X, dtype=float)
        if X.ndim == 1:
            X = X[:, None]
        out = self.fixed_values(X)
        if self.n_params:
            b = self.current_params() if beta is None else np.asarray(beta, float)
            out = out + self.basis(X) @ b
        return out

    def current_params(self) -> np.ndarray:
        """The fitted parameters β (physical units).

        Returns
        -------
        ndarray, shape (n_params,)
        """
        return np.zeros(0)

    def to_dict(self) -> dict:
        """JSON-compatible description; :func:`mean_from_dict` rebuilds it.

        Returns
        -------
        dict
            ``"type"`` and the parameters of the mean.
        """
        raise NotImplementedError


class ZeroMean(MeanFunction):
    """``m(ρ) = 0`` — the paper's choice (eq. (6)). Extrapolates towards 0."""

    def to_dict(self):
        return {"type": "ZeroMean"}

    def __repr__(self):
        return "ZeroMean()"


class ConstantMean(MeanFunction):
    """``m(ρ) = c``, fitted by the marginal likelihood (default) or fixed.

    Parameters
    ----------
    constant : float, optional
        Initial (or fixed) value in the physical units of the data. Default: the average of
        the observations.
    constant_bounds : (float, float), "fixed" or None
        Bounds in physical units. ``None`` (default) uses the data range widened by its
        spread on either side; ``"fixed"`` keeps ``constant`` (then required) fixed.
    """

    def __init__(self, constant: float | None = None, constant_bounds: Any = None):
        if constant is not None:
            try:
                constant = float(constant)
            except (TypeError, ValueError) as exc:
                raise InputTypeError(f"constant: expected a number, got {constant!r}") from exc
            if not np.isfinite(constant):
                raise InputError(f"constant: expected a finite number, got {constant!r}")
        self.constant = constant
        if isinstance(constant_bounds, str):
            if constant_bounds != "fixed":
                raise InputError(f"constant_bounds: expected (low, high), 'fixed' or None, got {constant_bounds!r}")
            if constant is None:
                raise InputError("constant: a fixed ConstantMean needs a value (constant=...)")
            self.fixed = True
            self.constant_bounds = None
        else:
            self.fixed = False
            if constant_bounds is None:
                self.constant_bounds = None
            else:
                b = as_float_array(constant_bounds, "constant_bounds").reshape(-1)
                if b.shape != (2,) or not np.all(np.isfinite(b)) or b[0] >= b[1]:
                    raise InputError(f"constant_bounds: expected finite (low, high) with low < high, got {b.tolist()}")
                if constant is not None and not (b[0] <= constant <= b[1]):
                    raise InputError(
                        f"constant: initial value {constant} lies outside constant_bounds {b.tolist()}"
                    )
                self.constant_bounds = b
        self.param_names = () if self.fixed else ("mean_constant",)

    def fixed_values(self, X):
        return np.full(X.shape[0], self.constant if self.fixed else 0.0)

    def basis(self, X):
        return np.ones((X.shape[0], 0 if self.fixed else 1))

    def initial_params(self, y_mean, counts, fixed):
        if self.fixed:
            return np.zeros(0)
        if self.constant is not None:
            return np.array([self.constant])
        return np.array([float(np.sum(counts * (y_mean - fixed)) / np.sum(counts))])

    def param_bounds(self, y_mean, fixed):
        if self.fixed:
            return np.zeros((0, 2))
        if self.constant_bounds is not None:
            return self.constant_bounds[None, :].copy()
        r = y_mean - fixed
        lo, hi = float(np.min(r)), float(np.max(r))
        if self.constant is not None:
            lo, hi = min(lo, self.constant), max(hi, self.constant)
        span = max(hi - lo, float(np.sqrt(np.mean(r**2))), 1e-300)
        return np.array([[lo - span, hi + span]])

    def current_params(self):
        if self.fixed:
            return np.zeros(0)
        if self.constant is None:
            raise InputError("ConstantMean: no value yet (fit the GP or pass constant=...)")
        return np.array([self.constant])

    def with_params(self, beta):
        if self.fixed:
            return self
        m = ConstantMean.__new__(ConstantMean)
        m.__dict__.update(self.__dict__)
        m.constant = float(np.asarray(beta).reshape(-1)[0])
        return m

    def to_dict(self):
        return {
            "type": "ConstantMean",
            "constant": self.constant,
            "constant_bounds": "fixed" if self.fixed else (
                None if self.constant_bounds is None else self.constant_bounds.tolist()
            ),
        }

    def __repr__(self):
        return f"ConstantMean(constant={self.constant!r}{', fixed' if self.fixed else ''})"


class FixedMean(MeanFunction):
    """``m(ρ) = function(ρ)``, fixed — e.g. the nominal model's value of the parameter.

    Parameters
    ----------
    function : callable or float
        ``function(X) -> (n,)`` with ``X`` of shape (n, n_pos), in the physical units of the
        data; a number gives a constant fixed mean.
    name : str, optional
        Label stored by ``to_dict`` (a callable cannot be serialised; pass it again to
        ``GaussianProcess.from_dict(d, mean=FixedMean(function))``).
    """

    def __init__(self, function: Callable[[np.ndarray], Any] | float, name: str | None = None):
        self.function: Callable[[np.ndarray], Any] | None
        self.value: float | None
        if callable(function):
            self.function = function
            self.value = None
        else:
            try:
                v = float(function)
            except (TypeError, ValueError) as exc:
                raise InputTypeError(f"function: expected a callable or a number, got {type(function).__name__}") from exc
            if not np.isfinite(v):
                raise InputError(f"function: expected a finite number, got {v!r}")
            self.value = v
            self.function = None
        self.name = name

    def fixed_values(self, X):
        if self.function is None:
            return np.full(X.shape[0], self.value)
        out = np.asarray(self.function(X), dtype=float)
        if out.shape == (X.shape[0], 1):
            out = out[:, 0]
        if out.shape != (X.shape[0],):
            raise ShapeError(f"FixedMean.function: expected an output of shape ({X.shape[0]},), got {out.shape}")
        if not np.all(np.isfinite(out)):
            raise InputError("FixedMean.function: returned NaN or inf")
        return out

    def to_dict(self):
        return {"type": "FixedMean", "value": self.value, "name": self.name, "callable": self.function is not None}

    def __repr__(self):
        return f"FixedMean({self.name or (self.value if self.function is None else 'callable')})"


class MultilinearMean(MeanFunction):
    """``m(ρ) = Σ_S β_S Π_{d∈S} u_d`` with ``u = (ρ − center)/scale``, every subset S of the axes.

    The tensor product of linear functions of each coordinate: in 1-D ``β_0 + β_1 u``; in 2-D
    ``β_0 + β_1 u_1 + β_2 u_2 + β_12 u_1 u_2`` (the bilinear interpolant of the four corners of
    a rectangle; 2^n_pos terms). β is fitted with the kernel hyperparameters by maximising the
    marginal likelihood (the likelihood is quadratic in β, so the fitted β is the generalised
    least-squares estimate at the fitted kernel). The GP then models the deviation from the trend;
    outside the training positions the estimate follows the trend instead of returning to a
    constant.

    Parameters
    ----------
    center : array_like, shape (n_pos,)
        Position (m) where ``u = 0``, typically the centre of the operating range.
    scale : array_like, shape (n_pos,)
        Half-widths of the range (m), so ``u ∈ [−1, 1]`` over it; > 0.
    beta : array_like, shape (2**n_pos,), optional
        Initial (or, after a fit, fitted) coefficients in the physical units of the data, ordered
        as :attr:`param_names`. Default: the data average for β_0, zero slopes.
    """

    def __init__(self, center: Any, scale: Any, beta: Any = None):
        c = as_float_array(center, "center").reshape(-1)
        sc = as_float_array(scale, "scale").reshape(-1)
        if c.size == 0 or not np.all(np.isfinite(c)):
            raise InputError(f"center: expected finite position coordinates, got {c.tolist()}")
        if sc.shape != c.shape:
            raise ShapeError(f"scale: expected {c.size} half-widths (one per coordinate of center), got {sc.size}")
        if not np.all(np.isfinite(sc)) or np.any(sc <= 0):
            raise InputError(f"scale: expected finite half-widths > 0 (m), got {sc.tolist()}")
        self.center, self.scale = c, sc
        n = c.size
        # subsets of the axes in order of size, then lexicographically: (), (0,), (1,), (0, 1), ...
        self._subsets = [S for k in range(n + 1) for S in itertools.combinations(range(n), k)]
        self.param_names = tuple("mean_constant" if not S else "mean_" + "_".join(f"u{d + 1}" for d in S)
                                 for S in self._subsets)
        if beta is not None:
            b = as_float_array(beta, "beta").reshape(-1)
            if b.size != len(self._subsets):
                raise ShapeError(f"beta: expected {len(self._subsets)} coefficients {self.param_names}, got {b.size}")
            if not np.all(np.isfinite(b)):
                raise InputError("beta: expected finite coefficients")
            beta = b
        self.beta = beta

    def _u(self, X: np.ndarray) -> np.ndarray:
        if X.shape[1] != self.center.size:
            raise ShapeError(f"MultilinearMean: positions with {X.shape[1]} coordinates, but center has "
                             f"{self.center.size}")
        return (X - self.center) / self.scale

    def basis(self, X):
        U = self._u(X)
        return np.column_stack([np.prod(U[:, list(S)], axis=1) if S else np.ones(X.shape[0])
                                for S in self._subsets])

    def initial_params(self, y_mean, counts, fixed):
        if self.beta is not None:
            return self.beta.copy()
        b = np.zeros(self.n_params)
        b[0] = float(np.sum(counts * (y_mean - fixed)) / np.sum(counts))
        return b

    def param_bounds(self, y_mean, fixed):
        # a search box only (the likelihood is quadratic in β): the constant within the data range
        # widened by its spread, each trend coefficient within ±10 spreads (|u| ≤ 1 over the range)
        r = y_mean - fixed
        lo, hi = float(np.min(r)), float(np.max(r))
        span = max(hi - lo, float(np.sqrt(np.mean(r**2))), 1e-300)
        B = np.tile([-10.0 * span, 10.0 * span], (self.n_params, 1))
        B[0] = [lo - span, hi + span]
        if self.beta is not None:  # an initial β outside the box widens it
            B[:, 0] = np.minimum(B[:, 0], self.beta - span)
            B[:, 1] = np.maximum(B[:, 1], self.beta + span)
        return B

    def current_params(self):
        if self.beta is None:
            raise InputError("MultilinearMean: no coefficients yet (fit the GP or pass beta=...)")
        return self.beta.copy()

    def with_params(self, beta):
        return MultilinearMean(self.center, self.scale, np.asarray(beta, float).reshape(-1))

    def to_dict(self):
        return {"type": "MultilinearMean", "center": self.center.tolist(), "scale": self.scale.tolist(),
                "beta": None if self.beta is None else self.beta.tolist()}

    def __repr__(self):
        return f"MultilinearMean(center={self.center.tolist()}, scale={self.scale.tolist()})"


def mean_from_dict(d: dict, mean: MeanFunction | None = None) -> MeanFunction:
    """Rebuild a mean function from :meth:`MeanFunction.to_dict` output.

    A :class:`FixedMean` with a callable cannot be stored; pass it as ``mean``.
    """
    t = d.get("type")
    if t == "ZeroMean":
        return ZeroMean()
    if t == "ConstantMean":
        b = d["constant_bounds"]
        return ConstantMean(d["constant"], b if (b is None or isinstance(b, str)) else np.asarray(b))
    if t == "FixedMean":
        if d.get("callable"):
            if not isinstance(mean, FixedMean):
                raise InputError(
                    "mean: the stored GP uses a FixedMean with a callable; pass mean=FixedMean(function)"
                )
            return mean
        return FixedMean(d["value"], name=d.get("name"))
    if t == "MultilinearMean":
        return MultilinearMean(d["center"], d["scale"], d.get("beta"))
    raise InputError(f"mean_from_dict: unknown mean type {t!r}")
