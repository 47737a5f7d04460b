"""Nonlinear, position-dependent closed-loop trial simulator (CasADi ``mapaccum``).

Sample-timing convention (:mod:`gpff_opt.plant.axis`): the encoder reads y(k) at t_k = k·Ts,
e(k) = r(k) − y(k), u(k) = f(k) + (C e)(k), and the amplifier holds gain·u(k) on
[t_k + τ, t_{k+1} + τ), τ = ``AxisPlant.delay``·Ts.  Per axis the plant is one of

* ``"delta"`` (legacy, paper Section II-A): m(·)·δ²y(k) + d(·)·δy(k) = k(·)·u_τ(k) − F(·),
  δ = (1 − q⁻¹)/Ts, written with the velocity state v(k) = δy(k) as

      v(k) = (k·u_τ(k) − F + m·v(k−1)/Ts) / (m/Ts + d),     y(k) = y(k−1) + Ts·v(k),

  u_τ(k) = (1 − α) u(k − n) + α u(k − n − 1) for τ = n + α (u_τ = u(k) without delay);
* ``"zoh"``: the exact ZOH sampling of m ẍ + d ẋ = k·u(t − τ) − F over [t_{k−1}, t_k), the hold
  split exactly at α·Ts for a fractional delay, the machine force F held over the interval
  (frictions: below),
  the state [y, ẏ] (v is the continuous velocity);
* ``"tf"``: a discrete force→position G(q⁻¹) in its state space, driven by k·u_τ(k) − F.

Every position/velocity-dependent quantity (the effects' terms) is evaluated at the previous
sample; the force-constant terms multiply the delayed amplifier force.  Exception: a friction
of the axis' own velocity (:meth:`~gpff_opt.plant.effects.Effect.friction`) on a "zoh" plant, or
on a "tf" plant with D_G = 0, is integrated along the interval instead of held — linearised with
a secant slope that is integrated exactly (stable however stiff: sticking within a sample), the
remainder averaged along the predicted velocity path (exact for tanh: a velocity crossing zero
within the sample).  Against the continuous machine (scipy ``solve_ivp``) a sharp Coulomb
friction tanh(v/1.5e-4) at 2.7 kHz is then reproduced to 0.2 % ("zoh") / 1 % ("tf") of its
effect, where the held force missed by 8 % / 28 % (``tests/test_interval_force.py``).  The controller runs in its
transposed-direct-form-II state space (A_c, B_c, C_c, D_c) (:meth:`DiscreteTF.to_ss`) on
the measured error r − y − n, and the algebraic loop

    u(k) = f(k) + C_c x_c(k) + D_c·(r(k) − n(k) − y(k)),   y(k) = β + α·u(k)

is solved exactly per step: u = (f + C_c x_c + D_c (r − n − β)) / (1 + D_c α) (α = 0 when y(k)
does not depend on u(k): "zoh", or a delay of a sample or more).  Without effects this is
exactly the loop of :class:`~gpff_opt.plant.closed_loop.ClosedLoop` with G = G0 of
:meth:`AxisPlant.linear_model`.

Every trial starts from the loop's static equilibrium at its start position ρ
(:class:`RestSolver`): with the effects' static forces there, integral action holds them with
y = 0; without it the axis rests with a static error, which the trial then shows.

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

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .._validation import as_signal, as_vector, check_nonnegative, check_positive
from ..errors import InputError, InputTypeError, ShapeError
from .closed_loop import ClosedLoop, make_rng, noise_levels, per_axis
from .effects import CASADI_OPS, Effect, EffectTerms, StepContext
from .axis import AxisPlant, split_delay, zoh_gamma, zoh_phi, _zoh_input_weights
from .lti import DiscreteTF
from .trial import TrialRecord

__all__ = ["AxisPlant", "TrialSimulator", "symbolic_step", "RestSolver", "state_layout"]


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
        self.layout = state_layout(self.n_axes, self.n_xc, self.n_eff, axes)
        self.nx = self.layout.nx
        self._step: Any = None  # the CasADi Function of step(), built on first use
        self._rest: RestSolver | None = None
        self._maps: dict[int, Any] = {}

    def rest_solver(self) -> "RestSolver":
        if self._rest is None:
            self._rest = RestSolver([(ax.mass, ax.damping, ax.gain, ax.effects) for ax in self.axes],
                                    self.axes, self.controllers, self.Ts, self.layout)
        return self._rest

    def initial_state(self, x0: np.ndarray) -> np.ndarray:
        """The state the trial starts from: the static equilibrium at ρ = x0 (module docstring)."""
        return self.rest_solver().state(x0)

    def step(self) -> Any:
        """The CasADi one-step map (X(k−1), p(k), x0) → X(k), built once."""
        if self._step is not None:
            return self._step
        import casadi as ca

        axes = [(ax.mass, ax.damping, ax.gain, ax.effects) for ax in self.axes]
        X, p, X0, Xn, _, _ = symbolic_step(axes, self.ss, self.Ts, self.n_eff, with_noise=True, plants=self.axes)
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

        Returns
        -------
        TrialSimulator
        """
        new = object.__new__(TrialSimulator)
        new._init(self._machine, self.r if r is None else r, position, self.noise_std, self._rng)
        return new

    # ------------------------------------------------------------------ running
    def __call__(self, f: Any = None, theta: Any = None) -> TrialRecord:
        """Run one trial with feedforward ``f`` (N), shape (N, n_axes) or (N,); None = 0.

        Parameters
        ----------
        f : array_like, shape (N, n_inputs) or (N,), optional
            Feedforward force (N); zero when omitted.
        theta : array_like, shape (n_theta,), optional
            The parameters that produced ``f``, stored in the record.

        Returns
        -------
        TrialRecord
            The measured trial: error e (m), measured output y (m), plant input u (N), with
            ``meta['e_true']`` the noise-free error.
        """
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


@dataclass(frozen=True)
class StateLayout:
    """Where each part of the simulator state lives (indices into X).

    ``[y (n), v (n), a (n), u (n), x_c per axis, effect states per axis/effect,
    delay buffers per axis (u(k−1), …, u(k−L)), plant states per axis ("tf" plants)]``.
    For "zoh" plants v is the continuous velocity at t_k; otherwise v = δy.
    """

    n: int
    xc: tuple          # (offset, size) per axis
    eff: tuple         # per axis: tuple of (offset, size) per effect
    buf: tuple         # (offset, size) per axis
    plant: tuple       # (offset, size) per axis
    nx: int


def state_layout(n: int, n_xc: Sequence[int], n_states: Sequence[Sequence[int]], plants: Sequence[Any] | None) -> StateLayout:
    """The :class:`StateLayout` of a machine (``plants`` None: legacy δ plants without delay)."""
    off = 4 * n
    xc = []
    for k in n_xc:
        xc.append((off, int(k)))
        off += int(k)
    eff = []
    for ns in n_states:
        row = []
        for k in ns:
            row.append((off, int(k)))
            off += int(k)
        eff.append(tuple(row))
    buf, pl = [], []
    for i in range(n):
        L = 0 if plants is None or plants[i] is None else plants[i].buffer_length
        buf.append((off, L))
        off += L
    for i in range(n):
        P = None if plants is None else plants[i]
        k = P.tf.order if P is not None and P.discretisation == "tf" else 0
        pl.append((off, k))
        off += k
    return StateLayout(n, tuple(xc), tuple(eff), tuple(buf), tuple(pl), off)


#: smallest velocity step (m/s) of the friction's secant slope (a smaller predicted change takes
#: the secant over this step, ≈ the tangent; rounding costs at most ~2e-6·|g| of J, J ~ |g|/v_eps)
SECANT_SMALL = 1e-10


def _is_zero(v: Any) -> bool:
    return isinstance(v, (int, float)) and v == 0.0


def _e12(x: Any) -> tuple[Any, Any]:
    """((1 − e^{−x})/x, (x − 1 + e^{−x})/x²) for symbolic x from one ``expm1``; a 7-term Horner
    series below |x| < 1e-2 (truncation < 3e-19, the closed form's cancellation there < 5e-14)."""
    import casadi as ca

    small = ca.fabs(x) < 1e-2
    xs = ca.if_else(small, 1.0, x)
    em = ca.expm1(-xs)
    s1, s2 = 0.0, 0.0
    for k in range(6, -1, -1):                  # Σ (−x)^k/(k+1)!  and  Σ (−x)^k/(k+2)!
        s1 = 1.0 / math.factorial(k + 1) - x * s1
        s2 = 1.0 / math.factorial(k + 2) - x * s2
    return ca.if_else(small, s1, -em / xs), ca.if_else(small, s2, (xs + em) / (xs * xs))


def _zoh_step_weights(m: Any, d: Any, Ts: float, al: float) -> tuple:
    """(Φ₁₂, Φ₂₂, Γ_y, Γ_v, g2y, g2v, g1y, g1v) of the ZOH mass–damper (:func:`zoh_phi`,
    :func:`zoh_gamma`, :func:`_zoh_input_weights`): plain numbers for numeric m, d; for symbolic
    ones the same quantities with one ``expm1`` per sub-interval (Φ₂₂ = 1 − x·e₁)."""
    if isinstance(m, float) and isinstance(d, float):
        p12, p22 = zoh_phi(m, d, Ts)
        gy, gv = zoh_gamma(m, d, Ts)
        return (p12, p22, gy, gv) + tuple(_zoh_input_weights(m, d, Ts, al))

    def parts(h: float) -> tuple:
        x = d / m * h
        e1, e2 = _e12(x)
        return h * e1, 1.0 - x * e1, h * h * e2 / m, h * e1 / m      # Φ₁₂, Φ₂₂, Γ_y, Γ_v over h

    p12, p22, gy, gv = parts(Ts)
    if al == 0.0:
        return p12, p22, gy, gv, gy, gv, 0.0, 0.0
    q12, q22, g2y, g2v = parts((1.0 - al) * Ts)
    _, _, a1y, a1v = parts(al * Ts)
    return p12, p22, gy, gv, g2y, g2v, a1y + q12 * a1v, q22 * a1v


def _tf_friction(frictions: list, v_sym: Any, AG: np.ndarray, BG: np.ndarray, CG: np.ndarray, xg: Any,
                 y_k: Any, v_last: Any, w_other: Any, Ts: float) -> Any:
    """The friction force held over [t_k, t_{k+1}) on a strictly proper "tf" plant (N).

    The plant has no velocity state; its output over the coming interval is y(k+1) = C_G A_G x_G
    + c·Ts·w(k), c = C_G B_G/Ts, so the interval's mean velocity v̄ = a + c·w(k), a = (C_G A_G x_G −
    y(k))/Ts, is known as a function of the force.  The friction is that of a straight velocity
    path with mean v̄ starting at (v_last + v̄)/2 (v_last: the mean velocity of the last
    interval), solved linearly implicitly in v̄ with a secant slope J (stable for stiff J·c, as
    the "zoh" step): stage 1 linearises g about v_last, stage 2 averages g along the path of the
    stage-1 v̄ (:meth:`Effect.friction_mean`) and linearises about it.
    """
    import casadi as ca

    a = ((ca.mtimes(ca.DM(CG @ AG), xg) if AG.shape[0] else 0.0) - y_k) / Ts
    c = float((CG @ BG).ravel()[0]) / Ts if AG.shape[0] else 0.0
    g_sum = sum(g for _, g in frictions)

    def g_at(v: Any) -> Any:
        return ca.substitute(g_sum, v_sym, v)

    g_last = g_at(v_last)
    vh = a + c * (w_other - g_last)                     # the held-force prediction, for the slope
    dv = vh - v_last
    dv = ca.if_else(ca.fabs(dv) <= SECANT_SMALL, SECANT_SMALL, dv)
    J = (g_at(v_last + dv) - g_last) / dv
    # stage 1: w = w_o − g(v_last) − J·(v̄ − v_last),  v̄ = a + c·w
    w1 = (w_other - g_last - J * (a - v_last)) / (1.0 + J * c)
    vbar = a + c * w1
    v0 = 0.5 * (v_last + vbar)
    g_mean = sum(eff.friction_mean(v0, 2.0 * vbar - v0, CASADI_OPS) for eff, _ in frictions)
    # stage 2: w = w_o − ḡ − J·(v̄ − v̄₁): the friction is w_o − w
    w2 = (w_other - g_mean - J * (a - vbar)) / (1.0 + J * c)
    return w_other - w2


def symbolic_step(axes: Sequence[tuple], ss: Sequence[tuple], Ts: float, n_states: Sequence[Sequence[int]],
                  with_noise: bool = True, plants: Sequence[Any] | None = None) -> tuple:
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
    plants : sequence of AxisPlant, optional
        The plant structure of every axis (discretisation, delay, tf; its numbers are taken
        from ``axes``).  None: the legacy δ plant without delay.

    Returns
    -------
    X, p, X0, X_next, y, u
        The state, input and start-position symbols, the next state, and the new output and
        plant input of every axis (lists of SX).

    Raises
    ------
    ShapeError
        If an effect's ``next_state`` returns another number of states than it declares.
    InputError
        If an effect changes the mass or damping of a "tf" plant (it has neither).
    """
    import casadi as ca

    n = len(axes)
    n_xc = [A.shape[0] for A, _, _, _ in ss]
    lay = state_layout(n, n_xc, n_states, plants)
    X = ca.SX.sym("X", lay.nx)
    p = ca.SX.sym("p", (3 if with_noise else 2) * n)
    X0 = ca.SX.sym("x0", n)
    y = [X[i] for i in range(n)]
    v = [X[n + i] for i in range(n)]
    a = [X[2 * n + i] for i in range(n)]
    u_prev = [X[3 * n + i] for i in range(n)]
    xc = [X[o:o + k] for o, k in lay.xc]
    est = [[[X[o + j] for j in range(k)] for o, k in row] for row in lay.eff]
    bufs = [[X[o + j] for j in range(k)] for o, k in lay.buf]
    xgs = [X[o:o + k] for o, k in lay.plant]
    x_abs = [X0[i] + y[i] for i in range(n)]
    x0 = [X0[i] for i in range(n)]
    r, f = [p[i] for i in range(n)], [p[n + i] for i in range(n)]
    # the controller sees r − noise − y; without noise, r − y (no zero term in the expression)
    r_meas = [p[i] - p[2 * n + i] for i in range(n)] if with_noise else r

    y_new, v_new, a_new, u_new, xc_new, buf_new, xg_new = [], [], [], [], [], [], []
    for i, (mass, damping, gain, effects) in enumerate(axes):
        P = None if plants is None else plants[i]
        kind = "delta" if P is None else P.discretisation
        nd, al = (0, 0.0) if P is None else split_delay(P.delay)
        buf = bufs[i]
        terms = EffectTerms()
        # frictions integrated along the interval: "zoh", and "tf" plants whose y(k) does not
        # depend on the force of sample k (D_G = 0); elsewhere held at v(k − 1) with the other forces
        along = kind == "zoh" or (kind == "tf" and P is not None and float(P.tf.to_ss()[3][0, 0]) == 0.0)
        frictions, v_sym = [], ca.SX.sym("v_path")
        for eff, s in zip(effects, est[i]):
            g = eff.friction(v_sym, CASADI_OPS) if along else None
            if g is not None:                           # integrated along the interval, below
                frictions.append((eff, g))
                continue
            ctx = StepContext(axis=i, x=x_abs, v=v, a=a, u=u_prev, x0=x0, state=s, Ts=Ts, ops=CASADI_OPS)
            terms = terms + eff.terms(ctx)
        # actuator force kf·u − F_t: the gain terms and an effect's input delay applied
        kf, F_t = terms.actuator(gain)
        # the interpolated delayed input u_τ(k) = c_now·u(k) + past  ("delta" and "tf")
        if nd == 0:
            c_now, past = 1.0 - al, (al * buf[0] if al > 0.0 else 0.0)
        else:
            c_now = 0.0
            past = (1.0 - al) * buf[nd - 1] + (al * buf[nd] if al > 0.0 else 0.0)
        A, B, C, D = ss[i]
        dc = float(D[0, 0])
        fb_free = ca.mtimes(ca.DM(C), xc[i]) if n_xc[i] else 0.0
        if kind == "delta":
            m = mass * (1.0 + terms.mass)
            d = damping + terms.damping
            den = m / Ts + d
            if P is None or P.is_legacy:                # m δ²y + d δy = k u − F  (v(k) = av·u(k) + bv)
                av = kf / den
                bv = (m * v[i] / Ts - F_t) / den
            else:
                av = kf * c_now / den
                bv = (kf * past + m * v[i] / Ts - F_t) / den
            alpha, beta = Ts * av, y[i] + Ts * bv       # y(k) = beta + alpha·u(k)
            u_i = (f[i] + fb_free + dc * (r_meas[i] - beta)) / (1.0 + dc * alpha)
            v_i = av * u_i + bv
            y_i = y[i] + Ts * v_i
        elif kind == "zoh":
            m = mass * (1.0 + terms.mass)
            d = damping + terms.damping
            fm = -F_t                           # machine force held over [t_{k−1}, t_k)
            if frictions:
                # a friction g(v) along the interval, not held at g(v0) (exponential Rosenbrock
                # with a secant slope, two stages): g ≈ g(v0) + J·(v − v0) joins the damping and
                # is integrated exactly — stable however stiff J·Ts/m is (a stick inside the
                # sample); the remainder g − g(v0) − J·(v − v0) is averaged along the straight
                # path from v0 to the end velocity this linearised step predicts (exactly for
                # tanh, :meth:`Effect.friction_mean`) and held, so a velocity that crosses zero
                # within the sample meets the friction the continuous machine meets.  Measured
                # against solve_ivp (tests/test_interval_force.py)
                g_sum = sum(g for _, g in frictions)
                g0 = ca.substitute(g_sum, v_sym, v[i])
                # the slope: the secant of g from v0 to the end velocity with g(v0) held (a
                # tangent would brake a breakaway from rest, where v leaves the band of width
                # v_eps within the sample; the secant is the tangent where v stays in the band)
                _, p22h, _, gvh, _, w2v, _, w1v = _zoh_step_weights(m, d, Ts, al)
                v_held = p22h * v[i] + gvh * (fm - g0) + kf * (w2v * buf[nd] + (w1v * buf[nd + 1] if al > 0.0 else 0.0))
                dv_h = v_held - v[i]
                dv_h = ca.if_else(ca.fabs(dv_h) <= SECANT_SMALL, SECANT_SMALL, dv_h)
                J = (ca.substitute(g_sum, v_sym, v[i] + dv_h) - g0) / dv_h
                d = d + J
                fm = fm - g0 + J * v[i]
            if frictions:
                p12, p22, gy, gv, g2y, g2v, g1y, g1v = _zoh_step_weights(m, d, Ts, al)
            else:                                       # (unchanged: bit-identical to before)
                sym = not (isinstance(m, float) and isinstance(d, float))
                ops = CASADI_OPS if sym else None
                p12, p22 = zoh_phi(m, d, Ts, ops)
                gy, gv = zoh_gamma(m, d, Ts, ops)
                g2y, g2v, g1y, g1v = _zoh_input_weights(m, d, Ts, al, ops)
            ua = buf[nd]
            ub = buf[nd + 1] if al > 0.0 else 0.0
            if frictions:
                v_pred = p22 * v[i] + gv * fm + kf * (g2v * ua + g1v * ub)
                g_mean = sum(eff.friction_mean(v[i], v_pred, CASADI_OPS) for eff, _ in frictions)
                fm = fm - (g_mean - g0 - J * (0.5 * (v_pred - v[i])))
            y_i = y[i] + p12 * v[i] + gy * fm + kf * (g2y * ua + g1y * ub)
            v_i = p22 * v[i] + gv * fm + kf * (g2v * ua + g1v * ub)
            u_i = f[i] + fb_free + dc * (r_meas[i] - y_i)
        else:  # "tf": w(k) = kf·u_τ(k) − F into G's state space (A_G, B_G, C_G, D_G)
            if not (_is_zero(terms.mass) and _is_zero(terms.damping)):
                raise InputError(f"axis {i}: an effect changes the mass or damping of a 'tf' plant, which has "
                                 "neither; use force terms (or a mass-damper plant)")
            if P is None:  # kind "tf" comes from a plant (kind is "delta" without one)
                raise InputError(f"plants[{i}]: expected the 'tf' plant of axis {i}, got None")
            AG, BG, CG, DG = P.tf.to_ss()
            dg = float(DG[0, 0])
            w_free = kf * past - F_t
            yfree = (ca.mtimes(ca.DM(CG), xgs[i]) if AG.shape[0] else 0.0) + dg * w_free
            alpha = dg * kf * c_now
            u_i = (f[i] + fb_free + dc * (r_meas[i] - yfree)) / (1.0 + dc * alpha)
            y_i = yfree + alpha * u_i
            v_i = (y_i - y[i]) / Ts
            w = kf * (c_now * u_i + past) - F_t
            if frictions:
                w = w - _tf_friction(frictions, v_sym, AG, BG, CG, xgs[i], y_i, v_i, w, Ts)
            if AG.shape[0]:
                xg_new.append(ca.mtimes(ca.DM(AG), xgs[i]) + ca.DM(BG) * w)
        e_c = r_meas[i] - y_i                           # measured error, controller input
        if n_xc[i]:
            xc_new.append(ca.mtimes(ca.DM(A), xc[i]) + ca.DM(B) * e_c)
        if buf:
            buf_new.extend([u_i] + buf[:-1])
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
    Xn = ca.vertcat(*y_new, *v_new, *a_new, *u_new, *xc_new, *st_new, *buf_new, *xg_new)
    return X, p, X0, Xn, y_new, u_new


def _dc(factors: Sequence[np.ndarray]) -> float:
    """Π p(1) of polynomial factors in q⁻¹ (exactly 0 with a (1 − q⁻¹) factor)."""
    out = 1.0
    for fct in factors:
        out *= float(np.sum(fct))
    return out


def _rest_maps(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(P1, P2) with x = P1·w + P2·y the rest state of x(k+1) = A x + B w, y = C x + D w for a
    constant input w and output y (least squares of the stacked, consistent system)."""
    k = A.shape[0]
    if k == 0:
        return np.zeros(0), np.zeros(0)
    M = np.vstack([np.eye(k) - A, C])
    P1 = np.linalg.lstsq(M, np.concatenate([B[:, 0], [-D[0, 0]]]), rcond=None)[0]
    P2 = np.linalg.lstsq(M, np.concatenate([np.zeros(k), [1.0]]), rcond=None)[0]
    return P1, P2


class RestSolver:
    """The static equilibrium of the closed loop at a start position ρ, and the simulator state there.

    At rest before a trial (r = f = 0, v = a = 0) every axis satisfies the controller's DC relation
    a_C(1)·u0 = b_C(1)·e0 with e0 = −y0, and the plant's a_G(1)·y0 = b_G(1)·(k(x)·u0 − F(x)) with
    the effects' force F and gain terms at x = ρ + y0 (a free mass: k u0 = F).  With integral action
    (a_C(1) = 0) this gives y0 = 0 and the integrator holds u0 = F(ρ)/k; without it the static
    error y0 ≠ 0 (−k·C(1)·y0 = F(ρ + y0) for a free mass).  Solved by Newton's method with the
    exact (CasADi) Jacobian of the effect terms; the controller, delay-buffer, plant and effect
    states then follow from the rest values (``Effect.rest_state``).

    Parameters
    ----------
    axes : sequence of (mass, damping, gain, effects)
        As for :func:`symbolic_step` (numbers; ``extra`` symbols allowed when ``extra`` is given).
    plants : sequence of AxisPlant
        Plant structures.
    controllers : sequence of DiscreteTF
    Ts : float
    layout : StateLayout
    extra : casadi.SX, optional
        Additional symbolic parameters the effect terms depend on (passed to :meth:`solve`).
    """

    def __init__(self, axes: Sequence[tuple], plants: Sequence[Any], controllers: Sequence[DiscreteTF], Ts: float,
                 layout: StateLayout, extra: Any = None) -> None:
        import casadi as ca

        n = len(axes)
        self.n, self.layout, self.Ts = n, layout, Ts
        self.axes, self.plants, self.ctrls = list(axes), list(plants), list(controllers)
        self.ss = [C.to_ss() for C in controllers]
        self.has_effects = any(len(a[3]) for a in axes)
        self.aC1, self.bC1, self.aG1, self.bG1 = [], [], [], []
        for (mass, damping, gain, _), P, C in zip(axes, plants, controllers):
            g, nf, df = C.factors()
            self.aC1.append(_dc(df))
            self.bC1.append(g * _dc(nf))
            if P.discretisation == "tf":
                pol = P.polynomials(Ts)
            else:
                pol = P.polynomials(Ts, float(mass) if isinstance(mass, (int, float)) else P.mass,
                                    float(damping) if isinstance(damping, (int, float)) else P.damping, 1.0)
            self.aG1.append(_dc(pol["den_factors"]))
            self.bG1.append(float(np.sum(pol["bF"])))
        Y0, U0, X0 = ca.SX.sym("y0", n), ca.SX.sym("u0", n), ca.SX.sym("x0", n)
        th = ca.SX.sym("th", 0) if extra is None else extra
        y0l, u0l, x0l = [Y0[j] for j in range(n)], [U0[j] for j in range(n)], [X0[j] for j in range(n)]
        kf, F, S_all = [], [], []
        zero = [ca.SX(0.0) for _ in range(n)]
        for i, (mass, damping, gain, effects) in enumerate(axes):
            terms = EffectTerms()
            for eff, (_, sz) in zip(effects, layout.eff[i]):
                # the effect's state at rest, a function of the rest (y0, u0): part of the Jacobian
                st = list(eff.rest_state(i, x0l, y0l, u0l)) if sz else []
                if len(st) != sz:
                    raise ShapeError(f"{type(eff).__name__}.rest_state: expected {sz} states, got {len(st)}")
                S_all.extend(st)
                ctx = StepContext(axis=i, x=[X0[j] + Y0[j] for j in range(n)], v=zero, a=zero, u=u0l, x0=x0l,
                                  state=st, Ts=Ts, ops=CASADI_OPS)
                terms = terms + eff.terms(ctx)
            k_u, F_t = terms.actuator(gain)
            kf.append(k_u)
            F.append(F_t)
        KF, FF = ca.vertcat(*kf), ca.vertcat(*F)
        Z = ca.vertcat(Y0, U0)
        SS = ca.vertcat(*S_all) if S_all else ca.SX(0, 1)
        self._fn = ca.Function("rest_terms", [Y0, U0, X0, th], [KF, FF, ca.jacobian(KF, Z), ca.jacobian(FF, Z), SS])
        self._extra = extra is not None
        self._maps: dict = {}
        # rest states are linear in the rest values: x_c = P1 e0 + P2 u0 from (I − A) x_c = B e0,
        # C x_c + D e0 = u0 (observable realisation: a unique solution); likewise a tf plant's state
        self._xc_maps = [_rest_maps(A, B, C, D) for A, B, C, D in self.ss]
        # (a tf plant's axis only: the other plants have no plant state)
        self._xg_maps = {i: _rest_maps(*P.tf.to_ss()) for i, P in enumerate(plants) if P.discretisation == "tf"}

    def _mapped(self, nb: int) -> Any:
        fn = self._maps.get(nb)
        if fn is None:
            fn = self._fn if nb == 1 else self._fn.map(nb)
            self._maps[nb] = fn
        return fn

    def _eval(self, Y: np.ndarray, U: np.ndarray, X0: np.ndarray, th: np.ndarray) -> tuple:
        """Effect terms at rest for every trial: kf, F (nb, n), Jk, JF (nb, n, 2n), S (nb, n_s)."""
        nb, n = Y.shape
        out = self._mapped(nb)(Y.T, U.T, X0.T, th)
        kf, F = (np.asarray(out[j].full(), float).reshape(n, nb).T for j in (0, 1))
        Jk, JF = (np.asarray(out[j].full(), float).reshape(n, nb, 2 * n).transpose(1, 0, 2) for j in (2, 3))
        S = np.asarray(out[4].full(), float)
        S = S.reshape(S.shape[0], nb).T if S.size else np.zeros((nb, 0))
        return kf, F, Jk, JF, S

    def solve_many(self, X0: Any, theta: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """(y0, u0), shape (n_trials, n_axes) each: rest displacement and input at the start
        positions ``X0`` (n_trials, n_axes); Newton's method on all trials at once.

        Parameters
        ----------
        X0 : array_like, shape (n_trials, n_axes)
            Start positions ρ (m).
        theta : array_like, optional
            Values of the ``extra`` symbolic parameters (when the solver was built with them).

        Returns
        -------
        y0 : ndarray, shape (n_trials, n_axes)
            Static displacement from ρ (m).
        u0 : ndarray, shape (n_trials, n_axes)
            Static plant input (N).

        Raises
        ------
        InputError
            If Newton's method finds no equilibrium (e.g. a static force the loop cannot hold).
        """
        n = self.n
        X0 = np.asarray(X0, float).reshape(-1, n)
        nb = X0.shape[0]
        th = np.zeros(0) if theta is None else np.asarray(theta, float).ravel()
        Y, U = np.zeros((nb, n)), np.zeros((nb, n))
        if not self.has_effects:
            return Y, U
        aC, bC, aG, bG = (np.array(v) for v in (self.aC1, self.bC1, self.aG1, self.bG1))
        gain0 = np.array([float(a[2]) if isinstance(a[2], (int, float)) else 1.0 for a in self.axes])
        # row scales: R1 in units of the controller's DC output, R2 of the plant force
        s1 = np.maximum(np.abs(aC) + np.abs(bC) * 1e-6, 1e-300)
        s2 = np.maximum(np.abs(bG) * gain0, np.abs(aG) * 1e-6) + 1e-300
        done = np.zeros(nb, bool)
        eye = np.eye(n)
        for it in range(60):
            kf, F, Jk, JF, _ = self._eval(Y, U, X0, th)
            R1 = aC * U + bC * Y
            R2 = aG * Y - bG * (kf * U - F)
            res = np.concatenate([R1 / s1, R2 / s2], axis=1)
            if not np.all(np.isfinite(res[~done])):
                break
            done |= np.max(np.abs(res), axis=1) <= 1e-13 * (1.0 + np.max(np.abs(U), axis=1))
            if np.all(done):
                return Y, U
            J = np.zeros((nb, 2 * n, 2 * n))
            J[:, :n, :n] = eye * bC
            J[:, :n, n:] = eye * aC
            J[:, n:, :n] = eye * aG - bG[None, :, None] * (Jk[:, :, :n] * U[:, :, None] - JF[:, :, :n])
            J[:, n:, n:] = -bG[None, :, None] * (Jk[:, :, n:] * U[:, :, None] + eye * kf[:, :, None] - JF[:, :, n:])
            J[:, :n] /= s1[None, :, None]
            J[:, n:] /= s2[None, :, None]
            act = ~done
            try:
                step = np.linalg.solve(J[act], -res[act][:, :, None])[:, :, 0]
            except np.linalg.LinAlgError:
                break
            Y[act] += step[:, :n]
            U[act] += step[:, n:]
            small = (np.all(np.abs(step[:, :n]) <= 1e-14 * np.abs(Y[act]) + 1e-300, axis=1)
                     & np.all(np.abs(step[:, n:]) <= 1e-14 * np.abs(U[act]) + 1e-300, axis=1))
            done[np.flatnonzero(act)[small]] = True
            if np.all(done):
                return Y, U
        bad = X0[~done][0].tolist() if np.any(~done) else X0[0].tolist()
        raise InputError(f"position: no static equilibrium of the loop found at ρ = {bad} (the effects' static "
                         "force there cannot be held by the controller, or the rest problem is singular)")

    def solve(self, x0: Any, theta: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """(y0, u0), shape (n_axes,) each, at one start position (:meth:`solve_many`).

        Parameters
        ----------
        x0 : array_like, shape (n_axes,)
            Start position ρ (m).
        theta : array_like, optional
            Values of the ``extra`` symbolic parameters (when the solver was built with them).

        Returns
        -------
        y0 : ndarray, shape (n_axes,)
            Static displacement from ρ (m).
        u0 : ndarray, shape (n_axes,)
            Static plant input (N).
        """
        Y, U = self.solve_many(np.asarray(x0, float).reshape(1, self.n), theta)
        return Y[0], U[0]

    def states(self, X0: Any, theta: Any = None) -> np.ndarray:
        """Simulator states X(−1), shape (nx, n_trials), of the rest at the start positions ``X0``.

        Parameters
        ----------
        X0 : array_like, shape (n_trials, n_axes)
            Start positions ρ (m).
        theta : array_like, optional
            Values of the ``extra`` symbolic parameters (when the solver was built with them).

        Returns
        -------
        ndarray, shape (nx, n_trials)
        """
        n, lay = self.n, self.layout
        X0 = np.asarray(X0, float).reshape(-1, n)
        nb = X0.shape[0]
        Y, U = self.solve_many(X0, theta)
        X = np.zeros((lay.nx, nb))
        X[0:n] = Y.T
        X[3 * n:4 * n] = U.T
        if self.has_effects:
            th = np.zeros(0) if theta is None else np.asarray(theta, float).ravel()
            kf, F, _, _, S = self._eval(Y, U, X0, th)
        else:
            S, kf, F = np.zeros((nb, 0)), np.zeros((nb, n)), np.zeros((nb, n))
        k = 0
        for i in range(n):
            for o, sz in lay.eff[i]:
                X[o:o + sz] = S[:, k:k + sz].T
                k += sz
            e0 = -Y[:, i]
            P1, P2 = self._xc_maps[i]
            o, sz = lay.xc[i]
            if sz:
                X[o:o + sz] = np.outer(P1, e0) + np.outer(P2, U[:, i])
            o, sz = lay.buf[i]
            X[o:o + sz] = U[:, i]
            o, sz = lay.plant[i]
            if sz:
                Q1, Q2 = self._xg_maps[i]
                w0 = kf[:, i] * U[:, i] - F[:, i]
                X[o:o + sz] = np.outer(Q1, w0) + np.outer(Q2, Y[:, i])
        return X

    def state(self, x0: Any, theta: Any = None) -> np.ndarray:
        """The simulator state X(−1) of the rest at ρ = ``x0`` (see :class:`StateLayout`).

        Parameters
        ----------
        x0 : array_like, shape (n_axes,)
            Start position ρ (m).
        theta : array_like, optional
            Values of the ``extra`` symbolic parameters (when the solver was built with them).

        Returns
        -------
        ndarray, shape (nx,)
        """
        return self.states(np.asarray(x0, float).reshape(1, self.n), theta)[:, 0]
