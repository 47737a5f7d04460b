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

Interaction with ``normalize_y`` (see :class:`~gpff_opt.gp.GaussianProcess`): the data are
*divided* by a scale ``s`` (the RMS of the data about the initial mean function) but never
shifted, so each mean function keeps its meaning — a zero mean really is 0 in physical units.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from ..errors import InputError, InputTypeError, ShapeError
from .._validation import as_float_array

__all__ = ["MeanFunction", "ZeroMean", "ConstantMean", "FixedMean", "mean_from_dict"]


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
    raise InputError(f"mean_from_dict: unknown mean type {t!r}")
