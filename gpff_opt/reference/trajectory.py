"""Fourth-order (snap-limited) point-to-point setpoints.

The references r of the paper's experimental case study (Section IV, "polynomial trajectories,
see [22]") are the fourth-order profiles of Lambrechts, Boerlage & Steinbuch (2005),
"Trajectory planning and feedforward design for electromechanical motion systems",
Control Eng. Practice 13:145–157 (reference [22] of the paper).

The snap is piecewise constant, ±S, in the 15-segment pattern of [22]::

    +S  0  -S  0  -S  0  +S | 0 | -S  0  +S  0  +S  0  -S
    ts  tj ts  ta ts  tj ts | tv| ts  tj ts  ta ts  tj ts

so that the jerk is a train of trapezoidal pulses and the acceleration and velocity are
smooth pulses with flat tops; their peaks are J = S·ts, A = J·(ts + tj), V = A·(2ts + tj + ta)
and the distance is
D = V·(4ts + 2tj + ta + tv)  (relations (P1)–(P4) below; equation numbers of this module,
not of [22]).

The times ts, tj, ta, tv follow the derivation in [22]: each is the largest value allowed by the
remaining bounds, taken in the order snap-time, jerk-time, acceleration-time, velocity-time
(a bound that is not reached leaves the corresponding constant phase empty).  The discrete
version of [22] rounds every duration **up** to a whole number of samples and lowers
the snap level so that D is reached exactly; all peaks then only decrease, so every bound
still holds, every segment boundary falls on a sample and the profile stays symmetric.

Samples are evaluated analytically (piecewise polynomial integration of the snap), so r, v,
a, j, s are exact derivatives of one another at the sample times — no numerical
integration drift.  Snap is discontinuous; at a segment boundary the sample holds the snap of
the interval that *starts* there (right-continuous, zero-order-hold convention), so the snap
at the final sample of a move is 0.

Several synchronised axes move along the straight line between start and end: one scalar
profile σ(t) from 0 to 1 is planned with the path bounds min_i bound_i/|d_i| and axis i
follows start_i + d_i·σ(t).  All axes start and stop together and every per-axis bound holds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import brentq

from .._validation import as_float_array, as_signal, as_vector, check_int, check_nonnegative
from .._validation import check_positive
from ..errors import InputError, ShapeError

__all__ = [
    "Trajectory",
    "ProfileTimes",
    "fourth_order_times",
    "fourth_order_setpoint",
    "back_and_forth",
]

#: Largest number of values (samples × axes) a generated trajectory may hold; beyond this the
#: call is almost certainly a unit mistake (e.g. ``Ts`` in µs instead of s).
MAX_VALUES = 10**8

# A duration within this relative amount above a whole number of samples is taken as that
# number (absorbs floating-point round-off in t/Ts; the bounds then hold to ~1e-10).
_ROUND_TOL = 1e-10

_NAMES = ("r", "v", "a", "j", "s")


def _n_samples_up(duration: float, Ts: float) -> int:
    """Whole number of samples ≥ ``duration``/``Ts`` (up to round-off)."""
    x = duration / Ts
    return int(math.ceil(x - _ROUND_TOL * max(1.0, x))) if x > 0.0 else 0


def _readonly(x: np.ndarray) -> np.ndarray:
    x.setflags(write=False)
    return x


# --------------------------------------------------------------------------------------------
# Trajectory container
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False, repr=False)
class Trajectory:
    """A sampled reference and its exact time derivatives.

    Parameters
    ----------
    Ts : float
        Sampling time (s).
    t : ndarray, shape (N,)
        Sample times, ``t[k] = k*Ts`` (s).
    r : ndarray, shape (N, n_axes)
        Position (m).  A 1-D array is read as one axis.
    v, a, j, s : ndarray, shape (N, n_axes)
        Velocity (m/s), acceleration (m/s²), jerk (m/s³) and snap (m/s⁴) at the sample times.
        For the setpoints of this module they are the exact analytic derivatives of ``r``;
        snap is sampled right-continuously (the value on ``[t[k], t[k] + Ts)``).

    Notes
    -----
    The arrays are stored read-only (copied first if they were writeable), so a
    ``Trajectory`` can be shared safely.
    """

    Ts: float
    t: np.ndarray
    r: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray
    s: np.ndarray

    def __post_init__(self) -> None:
        Ts = check_positive(self.Ts, "Ts")
        object.__setattr__(self, "Ts", Ts)
        r = as_signal(self.r, "r")
        N, n = r.shape
        for name in _NAMES:
            arr = r if name == "r" else as_signal(getattr(self, name), name, n_samples=N, n_channels=n)
            if arr.flags.writeable:
                arr = arr.copy()
            object.__setattr__(self, name, _readonly(arr))
        t = as_vector(self.t, "t", length=N)
        k = np.arange(N)
        if not np.allclose(t, k * Ts, rtol=1e-9, atol=1e-9 * Ts):
            raise InputError("t: expected sample times t[k] = k*Ts starting at 0")
        if t.flags.writeable:
            t = t.copy()
        object.__setattr__(self, "t", _readonly(t))

    # -- basic properties ---------------------------------------------------------------------
    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return int(self.r.shape[0])

    @property
    def n_axes(self) -> int:
        """Number of axes (columns of ``r``)."""
        return int(self.r.shape[1])

    @property
    def duration(self) -> float:
        """Time from the first to the last sample, ``(N - 1)*Ts`` (s)."""
        return (self.n_samples - 1) * self.Ts

    def __repr__(self) -> str:
        return (
            f"Trajectory(n_samples={self.n_samples}, n_axes={self.n_axes}, Ts={self.Ts!r}, "
            f"duration={self.duration!r}, start={self.r[0].tolist()}, end={self.r[-1].tolist()})"
        )

    def derivative(self, order: int) -> np.ndarray:
        """The ``order``-th time derivative: 0 → r, 1 → v, 2 → a, 3 → j, 4 → s.

        Parameters
        ----------
        order : int
            0 … 4.

        Returns
        -------
        ndarray, shape (N, n_axes)
            Units m/s^order.
        """
        order = check_int(order, "order", minimum=0)
        if order > 4:
            raise InputError(f"order: expected an integer in 0..4 (r, v, a, j, s), got {order}")
        return getattr(self, _NAMES[order])

    # -- building new trajectories ------------------------------------------------------------
    @classmethod
    def _from_arrays(cls, Ts: float, r, v, a, j, s) -> "Trajectory":
        arrs = [_readonly(np.ascontiguousarray(x, dtype=float)) for x in (r, v, a, j, s)]
        t = _readonly(np.arange(arrs[0].shape[0]) * Ts)
        return cls(Ts, t, *arrs)

    def shifted(self, offset: Any) -> "Trajectory":
        """The same motion from another start: ``r + offset``, derivatives unchanged.

        Parameters
        ----------
        offset : float or array_like, shape (n_axes,)
            Position offset per axis (m); a scalar applies to every axis.

        Returns
        -------
        Trajectory
        """
        off = self._per_axis(offset, "offset")
        return Trajectory._from_arrays(self.Ts, self.r + off, self.v, self.a, self.j, self.s)

    def concatenate(self, other: "Trajectory") -> "Trajectory":
        """Append ``other``, shifted so that it starts where ``self`` ends.

        The last sample of ``self`` and the first of ``other`` describe the same instant and
        are merged (the merged sample takes ``other``'s snap, right-continuous convention),
        so the result has ``self.n_samples + other.n_samples - 1`` samples and
        ``other``'s motion begins exactly at ``self``'s final time.

        Parameters
        ----------
        other : Trajectory
            The motion to append (same Ts and number of axes), starting at rest relative to its own
            start.

        Returns
        -------
        Trajectory

        Raises
        ------
        InputError
            If the sampling times differ, or if velocity, acceleration or jerk do not
            continue across the junction (the joined r would not be differentiable).
        ShapeError
            If the numbers of axes differ.
        """
        if not isinstance(other, Trajectory):
            raise InputError(f"other: expected a Trajectory, got {type(other).__name__}")
        if other.n_axes != self.n_axes:
            raise ShapeError(
                f"other: expected {self.n_axes} axis/axes to match self, got {other.n_axes}"
            )
        if not math.isclose(other.Ts, self.Ts, rel_tol=1e-12):
            raise InputError(f"other: expected sampling time Ts={self.Ts!r}, got {other.Ts!r}")
        for name in ("v", "a", "j"):
            x_end, x_start = getattr(self, name)[-1], getattr(other, name)[0]
            scale = max(np.max(np.abs(getattr(self, name))), np.max(np.abs(getattr(other, name))))
            if np.any(np.abs(x_end - x_start) > 1e-9 * scale + 1e-300):
                raise InputError(
                    f"other: its {name} at the start ({x_start.tolist()}) does not continue "
                    f"self's {name} at the end ({x_end.tolist()}); the joined trajectory would "
                    "not be differentiable"
                )
        r_other = other.r[1:] - other.r[0] + self.r[-1]
        r = np.concatenate([self.r, r_other])
        out = [r]
        for name in ("v", "a", "j", "s"):
            x, y = getattr(self, name), getattr(other, name)
            out.append(np.concatenate([x[:-1], y]))
        return Trajectory._from_arrays(self.Ts, *out)

    def with_dwell(self, before: float = 0.0, after: float = 0.0) -> "Trajectory":
        """Pad with samples at rest before and/or after.

        Parameters
        ----------
        before, after : float
            Dwell times (s), each rounded up to a whole number of samples.

        Returns
        -------
        Trajectory

        Raises
        ------
        InputError
            If a dwell is negative, or if the padded end is not at rest (v = a = j = 0).
        """
        before = check_nonnegative(before, "before")
        after = check_nonnegative(after, "after")
        n_b = _n_samples_up(before, self.Ts)
        n_a = _n_samples_up(after, self.Ts)
        for n_pad, idx, name in ((n_b, 0, "before"), (n_a, -1, "after")):
            if n_pad == 0:
                continue
            for d in ("v", "a", "j"):
                x = getattr(self, d)
                scale = float(np.max(np.abs(x)))
                if np.any(np.abs(x[idx]) > 1e-9 * scale + 1e-300):
                    which = "start" if idx == 0 else "end"
                    raise InputError(
                        f"{name}: can only dwell at rest, but {d} at the {which} is "
                        f"{x[idx].tolist()}"
                    )
        n = self.n_axes
        zb, za = np.zeros((n_b, n)), np.zeros((n_a, n))
        r = np.concatenate([np.repeat(self.r[:1], n_b, axis=0), self.r,
                            np.repeat(self.r[-1:], n_a, axis=0)])
        out = [r]
        for name in ("v", "a", "j"):
            out.append(np.concatenate([zb, getattr(self, name), za]))
        s = np.concatenate([zb, self.s, za])
        if n_a:
            s[-n_a - 1] = 0.0  # at rest from the old last sample on
        out.append(s)
        return Trajectory._from_arrays(self.Ts, *out)

    def _per_axis(self, x: Any, name: str) -> np.ndarray:
        arr = as_vector(x, name)
        if arr.shape[0] == 1:
            return np.full(self.n_axes, arr[0])
        if arr.shape[0] != self.n_axes:
            raise ShapeError(f"{name}: expected a scalar or length {self.n_axes}, got length {arr.shape[0]}")
        return arr


# --------------------------------------------------------------------------------------------
# Profile times (Lambrechts et al. 2005, Appendix A)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ProfileTimes:
    """Segment durations and peak values of a fourth-order profile.

    Attributes
    ----------
    t_s, t_j, t_a, t_v : float
        Durations (s) of a constant-snap, constant-jerk, constant-acceleration and the
        constant-velocity segment (pattern in the module docstring).
    duration : float
        Move time ``8 t_s + 4 t_j + 2 t_a + t_v`` (s).
    v_peak, a_peak, j_peak, s_peak : ndarray, shape (n_axes,)
        Peak |velocity|, |acceleration|, |jerk| and snap level per axis (SI units).
    discrete : bool
        True if the durations are whole multiples of the sampling time (discrete version).
    """

    t_s: float
    t_j: float
    t_a: float
    t_v: float
    duration: float
    v_peak: np.ndarray
    a_peak: np.ndarray
    j_peak: np.ndarray
    s_peak: np.ndarray
    discrete: bool


def _continuous_times(D: float, V: float, A: float, J: float, S: float) -> tuple[float, float, float, float]:
    """Time-optimal ts, tj, ta, tv of the continuous profile (following [22]).

    Peaks of the pattern: (P1) J = S ts, (P2) A = J (ts + tj), (P3) V = A (2ts + tj + ta),
    (P4) D = V (4ts + 2tj + ta + tv).

    Every bound is positive and D > 0.  Each step takes the largest duration the remaining
    bounds allow; the quadratics are solved in the cancellation-free form 2c/(b + √(b² − 4c')).
    """
    # (T1) snap time: limited by jerk (J = S ts), acceleration (A = S ts²),
    # velocity (V = 2 S ts³) or distance (D = 8 S ts⁴), whichever is reached first
    ts = min(J / S, math.sqrt(A / S), (V / (2.0 * S)) ** (1.0 / 3.0), (D / (8.0 * S)) ** 0.25)

    # (T2) jerk time, with J' = S ts
    tj_a = A / (S * ts) - ts  # A = S ts (ts + tj)
    # V = S ts (ts + tj)(2 ts + tj)  ->  tj² + 3 ts tj + 2 ts² − V/(S ts) = 0
    c = V / (S * ts) - 2.0 * ts * ts
    tj_v = 2.0 * c / (3.0 * ts + math.sqrt(ts * ts + 4.0 * V / (S * ts))) if c > 0 else 0.0
    # D = 2 S ts (ts + tj)(2 ts + tj)²  -> cubic, monotone in tj >= 0; solve for u = tj/ts
    q = D / (2.0 * S * ts**4)
    if q > 4.0:
        u_hi = max(q ** (1.0 / 3.0), 1.0)
        u = brentq(lambda u: (1.0 + u) * (2.0 + u) ** 2 - q, 0.0, u_hi, xtol=1e-15, rtol=1e-15)
        tj_d = u * ts
    else:
        tj_d = 0.0
    tj = max(0.0, min(tj_a, tj_v, tj_d))

    # (T3) acceleration time, with A' = S ts (ts + tj)
    Ap = S * ts * (ts + tj)
    b1, b2 = 2.0 * ts + tj, 4.0 * ts + 2.0 * tj
    ta_v = V / Ap - b1  # V = A' (2 ts + tj + ta)
    # D = A' (b1 + ta)(b2 + ta)  ->  ta² + (b1 + b2) ta + b1 b2 − D/A' = 0
    c = D / Ap - b1 * b2
    ta_d = 2.0 * c / ((b1 + b2) + math.sqrt((b2 - b1) ** 2 + 4.0 * D / Ap)) if c > 0 else 0.0
    ta = max(0.0, min(ta_v, ta_d))

    # (T4) velocity time: the rest of the distance at V' = A' (2 ts + tj + ta)
    Vp = Ap * (b1 + ta)
    tv = max(0.0, D / Vp - (4.0 * ts + 2.0 * tj + ta))
    return ts, tj, ta, tv


def _plan(distance, v_max, a_max, j_max, s_max, Ts, start=None):
    """Validate inputs and plan the unit-path profile.

    Returns the distance vector d, start vector, and the discrete segment sample counts
    (n_s, n_j, n_a, n_v) with the path snap level S (1/s⁴), or the continuous times when
    ``Ts`` is None.
    """
    d = as_vector(distance, "distance")
    n = d.shape[0]
    bounds = []
    for x, name in ((v_max, "v_max"), (a_max, "a_max"), (j_max, "j_max"), (s_max, "s_max")):
        b = as_vector(x, name)
        if b.shape[0] == 1:
            b = np.full(n, b[0])
        elif b.shape[0] != n:
            raise ShapeError(
                f"{name}: expected a scalar or one value per axis (length {n}, like distance), "
                f"got length {b.shape[0]}"
            )
        if np.any(b <= 0.0):
            raise InputError(f"{name}: expected values > 0, got {b.tolist()}")
        bounds.append(b)
    if start is not None:
        st = as_vector(start, "start")
        if st.shape[0] == 1:
            st = np.full(n, st[0])
        elif st.shape[0] != n:
            raise ShapeError(
                f"start: expected a scalar or one value per axis (length {n}), got length {st.shape[0]}"
            )
    else:
        st = np.zeros(n)
    moving = d != 0.0
    if not np.any(moving):
        raise InputError("distance: expected at least one non-zero entry, got all zeros")
    ad = np.abs(d[moving])
    # path bounds on the unit path σ ∈ [0, 1]: axis i moves d_i σ, so |d_i| σ^(k) ≤ bound_i
    V, A, J, S = (float(np.min(b[moving] / ad)) for b in bounds)
    if not all(math.isfinite(x) for x in (V, A, J, S)):
        raise InputError(
            f"distance: the moving entries {d[moving].tolist()} are too small for the bounds "
            "(bound/|distance| overflows)"
        )
    try:
        times = _continuous_times(1.0, V, A, J, S)
    except (ZeroDivisionError, OverflowError, ValueError):  # extreme ratios of the bounds
        times = (math.nan,) * 4
    if not (times[0] > 0.0 and all(math.isfinite(x) for x in times)):
        raise InputError(
            f"distance: no finite profile for {d.tolist()} with these bounds (check the units)"
        )
    if Ts is None:
        return d, st, times, None
    Ts = check_positive(Ts, "Ts")
    T_cont = 8 * times[0] + 4 * times[1] + 2 * times[2] + times[3]
    n_est = T_cont / Ts + 16.0  # ≥ the number of samples after rounding up
    if not n_est * n <= MAX_VALUES:
        raise InputError(
            f"Ts: the move would need about {n_est:.3g} samples × {n} axes (> {MAX_VALUES:.0e} values); "
            f"expected a larger Ts (got {Ts!r} s for a {T_cont:.3g} s move)"
        )
    # discrete version of [22]: round every duration up to whole samples (a snap phase
    # needs at least one) ...
    n_s = max(1, _n_samples_up(times[0], Ts))
    n_j, n_a, n_v = (_n_samples_up(x, Ts) for x in times[1:])
    # ... and lower the snap so that D = S ts (ts + tj)(2ts + tj + ta)(4ts + 2tj + ta + tv) = 1
    ts, tj, ta, tv = (k * Ts for k in (n_s, n_j, n_a, n_v))
    S_disc = 1.0 / (ts * (ts + tj) * (2 * ts + tj + ta) * (4 * ts + 2 * tj + ta + tv))
    return d, st, (n_s, n_j, n_a, n_v, S_disc), Ts


def _times_result(d, ts, tj, ta, tv, S, discrete) -> ProfileTimes:
    J = S * ts
    A = J * (ts + tj)
    V = A * (2 * ts + tj + ta)
    ad = np.abs(d)
    return ProfileTimes(
        t_s=ts, t_j=tj, t_a=ta, t_v=tv, duration=8 * ts + 4 * tj + 2 * ta + tv,
        v_peak=_readonly(ad * V), a_peak=_readonly(ad * A), j_peak=_readonly(ad * J),
        s_peak=_readonly(ad * S), discrete=discrete,
    )


def fourth_order_times(distance, v_max, a_max, j_max, s_max, Ts: float | None = None) -> ProfileTimes:
    """Segment durations of the fourth-order profile (continuous, or discrete if ``Ts`` given).

    Parameters
    ----------
    distance : float or array_like, shape (n_axes,)
        Move distance per axis (m); see :func:`fourth_order_setpoint`.
    v_max, a_max, j_max, s_max : float or array_like, shape (n_axes,)
        Bounds on |velocity| (m/s), |acceleration| (m/s²), |jerk| (m/s³), |snap| (m/s⁴).
    Ts : float, optional
        Sampling time (s).  Without it the continuous time-optimal durations of
        [22] are returned; with it the discrete ones (rounded up, lowered snap).

    Returns
    -------
    ProfileTimes
    """
    d, _, plan, Ts_ = _plan(distance, v_max, a_max, j_max, s_max, Ts)
    if Ts_ is None:
        ts, tj, ta, tv = plan
        # continuous: the snap level is the bound on the unit path, min_i s_i/|d_i|
        S = 1.0 / (ts * (ts + tj) * (2 * ts + tj + ta) * (4 * ts + 2 * tj + ta + tv))
        return _times_result(d, ts, tj, ta, tv, S, discrete=False)
    n_s, n_j, n_a, n_v, S = plan
    return _times_result(d, n_s * Ts_, n_j * Ts_, n_a * Ts_, n_v * Ts_, S, discrete=True)


# --------------------------------------------------------------------------------------------
# Sampling the profile
# --------------------------------------------------------------------------------------------


def _sample_unit_profile(n_s: int, n_j: int, n_a: int, n_v: int, S: float, Ts: float):
    """σ and its derivatives (1/s^k) at k = 0..N_total, N_total = 8n_s + 4n_j + 2n_a + n_v.

    The acceleration half (7 segments) is integrated exactly from the snap; the cruise is
    linear about the midpoint σ = 1/2; the deceleration half is its mirror image,
    σ(T − τ) = 1 − σ(τ), so that σ(T) = 1 exactly and v, a, j vanish exactly at both ends.
    """
    n_acc = 4 * n_s + 2 * n_j + n_a
    n_tot = 2 * n_acc + n_v
    seg_n = np.array([n_s, n_j, n_s, n_a, n_s, n_j, n_s])
    seg_s = S * np.array([1.0, 0.0, -1.0, 0.0, -1.0, 0.0, 1.0])
    bnd = np.concatenate([[0], np.cumsum(seg_n)])  # sample index of each segment start
    # states (p, v, a, j) at the start of each segment, by exact polynomial integration
    P, Vv, Aa, Jj = (np.zeros(7) for _ in range(4))
    p = v = a = j = 0.0
    for i in range(7):
        P[i], Vv[i], Aa[i], Jj[i] = p, v, a, j
        tau, s = seg_n[i] * Ts, seg_s[i]
        p = p + tau * (v + tau * (a / 2.0 + tau * (j / 6.0 + tau * s / 24.0)))
        v = v + tau * (a + tau * (j / 2.0 + tau * s / 6.0))
        a = a + tau * (j + tau * s / 2.0)
        j = j + tau * s
    V_peak = v  # = S ts (ts+tj)(2ts+tj+ta) up to round-off

    def accel_half(m: np.ndarray):
        seg = np.clip(np.searchsorted(bnd, m, side="right") - 1, 0, 6)
        tau = (m - bnd[seg]) * Ts
        s, j0, a0, v0, p0 = seg_s[seg], Jj[seg], Aa[seg], Vv[seg], P[seg]
        jj = j0 + tau * s
        aa = a0 + tau * (j0 + tau * s / 2.0)
        vv = v0 + tau * (a0 + tau * (j0 / 2.0 + tau * s / 6.0))
        pp = p0 + tau * (v0 + tau * (a0 / 2.0 + tau * (j0 / 6.0 + tau * s / 24.0)))
        return pp, vv, aa, jj

    k = np.arange(n_tot + 1)
    out = np.zeros((5, n_tot + 1))
    iA = k <= n_acc
    iB = (k >= n_tot - n_acc) & ~iA
    iC = ~(iA | iB)
    pp, vv, aa, jj = accel_half(k[iA])
    out[0, iA], out[1, iA], out[2, iA], out[3, iA] = pp, vv, aa, jj
    pp, vv, aa, jj = accel_half(n_tot - k[iB])
    out[0, iB], out[1, iB], out[2, iB], out[3, iB] = 1.0 - pp, vv, -aa, jj
    out[0, iC] = 0.5 + V_peak * ((k[iC] - 0.5 * n_tot) * Ts)
    out[1, iC] = V_peak
    # snap over the full 15-segment pattern, right-continuous; 0 from the final sample on
    full_n = np.concatenate([seg_n, [n_v], seg_n])
    full_s = np.concatenate([seg_s, [0.0], -seg_s, [0.0]])  # decel half: −S 0 +S 0 +S 0 −S
    full_b = np.concatenate([[0], np.cumsum(full_n)])
    idx = np.searchsorted(full_b, k, side="right") - 1
    out[4] = full_s[idx]
    return out


def fourth_order_setpoint(
    distance: Any,
    v_max: Any,
    a_max: Any,
    j_max: Any,
    s_max: Any,
    Ts: float,
    start: Any = 0.0,
    dwell_before: float = 0.0,
    dwell_after: float = 0.0,
) -> Trajectory:
    """Fourth-order point-to-point setpoint (Lambrechts et al. 2005, discrete version).

    Parameters
    ----------
    distance : float or array_like, shape (n_axes,)
        Move per axis (m); negative moves backwards.  A zero entry is an axis that stands
        still while the others move; all zeros is an error.
    v_max, a_max, j_max, s_max : float or array_like, shape (n_axes,)
        Bounds on |velocity| (m/s), |acceleration| (m/s²), |jerk| (m/s³) and |snap| (m/s⁴),
        scalar or per axis, each > 0.
    Ts : float
        Sampling time (s), > 0.
    start : float or array_like, shape (n_axes,)
        Start position (m).
    dwell_before, dwell_after : float
        Time at rest before and after the move (s), each rounded up to whole samples.

    Returns
    -------
    Trajectory
        ``n_samples = n_before + 8 n_s + 4 n_j + 2 n_a + n_v + 1 + n_after``; the move
        starts at sample ``n_before`` and ends (at rest, exactly at ``start + distance``)
        ``duration`` seconds later.

    Raises
    ------
    InputError, ShapeError, NonFiniteError, InputTypeError
        For non-positive or non-finite bounds or ``Ts``, mismatched vector lengths, or an
        all-zero ``distance``.

    Examples
    --------
    >>> from gpff_opt.reference.trajectory import fourth_order_setpoint
    >>> ref = fourth_order_setpoint(5e-3, 0.5, 50.0, 5e4, 5e7, Ts=1e-4)
    >>> float(ref.r[-1, 0])
    0.005
    """
    Ts = check_positive(Ts, "Ts")  # required here (fourth_order_times accepts None)
    before = check_nonnegative(dwell_before, "dwell_before")
    after = check_nonnegative(dwell_after, "dwell_after")
    d, st, (n_s, n_j, n_a, n_v, S), Ts = _plan(distance, v_max, a_max, j_max, s_max, Ts, start)
    sig = _sample_unit_profile(n_s, n_j, n_a, n_v, S, Ts)
    # σ(T) = 1 exactly (mirror of σ(0) = 0), so the last sample is exactly start + d
    r = st[None, :] + sig[0][:, None] * d[None, :]
    derivs = [sig[i][:, None] * d[None, :] for i in range(1, 5)]
    traj = Trajectory._from_arrays(Ts, r, *derivs)
    if before or after:
        traj = traj.with_dwell(before, after)
    return traj


def back_and_forth(
    distance: Any,
    v_max: Any,
    a_max: Any,
    j_max: Any,
    s_max: Any,
    Ts: float,
    start: Any = 0.0,
    dwell: float = 0.0,
) -> Trajectory:
    """Move ``distance``, dwell, move back to ``start``, dwell.

    Both moves are the profile of :func:`fourth_order_setpoint` (the return is its mirror
    image); parameters as there, ``dwell`` in seconds (rounded up to whole samples).

    Parameters
    ----------
    distance : float or array_like, shape (n_axes,)
        Move per axis (m); negative moves backwards.
    v_max, a_max, j_max, s_max : float or array_like, shape (n_axes,)
        Bounds on the magnitude of velocity (m/s), acceleration (m/s²), jerk (m/s³) and snap
        (m/s⁴), scalar or per axis, each > 0.
    Ts : float
        Sampling time (s), > 0.
    start : float or array_like, shape (n_axes,)
        Start position (m).
    dwell : float
        Time at rest after each move (s), ≥ 0.

    Returns
    -------
    Trajectory
        Starts and ends at rest at ``start``.
    """
    dwell = check_nonnegative(dwell, "dwell")
    there = fourth_order_setpoint(distance, v_max, a_max, j_max, s_max, Ts, start=start,
                                  dwell_after=dwell)
    d = as_float_array(distance, "distance")
    back = fourth_order_setpoint(-d, v_max, a_max, j_max, s_max, Ts, start=0.0, dwell_after=dwell)
    out = there.concatenate(back)
    # make the return exact (start, not (start + d) − d)
    r = np.array(out.r)
    st = there.r[0]
    tail = out.n_samples - _n_samples_up(dwell, out.Ts) - 1
    r[tail:] = st
    return Trajectory._from_arrays(out.Ts, r, out.v, out.a, out.j, out.s)
