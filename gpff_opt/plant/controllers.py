"""Feedback controllers for motion systems, as :class:`~gpff_opt.plant.lti.DiscreteTF` in q⁻¹.

:func:`pid_lowpass` is the standard loop-shaping PID of motion control tuned from one
number, the target crossover (bandwidth) frequency f_c, for a rigid mass m:

    C(s) = k_p · (1 + s/ω_d)/(1 + s/ω_t) · (s + ω_i)/s · ω_lp² / (s² + 2ζ ω_lp s + ω_lp²)

with the tamed derivative (lead/lag) acting between ω_d = ω_c/3 and ω_t = 3 ω_c (maximum
phase lead arcsin(8/10) ≈ 53° exactly at ω_c), the integrator zero at ω_i = ω_c/10 (about
6° phase lag at ω_c) and a second-order low-pass at ω_lp = 6 ω_c.  The rule is the one of
R. M. Schmidt, G. Schitter, A. Rankers, J. van Eijk, *The Design of High Performance
Mechatronics*, 2nd ed., IOS Press, 2014, Ch. 4 (PID control of a moving mass), also used in
M. Steinbuch, T. Oomen, "Advanced Motion Control" lecture notes (TU/e).  The ratios are
keyword arguments.

Each factor is discretised with the bilinear (Tustin) map s = c·(1 − q⁻¹)/(1 + q⁻¹),
c = 2/Ts (or c = ω_w / tan(ω_w Ts/2) with prewarping at ω_w), which is what
``scipy.signal.cont2discrete(..., method='bilinear')`` computes.  The gain k_p is then
chosen on the *discrete* loop so that |C(e^{jω_c Ts}) · G(e^{jω_c Ts})| = 1 exactly, with
G = 1/(m δ²) the paper's finite-difference mass (:func:`gpff_opt.plant.lti.mass`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import as_float_array, check_finite, check_positive
from ..errors import InputError, ShapeError
from .lti import DiscreteTF
from .lti import mass as _mass_tf

__all__ = ["pid_lowpass", "tustin", "as_controller"]


def tustin(num_s: Any, den_s: Any, Ts: float, prewarp_hz: float | None = None) -> DiscreteTF:
    """Discretise a continuous transfer function with the bilinear (Tustin) map.

    Parameters
    ----------
    num_s, den_s : array_like
        Polynomials in s, *descending* powers (numpy / scipy convention).
    Ts : float
        Sampling time (s).
    prewarp_hz : float, optional
        Frequency (Hz) at which the discrete and continuous responses coincide exactly;
        ``None`` uses c = 2/Ts (plain Tustin, as ``cont2discrete(method='bilinear')``).

    Returns
    -------
    DiscreteTF
        Coefficients in ascending powers of q⁻¹.

    Notes
    -----
    With n = max(deg num, deg den), p(s) = Σ_k p_k s^k maps to
    Σ_k p_k c^k (1 − q⁻¹)^k (1 + q⁻¹)^{n−k}: exact polynomial arithmetic, no state space.
    """
    Ts = check_positive(Ts, "Ts")
    b = np.atleast_1d(as_float_array(num_s, "num_s"))
    a = np.atleast_1d(as_float_array(den_s, "den_s"))
    for arr, name in ((b, "num_s"), (a, "den_s")):
        if arr.ndim != 1 or arr.size == 0:
            raise ShapeError(f"{name}: expected a 1-D polynomial in s, got shape {arr.shape}")
        check_finite(arr, name)
    b = np.trim_zeros(b, "f") if np.any(b) else np.zeros(1)
    a = np.trim_zeros(a, "f")
    if a.size == 0:
        raise InputError("den_s: expected a non-zero denominator polynomial")
    if b.size > a.size:
        raise InputError("num_s: the continuous system is improper (deg num > deg den)")
    if prewarp_hz is None:
        c = 2.0 / Ts
    else:
        w = 2.0 * np.pi * check_positive(prewarp_hz, "prewarp_hz")
        if w * Ts / 2.0 >= np.pi / 2.0:
            raise InputError(f"prewarp_hz: must lie below the Nyquist frequency {0.5 / Ts} Hz")
        c = w / np.tan(w * Ts / 2.0)
    n = a.size - 1
    minus = np.array([1.0, -1.0])
    plus = np.array([1.0, 1.0])

    def _map(p_desc: np.ndarray) -> np.ndarray:
        p = p_desc[::-1]  # ascending powers of s
        out = np.zeros(n + 1)
        for k, pk in enumerate(p):
            if pk == 0.0:
                continue
            term = np.array([1.0])
            for _ in range(k):
                term = np.convolve(term, minus)
            for _ in range(n - k):
                term = np.convolve(term, plus)
            out += pk * c**k * term
        return out

    return DiscreteTF(_map(b), _map(a), Ts)


def pid_lowpass(
    bandwidth_hz: float,
    mass: float,
    Ts: float,
    *,
    integrator_ratio: float | None = 10.0,
    lead_ratio: float = 3.0,
    lowpass_ratio: float | None = 6.0,
    damping: float = 0.5,
    prewarp: bool = False,
) -> DiscreteTF:
    """Motion-control PID with second-order low-pass, tuned for crossover at ``bandwidth_hz``.

    Parameters
    ----------
    bandwidth_hz : float
        Target crossover frequency f_c (Hz), below the Nyquist frequency 1/(2 Ts).
    mass : float
        Moving mass m (kg) of the rigid-body plant 1/(m δ²) the gain is tuned for.
    Ts : float
        Sampling time (s).
    integrator_ratio : float or None
        Integrator zero at f_c / integrator_ratio (default 10); ``None`` gives no integral
        action.
    lead_ratio : float
        Lead/lag zero at f_c / lead_ratio and pole at f_c · lead_ratio (default 3, i.e.
        ≈ 53° phase lead at f_c); must be > 1.
    lowpass_ratio : float or None
        Second-order low-pass at f_c · lowpass_ratio (default 6); ``None`` for none.
    damping : float
        Relative damping ζ of the low-pass (default 0.5).
    prewarp : bool
        Prewarp the Tustin map at f_c (the loop gain at f_c is exact either way).

    Returns
    -------
    DiscreteTF
        C(q⁻¹), order 4 with the defaults, gain such that |C G_mass| = 1 at f_c exactly.

    Notes
    -----
    Rule of Schmidt et al., *The Design of High Performance Mechatronics* (2014), Ch. 4;
    see the module docstring.  With the defaults and f_c ≪ 1/Ts the phase margin is about
    53° − 6° − 10° ≈ 37° for a continuous mass, plus ω_c Ts/2·2 ≈ 7° at f_c = 200 Hz,
    Ts = 0.1 ms from the finite-difference plant's phase advance (its feedthrough).
    """
    fc = check_positive(bandwidth_hz, "bandwidth_hz")
    m = check_positive(mass, "mass")
    Ts = check_positive(Ts, "Ts")
    if fc >= 0.5 / Ts:
        raise InputError(f"bandwidth_hz: expected a crossover below the Nyquist frequency {0.5 / Ts} Hz, got {fc}")
    lead = check_positive(lead_ratio, "lead_ratio")
    if lead <= 1.0:
        raise InputError(f"lead_ratio: expected a ratio > 1, got {lead}")
    zeta = check_positive(damping, "damping")
    wc = 2.0 * np.pi * fc
    pw = fc if prewarp else None

    wd, wt = wc / lead, wc * lead
    C = tustin([1.0 / wd, 1.0], [1.0 / wt, 1.0], Ts, pw)
    if integrator_ratio is not None:
        wi = wc / check_positive(integrator_ratio, "integrator_ratio")
        C = C * tustin([1.0, wi], [1.0, 0.0], Ts, pw)
    if lowpass_ratio is not None:
        wlp = wc * check_positive(lowpass_ratio, "lowpass_ratio")
        if wlp / (2.0 * np.pi) >= 0.5 / Ts:
            raise InputError(
                f"lowpass_ratio: the low-pass at {wlp / (2 * np.pi):.6g} Hz lies above the "
                f"Nyquist frequency {0.5 / Ts} Hz"
            )
        C = C * tustin([wlp**2], [1.0, 2.0 * zeta * wlp, wlp**2], Ts, pw)
    G = _mass_tf(m, Ts)
    loop = complex(C.freqresp(np.array([fc]))[0] * G.freqresp(np.array([fc]))[0])
    kp = 1.0 / abs(loop)
    return DiscreteTF(kp * C.num, C.den, Ts)


def as_controller(obj: Any, Ts: float | None = None) -> DiscreteTF:
    """A feedback controller in any form :meth:`DiscreteTF.from_any` accepts.

    Parameters
    ----------
    obj : DiscreteTF, python-control or scipy discrete system, (num, den) or float
        The controller C: error (m) → force (N); ``(num, den)`` in ascending powers of q⁻¹.
    Ts : float, optional
        Sampling time (s); needed for ``(num, den)`` and numbers, checked against a system's own.

    Returns
    -------
    DiscreteTF
    """
    return DiscreteTF.from_any(obj, Ts)
