"""Machine effects for :class:`~gpff_opt.plant.simulator.TrialSimulator` (delay, flexible
mode, Stribeck friction, cable, cogging, …), built on the :class:`~gpff_opt.plant.effects.Effect` seam.

They serve two purposes: the *hidden truth* of the diagnosis benchmark (a higher-fidelity
machine than the nominal model) and the *model* the diagnosis builds when it adds an effect
(the same classes, so an in-library effect can be reproduced exactly).

Sign convention of :mod:`gpff_opt.plant.effects`: a ``force`` term is subtracted from the
actuator force k·u, so friction with a positive level opposes the motion.

Static forces as they are
-------------------------
Every trial starts from the loop's own static equilibrium at its start position ρ
(:class:`~gpff_opt.plant.simulator.RestSolver`): with integral action the integrator holds the
static force there, without it the axis rests with a static error.  So static forces are written
as they act on the machine, F(x): :class:`CoggingForce`, :class:`CableForce`.  The older forms
relative to the start, F(x) − F(ρ) (:class:`CoggingFromRest`, :class:`CableSlab`), describe only
a loop whose integrator already holds F(ρ); they are kept for the diagnosis' candidates.

Effects with memory use the ``n_states`` / ``initial_state`` / ``next_state`` seam:
:class:`InputDelay` (a buffer of past inputs), :class:`FlexibleMode` (the position and
velocity of a second body) and :class:`ActuatorHysteresis` (a play-type hysteron).  The seam
expresses all of them; its one restriction is that a step must stay linear in the current
input u(k), so a delay replaces the current input by a gain term ``−1`` (or ``−α`` for a
fractional delay below one sample) and re-injects the delayed input as a force.  A delay and
a force-constant ripple on one axis therefore compose as k0·(1 + A sin)·u − k0·u + k0·u_τ (the
ripple acts on the undelayed input), a limitation of the additive ``gain`` terms.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from .._validation import check_nonnegative, check_positive
from ..errors import InputError
from ..plant.effects import Effect, EffectTerms, StepContext, real_number, stribeck_path_mean, tanh_path_mean

__all__ = [
    "CoggingForce",
    "CableForce",
    "CoggingFromRest",
    "SignedCoulomb",
    "StribeckFriction",
    "InputDelay",
    "CableSlab",
    "FlexibleMode",
    "QuadraticDrag",
    "ActuatorHysteresis",
    "flexible_mode_filter",
]


def _finite(value: Any, name: str) -> float:
    return real_number(value, name)


class CoggingForce(Effect):
    """Cogging force as it acts on the machine, F = b_s·sin θ + b_c·cos θ, θ = 2π x/pitch (N).

    Amplitude √(b_s² + b_c²) (N), phase atan2(b_c, b_s) (rad): F = A·sin(θ + φ).

    Parameters
    ----------
    b_sin, b_cos : float
        Coefficients (N).
    pitch : float
        Period in position (m), > 0.
    """

    def __init__(self, b_sin: float, b_cos: float, pitch: float) -> None:
        self.b_sin = _finite(b_sin, "b_sin")
        self.b_cos = _finite(b_cos, "b_cos")
        self.pitch = check_positive(pitch, "pitch")

    def terms(self, ctx: StepContext) -> EffectTerms:
        w = 2.0 * np.pi / self.pitch
        x, ops = ctx.x[ctx.axis], ctx.ops
        return EffectTerms(force=self.b_sin * ops.sin(w * x) + self.b_cos * ops.cos(w * x))


class CableForce(Effect):
    """Cable-slab force as it acts on the machine, with stiffness k(x) = k_mid + k_slope·(x − x_mid):

    F(x) = preload + k_mid (x − x_mid) + ½ k_slope (x − x_mid)²  (N).

    Parameters
    ----------
    k_mid : float
        Stiffness at ``x_mid`` (N/m).
    k_slope : float
        Change of stiffness with position (N/m²).
    x_mid : float
        Reference position (m).
    preload : float
        Force at ``x_mid`` (N).
    """

    def __init__(self, k_mid: float, k_slope: float = 0.0, x_mid: float = 0.0, preload: float = 0.0) -> None:
        self.k_mid = _finite(k_mid, "k_mid")
        self.k_slope = _finite(k_slope, "k_slope")
        self.x_mid = _finite(x_mid, "x_mid")
        self.preload = _finite(preload, "preload")

    def terms(self, ctx: StepContext) -> EffectTerms:
        dx = ctx.x[ctx.axis] - self.x_mid
        return EffectTerms(force=self.preload + self.k_mid * dx + 0.5 * self.k_slope * dx * dx)


class CoggingFromRest(Effect):
    """Cogging force F = b_s·(sin θ − sin θ₀) + b_c·(cos θ − cos θ₀), θ = 2π x/pitch (N).

    θ₀ = 2π ρ/pitch at the start position (the static cogging force there is held by the
    integrator before the trial, see the module docstring).  Amplitude √(b_s² + b_c²) (N),
    phase atan2(b_c, b_s) (rad): F + F(ρ) = A·sin(θ + φ).

    Parameters
    ----------
    b_sin, b_cos : float
        Coefficients (N).
    pitch : float
        Period in position (m), > 0.
    """

    def __init__(self, b_sin: float, b_cos: float, pitch: float) -> None:
        self.b_sin = _finite(b_sin, "b_sin")
        self.b_cos = _finite(b_cos, "b_cos")
        self.pitch = check_positive(pitch, "pitch")

    def terms(self, ctx: StepContext) -> EffectTerms:
        w = 2.0 * np.pi / self.pitch
        x, x0, ops = ctx.x[ctx.axis], ctx.x0[ctx.axis], ctx.ops
        f = self.b_sin * (ops.sin(w * x) - ops.sin(w * x0)) + self.b_cos * (ops.cos(w * x) - ops.cos(w * x0))
        return EffectTerms(force=f)


class SignedCoulomb(Effect):
    """Smooth Coulomb friction F = F_c·tanh(v/v_eps) (N) with a level of either sign.

    Like :class:`gpff_opt.plant.effects.CoulombFriction`, but a fitted level may come out
    negative (then it is not friction, and the diagnosis says so).
    """

    def __init__(self, level: float, v_eps: float) -> None:
        self.level = _finite(level, "level")
        self.v_eps = check_positive(v_eps, "v_eps")

    def terms(self, ctx: StepContext) -> EffectTerms:
        return EffectTerms(force=self.friction(ctx.v[ctx.axis], ctx.ops))

    def friction(self, v: Any, ops: Any) -> Any:
        return self.level * ops.tanh(v / self.v_eps)

    def friction_mean(self, v0: Any, v1: Any, ops: Any) -> Any:
        return self.level * tanh_path_mean(v0, v1, self.v_eps, ops)


class StribeckFriction(Effect):
    """Stribeck friction F = (F_c + (F_s − F_c)·exp(−(v/v_s)²))·tanh(v/v_eps) (N).

    Parameters
    ----------
    coulomb : float
        Coulomb level F_c (N).
    static_excess : float
        F_s − F_c (N): the extra force at low speed (the Stribeck peak).
    v_stribeck : float
        Stribeck velocity v_s (m/s), > 0.
    v_eps : float
        Velocity scale of the smooth sign (m/s), > 0.
    """

    def __init__(self, coulomb: float, static_excess: float, v_stribeck: float, v_eps: float) -> None:
        self.coulomb = _finite(coulomb, "coulomb")
        self.static_excess = _finite(static_excess, "static_excess")
        self.v_stribeck = check_positive(v_stribeck, "v_stribeck")
        self.v_eps = check_positive(v_eps, "v_eps")

    def terms(self, ctx: StepContext) -> EffectTerms:
        return EffectTerms(force=self.friction(ctx.v[ctx.axis], ctx.ops))

    def friction(self, v: Any, ops: Any) -> Any:
        level = self.coulomb + self.static_excess * ops.exp(-(v / self.v_stribeck) ** 2)
        return level * ops.tanh(v / self.v_eps)

    def friction_mean(self, v0: Any, v1: Any, ops: Any) -> Any:
        return stribeck_path_mean(v0, v1, self.coulomb, self.static_excess, self.v_stribeck, self.v_eps, ops)


class InputDelay(Effect):
    """Input (transport) delay: the actuator force is k0·u(k − τ), τ ≥ 0 samples (fractional).

    Written in the δ convention of a "delta" axis without its own delay.  On other axes use the
    axis' own delay instead (``dataclasses.replace(axis, delay=axis.delay + τ)``): on a "zoh"
    axis this effect adds τ − 1 samples (see :attr:`gpff_opt.plant.axis.AxisPlant.input_lag`).

    u(k − τ) is interpolated linearly between whole-sample delays from a buffer of the last
    ⌊τ⌋ + 1 inputs, and handed to the amplifier through the effect seam
    (:attr:`EffectTerms.input_weight` / ``input_past``): the axis' force constant and every gain
    term (a force-constant ripple) act on the delayed input, as they do on a real amplifier.

    Parameters
    ----------
    delay : float
        τ in samples, ≥ 0.
    k0 : float
        Nominal force constant of the axis (the AxisPlant ``gain``), kept in saved model files.
        The simulation uses the axis' own gain (with its gain terms) on the delayed input.
    """

    def __init__(self, delay: float, k0: float = 1.0) -> None:
        self.delay = check_nonnegative(delay, "delay")
        if self.delay > 1000:
            raise InputError(f"delay: expected at most 1000 samples, got {delay!r}")
        self.k0 = check_positive(k0, "k0")
        self._n = int(math.floor(self.delay))
        self._alpha = self.delay - self._n
        self.n_states = self._n + 1

    def terms(self, ctx: StepContext) -> EffectTerms:
        n, al, s = self._n, self._alpha, ctx.state
        if n == 0:   # u_τ = (1 − α) u(k) + α u(k − 1)
            return EffectTerms(input_weight=1.0 - al, input_past=al * s[0])
        # state[j] = u(k − 1 − j):  u(k − n) = s[n − 1], u(k − n − 1) = s[n]
        return EffectTerms(input_weight=0.0, input_past=(1.0 - al) * s[n - 1] + al * s[n])

    def next_state(self, prev: StepContext, new: StepContext) -> Sequence[Any]:
        s = list(prev.state)
        return [new.u[new.axis]] + s[:-1]

    def rest_state(self, axis: int, x0: Any, y0: Any, u0: Any) -> Sequence[Any]:
        # at rest every buffered input is the rest input
        return [u0[axis]] * self.n_states


class CableSlab(Effect):
    """Cable-slab force with a position-dependent stiffness k(x) = k_mid + k_slope·(x − x_mid).

    F(x) − F(ρ) = ∫_ρ^x k(ξ) dξ = k_mid (x − ρ) + ½ k_slope ((x − x_mid)² − (ρ − x_mid)²)  (N).

    Parameters
    ----------
    k_mid : float
        Stiffness at ``x_mid`` (N/m).
    k_slope : float
        Change of stiffness with position (N/m²).
    x_mid : float
        Reference position (m).
    """

    def __init__(self, k_mid: float, k_slope: float = 0.0, x_mid: float = 0.0) -> None:
        self.k_mid = _finite(k_mid, "k_mid")
        self.k_slope = _finite(k_slope, "k_slope")
        self.x_mid = _finite(x_mid, "x_mid")

    def terms(self, ctx: StepContext) -> EffectTerms:
        x, x0 = ctx.x[ctx.axis], ctx.x0[ctx.axis]
        f = self.k_mid * (x - x0) + 0.5 * self.k_slope * ((x - self.x_mid) ** 2 - (x0 - self.x_mid) ** 2)
        return EffectTerms(force=f)


class FlexibleMode(Effect):
    """A second body of mass m2 on a spring–damper (a flexible mode at ``freq_hz``).

    The second body moves as q̈ = ω²·(x − q) + 2ζω·(v − q̇), integrated semi-implicitly (q̇
    first, then q) in :meth:`next_state`; its reaction on the axis is the force
    F(k) = m2·q̈(k − 1) (action = reaction, one sample late like every effect term).  At low
    frequency F → m2·ẍ, so the rigid-body mass of the axis is ``AxisPlant.mass + m2``.

    Parameters
    ----------
    m2 : float
        Mass of the second body (kg).
    freq_hz : float
        Natural frequency f = ω/2π of the second body on its spring (Hz), > 0.
    zeta : float
        Damping ratio ζ, > 0.
    """

    n_states = 3   # [q − ρ, q̇, q̈]

    def __init__(self, m2: float, freq_hz: float, zeta: float) -> None:
        self.m2 = _finite(m2, "m2")
        self.freq_hz = check_positive(freq_hz, "freq_hz")
        self.zeta = check_positive(zeta, "zeta")

    def terms(self, ctx: StepContext) -> EffectTerms:
        return EffectTerms(force=self.m2 * ctx.state[2])

    def next_state(self, prev: StepContext, new: StepContext) -> Sequence[Any]:
        w = 2.0 * np.pi * self.freq_hz
        i = new.axis
        dq, qd = prev.state[0], prev.state[1]
        acc = w * w * ((new.x[i] - new.x0[i]) - dq) + 2.0 * self.zeta * w * (new.v[i] - qd)
        qd_new = qd + new.Ts * acc
        return [dq + new.Ts * qd_new, qd_new, acc]

    def rest_state(self, axis: int, x0: Any, y0: Any, u0: Any) -> Sequence[Any]:
        # the second body rests where the axis rests (no static spring force)
        return [y0[axis], 0.0, 0.0]


def flexible_mode_filter(freq_hz: float, zeta: float, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Discrete filter (b, a) from the displacement y = x − ρ to the unit-mass force of
    :class:`FlexibleMode` (m2 = 1 kg), exactly as the effect is simulated.

    With P = ω² + 2ζω·(1 − q⁻¹)/Ts (so that P·y = ω² y + 2ζω v) and
    D = (1 − q⁻¹)² + Ts²ω² q⁻¹ + 2ζω Ts q⁻¹(1 − q⁻¹), the recursion of
    :meth:`FlexibleMode.next_state` gives q̈ = (1 − q⁻¹)² P / D · y and F = q⁻¹ q̈:

        F / y = q⁻¹ (1 − q⁻¹)² P(q⁻¹) / D(q⁻¹).

    Returns
    -------
    b, a : ndarray
        Ascending powers of q⁻¹, for :func:`scipy.signal.lfilter`.
    """
    w = 2.0 * np.pi * check_positive(freq_hz, "freq_hz")
    z2 = 2.0 * check_positive(zeta, "zeta") * w
    Ts = check_positive(Ts, "Ts")
    P = np.array([w * w + z2 / Ts, -z2 / Ts])
    b = np.convolve([0.0, 1.0], np.convolve([1.0, -2.0, 1.0], P))
    a = np.array([1.0, -2.0 + Ts * Ts * w * w + Ts * z2, 1.0 - Ts * z2])
    return b, a


class QuadraticDrag(Effect):
    """Aerodynamic/viscous drag F = c·v·|v| (N), c in N·s²/m²: outside the diagnosis library."""

    def __init__(self, coefficient: float) -> None:
        self.coefficient = _finite(coefficient, "coefficient")

    def terms(self, ctx: StepContext) -> EffectTerms:
        v = ctx.v[ctx.axis]
        return EffectTerms(force=self.coefficient * v * ctx.ops.fabs(v))


class ActuatorHysteresis(Effect):
    """Hysteresis of the actuator force: F = h·s with a play-type hysteron s ∈ [−1, 1],

    s(k) = clip(s(k−1) + (u(k) − u(k−1))/width, −1, 1):

    when the commanded force reverses, the delivered force lags by up to h until the input
    has moved by ``width``.  Outside the diagnosis library.

    Parameters
    ----------
    level : float
        h (N).
    width : float
        Input change that saturates the hysteron (N), > 0.
    """

    n_states = 1

    def __init__(self, level: float, width: float) -> None:
        self.level = _finite(level, "level")
        self.width = check_positive(width, "width")

    def terms(self, ctx: StepContext) -> EffectTerms:
        return EffectTerms(force=self.level * ctx.state[0])

    def next_state(self, prev: StepContext, new: StepContext) -> Sequence[Any]:
        i, ops = new.axis, new.ops
        s = prev.state[0] + (new.u[i] - prev.u[i]) / self.width
        return [ops.fmin(ops.fmax(s, -1.0), 1.0)]
