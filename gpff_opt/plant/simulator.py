"""Nonlinear, position-dependent closed-loop trial simulator (CasADi ``mapaccum``).

Per axis i the plant is (see :mod:`gpff_opt.plant.effects`)

    m_i(·)·δ²y_i(k) + d_i(·)·δy_i(k) = k_i(·)·u_i(k) − F_i(·),

with δ = (1 − q⁻¹)/Ts (paper Section II-A) and every position/velocity-dependent quantity
evaluated at the previous sample.  Written with the velocity state v(k) = δy(k) the step is

    v(k) = (k·u(k) − F + m·v(k−1)/Ts) / (m/Ts + d),     y(k) = y(k−1) + Ts·v(k),

(exactly m δ²y + d δy = k u − F), linear in u(k).  The controller runs in its
transposed-direct-form-II state space (A_c, B_c, C_c, D_c) (:meth:`DiscreteTF.to_ss`) on
the measured error r − y − n, and the algebraic loop

    u(k) = f(k) + C_c x_c(k) + D_c·(r(k) − n(k) − y(k)),   y(k) = β + α·u(k)

is solved exactly per step: u = (f + C_c x_c + D_c (r − n − β)) / (1 + D_c α).  Without
effects this is exactly the loop of :class:`~gpff_opt.plant.closed_loop.ClosedLoop` with
G = k0/(m0 δ² + d0 δ).

Positions: ``r`` and ``y`` are displacements from the start position ρ (``position``),
zero before k = 0; effects see the absolute position x = ρ + y.  Running the same machine
from another ρ (:meth:`TrialSimulator.at`) changes what the position-dependent effects do.

The one-step map is a CasADi SX function; ``Function.mapaccum`` runs the samples in
CasADi's virtual machine (no Python loop per sample) in blocks of 4096 samples, the
last state of one block starting the next.  The block maps are built once per machine (and
block length) and cached — shared by :meth:`TrialSimulator.at` — so any N reuses them;
numpy draws the measurement noise (one :class:`numpy.random.Generator`, fresh noise on
every call, reproducible from ``seed``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .._validation import as_signal, as_vector, check_nonnegative, check_positive
from ..errors import InputError, InputTypeError, ShapeError
from .closed_loop import ClosedLoop, make_rng, noise_levels, per_axis
from .effects import CASADI_OPS, Effect, EffectTerms, StepContext
from .lti import DiscreteTF, mass_damper
from .trial import TrialRecord

__all__ = ["AxisPlant", "TrialSimulator", "symbolic_step"]


@dataclass(frozen=True)
class AxisPlant:
    """One axis of the simulated machine: m0 δ²y + d0 δy = k0 u − effects.

    Parameters
    ----------
    mass : float
        Nominal moving mass m0 (kg), > 0.
    damping : float
        Nominal viscous damping d0 (N s/m), ≥ 0.
    gain : float
        Nominal force constant k0 (dimensionless multiplier on the input force), > 0.
    effects : sequence of Effect
        Position-dependent and nonlinear effects acting on this axis.
    """

    mass: float
    damping: float = 0.0
    gain: float = 1.0
    effects: Sequence[Effect] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        object.__setattr__(self, "mass", check_positive(self.mass, "mass"))
        object.__setattr__(self, "damping", check_nonnegative(self.damping, "damping"))
        object.__setattr__(self, "gain", check_positive(self.gain, "gain"))
        effects = self.effects
        if isinstance(effects, Effect):
            effects = (effects,)
        effects = tuple(effects)
        for j, eff in enumerate(effects):
            if not isinstance(eff, Effect):
                raise InputTypeError(f"effects[{j}]: expected an Effect, got {type(eff).__name__}")
        object.__setattr__(self, "effects", effects)

    def linear_model(self, Ts: float) -> DiscreteTF:
        """The nominal (effect-free) model G = k0/(m0 δ² + d0 δ)."""
        return self.gain * mass_damper(self.mass, self.damping, Ts)


class _Machine:
    """Plant axes + controllers + compiled maps; shared by simulators of the same machine."""

    #: samples per compiled ``mapaccum`` block
    BLOCK = 4096

    def __init__(self, axes: list[AxisPlant], controllers: list[DiscreteTF], Ts: float) -> None:
        self.axes = axes
        self.controllers = controllers
        self.Ts = Ts
        self.n_axes = len(axes)
        for i, ax in enumerate(axes):
            for eff in ax.effects:
                eff.check(i, self.n_axes)
        self.closed_loop = ClosedLoop([ax.linear_model(Ts) for ax in axes], controllers)
        self.ss = [C.to_ss() for C in controllers]
        self.n_xc = [A.shape[0] for A, _, _, _ in self.ss]
        self.n_eff = [[int(e.n_states) for e in ax.effects] for ax in axes]
        n = self.n_axes
        self.nx = 4 * n + sum(self.n_xc) + sum(sum(k) for k in self.n_eff)
        self._step = None
        self._maps: dict[int, Any] = {}

    # state layout: [y (n), v (n), a (n), u (n), x_c per axis, effect states per axis/effect]
    def initial_state(self, x0: np.ndarray) -> np.ndarray:
        parts = [np.zeros(4 * self.n_axes + sum(self.n_xc))]
        for ax, ns in zip(self.axes, self.n_eff):
            for eff, k in zip(ax.effects, ns):
                s0 = np.asarray(eff.initial_state(x0), dtype=float).ravel()
                if s0.size != k:
                    raise ShapeError(
                        f"{type(eff).__name__}.initial_state: expected {k} states, got {s0.size}"
                    )
                parts.append(s0)
        return np.concatenate(parts)

    def step(self) -> Any:
        """The CasADi one-step map (X(k−1), p(k), x0) → X(k), built once."""
        if self._step is not None:
            return self._step
        import casadi as ca

        axes = [(ax.mass, ax.damping, ax.gain, ax.effects) for ax in self.axes]
        X, p, X0, Xn, _, _ = symbolic_step(axes, self.ss, self.Ts, self.n_eff, with_noise=True)
        self._step = ca.Function("gpff_step", [X, p, X0], [Xn], ["X", "p", "x0"], ["X_next"])
        return self._step

    def trial_map(self, n: int) -> Any:
        """The compiled n-sample map (``mapaccum``), cached per n."""
        fn = self._maps.get(n)
        if fn is None:
            fn = self.step().mapaccum("gpff_trial", n)
            self._maps[n] = fn
        return fn

    def run(self, r: np.ndarray, f: np.ndarray, noise: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Simulate one trial; returns the true output y (N, n) and the input u (N, n).

        The N samples run as ⌈N/B⌉ calls of one B-sample ``mapaccum`` (B = ``BLOCK``), the
        last state of a block starting the next: the same arithmetic as ``mapaccum(N)``
        (bit-identical here), but built in milliseconds once per machine instead of
        0.6–2 s per N (measured for N = 1e5).
        """
        N, n = r.shape
        P = np.vstack([r.T, f.T, noise.T])
        X = np.empty((self.nx, N))
        state = self.initial_state(x0)
        for k0 in range(0, N, self.BLOCK):
            k1 = min(N, k0 + self.BLOCK)
            Xs = self.trial_map(k1 - k0)(state, P[:, k0:k1], x0).full()
            X[:, k0:k1] = Xs
            state = Xs[:, -1]
        if not np.all(np.isfinite(X)):
            raise InputError(
                "simulation diverged (non-finite states); check the effects' sizes against the "
                "loop's robustness and the explicit-evaluation limit of stiff effects"
            )
        return X[0:n].T.copy(), X[3 * n:4 * n].T.copy()


class TrialSimulator:
    """Closed-loop trials of a machine with position-dependent, nonlinear effects.

    Satisfies the :class:`~gpff_opt.plant.trial.Trial` protocol: ``sim(f, theta=None)``
    returns a :class:`~gpff_opt.plant.trial.TrialRecord` with e = r − y_measured.

    Parameters
    ----------
    plant_axes : AxisPlant or sequence of AxisPlant
        One entry per (decoupled) axis.
    controllers : DiscreteTF or sequence of DiscreteTF
        Feedback controller per axis (one controller is used on every axis); anything
        :meth:`DiscreteTF.from_any` accepts.
    r : array_like, shape (N, n_axes) or (N,)
        Reference displacement from the start position (m), zero before k = 0.
    Ts : float
        Sampling time (s).
    position : array_like, shape (n_axes,), optional
        Start position ρ (m); default zeros.
    noise_std : float or array_like, shape (n_axes,)
        Std of white measurement noise on each measured output (m).
    seed : int, numpy Generator or None
        Seed of the noise generator; every call draws new noise.

    Attributes
    ----------
    closed_loop : ClosedLoop
        The nominal linear loop (no effects), e.g. for the ILCBF model SG0.

    Examples
    --------
    >>> from gpff_opt.plant import simulator, effects, controllers
    >>> import numpy as np
    >>> Ts = 1e-4
    >>> ax = simulator.AxisPlant(2.0, 10.0, effects=[effects.ForceConstantRipple(0.05, 0.03)])
    >>> C = controllers.pid_lowpass(200.0, 2.0, Ts)
    >>> r = np.zeros(1000)
    >>> sim = simulator.TrialSimulator([ax], C, r, Ts, position=[0.1])
    >>> rec = sim(np.zeros(1000))
    """

    def __init__(self, plant_axes: Any, controllers: Any, r: Any, Ts: float,
                 position: Any = None, noise_std: Any = 0.0, seed: Any = None) -> None:
        Ts = check_positive(Ts, "Ts")
        axes = [plant_axes] if isinstance(plant_axes, AxisPlant) else list(plant_axes) \
            if isinstance(plant_axes, (list, tuple)) else None
        if not axes or not all(isinstance(ax, AxisPlant) for ax in axes):
            raise InputTypeError("plant_axes: expected an AxisPlant or a non-empty sequence of AxisPlant")
        ctrls = per_axis(controllers, "controllers", n_axes=len(axes), Ts=Ts)
        machine = _Machine(axes, ctrls, Ts)
        self._init(machine, r, position, noise_levels(noise_std, machine.n_axes), make_rng(seed))

    def _init(self, machine: _Machine, r: Any, position: Any, noise_std: np.ndarray,
              rng: np.random.Generator) -> None:
        self._machine = machine
        self.Ts = machine.Ts
        self.r = as_signal(r, "r", n_channels=machine.n_axes)
        if position is None:
            position = np.zeros(machine.n_axes)
        self.position = as_vector(position, "position", length=machine.n_axes)
        self.noise_std = noise_std
        self._rng = rng
        self._count = 0

    # ------------------------------------------------------------------ description
    @property
    def n_axes(self) -> int:
        return self._machine.n_axes

    @property
    def n_samples(self) -> int:
        return self.r.shape[0]

    @property
    def closed_loop(self) -> ClosedLoop:
        """The nominal linear loop, G_i = k0_i/(m0_i δ² + d0_i δ) with the controllers."""
        return self._machine.closed_loop

    @property
    def plant_axes(self) -> tuple[AxisPlant, ...]:
        return tuple(self._machine.axes)

    @property
    def controllers(self) -> tuple[DiscreteTF, ...]:
        return tuple(self._machine.controllers)

    def __repr__(self) -> str:
        n_eff = sum(len(ax.effects) for ax in self._machine.axes)
        return (f"TrialSimulator(n_axes={self.n_axes}, N={self.n_samples}, Ts={self.Ts!r}, "
                f"position={self.position.tolist()}, effects={n_eff})")

    def at(self, position: Any, r: Any = None) -> "TrialSimulator":
        """The same machine (compiled maps and noise generator shared) at another start position.

        Parameters
        ----------
        position : array_like, shape (n_axes,)
            New start position ρ (m).
        r : array_like, optional
            New reference; default the current one.
        """
        new = object.__new__(TrialSimulator)
        new._init(self._machine, self.r if r is None else r, position, self.noise_std, self._rng)
        return new

    # ------------------------------------------------------------------ running
    def __call__(self, f: Any = None, theta: Any = None) -> TrialRecord:
        """Run one trial with feedforward ``f`` (N), shape (N, n_axes) or (N,); None = 0."""
        N, n = self.r.shape
        f = np.zeros((N, n)) if f is None else as_signal(f, "f", n_samples=N, n_channels=n)
        if np.any(self.noise_std > 0):
            noise = self._rng.standard_normal((N, n)) * self.noise_std
        else:
            noise = np.zeros((N, n))
        y_true, u = self._machine.run(self.r, f, noise, self.position)
        y_meas = y_true + noise
        rec = TrialRecord(
            position=self.position, Ts=self.Ts, r=self.r, f=f, e=self.r - y_meas, u=u, y=y_meas,
            repeat=self._count, theta=theta,
            meta={"simulator": "TrialSimulator", "noise_std": self.noise_std.copy(),
                  "e_true": self.r - y_true},
        )
        self._count += 1
        return rec

    run = __call__


def symbolic_step(axes: Sequence[tuple], ss: Sequence[tuple], Ts: float, n_states: Sequence[Sequence[int]],
                  with_noise: bool = True) -> tuple:
    """The symbolic (CasADi SX) closed-loop step of every axis: one sample of the plant with its
    effects, solved exactly with the controller's direct feedthrough (module docstring).

    Parameters
    ----------
    axes : sequence of (mass, damping, gain, effects)
        Per axis; mass (kg), damping (N·s/m) and gain (N per unit input) may be symbolic.
    ss : sequence of (A, B, C, D)
        State-space realisation of every controller.
    Ts : float
        Sample time (s).
    n_states : sequence of sequence of int
        Number of states of every effect of every axis.
    with_noise : bool
        Whether p carries the measurement noise (p = [r; f; noise], else [r; f]).

    Returns
    -------
    X, p, X0, X_next, y, u
        The state, input and start-position symbols, the next state, and the new output and
        plant input of every axis (lists of SX).

    Raises
    ------
    ShapeError
        If an effect's ``next_state`` returns another number of states than it declares.
    """
    import casadi as ca

    n = len(axes)
    n_xc = [A.shape[0] for A, _, _, _ in ss]
    nx = 4 * n + sum(n_xc) + sum(sum(k) for k in n_states)
    X = ca.SX.sym("X", nx)
    p = ca.SX.sym("p", (3 if with_noise else 2) * n)
    X0 = ca.SX.sym("x0", n)
    y = [X[i] for i in range(n)]
    v = [X[n + i] for i in range(n)]
    a = [X[2 * n + i] for i in range(n)]
    u_prev = [X[3 * n + i] for i in range(n)]
    off = 4 * n
    xc = []
    for k in n_xc:
        xc.append(X[off:off + k])
        off += k
    est: list[list[Any]] = []
    for ns in n_states:
        row = []
        for k in ns:
            row.append([X[off + j] for j in range(k)])
            off += k
        est.append(row)
    x_abs = [X0[i] + y[i] for i in range(n)]
    x0 = [X0[i] for i in range(n)]
    r, f = [p[i] for i in range(n)], [p[n + i] for i in range(n)]
    # the controller sees r − noise − y; without noise, r − y (no zero term in the expression)
    r_meas = [p[i] - p[2 * n + i] for i in range(n)] if with_noise else r

    y_new, v_new, a_new, u_new, xc_new = [], [], [], [], []
    for i, (mass, damping, gain, effects) in enumerate(axes):
        terms = EffectTerms()
        for eff, s in zip(effects, est[i]):
            ctx = StepContext(axis=i, x=x_abs, v=v, a=a, u=u_prev, x0=x0, state=s, Ts=Ts, ops=CASADI_OPS)
            terms = terms + eff.terms(ctx)
        m = mass * (1.0 + terms.mass)
        d = damping + terms.damping
        kf = gain * (1.0 + terms.gain)
        den = m / Ts + d
        av = kf / den                                   # v(k) = av·u(k) + bv
        bv = (m * v[i] / Ts - terms.force) / den
        alpha, beta = Ts * av, y[i] + Ts * bv           # y(k) = beta + alpha·u(k)
        A, B, C, D = ss[i]
        dc = float(D[0, 0])
        fb_free = ca.mtimes(ca.DM(C), xc[i]) if n_xc[i] else 0.0
        u_i = (f[i] + fb_free + dc * (r_meas[i] - beta)) / (1.0 + dc * alpha)
        v_i = av * u_i + bv
        y_i = y[i] + Ts * v_i
        e_c = r_meas[i] - y_i                           # measured error, controller input
        if n_xc[i]:
            xc_new.append(ca.mtimes(ca.DM(A), xc[i]) + ca.DM(B) * e_c)
        y_new.append(y_i)
        v_new.append(v_i)
        a_new.append((v_i - v[i]) / Ts)
        u_new.append(u_i)

    st_new = []
    x_abs_new = [X0[i] + y_new[i] for i in range(n)]
    for i, (_, _, _, effects) in enumerate(axes):
        for eff, s, k in zip(effects, est[i], n_states[i]):
            if k == 0:
                continue
            prev = StepContext(axis=i, x=x_abs, v=v, a=a, u=u_prev, x0=x0, state=s, Ts=Ts, ops=CASADI_OPS)
            new = StepContext(axis=i, x=x_abs_new, v=v_new, a=a_new, u=u_new, x0=x0, state=s, Ts=Ts,
                              ops=CASADI_OPS)
            nxt = list(eff.next_state(prev, new))
            if len(nxt) != k:
                raise ShapeError(f"{type(eff).__name__}.next_state: expected {k} states, got {len(nxt)}")
            st_new.extend(nxt)
    Xn = ca.vertcat(*y_new, *v_new, *a_new, *u_new, *xc_new, *st_new)
    return X, p, X0, Xn, y_new, u_new
