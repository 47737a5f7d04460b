"""Basis functions Ψ(r) of a feedforward that is linear in its parameters, f = Ψ(r)·θ.

Each *term* produces one column of Ψ and drives one actuator input — the block structure of
the paper's eq. (13), where θ1, θ2 act on input 1 and θ3, θ4, θ5 on input 2::

    Ψ(q⁻¹) r(k) = [ ṙ1  r̈1  0   0   0  ]
                  [ 0   0   ṙ2  r̈2  ψ2 ]

A :class:`Basis` is an ordered list of terms (bases concatenate with ``+``, as PySINDy's
feature libraries do); evaluating it on a reference gives a :class:`BasisMatrix` that stores
the N × nθ column values once plus the input each column drives: O(N·nθ) memory, never a
block-diagonal N·n_i × nθ matrix full of zeros.

Derivatives
-----------
By default the derivatives in Ψ use the same finite-difference operator δ = (1 − q⁻¹)/Ts as
the discrete plant models (Section II-A), so the nominal mass–damper's exact inverse
F = m·δ² + d·δ lies in the span of ``velocity`` and ``acceleration`` and ILCBF can recover m
and d exactly. ``derivatives="analytic"`` uses the trajectory's exact continuous-time
derivatives instead (needs a :class:`~gpff_opt.reference.trajectory.Trajectory`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from .._validation import as_signal, as_vector, check_int, check_positive
from ..errors import InputError, InputTypeError, ShapeError
from .differences import finite_difference

__all__ = [
    "BasisTerm",
    "DerivativeTerm",
    "CoulombTerm",
    "CallableTerm",
    "AlignedTerm",
    "Basis",
    "BasisMatrix",
    "velocity",
    "acceleration",
    "jerk",
    "snap",
    "coulomb",
    "rigid_body_basis",
    "basis_to_dict",
    "basis_from_dict",
    "as_basis",
]

_DERIVATIVE_NAMES = {1: "velocity", 2: "acceleration", 3: "jerk", 4: "snap"}
_DERIVATIVE_UNITS = {1: "N·s/m", 2: "kg", 3: "kg·s", 4: "kg·s²"}
_DERIVATIVE_MODES = ("finite-difference", "analytic")


def _reference_arrays(reference: Any, Ts: float | None) -> tuple[np.ndarray, float, Any]:
    """Split a reference (Trajectory or array) into (r (N, n_axes), Ts, trajectory-or-None)."""
    if hasattr(reference, "r") and hasattr(reference, "Ts") and hasattr(reference, "derivative"):
        r = as_signal(reference.r, "reference.r")
        ts = check_positive(reference.Ts, "reference.Ts")
        if Ts is not None and abs(check_positive(Ts, "Ts") - ts) > 1e-12 * ts:
            raise InputError(f"Ts: {Ts} differs from the trajectory's sampling time {ts}")
        return r, ts, reference
    if Ts is None:
        raise InputTypeError("Ts: needed when the reference is a plain array (or pass a Trajectory)")
    return as_signal(reference, "reference"), check_positive(Ts, "Ts"), None


class BasisTerm:
    """One column of Ψ: a function of the reference that drives input ``axis``.

    Subclasses implement :meth:`column`. ``name`` labels the parameter (e.g. ``"acceleration[0]"``)
    and ``unit`` its physical unit (kg for an acceleration term).
    """

    name: str
    axis: int
    unit: str = ""

    def column(self, r: np.ndarray, Ts: float, trajectory: Any, derivatives: str) -> np.ndarray:
        """Return the column values, shape (N,), for reference ``r`` of shape (N, n_axes).

        Parameters
        ----------
        r : ndarray, shape (N, n_axes)
            Reference positions (m), relative to the start position.
        Ts : float
            Sampling time (s).
        trajectory : Trajectory or None
            The reference as a Trajectory when one was given (exact derivatives), else None.
        derivatives : {"finite-difference", "analytic"}
            How derivatives are computed.

        Returns
        -------
        ndarray, shape (N,)
            The column, in the term's ``unit`` per unit of its parameter.
        """
        raise NotImplementedError

    def __add__(self, other: "BasisTerm | Basis") -> "Basis":
        if isinstance(other, Basis):
            # keep the other basis' derivative mode (a lone term has none of its own)
            return Basis([self], derivatives=other.derivatives) + other
        if isinstance(other, BasisTerm):
            return Basis([self]) + other
        return NotImplemented


def _derivative(r: np.ndarray, Ts: float, trajectory: Any, axis: int, order: int, mode: str) -> np.ndarray:
    if axis >= r.shape[1]:
        raise InputError(f"axis: basis term uses reference axis {axis}, but the reference has {r.shape[1]} axes")
    if mode == "analytic":
        if trajectory is None:
            raise InputTypeError(
                "derivatives='analytic' needs a Trajectory with exact derivatives, got a plain array"
            )
        return np.asarray(trajectory.derivative(order), dtype=float)[:, axis]
    return finite_difference(r[:, axis], order, Ts)


@dataclass(frozen=True)
class DerivativeTerm(BasisTerm):
    """The ``order``-th derivative of reference axis ``axis`` (1 velocity … 4 snap).

    Parameters
    ----------
    order : int
        1 … 4.
    axis : int
        Reference axis and driven input.
    name : str, optional
        Parameter name (default e.g. ``"velocity[0]"``).
    unit : str, optional
        Unit of the parameter (default from the order, e.g. ``"N·s/m"``).
    """

    order: int
    axis: int = 0
    name: str = ""
    unit: str = ""

    def __post_init__(self) -> None:
        order = check_int(self.order, "order", minimum=1)
        if order > 4:
            raise InputError(f"order: expected 1 (velocity) … 4 (snap), got {order}")
        check_int(self.axis, "axis", minimum=0)
        if not self.name:
            object.__setattr__(self, "name", f"{_DERIVATIVE_NAMES[order]}[{self.axis}]")
        if not self.unit:
            object.__setattr__(self, "unit", _DERIVATIVE_UNITS[order])

    def column(self, r, Ts, trajectory, derivatives):
        return _derivative(r, Ts, trajectory, self.axis, self.order, derivatives)


@dataclass(frozen=True)
class CoulombTerm(BasisTerm):
    """Smooth Coulomb-friction column tanh(v/v_eps) of reference axis ``axis`` (unit N).

    ``v_eps`` (m/s) sets how sharply the smooth sign switches; ``v_eps → 0`` gives sign(v).

    Parameters
    ----------
    axis : int
        Reference axis and driven input.
    v_eps : float
        Velocity scale of the smoothing (m/s), > 0.
    name : str, optional
        Parameter name (default ``"coulomb[<axis>]"``).
    unit : str
        Unit of the parameter (N).
    """

    axis: int = 0
    v_eps: float = 1e-3
    name: str = ""
    unit: str = "N"

    def __post_init__(self) -> None:
        check_int(self.axis, "axis", minimum=0)
        check_positive(self.v_eps, "v_eps")
        if not self.name:
            object.__setattr__(self, "name", f"coulomb[{self.axis}]")

    def column(self, r, Ts, trajectory, derivatives):
        v = _derivative(r, Ts, trajectory, self.axis, 1, derivatives)
        return np.tanh(v / self.v_eps)


@dataclass(frozen=True)
class CallableTerm(BasisTerm):
    """A user column: ``fn(r, Ts, trajectory) -> (N,)`` driving input ``axis``.

    ``trajectory`` is the Trajectory when one was given (None for a plain array), so a user
    term can use exact derivatives.

    Parameters
    ----------
    fn : callable
        ``fn(r, Ts, trajectory) -> (N,)``.
    axis : int
        Driven input.
    name : str
        Parameter name.
    unit : str
        Unit of the parameter.
    """

    fn: Callable[..., np.ndarray] = None  # type: ignore[assignment]
    axis: int = 0
    name: str = "user"
    unit: str = ""

    def __post_init__(self) -> None:
        if not callable(self.fn):
            raise InputTypeError(f"fn: expected a callable (r, Ts, trajectory) -> column, got {self.fn!r}")
        check_int(self.axis, "axis", minimum=0)

    def column(self, r, Ts, trajectory, derivatives):
        col = as_vector(self.fn(r, Ts, trajectory), f"column of basis term '{self.name}'", length=r.shape[0])
        return col


def _as_poly_tuple(c: Any, name: str) -> tuple[float, ...]:
    arr = np.atleast_1d(np.asarray(c, dtype=float))
    if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected a non-empty 1-D array of finite polynomial coefficients, got {c!r}")
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class AlignedTerm(BasisTerm):
    """A derivative term passed through a discretisation-alignment filter (non-causal, offline).

    The column is ψ(k) = (A δⁿ r)(k) with

        A(q) = gain · q^advance · Π num(q⁻¹) / (Π den(q⁻¹) · Π den_anticausal(q⁻¹)),

    polynomials in ascending powers of q⁻¹: ``num`` applied as FIR filters, ``den`` as causal
    IIR filters (roots on or inside the unit circle), ``den_anticausal`` (roots outside) as
    stable anti-causal filters run backwards in time, and the advance as a shift by
    ``advance`` samples.  The reference is extended past its end at its final position (at
    rest), so the shifted column is defined on all N samples.  Cost O(N) per factor.

    Build it with :func:`gpff_opt.reference.alignment.aligned_basis`, which chooses A so that
    the nominal model's exact inverse lies in the span of the basis
    (:mod:`gpff_opt.reference.alignment`).  ``name``, ``unit`` and ``axis`` are those of
    ``base``, so θ keeps its meaning (N·s/m, kg, …).

    Attributes
    ----------
    base : DerivativeTerm
        The finite-difference term δⁿ r that is filtered.
    advance : int
        Samples of time shift (≥ 0): ψ(k) uses the filtered δⁿ r at k + advance.
    gain : float
    num, den, den_anticausal : tuple of tuple of float
        Polynomial factors, ascending powers of q⁻¹.
    plant_numerator : tuple of float
        The nominal model's numerator (ascending q⁻¹, delays included, normalised to sum 1)
        that this term compensates; :func:`~gpff_opt.reference.alignment.check_alignment`
        compares it with the model an ILCBF problem is built on.
    kind : str
        What was compensated (e.g. ``"zoh"``, ``"delay"``), for messages.

    Parameters
    ----------
    base, advance, gain, num, den, den_anticausal, plant_numerator, kind
        As the attributes above.
    axis, name, unit : int, str, str
        Not chosen: always set to those of ``base`` (given only by a dataclass round trip).
    """

    base: DerivativeTerm = None  # type: ignore[assignment]
    advance: int = 0
    gain: float = 1.0
    num: tuple = ()
    den: tuple = ()
    den_anticausal: tuple = ()
    plant_numerator: tuple = (1.0,)
    kind: str = ""
    axis: int = -1
    name: str = ""
    unit: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.base, DerivativeTerm):
            raise InputTypeError(f"base: expected a DerivativeTerm (velocity, acceleration, …), got "
                                 f"{type(self.base).__name__}")
        object.__setattr__(self, "advance", check_int(self.advance, "advance", minimum=0))
        g = float(self.gain)
        if not np.isfinite(g) or g == 0.0:
            raise InputError(f"gain: expected a finite non-zero number, got {self.gain!r}")
        object.__setattr__(self, "gain", g)
        for fld in ("num", "den", "den_anticausal"):
            facs = tuple(_as_poly_tuple(c, f"{fld}[{j}]") for j, c in enumerate(getattr(self, fld)))
            object.__setattr__(self, fld, facs)
        for j, c in enumerate(self.den + self.den_anticausal):
            if c[0] == 0.0:
                raise InputError(f"den: factor {j} has a zero leading coefficient (not a causal/anti-causal filter)")
        for j, c in enumerate(self.den_anticausal):
            if c[-1] == 0.0:
                raise InputError(f"den_anticausal[{j}]: expected a non-zero last coefficient, got {c}")
        object.__setattr__(self, "plant_numerator", _as_poly_tuple(self.plant_numerator, "plant_numerator"))
        object.__setattr__(self, "axis", self.base.axis)
        object.__setattr__(self, "name", self.base.name)
        object.__setattr__(self, "unit", self.base.unit)

    @property
    def order(self) -> int:
        """Derivative order of the base term."""
        return self.base.order

    def _tail(self) -> tuple[int, int]:
        """(samples past the end, samples before the start) that the advance and the anti-causal
        factors reach: the anti-causal impulse responses run until they decay below 1e-17."""
        n = self.advance
        pre = self.advance
        for c in self.den_anticausal:
            roots = np.roots(c[::-1])           # poles of the backward-running (stable) filter
            rho = float(np.max(np.abs(roots))) if roots.size else 0.0
            n += len(c) - 1
            pre += len(c) - 1
            if 0.0 < rho < 1.0:
                k = int(np.ceil(np.log(1e-17) / np.log(rho)))
                n += k
                pre += k
        return n, pre

    def column(self, r, Ts, trajectory, derivatives):
        if derivatives != "finite-difference":
            raise InputError("derivatives: an aligned basis is built for the finite-difference operator "
                             f"δ = (1 − q⁻¹)/Ts, got derivatives={derivatives!r}")
        from scipy import signal

        N = r.shape[0]
        tail, pre = self._tail()
        # at rest before the start (the convention of finite_difference) and after the end
        r_ext = np.concatenate([np.repeat(r[:1], pre, axis=0), r, np.repeat(r[-1:], tail, axis=0)], axis=0)
        x = self.gain * self.base.column(r_ext, Ts, None, derivatives)
        for c in self.num:
            x = signal.lfilter(c, [1.0], x)
        for c in self.den:
            x = signal.lfilter([1.0], c, x)
        shift = self.advance
        for c in self.den_anticausal:
            # 1/c(q⁻¹) with all roots outside the unit circle: c(q⁻¹) = q⁻ⁿ c̄(q), run the
            # reversed polynomial (roots inside) backwards in time, then advance by n = deg c
            x = signal.lfilter([1.0], c[::-1], x[::-1])[::-1]
            shift += len(c) - 1
        start = pre + shift
        lost = float(np.max(np.abs(x[:start]), initial=0.0))
        peak = float(np.max(np.abs(x), initial=0.0))
        if lost > 1e-10 * peak:
            import warnings

            from ..errors import DiscretisationMismatchWarning

            k = int(np.flatnonzero(np.abs(x[:start]) > 1e-10 * peak)[0])
            warnings.warn(
                f"{self.name}: the aligned column needs feedforward {start - k} sample(s) before the trial "
                f"starts (largest dropped value {lost / peak:.2e} of its peak): the model's delay or "
                "non-minimum-phase zeros act before the reference moves, and the part before the start is "
                f"dropped, which biases θ. Start the reference at rest for at least {start - k} samples",
                DiscretisationMismatchWarning, stacklevel=2)
        return np.ascontiguousarray(x[start:start + N], dtype=float)


def velocity(axis: int = 0) -> DerivativeTerm:
    """Velocity term δr (viscous friction / damping parameter, N·s/m).

    Parameters
    ----------
    axis : int
        Index of the axis (reference column) whose derivative it is, and of the input it drives
        (default 0).

    Returns
    -------
    DerivativeTerm
        A basis term; combine terms with ``+`` into a :class:`Basis`. Its column is in m/s.
    """
    return DerivativeTerm(1, axis)


def acceleration(axis: int = 0) -> DerivativeTerm:
    """Acceleration term δ²r (mass parameter, kg).

    Parameters
    ----------
    axis : int
        Index of the axis (reference column) whose derivative it is, and of the input it drives
        (default 0).

    Returns
    -------
    DerivativeTerm
        A basis term; combine terms with ``+`` into a :class:`Basis`. Its column is in m/s².
    """
    return DerivativeTerm(2, axis)


def jerk(axis: int = 0) -> DerivativeTerm:
    """Jerk term δ³r (kg·s).

    Parameters
    ----------
    axis : int
        Index of the axis (reference column) whose derivative it is, and of the input it drives
        (default 0).

    Returns
    -------
    DerivativeTerm
        A basis term; combine terms with ``+`` into a :class:`Basis`. Its column is in m/s³.
    """
    return DerivativeTerm(3, axis)


def snap(axis: int = 0) -> DerivativeTerm:
    """Snap term δ⁴r (compliance of a flexible mode, kg·s²).

    Parameters
    ----------
    axis : int
        Index of the axis (reference column) whose derivative it is, and of the input it drives
        (default 0).

    Returns
    -------
    DerivativeTerm
        A basis term; combine terms with ``+`` into a :class:`Basis`. Its column is in m/s⁴.
    """
    return DerivativeTerm(4, axis)


def coulomb(axis: int = 0, v_eps: float = 1e-3) -> CoulombTerm:
    """Smooth Coulomb friction term tanh(ṙ/v_eps) (friction level, N).

    Parameters
    ----------
    axis : int
        Index of the axis (reference column) whose derivative it is, and of the input it drives
        (default 0).
    v_eps : float
        Velocity scale of the smoothing (m/s), > 0.

    Returns
    -------
    CoulombTerm
        A basis term whose column is dimensionless (−1 … 1).
    """
    return CoulombTerm(axis=axis, v_eps=v_eps)


@dataclass(frozen=True, eq=False)
class BasisMatrix:
    """Ψ(r) evaluated on one reference.

    Attributes
    ----------
    values : ndarray, shape (N, n_theta)
        Column values; column c drives input ``column_input[c]``.
    column_input : ndarray of int, shape (n_theta,)
    n_inputs : int
    names, units : tuple of str, length n_theta
    Ts : float
    """

    values: np.ndarray
    column_input: np.ndarray
    n_inputs: int
    names: tuple[str, ...]
    units: tuple[str, ...]
    Ts: float

    @property
    def n_samples(self) -> int:
        return self.values.shape[0]

    @property
    def n_theta(self) -> int:
        return self.values.shape[1]

    def force(self, theta: Any) -> np.ndarray:
        """Feedforward f = Ψθ, shape (N, n_inputs) in newtons. Cost O(N·nθ).

        Parameters
        ----------
        theta : array_like, shape (n_theta,)
            Feedforward parameters in physical units, ordered as ``names``.

        Returns
        -------
        ndarray, shape (N, n_inputs)
            Feedforward force (N).
        """
        theta = as_vector(theta, "theta", length=self.n_theta)
        return self.force_unchecked(theta)

    def force_unchecked(self, theta: np.ndarray) -> np.ndarray:
        """:meth:`force` without argument checks (inner loops that already validated θ).

        Parameters
        ----------
        theta : ndarray, shape (n_theta,)
            Feedforward parameters, already validated.

        Returns
        -------
        ndarray, shape (N, n_inputs)
            Feedforward force (N).
        """
        cols_t = self._columns_t
        f = np.zeros((self.n_inputs, self.n_samples))
        for c in range(self.n_theta):
            # column-by-column multiply-add on contiguous rows: faster than a skinny BLAS gemv
            f[self.column_input[c]] += theta[c] * cols_t[c]
        return f.T

    @functools.cached_property
    def _columns_t(self) -> np.ndarray:
        # (nθ, N) C-contiguous: every column is one contiguous row
        return np.ascontiguousarray(self.values.T)

    def columns_of_input(self, i: int) -> np.ndarray:
        """Indices of the parameters that drive input ``i``.

        Parameters
        ----------
        i : int
            Input (actuator) index.

        Returns
        -------
        ndarray of int
            Column indices c with ``column_input[c] == i``, increasing.
        """
        return np.flatnonzero(self.column_input == i)


@dataclass(frozen=True)
class Basis:
    """An ordered collection of basis terms; ``f = Ψ(r)θ`` with θ in the same order.

    Parameters
    ----------
    terms : sequence of BasisTerm
    derivatives : {"finite-difference", "analytic"}
        How derivative terms are computed (see module docstring).
    n_inputs : int, optional
        Number of actuator inputs; by default 1 + the largest axis a term drives.

    Examples
    --------
    The wire-bonder basis of eq. (13):

    >>> from gpff_opt.reference.basis import velocity, acceleration, coulomb
    >>> basis = velocity(0) + acceleration(0) + velocity(1) + acceleration(1) + coulomb(1)
    >>> basis.names
    ('velocity[0]', 'acceleration[0]', 'velocity[1]', 'acceleration[1]', 'coulomb[1]')
    """

    terms: tuple[BasisTerm, ...]
    derivatives: str = "finite-difference"
    n_inputs: int = None  # type: ignore[assignment]  # always an int once __init__ has run

    def __init__(self, terms: Iterable[BasisTerm], derivatives: str = "finite-difference",
                 n_inputs: int | None = None) -> None:
        terms = tuple(terms)
        if not terms:
            raise InputError("terms: expected at least one basis term")
        for t in terms:
            if not isinstance(t, BasisTerm):
                raise InputTypeError(f"terms: expected BasisTerm objects, got {type(t).__name__}")
        if derivatives not in _DERIVATIVE_MODES:
            raise InputError(f"derivatives: expected one of {_DERIVATIVE_MODES}, got {derivatives!r}")
        needed = 1 + max(t.axis for t in terms)
        if n_inputs is None:
            n_inputs = needed
        elif check_int(n_inputs, "n_inputs", minimum=1) < needed:
            raise InputError(f"n_inputs: a term drives input {needed - 1}, so n_inputs must be >= {needed}")
        names = [t.name for t in terms]
        if len(set(names)) != len(names):
            raise InputError(f"terms: parameter names must be unique, got {names}")
        object.__setattr__(self, "terms", terms)
        object.__setattr__(self, "derivatives", derivatives)
        object.__setattr__(self, "n_inputs", int(n_inputs))

    def __add__(self, other: "Basis | BasisTerm") -> "Basis":
        other_terms: tuple[BasisTerm, ...]
        if isinstance(other, BasisTerm):
            other_terms, n_other = (other,), 1 + other.axis
        elif isinstance(other, Basis):
            if other.derivatives != self.derivatives:
                raise InputError(
                    f"other: cannot concatenate a basis with derivatives={self.derivatives!r} and one "
                    f"with derivatives={other.derivatives!r}; use with_derivatives() on one of them"
                )
            other_terms, n_other = tuple(other.terms), other.n_inputs
        else:
            return NotImplemented
        # keep the larger n_inputs (an explicit n_inputs must survive concatenation)
        return Basis(self.terms + other_terms, derivatives=self.derivatives,
                     n_inputs=max(self.n_inputs, n_other))

    def __len__(self) -> int:
        return len(self.terms)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.terms)

    @property
    def units(self) -> tuple[str, ...]:
        return tuple(t.unit for t in self.terms)

    @property
    def column_input(self) -> np.ndarray:
        return np.array([t.axis for t in self.terms], dtype=int)

    def evaluate(self, reference: Any, Ts: float | None = None) -> BasisMatrix:
        """Evaluate Ψ(r).

        Parameters
        ----------
        reference : Trajectory or array_like, shape (N, n_axes)
            Reference positions (m). A Trajectory also supplies Ts and exact derivatives.
        Ts : float, optional
            Sampling time (s); required for a plain array.

        Returns
        -------
        BasisMatrix
            Ψ(r), shape (N, n_theta), with the column → input map, names, units and Ts.
        """
        r, ts, traj = _reference_arrays(reference, Ts)
        cols = [np.asarray(t.column(r, ts, traj, self.derivatives), dtype=float) for t in self.terms]
        values = np.column_stack(cols)
        if values.shape[0] != r.shape[0]:
            raise ShapeError(f"basis columns have {values.shape[0]} samples, reference has {r.shape[0]}")
        return BasisMatrix(values=np.ascontiguousarray(values), column_input=self.column_input,
                           n_inputs=self.n_inputs, names=self.names, units=self.units, Ts=ts)

    def with_derivatives(self, derivatives: str) -> "Basis":
        """The same terms with another derivative mode.

        Parameters
        ----------
        derivatives : {"finite-difference", "analytic"}
            How derivative terms are computed.

        Returns
        -------
        Basis
        """
        return Basis(self.terms, derivatives=derivatives, n_inputs=self.n_inputs)


def as_basis(obj: Any, name: str = "basis") -> Basis:
    """A :class:`Basis` from a Basis or a single :class:`BasisTerm`; anything else is a TypeError.

    Parameters
    ----------
    obj : Basis or BasisTerm
        The basis, or one term.
    name : str
        Argument name used in the error message.

    Returns
    -------
    Basis
    """
    if isinstance(obj, Basis):
        return obj
    if isinstance(obj, BasisTerm):
        return Basis([obj])
    raise InputTypeError(f"{name}: expected a Basis or a basis term (e.g. velocity(0) + acceleration(0)), "
                         f"got {type(obj).__name__}")


def rigid_body_basis(n_axes: int = 1, coulomb_axes: Sequence[int] = (), v_eps: float = 1e-3,
                     derivatives: str = "finite-difference") -> Basis:
    """Velocity and acceleration per axis, plus Coulomb terms on ``coulomb_axes``.

    With ``n_axes=2, coulomb_axes=(1,)`` this is the paper's eq. (13).

    Parameters
    ----------
    n_axes : int
        Number of axes, ≥ 1.
    coulomb_axes : sequence of int
        Axes with a smooth Coulomb friction term.
    v_eps : float
        Velocity scale of the Coulomb smoothing (m/s).
    derivatives : {"finite-difference", "analytic"}
        How derivative terms are computed.

    Returns
    -------
    Basis
        θ ordered per axis as [velocity, acceleration(, coulomb)].
    """
    n_axes = check_int(n_axes, "n_axes", minimum=1)
    for ax in coulomb_axes:
        if check_int(ax, "coulomb_axes", minimum=0) >= n_axes:
            raise InputError(f"coulomb_axes: axis {ax} does not exist, expected axes 0 … {n_axes - 1}")
    terms: list[BasisTerm] = []
    for ax in range(n_axes):
        terms += [velocity(ax), acceleration(ax)]
        if ax in coulomb_axes:
            terms.append(coulomb(ax, v_eps))
    return Basis(terms, derivatives=derivatives)


def basis_to_dict(basis: Basis) -> dict:
    """JSON-ready description of a basis; raises for user callables (they cannot be stored)."""
    terms = []
    for t in basis.terms:
        if isinstance(t, DerivativeTerm):
            terms.append({"kind": "derivative", "order": t.order, "axis": t.axis, "name": t.name, "unit": t.unit})
        elif isinstance(t, CoulombTerm):
            terms.append({"kind": "coulomb", "axis": t.axis, "v_eps": float(t.v_eps), "name": t.name, "unit": t.unit})
        elif isinstance(t, AlignedTerm):
            b = t.base
            terms.append({"kind": "aligned", "base": {"order": b.order, "axis": b.axis, "name": b.name, "unit": b.unit},
                          "advance": t.advance, "gain": t.gain, "num": [list(c) for c in t.num],
                          "den": [list(c) for c in t.den], "den_anticausal": [list(c) for c in t.den_anticausal],
                          "plant_numerator": list(t.plant_numerator), "aligned_kind": t.kind})
        else:
            raise InputTypeError(
                f"basis: term '{t.name}' ({type(t).__name__}) cannot be saved; pass the basis again when loading"
            )
    return {"terms": terms, "derivatives": basis.derivatives, "n_inputs": basis.n_inputs}


def basis_from_dict(d: dict) -> Basis:
    """Inverse of :func:`basis_to_dict`."""
    terms: list[BasisTerm] = []
    for t in d["terms"]:
        if t["kind"] == "derivative":
            terms.append(DerivativeTerm(int(t["order"]), int(t["axis"]), t["name"], t["unit"]))
        elif t["kind"] == "coulomb":
            terms.append(CoulombTerm(int(t["axis"]), float(t["v_eps"]), t["name"], t["unit"]))
        elif t["kind"] == "aligned":
            b = t["base"]
            terms.append(AlignedTerm(DerivativeTerm(int(b["order"]), int(b["axis"]), b["name"], b["unit"]),
                                     advance=int(t["advance"]), gain=float(t["gain"]),
                                     num=tuple(tuple(c) for c in t["num"]), den=tuple(tuple(c) for c in t["den"]),
                                     den_anticausal=tuple(tuple(c) for c in t["den_anticausal"]),
                                     plant_numerator=tuple(t["plant_numerator"]), kind=str(t["aligned_kind"])))
        else:
            raise InputError(f"basis: unknown term kind {t['kind']!r} in a stored basis")
    return Basis(terms, derivatives=d["derivatives"], n_inputs=int(d["n_inputs"]))
