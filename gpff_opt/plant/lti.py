"""Discrete-time SISO transfer functions in the backward-shift operator q⁻¹.

Everything in :mod:`gpff_opt.plant` is discrete time with the paper's finite-difference
convention δ = (1 − q⁻¹)/Ts (Section II-A).  A :class:`DiscreteTF` stores

    H(q⁻¹) = (b₀ + b₁ q⁻¹ + … + b_n q⁻ⁿ) / (a₀ + a₁ q⁻¹ + … + a_m q⁻ᵐ),

coefficients in *ascending* powers of q⁻¹ — the convention of :func:`scipy.signal.lfilter`
— normalised so that ``a₀ = 1``.  ``b₀ ≠ 0`` means direct feedthrough: y(k) depends on
u(k).  The mass–damper of the paper, G = 1/(m·δ² + d·δ), has it, and so its exact inverse
F = m·δ² + d·δ is causal.

Filtering is :func:`scipy.signal.lfilter` along axis 0, factor by factor (see
:class:`DiscreteTF`, "Factored storage"): O(N) per channel, never an N×N matrix.

Examples
--------
>>> from gpff_opt.plant.lti import mass_damper
>>> G = mass_damper(m=2.0, d=10.0, Ts=1e-4)
>>> G.has_feedthrough
True
>>> F = G.inv()            # m δ² + d δ, a causal FIR filter
"""

from __future__ import annotations

import numbers
import warnings
from typing import Any, Sequence

import numpy as np
from scipy import signal

from ..errors import InputError, InputTypeError, OptionalDependencyError, ShapeError
from .._validation import as_float_array, check_finite, check_nonnegative, check_positive
from ..reference.differences import difference_polynomial

__all__ = ["DiscreteTF", "as_discrete_tf", "mass_damper", "mass", "same_Ts", "ss_to_tf", "to_control", "to_scipy"]

# relative tolerance when comparing sampling times of two systems
_TS_RTOL = 1e-9


def same_Ts(Ts1: float, Ts2: float) -> bool:
    """True when two sampling times agree to a relative 1e-9."""
    return abs(Ts1 - Ts2) <= _TS_RTOL * max(abs(Ts1), abs(Ts2))


def _coefficients(c: Any, name: str) -> np.ndarray:
    arr = as_float_array(c, name)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim == 2 and 1 in arr.shape:  # scipy returns (1, n) numerators
        arr = arr.ravel()
    if arr.ndim != 1:
        raise ShapeError(f"{name}: expected a 1-D coefficient array, got shape {arr.shape}")
    if arr.size == 0:
        raise ShapeError(f"{name}: expected at least one coefficient, got none")
    check_finite(arr, name)
    return arr


def _trim_trailing(c: np.ndarray) -> np.ndarray:
    """Drop exact zeros at the high-power end of an ascending q⁻¹ polynomial (keep ≥ 1)."""
    nz = np.flatnonzero(c)
    if nz.size == 0:
        return np.zeros(1)
    return c[: nz[-1] + 1]


def _leading_zeros(c: np.ndarray) -> int:
    nz = np.flatnonzero(c)
    return c.size if nz.size == 0 else int(nz[0])


def _padd(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Sum of two ascending polynomials of possibly different length."""
    n = max(a.size, b.size)
    out = np.zeros(n)
    out[: a.size] += a
    out[: b.size] += b
    return out


def split_unit_roots(p: np.ndarray, rtol: float = 1e-12) -> tuple[int, np.ndarray]:
    """Write p(q⁻¹) = (1 − q⁻¹)^k · p̃(q⁻¹), deflating roots at z = 1.

    A root at z = 1 is taken to be present when |p(1)| ≤ rtol·Σ|p|.  Division by
    (1 − q⁻¹) is a cumulative sum.  Kept apart, (1 − q⁻¹) is applied as the exact difference
    x(k) − x(k−1) instead of through rounded expanded coefficients.
    """
    k = 0
    while p.size > 1 and abs(np.sum(p)) <= rtol * np.sum(np.abs(p)):
        p = np.cumsum(p)[:-1]
        k += 1
    return k, p


def _prod(factors: Sequence[np.ndarray]) -> np.ndarray:
    out = np.ones(1)
    for f in factors:
        out = np.convolve(out, f)
    return out


_UNIT = np.array([1.0, -1.0])  # (1 − q⁻¹)


class DiscreteTF:
    """A SISO discrete-time rational transfer function in q⁻¹.

    Parameters
    ----------
    num, den : array_like, shape (n_b,), (n_a,)
        Numerator and denominator coefficients in ascending powers of q⁻¹
        (``num[i]`` multiplies q⁻ⁱ), as :func:`scipy.signal.lfilter` uses them.
    Ts : float
        Sampling time (s), > 0.

    Notes
    -----
    Normalisation: common leading zeros of ``num`` and ``den`` (a common factor q⁻ᵏ, i.e.
    poles and zeros at z = 0) are cancelled, exact trailing zeros are dropped and both are
    divided by ``den[0]``, which must then be non-zero (a causal, proper system).  A
    numerator ``[0, 0, b]`` is a two-sample delay and is kept as such.

    Factored storage: products (``*``, :meth:`feedback`, :meth:`from_factors`) keep their
    factors, and roots at z = 1 (integrators, the δ of the plant) are split off as exact
    (1 − q⁻¹) factors.  :attr:`num` and :attr:`den` are the expanded products, but
    :meth:`lsim` and :meth:`freqresp` work factor by factor: multiplying out
    S = a_G a_C/(a_G a_C + b_G b_C) rounds away its exact zeros at z = 1 and an lfilter with
    the expanded numerator loses about seven digits (3.8e-7 relative seen for the default
    PID on the mass–damper); factor by factor the error stays near 1e-11.  Pole–zero pairs
    at z = 1 are not cancelled.

    Raises
    ------
    InputError
        If ``den`` is all zeros, if ``den[0] = 0`` after normalisation (the system would be
        non-causal in q⁻¹) or if ``Ts`` is not > 0.
    NonFiniteError
        If a coefficient is NaN or infinite.
    """

    __array_priority__ = 1000  # so that ndarray * DiscreteTF defers to __rmul__

    def __init__(self, num: Any, den: Any = 1.0, Ts: float = 1.0) -> None:
        self._build(check_positive(Ts, "Ts"), 1.0, [_coefficients(num, "num")],
                    [_coefficients(den, "den")])

    @classmethod
    def from_factors(cls, num_factors: Sequence[Any], den_factors: Sequence[Any], Ts: float,
                     gain: float = 1.0) -> "DiscreteTF":
        """gain · Π num_factors / Π den_factors, each factor a polynomial in q⁻¹ (ascending).

        The factors are kept apart (see the class notes), which preserves the accuracy of
        products such as S = a_G a_C / (a_G a_C + b_G b_C).

        Parameters
        ----------
        num_factors : sequence of array_like
            Numerator factors, each a polynomial in ascending powers of q⁻¹.
        den_factors : sequence of array_like
            Denominator factors, likewise.
        Ts : float
            Sampling time (s), > 0.
        gain : float
            Static factor in front (default 1).

        Returns
        -------
        DiscreteTF
        """
        obj = object.__new__(cls)
        nf = [_coefficients(c, f"num_factors[{i}]") for i, c in enumerate(num_factors)]
        df = [_coefficients(c, f"den_factors[{i}]") for i, c in enumerate(den_factors)]
        g = float(gain)
        if not np.isfinite(g):
            raise InputError(f"gain: expected a finite number, got {gain!r}")
        obj._build(check_positive(Ts, "Ts"), g, nf, df)
        return obj

    def _build(self, Ts: float, gain: float, num_factors: list[np.ndarray],
               den_factors: list[np.ndarray]) -> None:
        """Normalise: leading zeros → delays, monic factors, roots at z = 1 split off."""
        self._Ts = Ts
        g = gain
        delay = 0
        nu, nf = 0, []
        zero = g == 0.0
        for c in num_factors:
            if not np.any(c):
                zero = True
                continue
            k = _leading_zeros(c)
            delay += k
            c = _trim_trailing(c[k:])
            g *= c[0]
            u, rest = split_unit_roots(c / c[0])
            nu += u
            if rest.size > 1:
                nf.append(rest)
        du, df, ddelay = 0, [], 0
        for c in den_factors:
            if not np.any(c):
                raise InputError("den: expected a non-zero denominator polynomial, got all zeros")
            k = _leading_zeros(c)
            ddelay += k
            c = _trim_trailing(c[k:])
            g /= c[0]
            u, rest = split_unit_roots(c / c[0])
            du += u
            if rest.size > 1:
                df.append(rest)
        common = min(delay, ddelay)
        delay, ddelay = delay - common, ddelay - common
        if ddelay > 0 and not zero:
            raise InputError(
                "den: leading coefficient den[0] is zero after cancelling common delays; "
                "the transfer function is not proper (not causal) in q^-1"
            )
        if zero:
            g, delay, nu, nf = 0.0, 0, 0, []
        self._gain, self._delay = float(g), int(delay)
        self._nu, self._nf = nu, tuple(nf)
        self._du, self._df = du, tuple(df)
        for f in self._nf + self._df:
            f.setflags(write=False)
        num = self._gain * _prod([np.concatenate([np.zeros(self._delay), [1.0]])]
                                 + [_UNIT] * self._nu + list(self._nf))
        self._num = _trim_trailing(num) if self._gain != 0.0 else np.zeros(1)
        self._den = _prod([_UNIT] * self._du + list(self._df))
        self._num.setflags(write=False)
        self._den.setflags(write=False)

    def factors(self) -> tuple[float, list[np.ndarray], list[np.ndarray]]:
        """(gain, numerator factors, denominator factors) with H = gain·Π num/Π den.

        The lists hold the delay q⁻ᵏ (as ``[0, …, 0, 1]``), one ``[1, −1]`` per root at
        z = 1 and the remaining monic factors, all in ascending powers of q⁻¹.

        Returns
        -------
        gain : float
        num_factors : list of ndarray
            Numerator factors, ascending powers of q⁻¹.
        den_factors : list of ndarray
            Denominator factors, ascending powers of q⁻¹.
        """
        num = ([np.concatenate([np.zeros(self._delay), [1.0]])] if self._delay else []) \
            + [_UNIT.copy() for _ in range(self._nu)] + [f.copy() for f in self._nf]
        den = [_UNIT.copy() for _ in range(self._du)] + [f.copy() for f in self._df]
        return self._gain, num, den

    # ------------------------------------------------------------------ basic properties
    @property
    def num(self) -> np.ndarray:
        """Numerator coefficients, ascending powers of q⁻¹ (read-only), shape (n_b,)."""
        return self._num

    @property
    def den(self) -> np.ndarray:
        """Denominator coefficients, ascending powers of q⁻¹, ``den[0] == 1``, shape (n_a,)."""
        return self._den

    @property
    def Ts(self) -> float:
        """Sampling time (s)."""
        return self._Ts

    @property
    def order(self) -> int:
        """Number of delay elements of a minimal-length realisation, max(n_b, n_a) − 1."""
        return max(self._num.size, self._den.size) - 1

    @property
    def has_feedthrough(self) -> bool:
        """True when y(k) depends on u(k) (``num[0] != 0``)."""
        return bool(self._gain != 0.0 and self._delay == 0)

    @property
    def is_fir(self) -> bool:
        """True when the denominator is 1 (finite impulse response)."""
        return self._du == 0 and not self._df

    @property
    def delay(self) -> int:
        """Whole samples of input delay: the leading zeros of :attr:`num` (0 with feedthrough)."""
        return self._delay

    def __repr__(self) -> str:
        return f"DiscreteTF(num={self._num.tolist()}, den={self._den.tolist()}, Ts={self._Ts!r})"

    # ------------------------------------------------------------------ conversions
    @classmethod
    def from_any(cls, obj: Any, Ts: float | None = None) -> "DiscreteTF":
        """Build a :class:`DiscreteTF` from any supported representation.

        Parameters
        ----------
        obj
            One of

            * a :class:`DiscreteTF` (returned as is);
            * a discrete :class:`scipy.signal.dlti` (``TransferFunction``, ``ZerosPolesGain``
              or ``StateSpace`` with ``dt`` set) — scipy stores polynomials in *descending*
              powers of z, converted here;
            * a python-control ``TransferFunction`` (duck-typed: attributes ``num``, ``den``
              in descending powers of z, possibly nested ``[[array]]`` for MIMO storage, and
              ``dt``; ``dt = 0`` is continuous and refused, ``dt`` True/None means an
              unspecified sampling time that ``Ts`` must give);
            * a tuple ``(num, den)`` in ascending powers of q⁻¹ (needs ``Ts``);
            * a real number, a static gain (needs ``Ts``).
        Ts : float, optional
            Sampling time (s).  When ``obj`` carries its own sampling time, the two must agree.

        Returns
        -------
        DiscreteTF
            The same system in ascending powers of q⁻¹.

        Raises
        ------
        InputError
            Sampling times disagree, a continuous-time system was given, a MIMO system was
            given, or no sampling time is known.
        InputTypeError
            ``obj`` has none of the supported forms.
        """
        if Ts is not None:
            Ts = check_positive(Ts, "Ts")
        if isinstance(obj, DiscreteTF):
            if Ts is not None and not same_Ts(obj.Ts, Ts):
                raise InputError(f"Ts: system has Ts = {obj.Ts!r} but Ts = {Ts!r} was requested")
            return obj
        if isinstance(obj, signal.lti) and not isinstance(obj, signal.dlti):
            raise InputError(
                "system: expected a discrete-time system, got a continuous scipy.signal.lti; "
                "discretise it first (e.g. with scipy.signal.cont2discrete)"
            )
        if isinstance(obj, signal.dlti):
            if isinstance(obj, signal.StateSpace):
                num, den = ss_to_tf(obj.A, obj.B, obj.C, obj.D, "scipy.signal.StateSpace")
                return cls._from_z_descending(num, den, obj.dt, Ts, "scipy.signal.dlti")
            if isinstance(obj, signal.TransferFunction):
                tf = obj
            else:
                with warnings.catch_warnings():
                    # scipy warns when ss2tf gives numerator leading zeros (a delay); harmless
                    warnings.simplefilter("ignore", signal.BadCoefficients)
                    tf = obj.to_tf()
            return cls._from_z_descending(tf.num, tf.den, tf.dt, Ts, "scipy.signal.dlti")
        if isinstance(obj, tuple) and len(obj) == 2:
            if Ts is None:
                raise InputError("Ts: a (num, den) tuple needs the sampling time Ts")
            return cls(obj[0], obj[1], Ts)
        if isinstance(obj, numbers.Real) and not isinstance(obj, bool):
            if Ts is None:
                raise InputError("Ts: a static gain needs the sampling time Ts")
            return cls([float(obj)], [1.0], Ts)
        if all(hasattr(obj, attr) for attr in ("A", "B", "C", "D", "dt")) and not hasattr(obj, "num"):
            # a python-control StateSpace (duck-typed)
            if obj.dt is not None and obj.dt is not True and float(obj.dt) == 0.0:
                raise InputError(f"system: expected a discrete-time {type(obj).__name__}, got a continuous one "
                                 "(dt = 0); discretise it first (e.g. control.c2d(sys, Ts, 'zoh'))")
            num, den = ss_to_tf(obj.A, obj.B, obj.C, obj.D, type(obj).__name__)
            return cls._from_z_descending(num, den, obj.dt, Ts, type(obj).__name__)
        if all(hasattr(obj, attr) for attr in ("num", "den", "dt")):
            num = cls._unwrap_siso(obj.num, "num")
            den = cls._unwrap_siso(obj.den, "den")
            return cls._from_z_descending(num, den, obj.dt, Ts, type(obj).__name__)
        raise InputTypeError(
            "system: expected a DiscreteTF, a discrete scipy.signal.dlti, a python-control "
            f"TransferFunction, a (num, den) tuple or a number; got {type(obj).__name__}"
        )

    @staticmethod
    def _unwrap_siso(c: Any, name: str) -> np.ndarray:
        """Unwrap python-control's nested ``num[i][j]`` storage of a SISO system."""
        while isinstance(c, (list, tuple)) or (isinstance(c, np.ndarray) and c.dtype == object):
            if len(c) != 1:
                raise InputError(
                    f"{name}: expected a SISO system, got {len(c)} rows/columns; split the MIMO "
                    "system into decoupled SISO axes"
                )
            c = c[0]
        return _coefficients(c, name)

    @classmethod
    def _from_z_descending(cls, num: Any, den: Any, dt: Any, Ts: float | None,
                           what: str) -> "DiscreteTF":
        b = _coefficients(num, "num")
        a = _coefficients(den, "den")
        if dt is None or dt is True:
            if Ts is None:
                raise InputError(f"Ts: the {what} has no sampling time; pass Ts")
            sys_Ts = Ts
        else:
            dtf = float(dt)
            if dtf == 0.0:
                raise InputError(f"system: expected a discrete-time {what}, got a continuous one (dt = 0)")
            sys_Ts = check_positive(dtf, "dt")
            if Ts is not None and not same_Ts(sys_Ts, Ts):
                raise InputError(f"Ts: the {what} has dt = {sys_Ts!r} but Ts = {Ts!r} was requested")
        # Strip leading zeros of the descending polynomials (they carry no degree), then
        # divide both by z^n with n = max degree: the left-padded descending-z arrays become
        # ascending-q^-1 arrays.
        b = b[_leading_zeros(b):] if np.any(b) else np.zeros(1)
        a = a[_leading_zeros(a):] if np.any(a) else a
        if b.size > a.size:
            raise InputError(
                f"system: the {what} is improper (numerator degree {b.size - 1} > denominator "
                f"degree {a.size - 1}) and has no causal realisation"
            )
        n = max(b.size, a.size)
        b = np.concatenate([np.zeros(n - b.size), b])
        a = np.concatenate([np.zeros(n - a.size), a])
        return cls(b, a, sys_Ts)

    def to_scipy(self) -> signal.TransferFunction:
        """This system as a :class:`scipy.signal.TransferFunction` with ``dt = Ts`` (descending z).

        Returns
        -------
        scipy.signal.TransferFunction
        """
        n = max(self._num.size, self._den.size)
        b = np.concatenate([self._num, np.zeros(n - self._num.size)])
        a = np.concatenate([self._den, np.zeros(n - self._den.size)])
        # multiply by z^(n-1): ascending q^-1 arrays become descending z arrays; leading
        # zeros of the numerator carry no degree
        b = b[_leading_zeros(b):] if np.any(b) else np.zeros(1)
        return signal.TransferFunction(b, a, dt=self._Ts)

    def to_control(self, form: str = "tf") -> Any:
        """This system as a python-control discrete system (``dt = Ts``).

        Parameters
        ----------
        form : {"tf", "ss"}
            ``"tf"``: a ``TransferFunction`` with the expanded coefficients of :meth:`to_scipy`
            (descending z), so ``as_discrete_tf(G.to_control())`` gives back :attr:`num` and
            :attr:`den`.  Expanded polynomials with several roots near z = 1 (S and SG0 of a
            loop) evaluate to only ~1e-5 relative at low frequency (see the class notes).
            ``"ss"``: a ``StateSpace`` realised as the series connection of the stored factors
            (each in the observer form of :meth:`to_ss`), which keeps the factored accuracy
            (~1e-12); poles at z = 0 of the FIR factors appear as extra states.

        Returns
        -------
        control.TransferFunction or control.StateSpace
            Discrete (``dt = Ts``).

        Raises
        ------
        OptionalDependencyError
            python-control (``pip install control``, the ``control`` extra) is not installed.
        InputError
            ``form`` is not "tf" or "ss".
        """
        ct = _import_control()
        if form == "tf":
            tf = self.to_scipy()
            return ct.tf(np.asarray(tf.num, float), np.asarray(tf.den, float), self._Ts)
        if form != "ss":
            raise InputError(f"form: expected 'tf' or 'ss', got {form!r}")
        g, nf, df = self.factors()
        # pair numerator and denominator factors into biproper sections where the lengths allow
        sections = []
        nf, df = list(nf), list(df)
        while nf or df:
            b = nf.pop(0) if nf else np.ones(1)
            a = df.pop(0) if df else np.ones(1)
            sections.append(DiscreteTF.from_factors([b], [a], self._Ts))
        out = ct.ss([], [], [], [[g]], self._Ts)
        for sec in sections:
            A, B, C, Dm = sec.to_ss()
            part = ct.ss(A, B, C, Dm, self._Ts) if A.size else ct.ss([], [], [], Dm, self._Ts)
            out = part * out
        return out

    def to_ss(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The transposed direct-form-II (observer canonical) realisation (A, B, C, D) in z.

        ``x(k+1) = A x(k) + B u(k)``, ``y(k) = C x(k) + D u(k)``.  It is the realisation
        :func:`scipy.signal.lfilter` runs internally (zero state = the zero initial
        conditions of :meth:`lsim`), so a time-domain loop built from it reproduces
        ``lsim`` to rounding:

            y = b₀ u + x₀,   x_i(k+1) = x_{i+1}(k) + (b_{i+1} − a_{i+1} b₀) u − a_{i+1} x₀.

        Returns
        -------
        A : ndarray, shape (n, n)
        B : ndarray, shape (n, 1)
        C : ndarray, shape (1, n)
        D : ndarray, shape (1, 1)
            With n = :attr:`order`; for n = 0 the matrices A, B, C are empty.
        """
        n = self.order
        b = np.concatenate([self._num, np.zeros(n + 1 - self._num.size)])
        a = np.concatenate([self._den, np.zeros(n + 1 - self._den.size)])
        A = np.zeros((n, n))
        if n:
            A[:, 0] = -a[1:]
            A[:-1, 1:] = np.eye(n - 1)
        B = (b[1:] - a[1:] * b[0]).reshape(n, 1)
        C = np.zeros((1, n))
        if n:
            C[0, 0] = 1.0
        D = np.array([[b[0]]])
        return A, B, C, D

    # ------------------------------------------------------------------ algebra
    def _coerce(self, other: Any, op: str) -> "DiscreteTF":
        if isinstance(other, DiscreteTF):
            if not same_Ts(other.Ts, self._Ts):
                raise InputError(
                    f"{op}: sampling times differ (Ts = {self._Ts!r} and Ts = {other.Ts!r})"
                )
            return other
        if isinstance(other, numbers.Real) and not isinstance(other, bool):
            if not np.isfinite(other):  # type: ignore[call-overload]  # numpy's stubs do not take numbers.Real
                raise InputError(f"{op}: expected a finite gain, got {other!r}")
            return DiscreteTF([float(other)], [1.0], self._Ts)
        if isinstance(other, np.ndarray) and other.ndim == 0:
            return self._coerce(float(other), op)
        raise InputTypeError(f"{op}: expected a DiscreteTF or a real number, got {type(other).__name__}")

    def _combine(self, gain: float, num: list[np.ndarray], den: list[np.ndarray]) -> "DiscreteTF":
        obj = object.__new__(DiscreteTF)
        obj._build(self._Ts, gain, num, den)
        return obj

    def __mul__(self, other: Any) -> "DiscreteTF":
        """Series connection ``self · other`` (factors concatenated)."""
        o = self._coerce(other, "*")
        g1, n1, d1 = self.factors()
        g2, n2, d2 = o.factors()
        return self._combine(g1 * g2, n1 + n2, d1 + d2)

    __rmul__ = __mul__

    def __add__(self, other: Any) -> "DiscreteTF":
        """Parallel connection ``self + other``.

        Denominator factors the two share (roots at z = 1, identical factors) are kept once
        (least common multiple), so that e.g. G + C of a plant and a PID with an integrator
        does not expand (1 − q⁻¹) into the numerator.
        """
        o = self._coerce(other, "+")
        g1, n1, _ = self.factors()
        g2, n2, _ = o.factors()
        common_u = min(self._du, o._du)
        rest2 = list(o._df)
        common, only1 = [], []
        for fac in self._df:
            j = next((i for i, x in enumerate(rest2) if np.array_equal(x, fac)), None)
            if j is None:
                only1.append(fac)
            else:
                common.append(rest2.pop(j))
        only2 = rest2
        extra1 = [_UNIT] * (self._du - common_u) + only1   # self's den beyond the common part
        extra2 = [_UNIT] * (o._du - common_u) + only2
        num = _padd(g1 * _prod(n1 + extra2), g2 * _prod(n2 + extra1))
        den = [_UNIT] * common_u + common + extra1 + extra2
        return self._combine(1.0, [num], den)

    __radd__ = __add__

    def __neg__(self) -> "DiscreteTF":
        g, n, d = self.factors()
        return self._combine(-g, n, d)

    def __sub__(self, other: Any) -> "DiscreteTF":
        return self + (-self._coerce(other, "-"))

    def __rsub__(self, other: Any) -> "DiscreteTF":
        return self._coerce(other, "-") + (-self)

    def __truediv__(self, other: Any) -> "DiscreteTF":
        """``self · other⁻¹`` (must be proper)."""
        o = self._coerce(other, "/")
        if o._gain == 0.0:
            raise InputError("/: division by a zero transfer function")
        g1, n1, d1 = self.factors()
        g2, n2, d2 = o.factors()
        return self._combine(g1 / g2, n1 + d2, d1 + n2)

    def __rtruediv__(self, other: Any) -> "DiscreteTF":
        return self._coerce(other, "/") / self

    def feedback(self, other: Any = 1.0) -> "DiscreteTF":
        """Negative feedback loop ``self / (1 + self · other)``.

        Computed by polynomial algebra, so an algebraic loop (both with feedthrough) is
        solved exactly: num = b₁ a₂, den = a₁ a₂ + b₁ b₂ (the numerator kept in factors).

        Parameters
        ----------
        other : DiscreteTF, dlti, (num, den) or float
            The feedback path (default 1, unity feedback); same sampling time.

        Returns
        -------
        DiscreteTF
            The closed loop.

        Raises
        ------
        InputError
            If the loop is ill-posed (``1 + self(∞)·other(∞) = 0``, i.e. den[0] = 0).
        """
        o = self._coerce(other, "feedback")
        g1, n1, d1 = self.factors()
        g2, n2, d2 = o.factors()
        char = _padd(np.convolve(_prod(d1), _prod(d2)), g1 * g2 * np.convolve(_prod(n1), _prod(n2)))
        if char[0] == 0.0 and g1 != 0.0 and _leading_zeros(char) > self._delay:
            raise InputError("feedback: the algebraic loop is ill-posed (1 + H(∞)·K(∞) = 0)")
        return self._combine(g1, n1 + d2, [char])

    def inv(self) -> "DiscreteTF":
        """The inverse ``1/self``.

        Returns
        -------
        DiscreteTF

        Raises
        ------
        InputError
            If the inverse is not proper (the numerator starts with a delay, ``num[0] = 0``)
            or the system is zero.
        """
        if self._gain == 0.0:
            raise InputError("inv: the zero transfer function has no inverse")
        if self._delay:
            raise InputError(
                f"inv: the system has a delay of {self._delay} sample(s) (num[0] = 0), "
                "so its inverse is not causal"
            )
        g, n, d = self.factors()
        return self._combine(1.0 / g, d, n)

    # ------------------------------------------------------------------ analysis
    @staticmethod
    def _roots(unit: int, factors: Sequence[np.ndarray]) -> np.ndarray:
        parts = [np.ones(unit, complex)] + [np.roots(f).astype(complex) for f in factors]
        return np.concatenate(parts)

    def poles(self) -> np.ndarray:
        """Poles in the z-plane (complex); roots at z = 1 exact, poles at z = 0 omitted.

        Returns
        -------
        ndarray of complex, shape (n_poles,)
        """
        return self._roots(self._du, self._df)

    def zeros(self) -> np.ndarray:
        """Finite non-zero zeros in the z-plane (complex); delays' zeros at z = 0 omitted.

        Returns
        -------
        ndarray of complex, shape (n_zeros,)
        """
        return self._roots(self._nu, self._nf)

    def is_stable(self) -> bool:
        """True when every pole lies strictly inside the unit circle.

        Returns
        -------
        bool
        """
        p = self.poles()
        return bool(p.size == 0 or np.max(np.abs(p)) < 1.0)

    def dcgain(self) -> float:
        """Static gain H(z = 1); ``±inf`` for an uncancelled pole at z = 1 (integrator).

        Returns
        -------
        float
            Output units per input unit (e.g. m/N for a plant).
        """
        g = self._gain * np.prod([np.sum(f) for f in self._nf]) / np.prod([np.sum(f) for f in self._df])
        if g == 0.0 or self._nu > self._du:
            return 0.0
        if self._du > self._nu:
            return float(np.copysign(np.inf, g))
        return float(g)

    def freqresp(self, freqs_hz: Any) -> np.ndarray:
        """Frequency response H(e^{jωTs}), evaluated factor by factor.

        Parameters
        ----------
        freqs_hz : array_like, shape (n,)
            Frequencies (Hz), finite (normally 0 … 1/(2 Ts)).

        Returns
        -------
        ndarray, shape (n,), complex
        """
        f = as_float_array(freqs_hz, "freqs_hz")
        scalar = f.ndim == 0
        f = np.atleast_1d(f)
        if f.ndim != 1:
            raise ShapeError(f"freqs_hz: expected a 1-D array of frequencies, got shape {f.shape}")
        check_finite(f, "freqs_hz")
        zinv = np.exp(-2j * np.pi * f * self._Ts)
        with np.errstate(divide="ignore", invalid="ignore"):
            h = self._gain * zinv**self._delay * (1.0 - zinv) ** (self._nu - self._du)
            for fac in self._nf:
                h = h * np.polyval(fac[::-1], zinv)
            for fac in self._df:
                h = h / np.polyval(fac[::-1], zinv)
        return h[0] if scalar else h

    def lsim(self, u: Any) -> np.ndarray:
        """Filter a signal with zero initial conditions, along axis 0, O(N) per column.

        The factors are applied one after another (delay, exact differences for zeros at
        z = 1, FIR factors, IIR factors with :func:`scipy.signal.lfilter`, cumulative sums
        for poles at z = 1), which keeps the exact structure of e.g. S = a_G a_C/(…).

        Parameters
        ----------
        u : array_like, shape (N,) or (N, k)

        Returns
        -------
        ndarray, same shape as ``u``
        """
        arr = as_float_array(u, "u")
        if arr.ndim not in (1, 2):
            raise ShapeError(f"u: expected shape (N,) or (N, k), got shape {arr.shape}")
        if arr.shape[0] == 0:
            raise ShapeError("u: expected at least one sample, got an empty signal")
        check_finite(arr, "u")
        out = self._gain * arr
        if self._gain == 0.0:
            return out
        if self._delay:
            out = np.concatenate([np.zeros((self._delay,) + out.shape[1:]), out[:-self._delay]], axis=0)
        for _ in range(self._nu):
            prev = out
            out = prev.copy()
            out[1:] -= prev[:-1]
        for fac in self._nf:
            out = signal.lfilter(fac, [1.0], out, axis=0)
        for fac in self._df:
            out = signal.lfilter([1.0], fac, out, axis=0)
        for _ in range(self._du):
            out = np.cumsum(out, axis=0)
        return out


def ss_to_tf(A: Any, B: Any, C: Any, D: Any, what: str = "state space") -> tuple[np.ndarray, np.ndarray]:
    """Transfer function of a SISO discrete state space, without losing the small numerator.

    ``den = det(zI − A)`` (:func:`numpy.poly`) and the numerator from the Markov parameters
    h₀ = D, h_k = C A^{k−1} B: with a = den, b_k = Σ_{i≤k} a_i h_{k−i} (k = 0 … n), i.e. the
    first n + 1 coefficients of a(q⁻¹)·h(q⁻¹).  :func:`scipy.signal.ss2tf` forms the numerator
    as poly(A − BC) + (D − 1)·poly(A), a difference of O(1) polynomials: for a motion plant at
    a high sampling rate (numerator ~ Ts²/m ≈ 1e-9) that loses about eight digits (4e-8
    relative seen for the ZOH mass–damper); here the error stays at rounding level.

    Parameters
    ----------
    A, B, C, D : array_like, shapes (n, n), (n, 1), (1, n), (1, 1)
        ``x(k+1) = A x(k) + B u(k)``, ``y(k) = C x(k) + D u(k)``.
    what : str
        Name used in error messages.

    Returns
    -------
    num, den : ndarray, shape (n + 1,)
        Coefficients in descending powers of z (equivalently ascending powers of q⁻¹),
        ``den[0] = 1``.

    Raises
    ------
    InputError
        The system is not SISO or the matrices do not fit together.
    """
    mats = []
    for nm, M in (("A", A), ("B", B), ("C", C), ("D", D)):
        arr = np.asarray(M, dtype=float)
        arr = arr.reshape(0, 0) if arr.size == 0 and nm == "A" else np.atleast_2d(arr)
        check_finite(arr, f"{what}.{nm}")
        mats.append(arr)
    A_, B_, C_, D_ = mats
    n = A_.shape[0] if A_.size else 0
    if D_.shape != (1, 1) or (n and (B_.shape[1] != 1 or C_.shape[0] != 1)):
        n_in = D_.shape[1] if D_.ndim == 2 else "?"
        n_out = D_.shape[0] if D_.ndim == 2 else "?"
        raise InputError(
            f"system: expected a SISO system, got a {what} with {n_in} input(s) and {n_out} output(s); "
            "split the MIMO system into decoupled SISO axes")
    if n == 0:
        return D_.reshape(1).copy(), np.ones(1)
    if A_.shape != (n, n) or B_.shape != (n, 1) or C_.shape != (1, n):
        raise InputError(f"system: {what} matrices do not fit: A {A_.shape}, B {B_.shape}, C {C_.shape}, "
                         f"D {D_.shape} (expected (n, n), (n, 1), (1, n), (1, 1))")
    den = np.real_if_close(np.poly(A_)).astype(float)
    h = np.empty(n + 1)
    h[0] = D_[0, 0]
    x = B_[:, 0].copy()
    for k in range(1, n + 1):
        h[k] = float(C_[0] @ x)
        x = A_ @ x
    num = np.array([np.dot(den[:k + 1], h[k::-1]) for k in range(n + 1)])
    # a coefficient below the rounding of its own sum is zero (e.g. the exact zeros of a
    # realisation of b₀/a(q⁻¹), which come out as ~1e-16 relative)
    noise = 8.0 * np.finfo(float).eps * np.array([np.dot(np.abs(den[:k + 1]), np.abs(h[k::-1]))
                                                   for k in range(n + 1)])
    num[np.abs(num) <= noise] = 0.0
    return num, den


def _import_control() -> Any:
    """python-control, or a clear error when the optional dependency is missing."""
    try:
        import control
    except ImportError as exc:
        raise OptionalDependencyError(
            "python-control is not installed: it is an optional dependency of gpff_opt; install it with "
            "`pip install control` (or `pip install gpff_opt[control]`)") from exc
    return control


def _loop_parts(loop: Any, axis: int) -> dict[str, DiscreteTF]:
    return {"plant": loop.plant(axis), "controller": loop.controller(axis),
            "sensitivity": loop.sensitivity(axis), "process_sensitivity": loop.process_sensitivity(axis),
            "complementary_sensitivity": loop.complementary_sensitivity(axis)}


def _is_loop(obj: Any) -> bool:
    return all(callable(getattr(obj, a, None)) for a in ("plant", "controller", "sensitivity",
                                                          "process_sensitivity", "complementary_sensitivity"))


def to_control(system: Any, axis: int = 0, form: str = "tf") -> Any:
    """A library system as python-control object(s).

    Parameters
    ----------
    system : DiscreteTF or ClosedLoop
        A transfer function (plant, controller, S, …) or a closed loop.
    axis : int
        For a :class:`~gpff_opt.plant.closed_loop.ClosedLoop`: the axis to export.
    form : {"tf", "ss"}
        ``TransferFunction`` (expanded coefficients) or ``StateSpace`` (series of the stored
        factors, accurate near z = 1); see :meth:`DiscreteTF.to_control`.

    Returns
    -------
    control.TransferFunction, control.StateSpace or dict
        A discrete ``TransferFunction`` (``dt = Ts``, descending z) for a DiscreteTF; for a loop
        a dict of them with keys ``plant``, ``controller``, ``sensitivity`` (S),
        ``process_sensitivity`` (SG0) and ``complementary_sensitivity`` (T).

    Raises
    ------
    OptionalDependencyError
        python-control is not installed.
    InputTypeError
        ``system`` is neither.

    Examples
    --------
    >>> import control as ct                                      # doctest: +SKIP
    >>> G = to_control(mass_damper(2.0, 10.0, 1e-4))              # doctest: +SKIP
    >>> ct.bode_plot(G)                                           # doctest: +SKIP
    """
    if isinstance(system, DiscreteTF):
        return system.to_control(form)
    if _is_loop(system):
        _import_control()
        return {k: v.to_control(form) for k, v in _loop_parts(system, axis).items()}
    raise InputTypeError(f"system: expected a DiscreteTF or a ClosedLoop, got {type(system).__name__}")


def to_scipy(system: Any, axis: int = 0) -> Any:
    """A library system as :class:`scipy.signal.TransferFunction` object(s) (``dt = Ts``).

    Parameters
    ----------
    system : DiscreteTF or ClosedLoop
    axis : int
        For a loop: the axis to export.

    Returns
    -------
    scipy.signal.TransferFunction or dict
        For a loop a dict with the keys of :func:`to_control`.

    Raises
    ------
    InputTypeError
        ``system`` is neither.
    """
    if isinstance(system, DiscreteTF):
        return system.to_scipy()
    if _is_loop(system):
        return {k: v.to_scipy() for k, v in _loop_parts(system, axis).items()}
    raise InputTypeError(f"system: expected a DiscreteTF or a ClosedLoop, got {type(system).__name__}")


def as_discrete_tf(system: Any, Ts: float | None = None, name: str = "system") -> DiscreteTF:
    """A discrete SISO transfer function from the forms users have.

    Parameters
    ----------
    system
        A :class:`DiscreteTF`; a python-control discrete SISO ``TransferFunction`` or
        ``StateSpace``; a :class:`scipy.signal.dlti` (``TransferFunction``, ``ZerosPolesGain``,
        ``StateSpace``); a tuple ``(num, den)`` in ascending powers of q⁻¹ (needs ``Ts``).
    Ts : float, optional
        Expected sampling time (s); a system carrying another one is refused.
    name : str
        Name used in error messages (e.g. ``"axes[0].plant"``).

    Returns
    -------
    DiscreteTF
        The same system in ascending powers of q⁻¹.

    Raises
    ------
    InputError
        A continuous-time system, a MIMO system, a sampling time other than ``Ts``, or a
        non-causal (num, den) (den[0] = 0) — the message starts with ``name``.
    InputTypeError
        Any other object.
    """
    from ..errors import GpffError

    try:
        return DiscreteTF.from_any(system, Ts)
    except GpffError as exc:
        cls = type(exc)
        raise cls(f"{name}: {exc}") from exc


def _delta_poly(order: int, Ts: float) -> np.ndarray:
    return np.asarray(difference_polynomial(order, Ts), dtype=float)


def mass_damper(m: float, d: float, Ts: float) -> DiscreteTF:
    """The paper's finite-difference mass–damper G = 1/(m·δ² + d·δ), δ = (1 − q⁻¹)/Ts.

    Section II-A of the paper: m δ²y + d δy = u, i.e.
    m (y_k − 2y_{k−1} + y_{k−2})/Ts² + d (y_k − y_{k−1})/Ts = u_k.  It has direct
    feedthrough, and its exact inverse F = m δ² + d δ is causal.

    Parameters
    ----------
    m : float
        Mass (kg), > 0.
    d : float
        Viscous damping (N s/m), ≥ 0.
    Ts : float
        Sampling time (s), > 0.

    Returns
    -------
    DiscreteTF
        Force (N) → position (m).
    """
    m = check_positive(m, "m")
    d = check_nonnegative(d, "d")
    Ts = check_positive(Ts, "Ts")
    den = _padd(m * _delta_poly(2, Ts), d * _delta_poly(1, Ts))
    return DiscreteTF([1.0], den, Ts)


def mass(m: float, Ts: float) -> DiscreteTF:
    """A rigid mass G = 1/(m·δ²) (kg, s); :func:`mass_damper` with d = 0.

    Parameters
    ----------
    m : float
        Mass (kg), > 0.
    Ts : float
        Sampling time (s), > 0.

    Returns
    -------
    DiscreteTF
        Force (N) → position (m).
    """
    return mass_damper(m, 0.0, Ts)
