"""One axis of a machine: its plant, discretisation and computational delay.

Sample-timing convention
------------------------
Sample k is taken at t_k = k·Ts.  The encoder reads y(k) at t_k; e(k) = r(k) − y(k); the
controller outputs u(k) = f(k) + (C e)(k) (C may have direct feed-through).  With a
computational delay τ = ``delay``·Ts ≥ 0 (integer or fractional samples) the amplifier holds
the force F(t) = gain·u(k) on [t_k + τ, t_{k+1} + τ) (a zero-order hold, shifted).  Forces of
the machine itself (friction, cogging, cable, …, the ``force`` terms of
:mod:`gpff_opt.plant.effects`) act as they are: not delayed, not amplified.

Plant kinds (``discretisation``):

``"zoh"``
    The exact zero-order-hold sampling of gain/(m s² + d s).  With τ = 0, y(k+1) is the first
    sample that sees u(k).  With τ = (n + α)·Ts (0 ≤ α < 1) the interval [t_k, t_{k+1}) sees
    u(k − n − 1) for its first α·Ts and u(k − n) for the rest; the ZOH integral is split
    exactly over both sub-intervals:

        x(k+1) = Φ(Ts) x(k) + gain·(Φ(h₂) Γ(h₁) u(k−n−1) + Γ(h₂) u(k−n)) + Γ(Ts) F_m(k),

    x = [y, ẏ], h₁ = α Ts, h₂ = (1 − α) Ts, Γ(h) = ∫₀ʰ e^{Aσ} B dσ, F_m a machine force held
    over the interval.
``"delta"``
    The library's legacy finite-difference plant (paper Section II-A, δ = (1 − q⁻¹)/Ts):
    m δ²y(k) + d δy(k) = gain·u_τ(k), so y(k) responds to u(k) within sample k (τ = 0).  A
    delay interpolates linearly: u_τ(k) = (1 − α) u(k − n) + α u(k − n − 1).  Version-1
    model files mean this kind (with τ = 0).
``"tf"``
    Any discrete force→position transfer function G(q⁻¹) (:class:`DiscreteTF`), applied to
    gain·u_τ(k) (interpolated as for "delta") exactly as written: a ZOH plant from ``c2d`` has
    ``num[0] = 0``.  Machine forces enter the same input of G, undelayed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .._validation import check_nonnegative, check_positive
from ..errors import InputError, InputTypeError
from .effects import Effect
from .lti import DiscreteTF, mass_damper

__all__ = ["AxisPlant", "DISCRETISATIONS", "MAX_DELAY_SAMPLES", "split_delay", "delay_polynomial",
           "zoh_phi", "zoh_gamma", "zoh_mass_damper", "rigid_body_of"]

#: plant kinds of :class:`AxisPlant`
DISCRETISATIONS = ("delta", "zoh", "tf")
#: largest computational delay accepted (samples)
MAX_DELAY_SAMPLES = 1000.0


def split_delay(delay: float) -> tuple[int, float]:
    """τ = n + α samples with integer n ≥ 0 and 0 ≤ α < 1."""
    n = int(math.floor(delay))
    return n, float(delay - n)


def delay_polynomial(delay: float) -> np.ndarray:
    """(1 − α) q⁻ⁿ + α q⁻ⁿ⁻¹ in ascending powers of q⁻¹ (the interpolated delay)."""
    n, al = split_delay(delay)
    p = np.zeros(n + 2)
    p[n] = 1.0 - al
    p[n + 1] = al
    return p if al > 0.0 else p[:n + 1]


# ------------------------------------------------------------------ exact ZOH of gain/(m s² + d s)
def _e1(x: Any, ops: Any = None) -> Any:
    """(1 − e^{−x})/x, accurate for small x (series below |x| < 0.1)."""
    if ops is None:
        if abs(x) < 0.1:
            return sum((-x) ** k / math.factorial(k + 1) for k in range(14))
        return -math.expm1(-x) / x
    xs = ops.if_else(ops.fabs(x) < 0.1, 1.0, x)
    series = sum((-x) ** k / math.factorial(k + 1) for k in range(14))
    return ops.if_else(ops.fabs(x) < 0.1, series, -ops.expm1(-xs) / xs)


def _e2(x: Any, ops: Any = None) -> Any:
    """(x − 1 + e^{−x})/x², accurate for small x (series below |x| < 0.1)."""
    if ops is None:
        if abs(x) < 0.1:
            return sum((-x) ** k / math.factorial(k + 2) for k in range(14))
        return (x + math.expm1(-x)) / (x * x)
    xs = ops.if_else(ops.fabs(x) < 0.1, 1.0, x)
    series = sum((-x) ** k / math.factorial(k + 2) for k in range(14))
    return ops.if_else(ops.fabs(x) < 0.1, series, (xs + ops.expm1(-xs)) / (xs * xs))


def zoh_phi(m: Any, d: Any, h: float, ops: Any = None) -> tuple[Any, Any]:
    """(Φ₁₂, Φ₂₂) of Φ(h) = e^{A h}, A = [[0, 1], [0, −d/m]] (Φ₁₁ = 1, Φ₂₁ = 0)."""
    x = d / m * h
    if ops is None:
        return h * _e1(x), math.exp(-x)
    return h * _e1(x, ops), ops.exp(-x)


def zoh_gamma(m: Any, d: Any, h: float, ops: Any = None) -> tuple[Any, Any]:
    """Γ(h) = ∫₀ʰ e^{Aσ} B dσ for B = [0, 1/m]: (position, velocity) per unit force held over h."""
    x = d / m * h
    if ops is None:
        return h * h * _e2(x) / m, h * _e1(x) / m
    return h * h * _e2(x, ops) / m, h * _e1(x, ops) / m


def _zoh_input_weights(m: Any, d: Any, Ts: float, alpha: float, ops: Any = None) -> tuple:
    """(g2y, g2v, g1y, g1v): the state weights of u(k − n) (last (1 − α)Ts of the interval)
    and of u(k − n − 1) (first α Ts), per unit force."""
    h1, h2 = alpha * Ts, (1.0 - alpha) * Ts
    g2y, g2v = zoh_gamma(m, d, h2, ops)
    if alpha == 0.0:
        return g2y, g2v, 0.0, 0.0
    p12, p22 = zoh_phi(m, d, h2, ops)
    a1y, a1v = zoh_gamma(m, d, h1, ops)
    return g2y, g2v, a1y + p12 * a1v, p22 * a1v


def zoh_mass_damper(m: float, d: float, Ts: float, delay: float = 0.0, gain: float = 1.0) -> dict:
    """Transfer-function polynomials of the exact ZOH mass–damper with a computational delay.

    Returns
    -------
    dict with
        ``den_factors`` : [1 − q⁻¹, 1 − e^{−d Ts/m} q⁻¹] (ascending q⁻¹),
        ``b0`` : numerator of G0 = y/u (amplifier input, through gain and delay),
        ``bF`` : numerator of GF = y/F_m (a force on the machine held over each interval).

    Notes
    -----
    With x(k+1) = Φ x(k) + g(q⁻¹) w(k), y = [1 0] x:  y/w = q⁻¹ [1 0] adj(I − Φ q⁻¹) g / det,
    adj's first row [1 − Φ₂₂ q⁻¹, Φ₁₂ q⁻¹], det = (1 − q⁻¹)(1 − Φ₂₂ q⁻¹).
    """
    n, al = split_delay(delay)
    p12, p22 = zoh_phi(m, d, Ts)
    gy, gv = zoh_gamma(m, d, Ts)
    bF = np.array([0.0, gy, p12 * gv - p22 * gy])
    g2y, g2v, g1y, g1v = _zoh_input_weights(m, d, Ts, al)
    core = np.array([g2y, g1y + p12 * g2v - p22 * g2y, p12 * g1v - p22 * g1y])
    b0 = gain * np.concatenate([np.zeros(n + 1), core])
    return {"den_factors": [np.array([1.0, -1.0]), np.array([1.0, -p22])], "b0": b0, "bF": bF}


def rigid_body_of(tf: DiscreteTF, Ts: float, rtol: float = 1e-6) -> tuple[float, float] | None:
    """(m, d) when ``tf`` is the exact ZOH sampling of 1/(m s² + d s) (e.g. from ``c2d``), else None.

    The poles are 1 and p = e^{−d Ts/m}; the numerator q⁻¹ (Γ_y + (Φ₁₂Γ_v − Φ₂₂Γ_y) q⁻¹) gives m;
    the frequency responses must then agree to ``rtol`` (c2d's coefficients carry ~1e-8 rounding).
    """
    num, den = np.asarray(tf.num, float), np.asarray(tf.den, float)
    if den.size != 3 or num.size != 3 or num[0] != 0.0 or not num[1] > 0:
        return None
    # den = den0 (1 − q⁻¹)(1 − p q⁻¹) = den0 (1 − (1 + p) q⁻¹ + p q⁻²): read p from the
    # coefficients, not from np.roots — with little damping the poles 1 and p ≈ 1 are a near
    # double root, which np.roots resolves only to ~√eps (1e-8), too coarse for a pole at 1
    if den[0] == 0.0:
        return None
    a1, a2 = den[1] / den[0], den[2] / den[0]
    p = float(a2)
    if abs(1.0 + a1 + a2) > 1e-12 * (1.0 + abs(a1) + abs(a2)) or not 0.0 < p <= 1.0:
        return None
    a = -math.log(p) / Ts if p < 1.0 else 0.0
    unit = zoh_mass_damper(1.0, a, Ts)["bF"]        # the numerator for m = 1, d = a
    m = float(np.sum(unit) / np.sum(num))
    d = a * m
    pol = zoh_mass_damper(m, d, Ts)
    # the numerator coefficient by coefficient (relative to the largest): a c2d/ss2tf numerator
    # carries its rounding per coefficient (up to ~1e-7 from scipy's ss2tf), which near Nyquist,
    # where the two coefficients nearly cancel, is amplified 1e4× in the frequency response
    b = np.asarray(pol["bF"], float).reshape(-1)
    b = np.pad(b, (num.size - b.size, 0)) if b.size < num.size else b[-num.size:]
    if np.max(np.abs(b - num / den[0])) > rtol * np.max(np.abs(num / den[0])):
        return None
    G = DiscreteTF.from_factors([pol["bF"]], pol["den_factors"], Ts)
    f = np.array([0.001, 0.01, 0.1]) / Ts
    h0, h1 = tf.freqresp(f), G.freqresp(f)
    if np.max(np.abs(h1 - h0) / np.abs(h0)) > rtol:
        return None
    return float(m), float(d)


@dataclass(frozen=True)
class AxisPlant:
    """One axis of the machine: plant, amplifier gain, computational delay and effects.

    Parameters
    ----------
    mass : float or None
        Nominal moving mass m0 (kg), > 0 (may be None for a "tf" plant: then unknown).
    damping : float
        Nominal viscous damping d0 (N s/m), ≥ 0.
    gain : float
        Amplifier gain k0 (force per unit controller output), > 0.
    effects : sequence of Effect
        Position-dependent and nonlinear effects acting on this axis.
    discretisation : {"delta", "zoh", "tf"}
        Plant kind (module docstring); ``"tf"`` is implied by ``tf``.
    delay : float
        Computational delay τ in samples, 0 ≤ τ ≤ 1000 (integer or fractional).
    tf : DiscreteTF, optional
        A force→position plant (kind "tf"); build one from python-control/scipy systems with
        :func:`gpff_opt.plant.lti.as_discrete_tf`.
    """

    mass: float | None
    damping: float = 0.0
    gain: float = 1.0
    effects: Sequence[Effect] = field(default_factory=tuple)
    discretisation: str = "delta"
    delay: float = 0.0
    tf: DiscreteTF | None = None

    def __post_init__(self) -> None:
        if self.tf is not None:
            if not isinstance(self.tf, DiscreteTF):
                raise InputTypeError(f"tf: expected a DiscreteTF (see gpff_opt.plant.lti.as_discrete_tf), "
                                     f"got {type(self.tf).__name__}")
            if self.discretisation not in ("tf", "delta"):
                raise InputError(f"discretisation: a plant given as a transfer function has kind 'tf', "
                                 f"got {self.discretisation!r}")
            object.__setattr__(self, "discretisation", "tf")
            if self.mass is not None:
                object.__setattr__(self, "mass", check_positive(self.mass, "mass"))
        else:
            if self.discretisation not in ("delta", "zoh"):
                raise InputError(f"discretisation: expected 'zoh' or 'delta' for a mass-damper plant "
                                 f"(or a tf=... plant), got {self.discretisation!r}")
            if self.mass is None:
                raise InputError("mass: expected a positive mass (kg) for a mass-damper plant, got None")
            object.__setattr__(self, "mass", check_positive(self.mass, "mass"))
        object.__setattr__(self, "damping", check_nonnegative(self.damping, "damping"))
        object.__setattr__(self, "gain", check_positive(self.gain, "gain"))
        delay = check_nonnegative(self.delay, "delay")
        if delay > MAX_DELAY_SAMPLES:
            raise InputError(f"delay: expected at most {MAX_DELAY_SAMPLES:g} samples, got {self.delay!r}")
        object.__setattr__(self, "delay", delay)
        effects = self.effects
        if isinstance(effects, Effect):
            effects = (effects,)
        effects = tuple(effects)
        for j, eff in enumerate(effects):
            if not isinstance(eff, Effect):
                raise InputTypeError(f"effects[{j}]: expected an Effect, got {type(eff).__name__}")
        object.__setattr__(self, "effects", effects)

    @classmethod
    def from_tf(cls, tf: Any, Ts: float | None = None, *, gain: float = 1.0, delay: float = 0.0,
                effects: Sequence[Effect] = (), mass: float | None = None, damping: float = 0.0) -> "AxisPlant":
        """An axis whose plant is the discrete force→position system ``tf``: a DiscreteTF, a
        python-control discrete SISO TransferFunction/StateSpace, a :class:`scipy.signal.dlti`
        or ``(num, den)`` in ascending powers of q⁻¹ (:func:`~gpff_opt.plant.lti.as_discrete_tf`;
        ``Ts`` checks or supplies the sampling time).

        Parameters
        ----------
        tf : DiscreteTF, python-control or scipy discrete system, or (num, den)
            The force (N) → position (m) plant.
        Ts : float, optional
            Sampling time (s); needed for ``(num, den)``, checked against the system's own.
        gain : float
            Amplifier gain (force per unit of controller output), > 0.
        delay : float
            Computational delay τ/Ts in samples, ≥ 0 (integer or fractional).
        effects : sequence of Effect
            Unmodelled forces acting on the axis.
        mass, damping : float, optional
            Mass (kg) and damping (N·s/m) that describe the plant, when known (labels for the
            diagnosis; the simulation uses ``tf``).

        Returns
        -------
        AxisPlant
            With ``discretisation == "tf"``.
        """
        from .lti import as_discrete_tf

        return cls(mass, damping, gain, tuple(effects), "tf", delay, as_discrete_tf(tf, Ts, "tf"))

    # ------------------------------------------------------------------ description
    @property
    def is_legacy(self) -> bool:
        """True for the version-1 plant: δ convention, no delay."""
        return self.discretisation == "delta" and self.delay == 0.0

    @property
    def input_lag(self) -> float:
        """Samples between u(k) and the input the plant applies in the step that computes y(k):
        ``delay`` for "delta"/"tf" (u_τ(k) = u(k − τ)), ``1 + delay`` for "zoh" (the interval
        [t_{k−1}, t_k) holds u(k − 1 − τ)).  An extra delay τ' of the amplifier makes it
        u(k − input_lag − τ')."""
        return self.delay + (1.0 if self.discretisation == "zoh" else 0.0)

    @property
    def buffer_length(self) -> int:
        """Past inputs u(k−1), …, u(k−L) the simulator keeps for the delay."""
        n, al = split_delay(self.delay)
        if self.discretisation == "zoh":
            return n + 1 + (1 if al > 0.0 else 0)
        return n + (1 if al > 0.0 else 0)

    def _rigid_mass(self) -> float:
        """The mass of a mass-damper plant ("delta"/"zoh"; ``__post_init__`` makes it a float)."""
        if self.mass is None:
            raise InputError(f"mass: a {self.discretisation!r} plant has no mass (kg); expected a mass-damper plant")
        return self.mass

    def _plant_tf(self) -> DiscreteTF:
        """The force→position transfer function of a "tf" plant (``__post_init__`` requires it)."""
        if self.tf is None:
            raise InputError(f"tf: a {self.discretisation!r} plant has no transfer function; expected a 'tf' plant")
        return self.tf

    def polynomials(self, Ts: float, mass: float | None = None, damping: float | None = None,
                    gain: float | None = None) -> dict:
        """Polynomials (ascending q⁻¹) of the plant: ``den_factors`` (a_G as factors), ``b0``
        (numerator of G0 = y/u through gain and delay) and ``bF`` (numerator of GF = y/F_m).

        ``mass``, ``damping``, ``gain`` override the nominal values (recalibrated models).

        Parameters
        ----------
        Ts : float
            Sampling time (s).
        mass, damping, gain : float, optional
            Replace the axis' mass (kg), damping (N·s/m) and gain; a "tf" plant accepts only
            ``gain``.

        Returns
        -------
        dict
            ``"den_factors"`` (list of ndarray), ``"b0"`` and ``"bF"`` (ndarray), ascending
            powers of q⁻¹.
        """
        d = self.damping if damping is None else damping
        k = self.gain if gain is None else gain
        if self.discretisation == "zoh":
            return zoh_mass_damper(self._rigid_mass() if mass is None else mass, d, Ts, self.delay, k)
        if self.discretisation == "delta":
            m = self._rigid_mass() if mass is None else mass
            aG = m * np.array([1.0, -2.0, 1.0]) / Ts**2 + d * np.array([1.0, -1.0, 0.0]) / Ts
            return {"den_factors": [aG], "b0": k * delay_polynomial(self.delay), "bF": np.ones(1)}
        if mass is not None or damping is not None:
            raise InputError("mass/damping: a 'tf' plant has no mass or damping to recalibrate")
        g, nf, df = self._plant_tf().factors()
        bF = g * _prod(nf)
        return {"den_factors": df if df else [np.ones(1)], "b0": k * np.convolve(delay_polynomial(self.delay), bF),
                "bF": bF}

    def linear_model(self, Ts: float) -> DiscreteTF:
        """G0: amplifier input u → position y (through gain and delay), without effects.

        Parameters
        ----------
        Ts : float
            Sampling time (s).

        Returns
        -------
        DiscreteTF
            Amplifier input (controller units) → position (m).
        """
        if self.is_legacy:
            return self.gain * mass_damper(self._rigid_mass(), self.damping, Ts)
        p = self.polynomials(Ts)
        return DiscreteTF.from_factors([p["b0"]], p["den_factors"], Ts)

    def force_model(self, Ts: float) -> DiscreteTF:
        """GF: a force acting on the machine (N, undelayed) → position y, without effects.

        Parameters
        ----------
        Ts : float
            Sampling time (s).

        Returns
        -------
        DiscreteTF
            Force (N) → position (m).
        """
        p = self.polynomials(Ts)
        return DiscreteTF.from_factors([p["bF"]], p["den_factors"], Ts)


def _prod(factors: Sequence[np.ndarray]) -> np.ndarray:
    out = np.ones(1)
    for f in factors:
        out = np.convolve(out, f)
    return out
