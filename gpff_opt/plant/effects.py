"""Position-dependent and nonlinear plant effects for :class:`~gpff_opt.plant.simulator.TrialSimulator`.

Per axis i the simulated plant is (paper Section II-B: actuation, mechanics, sensing; shown for
the legacy δ plant — see :mod:`gpff_opt.plant.simulator` for the "zoh" and "tf" kinds and the delay)

    m_i·δ²y_i(k) + d_i·δy_i(k) = k_i·u_i(k) − F_i,

    m_i = m0_i·(1 + Σ mass terms),      d_i = d0_i + Σ damping terms,
    k_i = k0_i·(1 + Σ gain terms),      F_i = Σ force terms,

where every term is evaluated at the *previous* sample (positions x(k−1), velocities
v(k−1) = δy(k−1), accelerations δ²y(k−1), inputs u(k−1), the effects' own states).  The
step is then linear in y(k) and u(k), the feedback loop's algebraic loop is solved exactly,
and without effects the simulator is exactly the linear model G = k0/(m0 δ² + d0 δ).

Each effect is one small class that writes its contribution *once* with a backend
namespace ``ops`` (:data:`NUMPY_OPS` or :data:`CASADI_OPS`): the same code gives a numpy
evaluation (:meth:`Effect.evaluate`, for plots and diagnosis) and the CasADi expression the
simulator compiles.

Extending (the seam for later effects)
--------------------------------------
Subclass :class:`Effect` and implement :meth:`Effect.terms`, returning an
:class:`EffectTerms`; read whatever the effect depends on from the :class:`StepContext`
(``ctx.x``, ``ctx.v``, ``ctx.a``, ``ctx.u`` for every axis, ``ctx.x0`` the start
position, ``ctx.axis`` the axis acted on, ``ctx.Ts``) and use only ``ctx.ops`` functions
(``sin``, ``tanh``, ``exp``, ``fabs``, ``fmax``, ``fmin``, ``if_else``, ``sqrt``, …) so that
it works on numpy arrays and CasADi symbols alike.

* Stateless effects of position and velocity (Stribeck friction, cable-slab stiffness
  ``force = k_c·(x − x_c)``, position-dependent force constants) only need ``terms``.
* Effects with memory (hysteresis, a flexible mode observed at a position, a transport
  delay) set ``n_states`` and implement :meth:`Effect.initial_state` and
  :meth:`Effect.next_state`: the simulator carries the state vector ``ctx.state`` through
  the CasADi map and calls ``next_state(prev, new)`` after each sample with ``new`` holding
  x(k), v(k), a(k), u(k).  A flexible mode, for example, is a state (q, q̇) of a second
  body driven by the axis, contributing ``force = k_s (x − q) + c_s (v − q̇)``.
* A computational delay belongs to the axis (``AxisPlant.delay``): the simulator then applies
  the ``gain`` terms (ripple) to the delayed amplifier force.  An effect that delays the
  amplifier input further (:class:`~gpff_opt.plant.machine_effects.InputDelay`, the diagnosis'
  time-delay candidate) sets ``input_weight``/``input_past`` of :class:`EffectTerms`: the
  amplifier, with its gain terms, then acts on ``input_weight·u + input_past`` (at most one such
  effect per axis).
* Explicit evaluation at k−1 means stiff terms must satisfy (stiffness·Ts)/(m/Ts) ≪ 1; for
  friction ``tanh(v/v_eps)`` that is F_c·Ts/(m·v_eps) ≪ 1 — except for frictions of the own
  velocity (:meth:`Effect.friction`), which "zoh" and strictly proper "tf" plants integrate
  along the sample (:mod:`gpff_opt.plant.simulator`).

Sign convention: ``force`` terms are subtracted from the actuator force (friction opposes
motion for positive ``force``); ``mass`` and ``gain`` terms are *relative* (dimensionless),
``damping`` terms absolute (N s/m), ``force`` terms absolute (N).
"""

from __future__ import annotations

import abc
import math
import numbers
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from .._validation import as_float_array, as_vector, check_int, check_nonnegative, check_positive, check_finite
from ..errors import InputError, InputTypeError, ShapeError

__all__ = [
    "Backend",
    "NUMPY_OPS",
    "CASADI_OPS",
    "StepContext",
    "EffectTerms",
    "Effect",
    "FunctionEffect",
    "PositionEffect",
    "Profile",
    "Polynomial",
    "Sinusoid",
    "Tabulated",
    "CallableProfile",
    "as_profile",
    "ForceConstantRipple",
    "Cogging",
    "CoulombFriction",
    "tanh_path_mean",
    "stribeck_path_mean",
    "DampingChange",
    "PositionDependentMass",
    "CrossAxisCoupling",
]


def real_number(value: Any, name: str) -> float:
    """``value`` as a finite float; a named :class:`InputTypeError`/:class:`InputError` otherwise."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise InputTypeError(f"{name}: expected a real number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not np.isfinite(v):
        raise InputError(f"{name}: expected a finite number, got {value!r}")
    return v


def _np_if_else(c: Any, a: Any, b: Any) -> Any:
    return np.where(c, a, b)


def _np_erf(x: Any) -> Any:
    from scipy.special import erf

    return erf(x)


class Backend:
    """A namespace of math functions (``sin``, ``tanh``, ``fmax``, …) for one array library."""

    def __init__(self, name: str, **functions: Any) -> None:
        self.name = name
        self.__dict__.update(functions)

    def __repr__(self) -> str:
        return f"Backend({self.name!r})"


#: Backend functions for numpy evaluation.
NUMPY_OPS = Backend(
    "numpy", pi=np.pi, sin=np.sin, cos=np.cos, tan=np.tan, tanh=np.tanh, exp=np.exp,
    log=np.log, sqrt=np.sqrt, fabs=np.abs, fmax=np.maximum, fmin=np.minimum,
    sign=np.sign, if_else=_np_if_else, atan=np.arctan, expm1=np.expm1, erf=_np_erf,
)


def _casadi_ops() -> Backend:
    import casadi as ca

    return Backend(
        "casadi", pi=np.pi, sin=ca.sin, cos=ca.cos, tan=ca.tan, tanh=ca.tanh, exp=ca.exp,
        log=ca.log, sqrt=ca.sqrt, fabs=ca.fabs, fmax=ca.fmax, fmin=ca.fmin,
        sign=ca.sign, if_else=ca.if_else, atan=ca.atan, expm1=ca.expm1, erf=ca.erf,
    )


class _LazyCasadiBackend(Backend):
    """CasADi backend, imported on first use."""

    def __getattr__(self, item: str) -> Any:
        if item.startswith("__"):
            raise AttributeError(item)
        ops = _casadi_ops()
        self.__dict__.update(vars(ops))
        return getattr(ops, item)


#: Backend functions for CasADi SX/MX symbols (casadi imported lazily).
CASADI_OPS = _LazyCasadiBackend("casadi")


@dataclass
class StepContext:
    """What an effect may read at one step (values at sample k − 1 unless stated).

    Attributes
    ----------
    axis : int
        Index of the axis the effect acts on.
    x : sequence, length n_axes
        Absolute positions x_j = ρ_j + y_j (m).
    v : sequence, length n_axes
        Velocities δy_j (m/s).
    a : sequence, length n_axes
        Accelerations δ²y_j (m/s²).
    u : sequence, length n_axes
        Plant inputs u_j (N).
    x0 : sequence, length n_axes
        Start positions ρ_j of the trial (m).
    state : sequence
        This effect's own state (length ``n_states``).
    Ts : float
        Sampling time (s).
    ops : namespace
        Backend functions (:data:`NUMPY_OPS` or :data:`CASADI_OPS`).
    """

    axis: int
    x: Sequence[Any]
    v: Sequence[Any]
    a: Sequence[Any]
    u: Sequence[Any]
    x0: Sequence[Any]
    state: Sequence[Any] = ()
    Ts: float = 1.0
    ops: Any = NUMPY_OPS


@dataclass
class EffectTerms:
    """Contribution of an effect to one axis' equation of motion (module docstring).

    Attributes
    ----------
    mass : relative mass change (m = m0 (1 + Σ mass)), dimensionless
    damping : additional viscous damping (N s/m)
    gain : relative force-constant change (k = k0 (1 + Σ gain)), dimensionless
    force : force subtracted from the actuator force (N)
    input_weight, input_past : an input (transport) delay of the amplifier: the amplifier acts on
        ``input_weight·u + input_past`` (u the axis' own, possibly delayed, input; ``input_past``
        a combination of buffered earlier inputs) instead of u, and every gain term acts on that
        delayed input too (a force-constant ripple scales the force the amplifier produces).
        ``None``: no delay.  At most one effect per axis may set them.
    """

    mass: Any = 0.0
    damping: Any = 0.0
    gain: Any = 0.0
    force: Any = 0.0
    input_weight: Any = None
    input_past: Any = None

    def __add__(self, other: "EffectTerms") -> "EffectTerms":
        if self.input_weight is not None and other.input_weight is not None:
            raise InputError("effects: at most one input delay per axis (give the axis one delay, the sum)")
        w, pst = (self.input_weight, self.input_past) if self.input_weight is not None else \
            (other.input_weight, other.input_past)
        return EffectTerms(self.mass + other.mass, self.damping + other.damping,
                           self.gain + other.gain, self.force + other.force, w, pst)

    def actuator(self, gain: Any) -> tuple[Any, Any]:
        """The actuator force k_u·u − F for the axis' input u, with the gain terms and an input
        delay applied.

        Parameters
        ----------
        gain : float or CasADi expression
            Nominal force constant k0 of the axis (N per unit input).

        Returns
        -------
        k_u : float or CasADi expression
            k0·(1 + Σ gain)·input_weight (without a delay: k0·(1 + Σ gain)), N per unit input.
        F : float or CasADi expression
            Σ force − k0·(1 + Σ gain)·input_past (without a delay: Σ force), N.
        """
        k = gain * (1.0 + self.gain)
        if self.input_weight is None:
            return k, self.force
        return k * self.input_weight, self.force - k * self.input_past


class Effect(abc.ABC):
    """Base class of a plant effect acting on one axis (see the module docstring).

    Subclasses implement :meth:`terms`; effects with memory also set ``n_states`` and
    implement :meth:`initial_state` and :meth:`next_state`.
    """

    #: number of internal states carried from sample to sample
    n_states: int = 0

    @abc.abstractmethod
    def terms(self, ctx: StepContext) -> EffectTerms:
        """Contribution to the axis ``ctx.axis`` at step k from values at k − 1.

        Parameters
        ----------
        ctx : StepContext
            Positions, velocities, accelerations and inputs of every axis at k − 1, the effect's
            state and the backend ``ops`` (numpy or CasADi).

        Returns
        -------
        EffectTerms
            Relative mass and gain changes, added damping (N·s/m) and force (N).
        """

    def friction(self, v: Any, ops: Any) -> Any:
        """g(v) (N) when the effect is a force of the own axis' velocity only (a friction), else None.

        A friction's :meth:`terms` must be ``EffectTerms(force=g(v))``.  The "zoh" simulator (and
        the "tf" one for a strictly proper plant) then does not hold g(v(k − 1)) over the sample
        but integrates it along the interval
        (:mod:`gpff_opt.plant.simulator`: linearised at v(k − 1), the remainder averaged with
        :meth:`friction_mean`), so a sharp friction whose velocity crosses zero, or sticks, within
        a sample is simulated as the continuous machine.

        Parameters
        ----------
        v : float, ndarray or CasADi SX
            Velocity of the axis the effect acts on (m/s).
        ops : namespace
            Backend functions.

        Returns
        -------
        force or None
        """
        return None

    def friction_mean(self, v0: Any, v1: Any, ops: Any) -> Any:
        """Mean of g(v) along the straight velocity path v0 → v1 (N); only for a friction.

        Default: the trapezoid (g(v0) + g(v1))/2; sharp frictions override it with the exact mean.

        Parameters
        ----------
        v0, v1 : float, ndarray or CasADi SX
            Velocities at the start and (predicted) end of the sample interval (m/s).
        ops : namespace
            Backend functions.

        Returns
        -------
        float, ndarray or CasADi SX
            The mean friction force over the path (N).
        """
        return 0.5 * (self.friction(v0, ops) + self.friction(v1, ops))

    def check(self, axis: int, n_axes: int) -> None:
        """Validate that the effect can act on ``axis`` of a machine with ``n_axes`` axes.

        Parameters
        ----------
        axis : int
            Axis the effect acts on.
        n_axes : int
            Number of axes of the machine.

        Raises
        ------
        InputError
            The effect refers to an axis the machine does not have.
        """

    def initial_state(self, x0: np.ndarray) -> np.ndarray:
        """State before the first sample, shape (n_states,), given the start positions (m).

        Parameters
        ----------
        x0 : ndarray, shape (n_axes,)
            Start positions ρ (m).

        Returns
        -------
        ndarray, shape (n_states,)
        """
        return np.zeros(self.n_states)

    def next_state(self, prev: StepContext, new: StepContext) -> Sequence[Any]:
        """State after sample k: ``prev`` holds k − 1 values and the old state, ``new`` x(k), v(k), a(k), u(k).

        Parameters
        ----------
        prev : StepContext
            Values at k − 1 and the effect's state before sample k.
        new : StepContext
            Values at k.

        Returns
        -------
        sequence, length n_states
        """
        return list(prev.state)

    def rest_state(self, axis: int, x0: np.ndarray, y0: Sequence[float], u0: Sequence[float]) -> Sequence[Any]:
        """State of the effect (acting on ``axis``) when the machine rests at x0 + y0 with
        inputs u0 (per-axis sequences): the static equilibrium every trial starts from
        (:class:`~gpff_opt.plant.simulator.RestSolver`); default :meth:`initial_state`.

        Parameters
        ----------
        axis : int
            Axis the effect acts on.
        x0 : ndarray, shape (n_axes,)
            Start positions ρ (m).
        y0 : sequence of float, length n_axes
            Static displacement from ρ of every axis at rest (m).
        u0 : sequence of float, length n_axes
            Static plant inputs (N).

        Returns
        -------
        sequence, length n_states
        """
        return list(np.asarray(self.initial_state(x0), dtype=float).ravel())

    def evaluate(self, x: Any, v: Any = 0.0, *, a: Any = 0.0, u: Any = 0.0, x0: Any = None,
                 axis: int = 0, state: Any = None, Ts: float = 1.0) -> EffectTerms:
        """Evaluate the effect with numpy, e.g. to plot a force profile over position.

        Parameters
        ----------
        x, v, a, u : array_like, shape (M,) for one axis or (M, n_axes)
            Positions (m), velocities (m/s), accelerations (m/s²), inputs (N); scalars
            broadcast.
        x0 : array_like, optional
            Start positions, same layout as ``x``; defaults to ``x``.
        axis : int
            Axis the effect acts on.
        state : sequence, optional
            Internal state (effects with memory).
        Ts : float
            Sampling time (s), for effects whose terms depend on it.

        Returns
        -------
        EffectTerms
            With numpy arrays (or floats) in every field.
        """
        X = np.atleast_1d(as_float_array(x, "x"))
        check_finite(X, "x")
        if X.ndim == 1:
            X = X[:, None]
        if X.ndim != 2:
            raise ShapeError(f"x: expected shape (M,) or (M, n_axes), got {X.shape}")
        n_axes = X.shape[1]
        self.check(axis, n_axes)

        def _split(val: Any, name: str) -> list:
            arr = as_float_array(val, name)
            check_finite(arr, name)
            if arr.ndim == 0:
                return [arr[()] for _ in range(n_axes)]
            if arr.ndim == 1 and n_axes == 1:
                return [arr]
            arr = np.broadcast_to(arr, X.shape)
            return [arr[:, j] for j in range(n_axes)]

        xs = [X[:, j] for j in range(n_axes)]
        ctx = StepContext(axis=axis, x=xs, v=_split(v, "v"), a=_split(a, "a"), u=_split(u, "u"),
                          x0=xs if x0 is None else _split(x0, "x0"),
                          state=() if state is None else list(state), Ts=Ts, ops=NUMPY_OPS)
        return self.terms(ctx)

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in vars(self).items() if not k.startswith("_"))
        return f"{type(self).__name__}({params})"


# ---------------------------------------------------------------------- friction along a sample
#: |v1 − v0| below this fraction of the sharpest velocity scale: the mean is g at the midpoint
#: (error ~ (Δv/v_eps)²/24 ≈ 4e-14 of the level; above it the difference quotient loses at most
#: ~1e-10 of the level to rounding)
PATH_MEAN_SMALL = 1e-6


def _path_quotient(num: Any, v0: Any, v1: Any, scale: Any, mid_value: Callable, ops: Any) -> Any:
    """num/(v1 − v0), or ``mid_value((v0 + v1)/2)`` where |v1 − v0| ≤ PATH_MEAN_SMALL·scale."""
    dv = v1 - v0
    small = ops.fabs(dv) <= PATH_MEAN_SMALL * scale
    return ops.if_else(small, mid_value(0.5 * (v0 + v1)), num / ops.if_else(small, 1.0, dv))


def _log1p_exp_m2(w: Any, v_eps: Any, ops: Any) -> Any:
    """log(1 + e^{−2w/v_eps}) for w ≥ 0: log cosh(w/v_eps) = w/v_eps + this − log 2."""
    return ops.log(1.0 + ops.exp(-2.0 * w / v_eps))


def tanh_path_mean(v0: Any, v1: Any, v_eps: Any, ops: Any = NUMPY_OPS) -> Any:
    """Mean of tanh(v/v_eps) along the straight path v0 → v1 (dimensionless).

    (1/(v1 − v0))·∫ tanh(v/v_eps) dv = v_eps·[log cosh(v1/v_eps) − log cosh(v0/v_eps)]/(v1 − v0),
    written as (|v1| − |v0| + v_eps·[log(1 + e^{−2|v|/v_eps})]₀¹)/(v1 − v0) so that nothing large
    cancels; tanh at the midpoint when v1 → v0.

    Parameters
    ----------
    v0, v1 : float, ndarray or CasADi SX
        Velocities at the ends of the path (m/s).
    v_eps : float or CasADi SX
        Velocity scale of the smooth sign (m/s), > 0.
    ops : namespace
        Backend functions.
    """
    a0, a1 = ops.fabs(v0), ops.fabs(v1)
    num = a1 - a0 + v_eps * (_log1p_exp_m2(a1, v_eps, ops) - _log1p_exp_m2(a0, v_eps, ops))
    return _path_quotient(num, v0, v1, v_eps, lambda v: ops.tanh(v / v_eps), ops)


def stribeck_path_mean(v0: Any, v1: Any, coulomb: Any, excess: Any, v_stribeck: Any, v_eps: Any,
                       ops: Any = NUMPY_OPS) -> Any:
    """Mean of (F_c + ΔF·e^{−(v/v_s)²})·tanh(v/v_eps) along the straight path v0 → v1 (N).

    ∫ g dv = F_c·|v| + ΔF·v_s·(√π/2)·erf(|v|/v_s) + (F_c + ΔF)·v_eps·log(1 + e^{−2|v|/v_eps}) + c:
    exact for ΔF = 0 (F_c·v_eps·log cosh(v/v_eps)); the last term, the smoothing of the sign,
    takes the level at v = 0, so the mean is off by at most 0.2415·ΔF·(v_eps/v_s)² (the largest
    |tanh z − sign z|·z²; 2 % of ΔF at v_s = 7 v_eps).

    Parameters
    ----------
    v0, v1 : float, ndarray or CasADi SX
        Velocities at the ends of the path (m/s).
    coulomb, excess : float or CasADi SX
        F_c and ΔF = F_s − F_c (N).
    v_stribeck, v_eps : float or CasADi SX
        v_s and the smoothing velocity (m/s), > 0.
    ops : namespace
        Backend functions.
    """
    a0, a1 = ops.fabs(v0), ops.fabs(v1)
    h = 0.5 * math.sqrt(math.pi) * v_stribeck
    num = (coulomb * (a1 - a0) + excess * h * (ops.erf(a1 / v_stribeck) - ops.erf(a0 / v_stribeck))
           + (coulomb + excess) * v_eps * (_log1p_exp_m2(a1, v_eps, ops) - _log1p_exp_m2(a0, v_eps, ops)))
    def g(v: Any) -> Any:
        return (coulomb + excess * ops.exp(-(v / v_stribeck) ** 2)) * ops.tanh(v / v_eps)

    return _path_quotient(num, v0, v1, v_eps, g, ops)


# ---------------------------------------------------------------------- profiles of position
class FunctionEffect(Effect):
    """An effect given by functions (e.g. of symbolic parameters; no validation).

    ``terms_fn(ctx) -> EffectTerms``; ``next_fn(prev, new) -> list`` for ``n_states`` > 0
    (default: the state is kept); ``rest_fn(axis, x0, y0, u0) -> list`` the state at the static
    equilibrium (default zeros; e.g. a delay buffer holds u0[axis], a second body rests at y0[axis]).
    A friction of the own velocity gives ``friction_fn(v, ops) -> g(v)`` (then ``terms_fn`` must
    return ``EffectTerms(force=g(ctx.v[axis]))``) and optionally ``mean_fn(v0, v1, ops)``, its mean
    along a straight velocity path (:meth:`Effect.friction`).
    """

    def __init__(self, terms_fn: Callable, n_states: int = 0, next_fn: Callable | None = None,
                 rest_fn: Callable | None = None, friction_fn: Callable | None = None,
                 mean_fn: Callable | None = None) -> None:
        self._terms = terms_fn
        self.n_states = int(n_states)
        self._next = next_fn
        self._rest = rest_fn
        self._friction = friction_fn
        self._mean = mean_fn

    def friction(self, v: Any, ops: Any) -> Any:
        return None if self._friction is None else self._friction(v, ops)

    def friction_mean(self, v0: Any, v1: Any, ops: Any) -> Any:
        if self._mean is None:
            return super().friction_mean(v0, v1, ops)
        return self._mean(v0, v1, ops)

    def rest_state(self, axis: int, x0: np.ndarray, y0: Sequence[float], u0: Sequence[float]) -> Sequence[Any]:
        if self._rest is None:
            return [0.0] * self.n_states
        return list(self._rest(axis, x0, y0, u0))

    def terms(self, ctx: StepContext) -> EffectTerms:
        return self._terms(ctx)

    def next_state(self, prev: StepContext, new: StepContext) -> Sequence[Any]:
        return self._next(prev, new) if self._next is not None else list(prev.state)


class Profile(abc.ABC):
    """A scalar function p(x) of a position (m), written with backend ``ops``."""

    @abc.abstractmethod
    def __call__(self, x: Any, ops: Any = NUMPY_OPS) -> Any:
        """p(x).

        Parameters
        ----------
        x : float, ndarray or CasADi SX
            Position (m).
        ops : namespace
            Backend functions (:data:`NUMPY_OPS` or :data:`CASADI_OPS`).

        Returns
        -------
        float, ndarray or CasADi SX
            p(x), same kind as ``x``.
        """


class Polynomial(Profile):
    """p(x) = Σ_i c_i (x − center)^i, coefficients in ascending powers (Horner evaluation).

    The paper's Example 1 mass m̄(1 − 2(1/2 − ρ)²) is
    ``PositionDependentMass(Polynomial([-0.5, 2.0, -2.0]))`` (on top of m0 = m̄).

    Parameters
    ----------
    coeffs : array_like, shape (n,)
        c_0 … c_{n−1}, ascending powers of (x − center).
    center : float
        Expansion point (m).
    """

    def __init__(self, coeffs: Any, center: float = 0.0) -> None:
        self.coeffs = as_vector(coeffs, "coeffs")
        self.center = real_number(center, "center")

    def __call__(self, x: Any, ops: Any = NUMPY_OPS) -> Any:
        s = x - self.center
        out = 0.0 * s + float(self.coeffs[-1])
        for c in self.coeffs[-2::-1]:
            out = out * s + float(c)
        return out

    def __repr__(self) -> str:
        return f"Polynomial(coeffs={self.coeffs.tolist()}, center={self.center})"


class Sinusoid(Profile):
    """p(x) = amplitude · sin(2π x / pitch + phase).

    Parameters
    ----------
    amplitude : float
        In the units of the profile.
    pitch : float
        Period in position (m), > 0.
    phase : float
        Phase (rad).
    """

    def __init__(self, amplitude: float, pitch: float, phase: float = 0.0) -> None:
        self.amplitude = real_number(amplitude, "amplitude")
        self.pitch = check_positive(pitch, "pitch")
        self.phase = real_number(phase, "phase")

    def __call__(self, x: Any, ops: Any = NUMPY_OPS) -> Any:
        return self.amplitude * ops.sin(2.0 * np.pi * x / self.pitch + self.phase)

    def __repr__(self) -> str:
        return f"Sinusoid(amplitude={self.amplitude}, pitch={self.pitch}, phase={self.phase})"


class Tabulated(Profile):
    """Piecewise-linear interpolation of (grid, values), constant outside the grid.

    Written as v₀ + Σ_j s_j·(clamp(x, g_j, g_{j+1}) − g_j) with the slopes s_j, which is
    exact linear interpolation and needs only ``fmin``/``fmax`` (CasADi SX friendly).

    Parameters
    ----------
    grid : array_like, shape (n,)
        Strictly increasing positions (m), n ≥ 2.
    values : array_like, shape (n,)
        p at the grid positions.
    """

    def __init__(self, grid: Any, values: Any) -> None:
        g = as_vector(grid, "grid")
        v = as_vector(values, "values", length=g.size)
        if g.size < 2:
            raise ShapeError("grid: expected at least two points")
        if np.any(np.diff(g) <= 0):
            raise InputError("grid: expected strictly increasing positions")
        self.grid, self.values = g, v
        self._slopes = np.diff(v) / np.diff(g)

    def __call__(self, x: Any, ops: Any = NUMPY_OPS) -> Any:
        out = 0.0 * x + float(self.values[0])
        for j, s in enumerate(self._slopes):
            g0, g1 = float(self.grid[j]), float(self.grid[j + 1])
            out = out + float(s) * (ops.fmin(ops.fmax(x, g0), g1) - g0)
        return out

    def __repr__(self) -> str:
        return f"Tabulated(grid=<{self.grid.size} points>, values=<{self.values.size} values>)"


class CallableProfile(Profile):
    """A user function ``fn(x, ops)`` using only ``ops`` functions (numpy and CasADi)."""

    def __init__(self, fn: Callable[[Any, Any], Any]) -> None:
        if not callable(fn):
            raise InputTypeError(f"fn: expected a callable fn(x, ops), got {type(fn).__name__}")
        self.fn = fn

    def __call__(self, x: Any, ops: Any = NUMPY_OPS) -> Any:
        return self.fn(x, ops)

    def __repr__(self) -> str:
        return f"CallableProfile({getattr(self.fn, '__name__', 'fn')})"


def as_profile(obj: Any, name: str = "profile") -> Profile:
    """A :class:`Profile` from a Profile, a callable ``fn(x, ops)``, a number (constant) or
    a sequence of polynomial coefficients (ascending powers of x)."""
    if isinstance(obj, Profile):
        return obj
    if callable(obj):
        return CallableProfile(obj)
    if isinstance(obj, numbers.Real) and not isinstance(obj, bool):
        return Polynomial([float(obj)])
    try:
        return Polynomial(obj)
    except (InputError, InputTypeError) as exc:
        raise InputTypeError(
            f"{name}: expected a Profile, a callable fn(x, ops), a number or polynomial coefficients"
        ) from exc


# ---------------------------------------------------------------------- concrete effects
_SCHEDULES = ("position", "start")


class PositionEffect(Effect):
    """Base of effects that depend on one axis' position.

    Parameters
    ----------
    of_axis : int, optional
        Axis whose position the effect depends on (default: the axis it acts on), e.g.
        the mass seen by y₁ may depend on the position of axis 2.
    schedule : {'position', 'start'}
        'position' evaluates at the instantaneous position x(k − 1); 'start' freezes the
        effect at the trial's start position ρ — the spatially distributed LTI system of
        the paper's eq. (1).
    """

    def __init__(self, of_axis: int | None = None, schedule: str = "position") -> None:
        self.of_axis = None if of_axis is None else check_int(of_axis, "of_axis", minimum=0)
        if schedule not in _SCHEDULES:
            raise InputError(f"schedule: expected one of {_SCHEDULES}, got {schedule!r}")
        self.schedule = schedule

    def check(self, axis: int, n_axes: int) -> None:
        if self.of_axis is not None and self.of_axis >= n_axes:
            raise InputError(
                f"{type(self).__name__}.of_axis: axis {self.of_axis} does not exist (machine has {n_axes} axes)"
            )

    def coordinate(self, ctx: StepContext) -> Any:
        """The position the effect is evaluated at (m).

        Parameters
        ----------
        ctx : StepContext
            Values at k − 1.

        Returns
        -------
        float or CasADi SX
            x(k − 1) of ``of_axis`` (``schedule="position"``) or its start position ρ
            (``schedule="start"``).
        """
        j = ctx.axis if self.of_axis is None else self.of_axis
        return ctx.x0[j] if self.schedule == "start" else ctx.x[j]


class ForceConstantRipple(PositionEffect):
    """Periodic force-constant ripple k(x) = k0·(1 + A·sin(2π x/pitch + φ)).

    The varying magnetic flux density of a linear motor along its magnet pitch (paper
    Section IV-C: the peaks of θ₂ lie one magnet pitch apart).

    Parameters
    ----------
    amplitude : float
        Relative ripple A (dimensionless, |A| < 1).
    pitch : float
        Period in position (m), e.g. the magnet pitch.
    phase : float
        φ (rad).
    of_axis : int, optional
        Axis whose position the effect depends on (default: the axis it acts on).
    schedule : {'position', 'start'}
        Evaluate at the instantaneous position x(k − 1) or freeze at the start position ρ.
    """

    def __init__(self, amplitude: float, pitch: float, phase: float = 0.0, *,
                 of_axis: int | None = None, schedule: str = "position") -> None:
        super().__init__(of_axis, schedule)
        if not abs(real_number(amplitude, "amplitude")) < 1.0:
            raise InputError(f"amplitude: expected a relative ripple with |A| < 1, got {amplitude!r}")
        self.profile = Sinusoid(amplitude, pitch, phase)

    def terms(self, ctx: StepContext) -> EffectTerms:
        return EffectTerms(gain=self.profile(self.coordinate(ctx), ctx.ops))


class Cogging(PositionEffect):
    """Cogging force F = A_c·sin(2π x/pitch_c + φ_c) (N), periodic in position.

    Parameters
    ----------
    amplitude : float
        A_c (N).
    pitch : float
        pitch_c, period in position (m).
    phase : float
        φ_c (rad).
    of_axis : int, optional
        Axis whose position the effect depends on (default: the axis it acts on).
    schedule : {'position', 'start'}
        Evaluate at the instantaneous position x(k − 1) or freeze at the start position ρ.
    """

    def __init__(self, amplitude: float, pitch: float, phase: float = 0.0, *,
                 of_axis: int | None = None, schedule: str = "position") -> None:
        super().__init__(of_axis, schedule)
        self.profile = Sinusoid(amplitude, pitch, phase)

    def terms(self, ctx: StepContext) -> EffectTerms:
        return EffectTerms(force=self.profile(self.coordinate(ctx), ctx.ops))


class CoulombFriction(Effect):
    """Smooth Coulomb friction F = F_c·tanh(v/v_eps) (N), opposing the motion.

    Parameters
    ----------
    force : float
        Coulomb level F_c (N), ≥ 0.
    v_eps : float
        Velocity scale of the smooth sign (m/s), > 0.  On "zoh" plants (and strictly proper
        "tf" plants) the simulator integrates the friction along each sample
        (:meth:`Effect.friction`), sharp down to v_eps far below the velocity change of one
        sample; on "delta" plants it is evaluated explicitly at v(k − 1) and the loop stays
        well-behaved for F_c·Ts/(m·v_eps) ≪ 1.
    """

    def __init__(self, force: float, v_eps: float) -> None:
        self.force = check_nonnegative(force, "force")
        self.v_eps = check_positive(v_eps, "v_eps")

    def terms(self, ctx: StepContext) -> EffectTerms:
        return EffectTerms(force=self.friction(ctx.v[ctx.axis], ctx.ops))

    def friction(self, v: Any, ops: Any) -> Any:
        return self.force * ops.tanh(v / self.v_eps)

    def friction_mean(self, v0: Any, v1: Any, ops: Any) -> Any:
        return self.force * tanh_path_mean(v0, v1, self.v_eps, ops)


class DampingChange(PositionEffect):
    """Additional viscous damping Δd·p(x) (N s/m); p ≡ 1 without a profile.

    Parameters
    ----------
    delta : float
        Δd (N s/m); the total damping d0 + Δd·p(x) should stay ≥ 0.
    profile : Profile, callable, number or polynomial coefficients, optional
        Position dependence p(x) (dimensionless).
    of_axis : int, optional
        Axis whose position the effect depends on (default: the axis it acts on).
    schedule : {'position', 'start'}
        Evaluate at the instantaneous position x(k − 1) or freeze at the start position ρ.
    """

    def __init__(self, delta: float, profile: Any = None, *, of_axis: int | None = None,
                 schedule: str = "position") -> None:
        super().__init__(of_axis, schedule)
        self.delta = real_number(delta, "delta")
        if not np.isfinite(self.delta):
            raise InputError(f"delta: expected a finite damping change, got {delta!r}")
        self.profile = None if profile is None else as_profile(profile, "profile")

    def terms(self, ctx: StepContext) -> EffectTerms:
        if self.profile is None:
            return EffectTerms(damping=self.delta)
        return EffectTerms(damping=self.delta * self.profile(self.coordinate(ctx), ctx.ops))


class PositionDependentMass(PositionEffect):
    """Position-dependent mass m(x) = m0·(1 + p(x)).

    Parameters
    ----------
    profile : Profile, callable ``fn(x, ops)``, number or polynomial coefficients
        Relative mass change p(x) (dimensionless, > −1 on the operating range).
    of_axis : int, optional
        Axis whose position the effect depends on (default: the axis it acts on).
    schedule : {'position', 'start'}
        Evaluate at the instantaneous position x(k − 1) or freeze at the start position ρ.
    """

    def __init__(self, profile: Any, *, of_axis: int | None = None, schedule: str = "position") -> None:
        super().__init__(of_axis, schedule)
        self.profile = as_profile(profile, "profile")

    def terms(self, ctx: StepContext) -> EffectTerms:
        return EffectTerms(mass=self.profile(self.coordinate(ctx), ctx.ops))


class CrossAxisCoupling(Effect):
    """Force on this axis proportional to the acceleration of another: F = c·δ²y_src(k − 1).

    Parameters
    ----------
    source_axis : int
        Axis i whose acceleration drives the force.
    coefficient : float
        c (kg): a reaction force of a mass c coupled to the source axis.
    """

    def __init__(self, source_axis: int, coefficient: float) -> None:
        self.source_axis = check_int(source_axis, "source_axis", minimum=0)
        self.coefficient = real_number(coefficient, "coefficient")
        if not np.isfinite(self.coefficient):
            raise InputError(f"coefficient: expected a finite number, got {coefficient!r}")

    def check(self, axis: int, n_axes: int) -> None:
        if self.source_axis >= n_axes:
            raise InputError(
                f"CrossAxisCoupling.source_axis: axis {self.source_axis} does not exist (machine has {n_axes} axes)"
            )
        if self.source_axis == axis:
            raise InputError(
                "CrossAxisCoupling.source_axis: expected another axis than the one acted on "
                "(use PositionDependentMass for the own mass)"
            )

    def terms(self, ctx: StepContext) -> EffectTerms:
        return EffectTerms(force=self.coefficient * ctx.a[self.source_axis])
