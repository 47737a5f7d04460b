"""The linear closed loop of every axis as second-order sections: S, S·G0, S·G_F and C.

For the many loops a fit builds (every recalibrated mass and damping): the characteristic
polynomial a_G a_C + b_0 b_C is formed in floating point and factored with
:func:`numpy.roots`, the numerators from the roots of their small factors — accurate to
~1e-10 relative, about a hundred times faster than
:class:`~gpff_opt.plant.closed_loop.ClosedLoop` (exact rational arithmetic), which remains
the reference.  Per axis (plant G0 = b_0/a_G from the amplifier input, G_F = b_F/a_G from a
force on the machine, :meth:`~gpff_opt.plant.axis.AxisPlant.polynomials`):

    e = S r − S G0 f − S G_F F_m,     S = a_G a_C / char,  S G0 = b_0 a_C / char,
    S G_F = b_F a_C / char,           char = a_G a_C + b_0 b_C,

with F_m a force pushing the machine (an effect's subtracted ``force`` term enters with the
opposite sign).  All filtering is O(N) per column (:func:`scipy.signal.sosfilt`).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from scipy import signal

from ..errors import UnstableClosedLoopError
from .axis import AxisPlant
from .lti import DiscreteTF

__all__ = ["FastLoop", "sos_of", "sos_dc_gain", "filter_from_rest"]


def sos_of(H: DiscreteTF, cancel: bool = False) -> np.ndarray:
    """Second-order sections equal to a :class:`DiscreteTF`, from the roots of each of its
    (small) factors, which keeps the accuracy of the factored closed loop.

    A factor p(q⁻¹) = Σ c_k q⁻ᵏ of degree D is z^(−D)·(c_lead Π (z − r)) in z; the powers of z
    of numerator and denominator together give zeros or poles at z = 0 (delays).
    """
    g, num, den = H.factors()
    zeros: list = []
    poles: list = []
    e = 0
    for f, sink, sign in [(f, zeros, -1) for f in num] + [(f, poles, 1) for f in den]:
        f = np.asarray(f, float)
        nz = np.flatnonzero(f)
        lead = float(f[nz[0]])
        g = g * lead if sign < 0 else g / lead
        sink.extend(np.roots(f).tolist())
        e += sign * (f.size - 1)
    if e > 0:
        zeros.extend([0.0] * e)
    elif e < 0:
        poles.extend([0.0] * (-e))
    z = np.array(zeros, complex)
    p = np.array(poles, complex)
    if cancel and z.size and p.size:
        keep_z = np.ones(z.size, bool)
        keep_p = np.ones(p.size, bool)
        for a in range(z.size):
            d = np.abs(p - z[a])
            d[~keep_p] = np.inf
            b = int(np.argmin(d))
            if d[b] < 1e-9 * max(1.0, abs(z[a])):
                keep_z[a] = keep_p[b] = False
        z, p = z[keep_z], p[keep_p]
    # H = g·Π(z − z_i)/Π(z − p_i); a causal H has at most as many zeros as poles, the
    # difference r being its delay (relative degree): H = z^(−r)·[g·z^r Π(z − z_i)/Π(z − p_i)],
    # the bracket with r zeros at the origin, the delay as r sections b = [0, 1, 0]
    r = max(p.size - z.size, 0)
    n = max(z.size, p.size)
    z = np.concatenate([z, np.zeros(n - z.size)])
    p = np.concatenate([p, np.zeros(n - p.size)])
    sos = signal.zpk2sos(z, p, g)
    if r:
        sos = np.vstack([sos, np.tile([0.0, 1.0, 0.0, 1.0, 0.0, 0.0], (r, 1))])
    return sos


def sos_dc_gain(sos: np.ndarray) -> float:
    """H(z = 1) of second-order sections (the steady-state gain of a stable filter)."""
    sos = np.asarray(sos, float)
    return float(np.prod(np.sum(sos[:, :3], axis=1) / np.sum(sos[:, 3:], axis=1)))


def filter_from_rest(sos: np.ndarray, x: np.ndarray, x_rest: Any, dc: float | None = None) -> np.ndarray:
    """Response along axis 0 to a signal that was constant ``x_rest`` for all k < 0.

    = H(1)·x_rest + H·(x − x_rest) (zero initial state for the departure), for a stable H.

    Parameters
    ----------
    sos : ndarray, shape (n_sections, 6)
    x : ndarray, shape (N, ...)
    x_rest : float or ndarray broadcastable to x[0]
    dc : float, optional
        H(1) if known (:func:`sos_dc_gain` otherwise).
    """
    g = sos_dc_gain(sos) if dc is None else float(dc)
    xr = np.asarray(x_rest, float)
    return g * xr + signal.sosfilt(sos, x - xr, axis=0)


def _prod(factors: Sequence[np.ndarray]) -> np.ndarray:
    out = np.ones(1)
    for f in factors:
        out = np.convolve(out, f)
    return out


class FastLoop:
    """S, S·G0, S·G_F and C of decoupled axes as second-order sections (module docstring).

    Parameters
    ----------
    axes : sequence of AxisPlant or of (mass, damping, gain)
        One per axis; a tuple is the legacy δ plant without delay.
    controllers : sequence of DiscreteTF
    Ts : float
    params : sequence of (mass, damping, gain), optional
        Rigid-body values replacing those of axes (recalibrated models; the plant kind
        and delay of each AxisPlant are kept).

    Attributes
    ----------
    S, SG0, SGF, C : list of ndarray (n_sections, 6)
        Per axis: r → e;  f (amplifier input) → −e through delay and gain;  a force on the
        machine (N) → −e;  e → feedback part of u.
    dc_S, dc_SG0, dc_SGF : list of float
        Their gains at z = 1.
    poles : list of ndarray
        Closed-loop poles per axis.

    Raises
    ------
    UnstableClosedLoopError
        If a loop has a pole on or outside the unit circle.
    """

    def __init__(self, axes: Sequence[Any], controllers: Sequence[DiscreteTF], Ts: float,
                 params: Sequence[tuple] | None = None) -> None:
        self.Ts = Ts
        self.poles = []
        self._parts = []
        self._sos: dict = {}
        for i, (ax, C) in enumerate(zip(axes, controllers)):
            if not isinstance(ax, AxisPlant):
                m, d, k = ax
                ax = AxisPlant(m, d, k)
            if params is not None:
                m, d, k = params[i]
                pol = ax.polynomials(Ts, *(None, None, k) if ax.discretisation == "tf" else (m, d, k))
            else:
                m, d, k = ax.mass, ax.damping, ax.gain
                pol = ax.polynomials(Ts)
            aGf, b0, bF = pol["den_factors"], pol["b0"], pol["bF"]
            gC, nC, dC = C.factors()
            aC = np.ones(1)
            for f in dC:
                aC = np.convolve(aC, f)
            bC = gC * np.ones(1)
            for f in nC:
                bC = np.convolve(bC, f)
            a = np.convolve(aGf[0] if len(aGf) == 1 else _prod(aGf), aC)
            b = b0[0] * bC if b0.size == 1 else np.convolve(b0, bC)
            L = max(a.size, b.size)
            char = np.zeros(L)
            char[:a.size] += a
            char[:b.size] += b
            char = np.trim_zeros(char, "b")
            poles = np.roots(char) if char.size > 1 else np.zeros(0)
            if poles.size and np.max(np.abs(poles)) >= 1.0:
                what = f"m = {m:.6g}, d = {d:.6g}, k = {k:.6g}" if m is not None else f"k = {k:.6g}"
                raise UnstableClosedLoopError(f"axis {i}: the closed loop with {what}, delay = {ax.delay:g} samples "
                                              f"is unstable (largest |pole| {np.max(np.abs(poles)):.6g})")
            self.poles.append(poles)
            self._parts.append((list(aGf), b0, bF, list(dC), char, C))

    # the second-order sections are built on first use (zpk2sos dominates the cost)
    def _filters(self, which: str) -> list:
        out = self._sos.get(which)
        if out is None:
            out = []
            for aGf, b0, bF, dC, char, C in self._parts:
                if which == "C":
                    out.append(sos_of(C))
                else:
                    num = {"S": aGf, "SG0": [b0], "SGF": [bF]}[which]
                    out.append(sos_of(DiscreteTF.from_factors(list(num) + dC, [char], self.Ts)))
            self._sos[which] = out
        return out

    def _dc(self, which: str) -> list:
        out = []
        for aGf, b0, bF, dC, char, _ in self._parts:
            a1 = float(np.prod([np.sum(f) for f in dC])) if dC else 1.0
            n1 = {"S": float(np.prod([np.sum(f) for f in aGf])), "SG0": float(np.sum(b0)),
                  "SGF": float(np.sum(bF))}[which]
            out.append(n1 * a1 / float(np.sum(char)))
        return out

    @property
    def S(self) -> list:
        return self._filters("S")

    @property
    def SG0(self) -> list:
        return self._filters("SG0")

    @property
    def SGF(self) -> list:
        return self._filters("SGF")

    @property
    def C(self) -> list:
        return self._filters("C")

    @property
    def dc_S(self) -> list:
        return self._dc("S")

    @property
    def dc_SG0(self) -> list:
        return self._dc("SG0")

    @property
    def dc_SGF(self) -> list:
        return self._dc("SGF")

    def simulate(self, r: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """e = S r − S G0 f and u = f + C e for arrays (N, n_b, n_axes), from rest at zero.

        Parameters
        ----------
        r : ndarray, shape (N, n_b, n_axes)
            References of a batch of n_b trials (m).
        f : ndarray, shape (N, n_b, n_axes)
            Feedforward forces (N).

        Returns
        -------
        e : ndarray, shape (N, n_b, n_axes)
            Error (m).
        u : ndarray, shape (N, n_b, n_axes)
            Plant input (N).
        """
        e = np.empty_like(r)
        u = np.empty_like(r)
        for i in range(r.shape[2]):
            e[:, :, i] = signal.sosfilt(self.S[i], r[:, :, i], axis=0) - signal.sosfilt(self.SG0[i], f[:, :, i], axis=0)
            u[:, :, i] = f[:, :, i] + signal.sosfilt(self.C[i], e[:, :, i], axis=0)
        return e, u
