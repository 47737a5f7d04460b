"""The library of candidate unmodelled effects (and the recalibration of mass and damping).

Every candidate is a physical model of a force acting on the machine of one axis, with
few nonlinear parameters η (scanned on a grid, then refined: pitch, velocity scales, delay,
frequency) and linear coefficients β.  It provides

* ``screen(sig, η)`` — regressor columns w_j(η) of that force (N), built from the *model's*
  motion (its simulated position, velocity, acceleration and amplifier force for the trial's
  reference and feedforward — not from the measured closed-loop signals, which would bias
  least squares).  The exception are frictions of the own velocity (``changes_own_motion``):
  a machine that sticks moves unlike the friction-free model, so they are screened with the
  measured motion at k − 1, which the strictly proper S·G_F keeps uncorrelated with the noise
  innovation at k; their fit is the simulated model as for every candidate;
* a parameter vector p = [β, log η] for the nonlinear fit, with ``force(sig, p)`` and its
  Jacobian;
* ``apply(spec, p)``: the plant effect (:mod:`gpff_opt.plant.effects`,
  :mod:`gpff_opt.plant.machine_effects`) that reproduces it in the simulator;
* ``physical(p, cov)``: physical parameters with 95 % confidence half-widths (delta method).

Forces act as they are (issue #10): static forces (cogging A·sin(2πx/p + φ), a cable force
F_0 + k (x − x_m) + ½ k' (x − x_m)², friction) are absolute, not "relative to the start".  To
first order the residual of an axis is ε ≈ S·G_F·w (paper eq. (10) with a force on the
machine; S·G_F = S·G0/k without a computational delay), with the filter in its steady state for
w(0) — every trial starts at rest at the loop's static equilibrium, so a loop without integral
action shows the static error S·G_F(1)·w(0) and its settling transient, and a loop with integral
action shows nothing of a constant force.  Force-constant changes (ripple, gain, an extra delay)
act on the force the amplifier produces, after the model's computational delay
(:attr:`~gpff_opt.diagnosis.residual.AxisSignals.fa`).  Position and velocity forces are
evaluated one sample late (x(k−1), v(k−1)), as in :mod:`gpff_opt.plant.effects`.

Friction is sharp down to the data's velocity resolution (σ/max(Ts, 0.1 ms)); Stribeck friction is screened
as a nested increment over an accepted Coulomb friction (a test of nested models), with its
velocity from 1 mm/s.  Pitches are scanned up to 1.5 × the span of the start positions.

Like PySINDy's feature libraries, a library is a list of candidates; :func:`default_library`
builds the one used by default from the data's ranges of position and speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from scipy import signal

from ..errors import InputTypeError
from ..plant import effects as pe
from ..plant.effects import EffectTerms, FunctionEffect
from ..plant.machine_effects import (CableForce, CoggingForce, FlexibleMode, InputDelay, ModeSampling, SignedCoulomb,
                            StribeckFriction, flexible_mode_filter, mode_next, mode_terms)
from .residual import AxisSignals

__all__ = ["AxisSpec", "Candidate", "Recalibration", "library_context", "ForceConstantRippleCandidate", "CoggingCandidate",
           "CoulombCandidate", "StribeckCandidate", "AmplifierGainCandidate", "TimeDelayCandidate",
           "CableSlabCandidate", "PositionDependentMassCandidate", "FlexibleModeCandidate",
           "CrossAxisCouplingCandidate", "LibraryContext", "default_library"]

Z95 = 1.959963984540054


@dataclass
class AxisSpec:
    """Mutable description of one axis while a model is assembled (see :func:`Candidate.apply`)."""

    mass: float          # rigid-body mass (kg), including second bodies of flexible modes
    damping: float       # N·s/m
    gain: float          # force constant
    effects: list
    m2: float = 0.0      # mass held by flexible-mode second bodies


@dataclass
class LibraryContext:
    """Ranges of the data that set the scan grids."""

    Ts: float
    n_axes: int
    x_lo: np.ndarray      # (n_axes,) lowest position reached (m)
    x_hi: np.ndarray      # (n_axes,) highest position reached (m)
    v_max: np.ndarray     # (n_axes,) highest reference speed (m/s)
    stroke: np.ndarray | None = None   # (n_axes,) longest move within one trial (m)
    pitch_min: float = 5e-3
    pitch_max: float | None = None
    #: (n_axes,) steady-state gain of S·G_F (m/N): the static error per newton of a constant force
    #: (0 with integral action)
    static_gain: np.ndarray | None = None
    #: (n_axes,) smallest velocity the data resolve (m/s): sets the sharpest friction
    v_resolution: np.ndarray | None = None
    #: (n_axes,) span of the start positions (m)
    start_span: np.ndarray | None = None

    @property
    def span(self) -> np.ndarray:
        return np.maximum(self.x_hi - self.x_lo, 1e-6)

    #: (n_axes,) peak |S·G_F| over frequency (m/N), the scale static_gain is compared with
    peak_gain: np.ndarray | None = None
    #: (n_axes,) samples an input-delay *effect* lags behind the plant's own delay convention:
    #: 0 for the legacy δ plant (y(k) responds to u(k)), 1 for ZOH and transfer-function plants
    #: (y(k + 1) first sees u(k), and an effect's force acts one sample after it is formed),
    #: plus the axis' own computational delay (the effect replaces the delayed input)
    delay_offset: np.ndarray | None = None

    #: (n_axes,) whether the controller has a pole at z = 1 (its denominator vanishes at DC)
    controller_integrates: np.ndarray | None = None
    #: (n_axes,) plant kind of every axis ("delta", "zoh", "tf"; None: unknown, read as "delta")
    discretisation: tuple | None = None

    def integral_action(self, axis: int) -> bool:
        """Whether the loop of ``axis`` holds a constant force without a static error: the
        controller integrates, or |S·G_F(1)| is below 10⁻⁶ of its peak."""
        if self.controller_integrates is not None and bool(self.controller_integrates[axis]):
            return True
        if self.static_gain is None or self.peak_gain is None:
            return True
        return bool(abs(float(self.static_gain[axis])) < 1e-6 * float(self.peak_gain[axis]))

    def friction_v_min(self, axis: int) -> float:
        """Sharpest smoothing velocity of a friction candidate (m/s): the data's velocity
        resolution, at most 3e-3 × the peak speed."""
        vm = float(self.v_max[axis])
        if self.v_resolution is None:
            return 3e-3 * vm
        return float(min(max(float(self.v_resolution[axis]), 1e-7), 3e-3 * vm))


def _ci(value: float, grad: np.ndarray, cov: np.ndarray | None) -> float | None:
    if cov is None:
        return None
    var = float(grad @ cov @ grad)
    return Z95 * math.sqrt(var) if var >= 0 and math.isfinite(var) else None


class Candidate:
    """Base class of a candidate effect on ``axis`` (see the module docstring).

    Subclasses set ``name``, ``label``, ``n_lin``, ``nl_keys`` and implement
    :meth:`columns` (and :meth:`offset` for parts with a fixed coefficient), :meth:`apply`
    and :meth:`physical`.
    """

    name = "candidate"
    label = "candidate"
    family = ""
    n_lin = 0
    nl_keys: tuple = ()
    requires: tuple = ()
    replaces: tuple = ()
    #: accepted candidates screened with a free scale but fitted with a fixed one (delay)
    screen_scale = False

    def __init__(self, axis: int) -> None:
        self.axis = int(axis)

    # -- identification -------------------------------------------------------------------
    @property
    def key(self) -> str:
        return f"{self.name}[{self.axis}]"

    def __repr__(self) -> str:
        return f"{type(self).__name__}(axis={self.axis})"

    def grid(self) -> list[dict]:
        """Values of the nonlinear parameters to scan (``[{}]`` when there are none)."""
        return [{}]

    def multiplicity(self) -> float:
        """Effective number of independent hypotheses the scan tests (Bonferroni)."""
        return 1.0

    def refine_bounds(self, eta: dict) -> dict:
        """Bounds (lo, hi) of each nonlinear parameter for the refinement around ``eta``."""
        return {}

    # -- model ------------------------------------------------------------------------------
    def columns(self, sig: Sequence[AxisSignals], eta: dict) -> np.ndarray:
        """Regressor columns of w, shape (N, n_b, n_lin)."""
        raise NotImplementedError

    def offset(self, sig: Sequence[AxisSignals], eta: dict) -> np.ndarray | None:
        """Part of w with a fixed coefficient (None if there is none), shape (N, n_b)."""
        return None

    def screen(self, sig: Sequence[AxisSignals], eta: dict) -> np.ndarray:
        """Columns used to screen the candidate (the linear columns, or a freely scaled offset)."""
        if self.screen_scale:
            w = self.offset(sig, eta)
            if w is None:
                raise InputTypeError(f"{type(self).__name__}.screen: screen_scale is set, so offset() must "
                                     "return the offset's columns, shape (N, n_b); got None")
            return w[:, :, None]
        return self.columns(sig, eta)

    @property
    def n_screen(self) -> int:
        return 1 if self.screen_scale else self.n_lin

    @property
    def n_params(self) -> int:
        return self.n_lin + len(self.nl_keys)

    @property
    def param_names(self) -> tuple:
        return tuple(f"beta{j}" for j in range(self.n_lin)) + tuple(f"log_{k}" for k in self.nl_keys)

    def init_params(self, beta: np.ndarray, eta: dict) -> np.ndarray:
        return np.concatenate([np.asarray(beta, float).ravel()[:self.n_lin],
                               [math.log(eta[k]) for k in self.nl_keys]])

    def eta(self, p: np.ndarray) -> dict:
        return {k: math.exp(min(max(float(p[self.n_lin + j]), -60.0), 60.0)) for j, k in enumerate(self.nl_keys)}

    def force(self, sig: Sequence[AxisSignals], p: np.ndarray) -> np.ndarray:
        """w(p), shape (N, n_b)."""
        eta = self.eta(p)
        w = np.zeros(sig[self.axis].shape)
        if self.n_lin:
            w = w + self.columns(sig, eta) @ p[:self.n_lin]
        off = self.offset(sig, eta)
        if off is not None:
            w = w + off
        return w

    def jacobian(self, sig: Sequence[AxisSignals], p: np.ndarray) -> np.ndarray:
        """∂w/∂p, shape (N, n_b, n_params): analytic in β, central differences in log η."""
        eta = self.eta(p)
        parts = []
        if self.n_lin:
            parts.append(self.columns(sig, eta))
        for j in range(len(self.nl_keys)):
            h = 1e-4
            pp, pm = p.copy(), p.copy()
            pp[self.n_lin + j] += h
            pm[self.n_lin + j] -= h
            parts.append(((self.force(sig, pp) - self.force(sig, pm)) / (2 * h))[:, :, None])
        return np.concatenate(parts, axis=2)

    def apply(self, spec: AxisSpec, p: np.ndarray) -> None:
        """Add the effect with parameters p to the axis description."""
        raise NotImplementedError

    def apply_sym(self, spec: AxisSpec, th: Any) -> None:
        """Like :meth:`apply` with CasADi symbols ``th`` (for :class:`~gpff_opt.diagnosis.fastsim.CompiledSim`)."""
        raise NotImplementedError

    def physical(self, p: np.ndarray, cov: np.ndarray | None) -> tuple[dict, dict, dict]:
        """(parameters, 95 % CI half-widths, units) in physical terms."""
        raise NotImplementedError

    def bounds(self) -> dict:
        """Admissible range (lo, hi) of every nonlinear parameter (the fit is kept inside)."""
        return {}

    def plausible(self, p: np.ndarray) -> tuple[bool, str]:
        """Whether fitted parameters describe the physical effect (e.g. friction opposes
        motion); an implausible fit is a sign of a different, unmodelled effect."""
        return True, ""

    def clip(self, p: np.ndarray) -> np.ndarray:
        """p with its nonlinear parameters clipped into :meth:`bounds` (log scale)."""
        b = self.bounds()
        q = np.array(p, float)
        for j, k in enumerate(self.nl_keys):
            if k in b:
                lo, hi = b[k]
                q[self.n_lin + j] = min(max(q[self.n_lin + j], math.log(lo)), math.log(hi))
        return q

    def valid(self, p: np.ndarray) -> bool:
        """Whether p describes a simulatable effect."""
        return bool(np.all(np.isfinite(p)) and np.all(np.abs(p[self.n_lin:]) < 40.0))

    def separating_experiment(self, other: "Candidate") -> str:
        return _experiment(self, other)


# ------------------------------------------------------------------------------ recalibration
class Recalibration(Candidate):
    """Errors of the nominal mass and damping: w = ΔM·δ²y/k + Δd·δy/k (always fitted first)."""

    name = "mass_damping"
    label = "mass and damping recalibration"
    family = "recalibration"
    n_lin = 2

    def __init__(self, axis: int, damping: float | None = None) -> None:
        super().__init__(axis)
        #: nominal damping (N·s/m): the fit keeps the recalibrated damping ≥ 0 (the simulator
        #: clips a negative damping, so a step past zero would not be seen by the simulation)
        self.damping = None if damping is None else float(damping)

    def clip(self, p):
        q = np.array(p, float)
        if self.damping is not None and math.isfinite(self.damping):
            q[1] = max(q[1], -self.damping)
        return q

    def columns(self, sig, eta):
        s = sig[self.axis]
        return np.stack([s.a, s.v], axis=2)

    def apply(self, spec, p):
        spec.mass += float(p[0])
        spec.damping += float(p[1])

    def apply_sym(self, spec, th):
        spec.mass = spec.mass + th[0]
        spec.damping = spec.damping + th[1]

    def physical(self, p, cov):
        c = None if cov is None else cov
        return ({"delta_mass": float(p[0]), "delta_damping": float(p[1])},
                {"delta_mass": _ci(p[0], np.array([1.0, 0.0]), c), "delta_damping": _ci(p[1], np.array([0.0, 1.0]), c)},
                {"delta_mass": "kg", "delta_damping": "N·s/m"})

    def valid(self, p):
        return bool(np.all(np.isfinite(p)))


# ------------------------------------------------------------------------------ periodic in position
def _pitch_max(ctx: LibraryContext, axis: int) -> float:
    """Longest pitch scanned (m): ``ctx.pitch_max``, else 1.5 × the span of the start positions
    (a pitch up to there is resolved by the phase of the effect across the positions), at
    least half the span of all positions reached."""
    if ctx.pitch_max:
        return float(ctx.pitch_max)
    span = float(ctx.span[axis])
    if ctx.start_span is None:
        return 0.5 * span
    return max(0.5 * span, 1.5 * float(ctx.start_span[axis]))


def _pitch_grid(ctx: LibraryContext, axis: int) -> list[float]:
    span = float(ctx.span[axis])
    p_max = _pitch_max(ctx, axis)
    p_min = max(ctx.pitch_min, 10.0 * float(ctx.v_max[axis]) * ctx.Ts)
    if p_min >= p_max:
        return [p_max]
    k_lo, k_hi = 1.0 / p_max, 1.0 / p_min
    n = max(2, int(math.ceil((k_hi - k_lo) * 6.0 * span)) + 1)
    return list(1.0 / np.linspace(k_lo, k_hi, n))


class _Periodic(Candidate):
    n_lin = 2
    nl_keys = ("pitch",)
    family = "periodic"

    def __init__(self, axis: int, ctx: LibraryContext) -> None:
        super().__init__(axis)
        self.span = float(ctx.span[axis])
        self.stroke = float(ctx.stroke[axis]) if ctx.stroke is not None else 0.1 * self.span
        p_max = _pitch_max(ctx, axis)
        self.p_max = p_max
        p_min = max(ctx.pitch_min, 10.0 * float(ctx.v_max[axis]) * ctx.Ts)
        self.k_lo, self.k_hi = 1.0 / p_max, 1.0 / min(p_min, p_max)
        self._grid = _pitch_grid(ctx, axis)

    def bounds(self):
        return {"pitch": (0.8 / self.k_hi, 1.25 / self.k_lo)}

    def kappa_range(self) -> tuple[float, float, float]:
        """(κ_min, κ_max, coarse step) of the spatial-frequency scan (1/m)."""
        return self.k_lo, self.k_hi, 1.0 / (4.0 * max(self.stroke, 1e-6))

    def grid(self):
        return [{"pitch": p} for p in self._grid]

    def multiplicity(self):
        return max(1.0, (self.k_hi - self.k_lo) * self.span)

    def refine_bounds(self, eta):
        p = eta["pitch"]
        dk = 1.0 / (8.0 * self.span)
        k = 1.0 / p
        return {"pitch": (1.0 / (k + dk), 1.0 / max(k - dk, 1e-9))}

    def _amp_phase(self, p, cov):
        """Amplitude A = |(b₁, b₂)|, phase φ = atan2(b₂, b₁) and pitch (p[n_lin] is its log),
        each with its 95 % half-width (delta method with the full covariance ``cov``)."""
        n = self.n_params
        b1, b2 = float(p[0]), float(p[1])
        A = math.hypot(b1, b2)
        phi = math.atan2(b2, b1)
        gA = np.zeros(n)
        gP = np.zeros(n)
        gp = np.zeros(n)
        if A > 0:
            gA[:2] = [b1 / A, b2 / A]
            gP[:2] = [-b2 / A**2, b1 / A**2]
        pitch = math.exp(p[self.n_lin])
        gp[self.n_lin] = pitch
        return A, phi, pitch, _ci(A, gA, cov), _ci(phi, gP, cov), _ci(pitch, gp, cov)


class ForceConstantRippleCandidate(_Periodic):
    """Force-constant ripple k(x) = k0·(1 + A sin(2πx/pitch + φ)) (paper Section IV-C) on the
    force the amplifier produces, including a static force f_h it holds that the model does not
    know (an offset force, held by integral action or by a static error):

        w = −(b_s sin θ + b_c cos θ)·(f_a + f_h),   θ = 2π x(k−1)/pitch,

    with f_a the model's amplifier force (after its computational delay); p = (b_s, b_c, f_h,
    log pitch).  The held part −(b_s sin θ + b_c cos θ)·f_h has the cogging form at the ripple's
    pitch and phase; left out, it bends the ripple's pitch and phase (2.4 % on independent machine
    600110, PI-lead holding a 0.54 N offset force).

    The screen is the ripple on the amplifier force alone (columns −sin θ·f_a, −cos θ·f_a, f_h = 0:
    the cogging candidate keeps the cogging form, so a machine with cogging alone is named
    cogging); the nonlinear fit starts there with f_h = 0.

    f_h is a nested parameter (:attr:`fit_held_force`): the selection fits the ripple with f_h
    pinned at 0 (the three-parameter ripple on the amplifier force) and keeps f_h free only where
    freeing it lowers the whitened SSE significantly (:func:`~gpff_opt.diagnosis.selection.held_force_test`).
    A free f_h on a machine that holds no force is one more direction of the fit that takes up
    what else is missing (a small delay beside the ripple: independent machine 600231).
    ``holding_force`` = f_h (N, the force the amplifier holds, −F_offset).
    """

    name = "force_constant_ripple"
    label = "force-constant ripple"
    n_lin = 3

    def __init__(self, axis: int, ctx: LibraryContext) -> None:
        super().__init__(axis, ctx)
        #: largest |f_a| (N) of the signals the columns were built from: the scale of the
        #: amplifier force a held force is compared with (see :meth:`plausible`)
        self.fa_peak = 0.0
        #: whether f_h (p[2]) is a free parameter; pinned (False), the fit keeps f_h = 0 exactly
        #: (:meth:`clip`, a zero Jacobian column, and :meth:`force` ignores p[2])
        self.fit_held_force = True

    @property
    def n_screen(self) -> int:
        return 2

    def clip(self, p):
        """p with the pitch clipped into :meth:`bounds`, and f_h = 0 while it is pinned."""
        q = super().clip(p)
        if not self.fit_held_force:
            q[2] = 0.0
        return q

    @property
    def param_names(self) -> tuple:
        return ("b_sin", "b_cos", "holding_force", "log_pitch")

    def columns(self, sig, eta):
        """∂w/∂(b_s, b_c) at f_h = 0 (N, n_b, 2): the ripple on the amplifier force alone."""
        s = sig[self.axis]
        self.fa_peak = max(self.fa_peak, float(np.max(np.abs(s.fa))) if s.fa.size else 0.0)
        th = 2.0 * np.pi * s.xl / eta["pitch"]
        return np.stack([-np.sin(th) * s.fa, -np.cos(th) * s.fa], axis=2)

    def init_params(self, beta, eta):
        """The screen's (b_s, b_c) at pitch η, with no held force: (b_s, b_c, 0, log pitch)."""
        beta = np.asarray(beta, float).ravel()
        return np.array([beta[0], beta[1], 0.0, math.log(eta["pitch"])])

    def force(self, sig, p):
        s = sig[self.axis]
        th = 2.0 * np.pi * s.xl / math.exp(min(max(float(p[3]), -60.0), 60.0))
        fh = float(p[2]) if self.fit_held_force else 0.0
        return -(p[0] * np.sin(th) + p[1] * np.cos(th)) * (s.fa + fh)

    def jacobian(self, sig, p):
        """∂w/∂p (N, n_b, 4), analytic: w = −A sin(θ + φ)·(f_a + f_h), θ = 2π x/e^{p₃}."""
        s = sig[self.axis]
        th = 2.0 * np.pi * s.xl / math.exp(min(max(float(p[3]), -60.0), 60.0))
        sn, cs = np.sin(th), np.cos(th)
        g = p[0] * sn + p[1] * cs
        ft = s.fa + (float(p[2]) if self.fit_held_force else 0.0)
        # ∂θ/∂(log pitch) = −θ
        dth = -(p[0] * cs - p[1] * sn) * ft * (-th)
        # f_h pinned: no direction of the fit (its column is zero)
        return np.stack([-sn * ft, -cs * ft, -g if self.fit_held_force else np.zeros_like(g), dth], axis=2)

    def apply(self, spec, p):
        A, phi = math.hypot(p[0], p[1]), math.atan2(p[1], p[0])
        pitch = math.exp(p[3])
        spec.effects.append(pe.ForceConstantRipple(min(A, 0.95), pitch, phi))
        if p[2] != 0.0:
            # the ripple on the held force: w = −(b_s sin θ + b_c cos θ)·f_h, a force on the machine
            spec.effects.append(CoggingForce(-float(p[0] * p[2]), -float(p[1] * p[2]), pitch))

    def apply_sym(self, spec, th):
        import casadi as ca

        i = self.axis
        w = 2.0 * np.pi / ca.exp(th[3])

        def terms(ctx):
            x, o = ctx.x[i], ctx.ops
            g = th[0] * o.sin(w * x) + th[1] * o.cos(w * x)
            return EffectTerms(gain=g, force=-g * th[2])

        spec.effects.append(FunctionEffect(terms))

    def valid(self, p):
        return bool(np.all(np.isfinite(p)) and math.hypot(p[0], p[1]) < 0.95 and abs(p[3]) < 40.0)

    def plausible(self, p):
        A = math.hypot(p[0], p[1])
        if not A < 0.5:
            return False, f"ripple amplitude {A:.2f} is not a ripple"
        fh = float(p[2])
        if self.fa_peak > 0 and not abs(fh) <= self.fa_peak:
            # A·f_h is then a cogging force carried by a vanishing ripple (a machine with cogging
            # alone fits A → 0, f_h → ∞): a held force larger than every force the amplifier
            # produces in the trials is not what the ripple acts on
            return False, (f"a ripple of {A:.2g} on a held force of {fh:.3g} N (above the peak amplifier force "
                           f"{self.fa_peak:.3g} N) is a position-periodic force, not a ripple")
        return True, ""

    def physical(self, p, cov):
        A, phi, pitch, cA, cP, cp = self._amp_phase(p, cov)
        g = np.zeros(self.n_params)
        g[2] = 1.0
        return ({"amplitude": A, "pitch": pitch, "phase": phi, "holding_force": float(p[2])},
                # pinned at 0, f_h is not fitted: no interval
                {"amplitude": cA, "pitch": cp, "phase": cP,
                 "holding_force": _ci(float(p[2]), g, cov) if self.fit_held_force else None},
                {"amplitude": "relative", "pitch": "m", "phase": "rad", "holding_force": "N"})


class CoggingCandidate(_Periodic):
    """Cogging force A_c sin(2πx/pitch + φ) relative to the start position:
    w = (b_s (sin θ − sin θ₀) + b_c (cos θ − cos θ₀))/k."""

    name = "cogging"
    label = "cogging force"

    def columns(self, sig, eta):
        s = sig[self.axis]
        th = 2.0 * np.pi * s.xl / eta["pitch"]
        return np.stack([np.sin(th), np.cos(th)], axis=2)

    def apply(self, spec, p):
        spec.effects.append(CoggingForce(float(p[0]), float(p[1]), math.exp(p[2])))

    def apply_sym(self, spec, th):
        import casadi as ca

        i = self.axis
        w = 2.0 * np.pi / ca.exp(th[2])

        def terms(ctx):
            x, o = ctx.x[i], ctx.ops
            return EffectTerms(force=th[0] * o.sin(w * x) + th[1] * o.cos(w * x))

        spec.effects.append(FunctionEffect(terms))

    def physical(self, p, cov):
        A, phi, pitch, cA, cP, cp = self._amp_phase(p, cov)
        return ({"amplitude": A, "pitch": pitch, "phase": phi}, {"amplitude": cA, "pitch": cp, "phase": cP},
                {"amplitude": "N", "pitch": "m", "phase": "rad"})


# ------------------------------------------------------------------------------ friction
class CoulombCandidate(Candidate):
    """Coulomb friction F_c·tanh(v/v_eps) acting on the machine: w = F_c·tanh(v(k−1)/v_eps).

    The smoothing velocity is scanned from the data's velocity resolution
    (:meth:`LibraryContext.friction_v_min`: real friction is sharp down to what the encoder
    resolves) to a tenth of the peak speed, a factor of about 2 apart."""

    name = "coulomb_friction"
    label = "Coulomb friction"
    family = "friction"
    n_lin = 1
    nl_keys = ("v_eps",)
    #: a sharp friction changes the motion it is a function of: near v = 0 it acts as a damping
    #: F_c/v_eps far above the controller's (the machine sticks), so neither the model's
    #: friction-free velocity nor the rigid-body loop describe its effect.  Screened with the
    #: measured motion (:func:`~gpff_opt.diagnosis.selection.measured_signals`); fitted with the
    #: simulation's own (forward-difference) Jacobian (:func:`~.selection.gauss_newton`)
    changes_own_motion = True

    def __init__(self, axis: int, ctx: LibraryContext) -> None:
        super().__init__(axis)
        vm = float(ctx.v_max[axis])
        self.v_lo = ctx.friction_v_min(axis)
        self.v_hi = 0.3 * vm
        n = max(6, int(math.ceil(math.log2(0.1 * vm / self.v_lo))) + 1)
        self._grid = list(np.geomspace(self.v_lo, 0.1 * vm, n))

    def bounds(self):
        return {"v_eps": (0.5 * self.v_lo, self.v_hi)}

    def plausible(self, p):
        return (bool(p[0] > 0), "" if p[0] > 0 else "negative friction level (it would push along the motion)")

    def grid(self):
        return [{"v_eps": v} for v in self._grid]

    def multiplicity(self):
        return 2.0

    def refine_bounds(self, eta):
        return {"v_eps": (max(0.5 * self.v_lo, eta["v_eps"] / 2.0), eta["v_eps"] * 2.0)}

    def columns(self, sig, eta):
        s = sig[self.axis]
        return np.tanh(s.vl / eta["v_eps"])[:, :, None]

    def apply(self, spec, p):
        spec.effects.append(SignedCoulomb(float(p[0]), max(math.exp(p[1]), 0.5 * self.v_lo)))

    def apply_sym(self, spec, th):
        import casadi as ca

        i, ve = self.axis, ca.fmax(ca.exp(th[1]), 0.5 * self.v_lo)
        # a friction of the own velocity: integrated along the sample on "zoh" plants (Effect.friction)
        spec.effects.append(FunctionEffect(lambda ctx: EffectTerms(force=th[0] * ctx.ops.tanh(ctx.v[i] / ve)),
                                           friction_fn=lambda v, o: th[0] * o.tanh(v / ve),
                                           mean_fn=lambda v0, v1, o: th[0] * pe.tanh_path_mean(v0, v1, ve, o)))

    def physical(self, p, cov):
        ve = math.exp(p[1])
        return ({"level": float(p[0]), "v_eps": ve},
                {"level": _ci(p[0], np.array([1.0, 0.0]), cov), "v_eps": _ci(ve, np.array([0.0, ve]), cov)},
                {"level": "N", "v_eps": "m/s"})


class StribeckCandidate(Candidate):
    """Stribeck friction (F_c + (F_s − F_c)·exp(−(v/v_s)²))·tanh(v/v_eps); refines an
    accepted Coulomb friction (requires it, replaces it).

    Coulomb against Stribeck is a test of nested models: the candidate is screened by its
    *increment* over the fitted Coulomb friction, the column exp(−(v/v_s)²)·tanh(v/v_eps)
    with the Coulomb level and v_eps in the current model's Jacobian (v_eps not when the Coulomb
    fit holds it at its bound: a sharper friction is the Coulomb model's stand-in for a peak it
    cannot describe, 600138), so its Wald test, share and withheld score are those of the extra
    Stribeck term alone (Bonferroni over the v_s grid, which starts at 1 mm/s).  Accepted only with a static friction above the Coulomb
    level (F_s > F_c)."""

    name = "stribeck_friction"
    label = "Stribeck friction"
    family = "friction"
    n_lin = 2
    nl_keys = ("v_eps", "v_stribeck")
    requires = ("coulomb_friction",)
    replaces = ("coulomb_friction",)
    #: screened as the increment over the accepted Coulomb friction (kept in the design)
    nested = True
    n_screen_nl = 1
    #: screened with the measured motion and fitted as :class:`CoulombCandidate`
    changes_own_motion = True

    def __init__(self, axis: int, ctx: LibraryContext) -> None:
        super().__init__(axis)
        vm = float(ctx.v_max[axis])
        self.v_lo = ctx.friction_v_min(axis)
        vs_lo = min(1e-3, 0.03 * vm)
        n = max(8, int(math.ceil(math.log(0.6 * vm / vs_lo) / math.log(1.6))) + 1)
        self._vs = list(np.geomspace(vs_lo, 0.6 * vm, n))
        self.vs_lo = vs_lo
        self.v_eps0 = 0.01 * vm
        self.level0 = 0.0
        self.vm = vm

    @property
    def n_screen(self) -> int:
        return 1

    def bounds(self):
        return {"v_eps": (0.5 * self.v_lo, 0.3 * self.vm), "v_stribeck": (0.3 * self.vs_lo, self.vm)}

    #: smallest Stribeck peak (F_s − F_c)/F_c that is reported as one.  Below it the "peak" is
    #: the fit taking up what else is left: on independent machines sampled at 2–3 kHz, sharp
    #: Coulomb friction (which reverses within a sample) gave peaks of 0.5–1 % at v_s far above
    #: any real Stribeck velocity; measured Stribeck peaks are tens of per cent.
    min_peak = 0.05

    def plausible(self, p):
        if not (p[0] > 0 and p[1] > 0):
            return False, ("negative Coulomb friction level" if p[0] <= 0 else
                           "static friction below the Coulomb level (not a Stribeck peak)")
        if p[1] < self.min_peak * p[0]:
            return False, (f"a Stribeck peak of {100 * p[1] / p[0]:.2g} % of the Coulomb level is below the "
                           f"{100 * self.min_peak:.0f} % that tells Stribeck from Coulomb friction")
        return True, ""

    def set_from(self, coulomb_params: np.ndarray) -> None:
        self.level0 = float(coulomb_params[0])
        self.v_eps0 = math.exp(coulomb_params[1])

    def grid(self):
        return [{"v_eps": self.v_eps0, "v_stribeck": v} for v in self._vs]

    def multiplicity(self):
        return max(2.0, 0.5 * len(self._vs))

    def refine_bounds(self, eta):
        return {"v_stribeck": (eta["v_stribeck"] / 1.6, eta["v_stribeck"] * 1.6)}

    def screen(self, sig, eta):
        s = sig[self.axis]
        return (np.exp(-(s.vl / eta["v_stribeck"]) ** 2) * np.tanh(s.vl / eta["v_eps"]))[:, :, None]

    def init_params(self, beta, eta):
        b = np.asarray(beta, float).ravel()
        return np.array([self.level0, float(b[0]) if b.size else 0.0, math.log(eta["v_eps"]),
                         math.log(eta["v_stribeck"])])

    def columns(self, sig, eta):
        s = sig[self.axis]
        t = np.tanh(s.vl / eta["v_eps"])
        return np.stack([t, np.exp(-(s.vl / eta["v_stribeck"]) ** 2) * t], axis=2)

    def apply(self, spec, p):
        spec.effects.append(StribeckFriction(float(p[0]), float(p[1]), math.exp(p[3]),
                                             max(math.exp(p[2]), 0.5 * self.v_lo)))

    def apply_sym(self, spec, th):
        import casadi as ca

        i, ve, vs = self.axis, ca.fmax(ca.exp(th[2]), 0.5 * self.v_lo), ca.exp(th[3])

        def terms(ctx):
            v, o = ctx.v[i], ctx.ops
            return EffectTerms(force=(th[0] + th[1] * o.exp(-(v / vs) ** 2)) * o.tanh(v / ve))

        spec.effects.append(FunctionEffect(
            terms, friction_fn=lambda v, o: (th[0] + th[1] * o.exp(-(v / vs) ** 2)) * o.tanh(v / ve),
            mean_fn=lambda v0, v1, o: pe.stribeck_path_mean(v0, v1, th[0], th[1], vs, ve, o)))

    def physical(self, p, cov):
        ve, vs = math.exp(p[2]), math.exp(p[3])
        fs = float(p[0] + p[1])
        return ({"coulomb": float(p[0]), "static": fs, "v_stribeck": vs, "v_eps": ve},
                {"coulomb": _ci(p[0], np.array([1.0, 0, 0, 0]), cov), "static": _ci(fs, np.array([1.0, 1.0, 0, 0]), cov),
                 "v_stribeck": _ci(vs, np.array([0, 0, 0, vs]), cov), "v_eps": _ci(ve, np.array([0, 0, ve, 0]), cov)},
                {"coulomb": "N", "static": "N", "v_stribeck": "m/s", "v_eps": "m/s"})


# ------------------------------------------------------------------------------ actuator
class AmplifierGainCandidate(Candidate):
    """Amplifier / force-constant gain error k = k0·(1 + g): w = −g·u.

    On closed-loop position data it is indistinguishable from a common relative change of
    mass and damping (G = k/(m δ² + d δ)); the selection reports it as aliased with the
    recalibration."""

    name = "amplifier_gain"
    label = "amplifier gain"
    family = "gain"
    n_lin = 1
    #: reported aliased with the recalibration when ≥ 99 % of its column lies in the model's span
    aliases_model = True

    def columns(self, sig, eta):
        return (-sig[self.axis].fa)[:, :, None]

    def apply(self, spec, p):
        spec.gain *= 1.0 + float(p[0])

    def apply_sym(self, spec, th):
        spec.gain = spec.gain * (1.0 + th[0])

    def valid(self, p):
        return bool(np.isfinite(p[0]) and p[0] > -0.9)

    def physical(self, p, cov):
        return ({"relative_gain": float(p[0])}, {"relative_gain": _ci(p[0], np.array([1.0]), cov)},
                {"relative_gain": "relative"})


def _delayed(u: np.ndarray, tau: float) -> np.ndarray:
    """u(k − τ), linear interpolation between whole-sample delays; before k = 0 u holds u(0)
    (the machine rests at its equilibrium)."""
    n = int(math.floor(tau))
    al = tau - n
    N = u.shape[0]

    def sh(m):
        out = np.empty_like(u)
        out[:min(m, N)] = u[:1]
        if m < N:
            out[m:] = u[:N - m]
        return out

    return (1.0 - al) * sh(n) + al * sh(n + 1)


class TimeDelayCandidate(Candidate):
    """Input delay τ (samples): the actuator acts with u(k − τ); w = u − u(k − τ).

    No free coefficient in the fit (a delay has none); screened with a free scale."""

    name = "time_delay"
    label = "time delay"
    family = "delay"
    n_lin = 0
    nl_keys = ("delay",)
    screen_scale = True

    def __init__(self, axis: int, ctx: LibraryContext) -> None:
        super().__init__(axis)
        self.Ts = ctx.Ts
        self._grid = [0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0]
        #: the effect is simulated with τ + offset samples so that τ is the extra delay of the
        #: amplifier force (see :attr:`LibraryContext.delay_offset`)
        self.lag_offset = 0.0 if ctx.delay_offset is None else float(ctx.delay_offset[axis])

    def grid(self):
        return [{"delay": d} for d in self._grid]

    def bounds(self):
        return {"delay": (0.02, self.n_max - 1.0 - self.lag_offset)}

    def multiplicity(self):
        return 3.0

    def refine_bounds(self, eta):
        return {"delay": (eta["delay"] / 1.5, eta["delay"] * 1.5)}

    def offset(self, sig, eta):
        fa = sig[self.axis].fa
        return fa - _delayed(fa, eta["delay"])

    def init_params(self, beta, eta):
        c = float(np.asarray(beta).ravel()[0]) if np.size(beta) else 1.0
        tau = eta["delay"] * c if c > 0 else eta["delay"]
        return np.array([math.log(min(max(tau, 0.05), 50.0))])

    def apply(self, spec, p):
        spec.effects.append(InputDelay(math.exp(p[0]) + self.lag_offset, spec.gain))

    #: buffer length of the compiled delay (samples)
    n_max = 10

    def apply_sym(self, spec, th):
        import casadi as ca

        i, nm = self.axis, self.n_max
        tau = ca.fmin(ca.exp(th[0]) + self.lag_offset, nm - 1.0)
        w = [ca.fmax(0.0, 1.0 - ca.fabs(tau - j)) for j in range(nm + 1)]

        def terms(ctx):
            s = ctx.state
            # the amplifier (with any gain term, e.g. a ripple) acts on the delayed input
            return EffectTerms(input_weight=w[0], input_past=sum(w[j] * s[j - 1] for j in range(1, nm + 1)))

        def nxt(prev, new):
            return [new.u[i]] + list(prev.state)[:-1]

        def rest(axis, x0, y0, u0):
            # at rest every buffered input is the rest input u0 (as :class:`InputDelay`): with an
            # empty buffer the amplifier would hold no force at rest, so a static force (cogging,
            # cable, an offset) had no equilibrium in a loop without integral action
            return [u0[axis]] * nm

        spec.effects.append(FunctionEffect(terms, nm, nxt, rest))

    def valid(self, p):
        return bool(np.isfinite(p[0]) and math.exp(p[0]) < 200)

    def physical(self, p, cov):
        tau = math.exp(p[0])
        ci = _ci(tau, np.array([tau]), cov)
        return ({"delay": tau * self.Ts, "delay_samples": tau},
                {"delay": None if ci is None else ci * self.Ts, "delay_samples": ci},
                {"delay": "s", "delay_samples": "samples"})


# ------------------------------------------------------------------------------ mechanics
class CableSlabCandidate(Candidate):
    """Cable-slab force with position-dependent stiffness k(x) = k_mid + k_slope (x − x_mid), as
    it acts on the machine: F = k_mid (x − x_mid) + ½ k_slope (x − x_mid)² (+ F_0, a constant
    pre-load, for a loop without integral action: there a constant force shows as a static
    error; with integral action it is held and leaves no trace, so it is no column)."""

    name = "cable_slab"
    label = "cable-slab stiffness"
    family = "stiffness"
    n_lin = 2

    def __init__(self, axis: int, ctx: LibraryContext) -> None:
        super().__init__(axis)
        self.x_mid = float(0.5 * (ctx.x_lo[axis] + ctx.x_hi[axis]))
        self.preload = not ctx.integral_action(axis)
        self.n_lin = 3 if self.preload else 2

    def columns(self, sig, eta):
        s = sig[self.axis]
        d = s.xl - self.x_mid
        cols = [d, 0.5 * d * d] + ([np.ones_like(d)] if self.preload else [])
        return np.stack(cols, axis=2)

    def apply(self, spec, p):
        spec.effects.append(CableForce(float(p[0]), float(p[1]), self.x_mid, float(p[2]) if self.preload else 0.0))

    def apply_sym(self, spec, th):
        i, xm, pre = self.axis, self.x_mid, self.preload

        def terms(ctx):
            dx = ctx.x[i] - xm
            return EffectTerms(force=th[0] * dx + 0.5 * th[1] * dx * dx + (th[2] if pre else 0.0))

        spec.effects.append(FunctionEffect(terms))

    def physical(self, p, cov):
        g = np.zeros((3, p.size))
        for j in range(min(3, p.size)):
            g[j, j] = 1.0
        out = ({"k_mid": float(p[0]), "k_slope": float(p[1]), "x_mid": self.x_mid},
               {"k_mid": _ci(p[0], g[0], cov), "k_slope": _ci(p[1], g[1], cov), "x_mid": None},
               {"k_mid": "N/m", "k_slope": "N/m²", "x_mid": "m"})
        if self.preload:
            out[0]["preload"] = float(p[2])
            out[1]["preload"] = _ci(p[2], g[2], cov)
            out[2]["preload"] = "N"
        return out


class PositionDependentMassCandidate(Candidate):
    """Mass varying with the position of axis ``of_axis``: m(x) = m·(1 + c₁ξ + c₂ξ²),
    ξ = (x − x_mid)/half_range; w = m (c₁ ξ + c₂ ξ²)·δ²y/k."""

    name = "position_dependent_mass"
    label = "position-dependent mass"
    family = "mass"
    n_lin = 2

    def __init__(self, axis: int, ctx: LibraryContext, of_axis: int | None = None) -> None:
        super().__init__(axis)
        self.of_axis = axis if of_axis is None else int(of_axis)
        j = self.of_axis
        self.x_mid = float(0.5 * (ctx.x_lo[j] + ctx.x_hi[j]))
        self.half = float(max(0.5 * (ctx.x_hi[j] - ctx.x_lo[j]), 1e-6))

    @property
    def key(self):
        return f"{self.name}[{self.axis}]" if self.of_axis == self.axis else f"{self.name}[{self.axis}<-{self.of_axis}]"

    def columns(self, sig, eta):
        s = sig[self.axis]
        xi = (sig[self.of_axis].xl - self.x_mid) / self.half
        return np.stack([s.m * xi * s.a, s.m * xi * xi * s.a], axis=2)

    def apply(self, spec, p):
        h = self.half
        spec.effects.append(pe.PositionDependentMass(pe.Polynomial([0.0, float(p[0]) / h, float(p[1]) / h**2],
                                                                   center=self.x_mid),
                                                     of_axis=None if self.of_axis == self.axis else self.of_axis))

    def apply_sym(self, spec, th):
        j, xm, h = self.of_axis, self.x_mid, self.half

        def terms(ctx):
            xi = (ctx.x[j] - xm) / h
            return EffectTerms(mass=th[0] * xi + th[1] * xi * xi)

        spec.effects.append(FunctionEffect(terms))

    def plausible(self, p):
        xi = np.linspace(-1.0, 1.0, 41)
        ok = bool(np.min(1.0 + p[0] * xi + p[1] * xi * xi) > 0.2)
        return ok, "" if ok else "the mass would drop below 20 % of its value"

    def physical(self, p, cov):
        return ({"slope": float(p[0]), "curvature": float(p[1]), "center": self.x_mid, "half_range": self.half,
                 "of_axis": self.of_axis},
                {"slope": _ci(p[0], np.array([1.0, 0.0]), cov), "curvature": _ci(p[1], np.array([0.0, 1.0]), cov),
                 "center": None, "half_range": None, "of_axis": None},
                {"slope": "relative per half range", "curvature": "relative per half range²", "center": "m",
                 "half_range": "m", "of_axis": ""})


class FlexibleModeCandidate(Candidate):
    """A flexible mode: a second body m2 on a spring–damper at f Hz, damping ratio ζ.

    With the rigid-body mass kept (the recalibrated mass includes m2), the column is
    w = m2·(F_unit(f, ζ) − δ²y)/k with F_unit the second body's mean reaction per kg over each
    sample, exactly as :class:`~gpff_opt.plant.machine_effects.FlexibleMode` applies it
    (:func:`~gpff_opt.plant.machine_effects.flexible_mode_filter`); ``apply_sym`` runs the same
    arithmetic (:class:`~gpff_opt.plant.machine_effects.ModeSampling`) with symbolic f, ζ."""

    name = "flexible_mode"
    label = "flexible mode"
    family = "dynamics"
    n_lin = 1
    nl_keys = ("freq_hz", "zeta")

    def __init__(self, axis: int, ctx: LibraryContext) -> None:
        super().__init__(axis)
        self.Ts = ctx.Ts
        self.f_lo, self.f_hi = 0.02 / ctx.Ts, 0.15 / ctx.Ts
        self._f = list(np.geomspace(self.f_lo, self.f_hi, 14))
        self._z = [0.02, 0.05, 0.12]
        kinds = ctx.discretisation
        self._zoh = kinds is not None and kinds[axis] != "delta"

    def grid(self):
        return [{"freq_hz": f, "zeta": z} for f in self._f for z in self._z]

    def bounds(self):
        return {"freq_hz": (0.5 * self.f_lo, 1.1 / (2 * np.pi * self.Ts)), "zeta": (0.003, 0.45)}

    def multiplicity(self):
        return 10.0

    def refine_bounds(self, eta):
        r = (self.f_hi / self.f_lo) ** (1.0 / 13.0)
        return {"freq_hz": (eta["freq_hz"] / r, eta["freq_hz"] * r),
                "zeta": (max(0.005, eta["zeta"] / 2.0), min(0.7, eta["zeta"] * 2.0))}

    def columns(self, sig, eta):
        s = sig[self.axis]
        b, a = flexible_mode_filter(eta["freq_hz"], eta["zeta"], self.Ts, "zoh" if self._zoh else "delta")
        F = signal.lfilter(b, a, s.y - s.y[:1], axis=0)      # the second body at rest at k = 0
        # minus what the mass m2 did in the rigid plant, as the force held over each sample: m2·δ²y(k)
        # on a "delta" plant; on a ZOH plant m2 times the mean acceleration over [t_{k−1}, t_k]
        # (2δ²y/(1 + q⁻¹) exactly; (3δ²y(k) − δ²y(k−1))/2 to second order, without the pole at
        # q = −1) — δ²y(k) is centred half a sample earlier, and that lag of the large m2·ẍ would
        # swamp the mode's own slow signature (its compliance)
        acc = 1.5 * s.a - 0.5 * s.al if self._zoh else s.a
        return (F - acc)[:, :, None]

    def apply(self, spec, p):
        m2 = float(p[0])
        spec.m2 += m2
        spec.effects.append(FlexibleMode(m2, math.exp(p[1]), math.exp(p[2])))

    def apply_sym(self, spec, th):
        # the arithmetic of FlexibleMode (ModeSampling, closed-form Φ for the symbolic f, ζ)
        m2 = th[0]
        ms = ModeSampling(2.0 * np.pi * pe.CASADI_OPS.exp(th[1]), pe.CASADI_OPS.exp(th[2]), self.Ts, pe.CASADI_OPS)
        spec.m2 = spec.m2 + m2

        def terms(ctx):
            return mode_terms(ms, m2, ctx)

        def nxt(prev, new):
            return mode_next(ms, prev, new)

        def rest(axis, x0, y0, u0):         # the second body rests with the machine
            return [0.0, 0.0, y0[axis], 0.0]

        spec.effects.append(FunctionEffect(terms, FlexibleMode.n_states, nxt, rest))

    def valid(self, p):
        return bool(np.all(np.isfinite(p)) and p[0] > 0 and 2 * math.pi * math.exp(p[1]) * self.Ts < 1.2 and math.exp(p[2]) < 0.5)

    def plausible(self, p):
        if not p[0] > 0:
            return False, "negative modal mass"
        # a damping ratio at the lower end of its range is a resonance sharper than any the
        # data resolve: the fit is using the mode for something else (at low sampling rates,
        # forces that change within a sample)
        z_lo = self.bounds()["zeta"][0]
        if math.exp(p[2]) <= 1.05 * z_lo:
            return False, f"damping ratio at the bound of its range ({z_lo:g}): not a resolved mode"
        return True, ""

    def bound_reference(self, p):
        """Where :meth:`plausible` rejects a damping ratio at its bound: the same mode with the
        central damping ratio of the scan grid, to test whether the data prefer the bound at all
        (the selection keeps the mode when they do not: its damping is then not resolved)."""
        if not p[0] > 0 or math.exp(p[2]) > 1.05 * self.bounds()["zeta"][0]:
            return None
        return {"freq_hz": math.exp(p[1]), "zeta": float(np.exp(np.mean(np.log(self._z))))}

    def physical(self, p, cov):
        f, z = math.exp(p[1]), math.exp(p[2])
        return ({"m2": float(p[0]), "freq_hz": f, "zeta": z},
                {"m2": _ci(p[0], np.array([1.0, 0, 0]), cov), "freq_hz": _ci(f, np.array([0, f, 0]), cov),
                 "zeta": _ci(z, np.array([0, 0, z]), cov)},
                {"m2": "kg", "freq_hz": "Hz", "zeta": ""})


class CrossAxisCouplingCandidate(Candidate):
    """Reaction force of another axis' acceleration: F = c·δ²y_source(k−1); w = F/k."""

    name = "cross_axis_coupling"
    label = "cross-axis coupling"
    family = "coupling"
    n_lin = 1

    def __init__(self, axis: int, source_axis: int) -> None:
        super().__init__(axis)
        self.source_axis = int(source_axis)

    @property
    def key(self):
        return f"{self.name}[{self.axis}<-{self.source_axis}]"

    def columns(self, sig, eta):
        return sig[self.source_axis].al[:, :, None]

    def apply(self, spec, p):
        spec.effects.append(pe.CrossAxisCoupling(self.source_axis, float(p[0])))

    def apply_sym(self, spec, th):
        j = self.source_axis
        spec.effects.append(FunctionEffect(lambda ctx: EffectTerms(force=th[0] * ctx.a[j])))

    def physical(self, p, cov):
        return ({"coefficient": float(p[0]), "source_axis": self.source_axis},
                {"coefficient": _ci(p[0], np.array([1.0]), cov), "source_axis": None},
                {"coefficient": "kg", "source_axis": ""})


# ------------------------------------------------------------------------------ separating experiments
_EXPERIMENTS = {
    frozenset({"amplifier_gain", "mass_damping"}):
        "a force or current measurement, or a trial with a calibrated added load mass: closed-loop position "
        "data fix only m/k and d/k",
    frozenset({"force_constant_ripple", "cogging"}):
        "trials at a second acceleration level at the same positions (ripple scales with the force, cogging does "
        "not), or a constant-velocity segment over one pitch",
    frozenset({"force_constant_ripple", "position_dependent_mass"}):
        "more start positions, covering at least two pitches of the suspected ripple",
    frozenset({"cogging", "cable_slab"}):
        "more start positions and longer strokes (a periodic force repeats, a stiffness grows with the stroke)",
    frozenset({"coulomb_friction", "mass_damping"}):
        "trials at a second and third speed (Coulomb friction does not grow with speed, damping does)",
    frozenset({"stribeck_friction", "coulomb_friction"}):
        "slow moves (below the suspected Stribeck velocity) in addition to the fast ones",
    frozenset({"time_delay", "flexible_mode"}):
        "a frequency-response measurement above the bandwidth, or references with more jerk content",
    frozenset({"flexible_mode", "mass_damping"}):
        "references with a higher jerk/snap that excite the mode",
    frozenset({"cross_axis_coupling", "position_dependent_mass"}):
        "moves of the other axis alone (the coupling acts without own motion)",
    frozenset({"cross_axis_coupling", "mass_damping"}):
        "moves of each axis alone and both together",
    frozenset({"cable_slab", "mass_damping"}):
        "longer strokes and a dwell at the far end of the move (a stiffness holds a static force)",
}


def _experiment(a: Candidate | str, b: Candidate | str) -> str:
    na = a if isinstance(a, str) else a.name
    nb = b if isinstance(b, str) else b.name
    return _EXPERIMENTS.get(frozenset({na, nb}),
                            "trials that excite the two effects differently: more start positions, a second speed "
                            "and acceleration level, and moves of each axis alone")


def default_library(data: Any, ctx: LibraryContext | None = None, axes: Sequence[int] | None = None,
                    exclude: Sequence[str] = ()) -> list[Candidate]:
    """The default candidates for every axis of ``data`` (a :class:`~gpff_opt.diagnosis.data.TrialData`).

    Force-constant ripple, cogging, Coulomb and Stribeck friction, amplifier gain, time delay,
    cable-slab stiffness, position-dependent mass (of the own and of every other axis' position),
    a flexible mode and cross-axis coupling (from every other axis).  ``exclude`` drops
    candidates by name.
    """
    if ctx is None:
        ctx = library_context(data)
    n = ctx.n_axes
    out: list[Candidate] = []
    for i in (range(n) if axes is None else axes):
        out += [ForceConstantRippleCandidate(i, ctx), CoggingCandidate(i, ctx), CoulombCandidate(i, ctx),
                StribeckCandidate(i, ctx), AmplifierGainCandidate(i), TimeDelayCandidate(i, ctx),
                CableSlabCandidate(i, ctx), PositionDependentMassCandidate(i, ctx), FlexibleModeCandidate(i, ctx)]
        for j in range(n):
            if j != i:
                out += [PositionDependentMassCandidate(i, ctx, of_axis=j), CrossAxisCouplingCandidate(i, j)]
    return [c for c in out if c.name not in set(exclude)]


def library_context(data: Any, pitch_min: float = 5e-3, pitch_max: float | None = None,
                    noise: Sequence[Any] | None = None) -> LibraryContext:
    """Position and speed ranges of a :class:`~gpff_opt.diagnosis.data.TrialData`, the static
    gain of every axis' loop (from ``data.model``) and, with the noise floor ``noise``
    (:class:`~gpff_opt.diagnosis.residual.AxisNoise` per axis), the velocity resolution
    σ/max(Ts, 0.1 ms)."""
    from .residual import force_filter, sos_dc_gain

    n = data.n_axes
    lo = np.full(n, np.inf)
    hi = np.full(n, -np.inf)
    vmax = np.zeros(n)
    for b in data.batches:
        x = b.positions[None, :, :] + b.r
        lo = np.minimum(lo, x.min(axis=(0, 1)))
        hi = np.maximum(hi, x.max(axis=(0, 1)))
        v = np.abs(np.diff(b.r, axis=0)) / data.Ts
        if v.size:
            vmax = np.maximum(vmax, v.max(axis=(0, 1)))
    vmax = np.where(vmax > 0, vmax, 1e-3)
    stroke = np.zeros(n)
    for b in data.batches:
        stroke = np.maximum(stroke, np.max(np.ptp(b.r, axis=0), axis=0))
    stroke = np.where(stroke > 0, stroke, 1e-3)
    pos = np.asarray(data.positions, float)
    start_span = np.ptp(pos, axis=0) if pos.size else np.zeros(n)
    static_gain = peak_gain = None
    model = getattr(data, "model", None)
    if model is not None:
        try:
            loop = model.fast_loop()
            sos = [force_filter(loop, i, model.axes[i].gain) for i in range(n)]
            static_gain = np.array([sos_dc_gain(s) for s in sos])
            peak_gain = np.array([float(np.max(np.abs(signal.sosfreqz(s, worN=512)[1]))) for s in sos])
        except Exception:           # a model without a linear loop: assume integral action
            static_gain = peak_gain = None
    v_res = None
    if noise is not None:
        # the velocity a position noise σ resolves over one sample, the sample taken at least
        # 0.1 ms long (so that the resolution does not get coarser as the rate grows)
        v_res = np.array([float(nz.sigma) / max(data.Ts, 1e-4) for nz in noise])
    integ = None
    if model is not None:
        integ = np.zeros(n, bool)
        for i, C in enumerate(model.controllers):
            _, _, den = C.factors()
            integ[i] = any(np.asarray(f).size > 1 and abs(float(np.sum(f))) <= 1e-12 * float(np.sum(np.abs(f)))
                           for f in den)
    offset = None
    if model is not None:
        # the input-delay effect replaces the amplifier input of the axis (its own delay
        # included): τ is the *extra* delay when the effect is simulated with τ + the axis' own
        # delay (+ 1 on ZOH/tf plants, see :attr:`LibraryContext.delay_offset`)
        offset = np.array([(0.0 if getattr(ax, "discretisation", "delta") == "delta" else 1.0)
                           + float(getattr(ax, "delay", 0.0) or 0.0) for ax in model.axes])
    ctx = LibraryContext(data.Ts, n, lo, hi, vmax, stroke, pitch_min, pitch_max, static_gain, v_res,
                         start_span, peak_gain, offset)
    ctx.controller_integrates = integ
    if model is not None:
        ctx.discretisation = tuple(str(getattr(ax, "discretisation", "delta")) for ax in model.axes)
    return ctx
