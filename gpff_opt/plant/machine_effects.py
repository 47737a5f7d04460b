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
velocity of a second body relative to the axis, the last axis position and velocity offset) and :class:`ActuatorHysteresis` (a play-type hysteron).  The seam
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
    "ModeSampling",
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


class ModeSampling:
    """The exact sampling of a second body on a spring–damper driven by a sampled axis.

    Per kg of second body, the relative coordinate r = x − q obeys

        r̈ + 2ζω·ṙ + ω²·r = ẍ,

    and the reaction on the axis is −q̈ = −(ẍ − r̈).  A discrete effect knows the axis only at the
    samples; here its acceleration is taken as held at its mean over each sample, ā(k) =
    (v(k) − v(k−1))/Ts (exact for a free "zoh" mass under a held force), and r is integrated
    exactly: (r, ṙ)(k) = Φ (r, ṙ)(k−1) + Γ ā(k), Φ = exp([[0, 1], [−ω², −2ζω]]·Ts)
    (:func:`scipy.linalg.expm` for numbers; its closed form, ζ < 1, for CasADi symbols),
    Γ = (I − Φ)(1/ω², 0).  The reaction's exact mean over the sample is ā(k) − (ṙ(k) − ṙ(k−1))/Ts.

    Parameters
    ----------
    w : float or casadi.SX
        Natural frequency ω (rad/s), > 0.
    zeta : float or casadi.SX
        Damping ratio ζ (> 0; < 1 for symbols).
    Ts : float
        Sample time (s).
    ops : backend namespace, optional
        ``CASADI_OPS`` for symbolic ``w``/``zeta`` (closed-form Φ); None for numbers (expm).
    """

    def __init__(self, w: Any, zeta: Any, Ts: float, ops: Any = None) -> None:
        self.Ts = float(Ts)
        self.inv_w2 = 1.0 / (w * w)
        if ops is None:
            import scipy.linalg

            w, zeta = float(w), float(zeta)
            P = scipy.linalg.expm(np.array([[0.0, 1.0], [-w * w, -2.0 * zeta * w]]) * self.Ts)
            self.phi = tuple(float(v) for v in P.ravel())
        else:   # closed form of the same exponential (underdamped)
            sig, wd = zeta * w, w * ops.sqrt(1.0 - zeta * zeta)
            ex, c, sn = ops.exp(-sig * self.Ts), ops.cos(wd * self.Ts), ops.sin(wd * self.Ts)
            self.phi = (ex * (c + sig / wd * sn), ex * sn / wd, -w * w * ex * sn / wd, ex * (c - sig / wd * sn))
        p11, p12, p21, p22 = self.phi
        T = self.Ts
        #: Γ of the relative coordinate r = x − q under a held axis acceleration ā,
        #: (r, ṙ)(k) = Φ (r, ṙ)(k−1) + Γ ā(k): r̈ + 2ζω ṙ + ω² r = ā, Γ = (I − Φ)(1/ω², 0)
        self.gamma = ((1.0 - p11) * self.inv_w2, -p21 * self.inv_w2)
        #: fraction of m2·ā(k) the reaction carries within the sample (the rest follows from (r, ṙ)):
        #: 1 − Γ₂/Ts ≈ ζωTs + (ωTs)²/6
        self.inertia_fraction = 1.0 - self.gamma[1] / T

    def advance_relative(self, r: Any, rd: Any, acc: Any) -> tuple[Any, Any]:
        """(r(k), ṙ(k)) of r = x − q from (r(k−1), ṙ(k−1)) and the axis' mean acceleration ā(k)
        over [t_{k−1}, t_k] (m/s²), exact for ā held over the interval."""
        p11, p12, p21, p22 = self.phi
        return p11 * r + p12 * rd + self.gamma[0] * acc, p21 * r + p22 * rd + self.gamma[1] * acc

    def free_force(self, r: Any, rd: Any) -> Any:
        """The mean reaction per kg over the next interval from (r, ṙ) alone (ā = 0): −Δṙ/Ts."""
        p11, p12, p21, p22 = self.phi
        return -(p21 * r + (p22 - 1.0) * rd) / self.Ts


def mode_terms(ms: ModeSampling, m2: Any, ctx: StepContext) -> EffectTerms:
    """The terms of step k of a mode (:class:`FlexibleMode`): state (r(k−1), ṙ(k−1), y(k−2),
    D(k−2)) with r = x − q, ``ctx.x`` = x(k−1), ``ctx.v`` = v(k−1)."""
    # mean reaction over [t_{k−1}, t_k] = m2·(ā − Δṙ/Ts) = m2·free_force(r, ṙ) + m_a·ā(k), m_a =
    # m2·(1 − Γ₂/Ts), ā(k) = (v(k) − v(k−1))/Ts the plant's own mean acceleration (its mass acts with
    # exactly that).  The held part is the free term; m_a·ā(k) depends on the sample being computed:
    # m_a·(v̄(k) + D(k) − v(k−1))/Ts with v̄(k) = δy(k) the sample-mean velocity and D = v − δy — a
    # damping m_a/Ts on the plant's velocity (on a "delta" plant that is δy(k) itself; on a "zoh"
    # plant ẋ(t), whose mean over the sample is δy(k)) plus the held rest, D(k) predicted as
    # 2D(k−1) − D(k−2) (exactly 0 on a "delta" plant, ≈ Ts·ẍ/2 on a ZOH plant).  On a ZOH plant the
    # damping acts as a ramp along the sample (slope (m_a/Ts)·ẍ), which moves the sample by
    # −Ts²m_a ẍ/(12 m) against its held mean — accumulating to a position error ∝ ẋ that would swamp
    # the mode's slow (compliance) signature; the held (m_a/(6 Ts))·(D(k−1) − D(k−2)) ≈
    # (Ts m_a/12)·x⃛ cancels it to leading order (0 on a "delta" plant)
    i = ctx.axis
    y1 = ctx.x[i] - ctx.x0[i]
    r, rd, y2, D2 = ctx.state[0], ctx.state[1], ctx.state[2], ctx.state[3]
    T = ms.Ts
    ma = m2 * ms.inertia_fraction
    v1 = ctx.v[i]
    D1 = v1 - (y1 - y2) / T
    held = m2 * ms.free_force(r, rd) + ma * (2.0 * D1 - D2 - v1) / T + ma / (6.0 * T) * (D1 - D2)
    return EffectTerms(force=held, damping=ma / T)


def mode_next(ms: ModeSampling, prev: StepContext, new: StepContext) -> list:
    """The state after step k (:func:`mode_terms`)."""
    i = new.axis
    acc = (new.v[i] - prev.v[i]) / ms.Ts
    r, rd = ms.advance_relative(prev.state[0], prev.state[1], acc)
    y1 = prev.x[i] - prev.x0[i]
    return [r, rd, y1, prev.v[i] - (y1 - prev.state[2]) / ms.Ts]


class FlexibleMode(Effect):
    """A second body of mass m2 on a spring–damper (a flexible mode at ``freq_hz``).

    Physics: m₂ q̈ = k (x − q) + c (ẋ − q̇), k = m₂ω², c = 2ζω m₂; the reaction on the axis is
    −k (x − q) − c (ẋ − q̇) = −m₂ q̈.

    Discretisation (sample-timing convention of :mod:`gpff_opt.plant.axis`: a machine force of
    step k acts on [t_{k−1}, t_k), the interval ending at the new sample y(k)).  A discrete effect
    does not know the axis' path inside a sample; what is exact here (:class:`ModeSampling`):

    * the relative coordinate r = x − q (r̈ + 2ζω ṙ + ω² r = ẍ) integrated exactly (matrix
      exponential) under the axis' mean acceleration over each sample, ā(k) = (v(k) − v(k−1))/Ts —
      the acceleration the plant's own mass acts with ("zoh": v the continuous velocity; "delta":
      v = δy, ā = δ²y), so that at low frequency the reaction is exactly the inertia m₂·ā the
      rigid-body model would give and only the mode's own dynamics differ;
    * the reaction as its exact mean over the sample, m₂·(ā − Δṙ/Ts), acting in that sample (no
      lag): the free part from (r, ṙ) held, the small part m₂(1 − Γ₂/Ts)·ā(k) ≈ m₂(ζωTs +
      (ωTs)²/6)·ā(k) that depends on the sample being computed through a damping on the plant's
      velocity (exact on "delta"; on "zoh" with the velocity's offset from its sample mean
      predicted and the damping's ramp along the sample compensated, see :func:`mode_terms`).

    Against the exact ZOH of the continuous two-mass plant in a PD loop the mode's response is
    right to 0.1 %, 1.7 %, 5.9 % at ωTs = 0.1, 0.4, 0.75 (frequency response over 0.3–3 ω) and
    to 0.08 %, 1.0 %, 3.3 % (a slow move); the semi-implicit Euler with its reaction one sample
    late that this class used before missed by 5–58 % and 23–1450 % (``tests/test_flexible_mode.py``).
    A "tf" plant has no damping to carry the new-sample part: give a flexible mode there as part
    of the transfer function.  At low frequency the reaction is m₂·ā, so the rigid-body mass of
    the axis is ``AxisPlant.mass + m2``.

    Parameters
    ----------
    m2 : float
        Mass of the second body (kg).
    freq_hz : float
        Natural frequency f = ω/2π of the second body on its spring (Hz), > 0.
    zeta : float
        Damping ratio ζ, > 0.
    """

    n_states = 4   # [r(k) = x(k) − q(k), ṙ(k), y(k − 1), D(k − 1) = v(k − 1) − δy(k − 1)]

    def __init__(self, m2: float, freq_hz: float, zeta: float) -> None:
        self.m2 = _finite(m2, "m2")
        self.freq_hz = check_positive(freq_hz, "freq_hz")
        self.zeta = check_positive(zeta, "zeta")
        self._ms: dict = {}

    def sampling(self, Ts: float) -> ModeSampling:
        """The :class:`ModeSampling` of this mode at sample time ``Ts`` (cached)."""
        ms = self._ms.get(Ts)
        if ms is None:
            ms = self._ms[Ts] = ModeSampling(2.0 * np.pi * self.freq_hz, self.zeta, Ts)
        return ms

    def terms(self, ctx: StepContext) -> EffectTerms:
        return mode_terms(self.sampling(ctx.Ts), self.m2, ctx)

    def next_state(self, prev: StepContext, new: StepContext) -> Sequence[Any]:
        return mode_next(self.sampling(new.Ts), prev, new)

    def rest_state(self, axis: int, x0: Any, y0: Any, u0: Any) -> Sequence[Any]:
        # the second body rests where the axis rests (no static spring force)
        return [0.0, 0.0, y0[axis], 0.0]


def flexible_mode_filter(freq_hz: float, zeta: float, Ts: float, plant: str = "delta") -> tuple[np.ndarray, np.ndarray]:
    """Discrete filter (b, a) from the displacement y = x − ρ to the force of :class:`FlexibleMode`
    per kg of second body (m2 = 1 kg): its mean over [t_{k−1}, t_k], acted on in step k (the held
    part plus the damping part), from the effect's own arithmetic (:class:`ModeSampling`).

    With the axis' mean acceleration ā(k) over the sample, (r, ṙ)(k) = Φ (r, ṙ)(k−1) + Γ ā(k) and
    f̄ = ā − Δṙ/Ts:

        f̄ = [1 − (1 − q⁻¹)/Ts · (Γ₂ + (Φ₂₁Γ₁ − Φ₁₁Γ₂) q⁻¹) / det(I − Φ q⁻¹)] · ā.

    On a "delta" plant ā(k) = δ²y(k), and this is exact.  On a "zoh" plant ā(k) = (v(k) − v(k−1))/Ts
    of the continuous velocity, which the displacement alone does not give: here its second-order
    form (3δ²y(k) − δ²y(k−1))/2 (and without the effect's small velocity-based corrections).

    Parameters
    ----------
    freq_hz : float
        Natural frequency (Hz), > 0.
    zeta : float
        Damping ratio, > 0.
    Ts : float
        Sample time (s), > 0.
    plant : {"delta", "zoh"}
        The plant kind the mode acts on.

    Returns
    -------
    b, a : ndarray
        Ascending powers of q⁻¹, for :func:`scipy.signal.lfilter`.
    """
    if plant not in ("delta", "zoh"):
        raise InputError(f"plant: expected 'delta' or 'zoh', got {plant!r}")
    w = 2.0 * np.pi * check_positive(freq_hz, "freq_hz")
    ms = ModeSampling(w, check_positive(zeta, "zeta"), check_positive(Ts, "Ts"))
    p11, p12, p21, p22 = ms.phi
    g1, g2 = ms.gamma
    a = np.array([1.0, -(p11 + p22), p11 * p22 - p12 * p21])
    acc = np.array([1.0, -2.0, 1.0]) / Ts**2                       # ā from y: δ²y(k)
    if plant == "zoh":
        acc = np.convolve(acc, [1.5, -0.5])
    num = a - np.convolve([1.0, -1.0], [g2, p21 * g1 - p11 * g2]) / Ts
    return np.convolve(num, acc), a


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
