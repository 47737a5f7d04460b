"""The feedback loop of the paper's Fig. 2 and the linear trial of eq. (10).

For each (decoupled) axis with plant G = b_G/a_G and controller C = b_C/a_C (polynomials in
q⁻¹) the closed loop is computed by polynomial algebra:

    S   = 1/(1 + G C)  = a_G a_C / (a_G a_C + b_G b_C),
    SG0 = G/(1 + G C)  = b_G a_C / (a_G a_C + b_G b_C),

so the algebraic loop created by the plant's direct feedthrough (b_G[0] ≠ 0, as for the
finite-difference mass–damper) and the controller's (b_C[0] ≠ 0) is solved exactly.  The
characteristic polynomial a_G a_C + b_G b_C holds every closed-loop pole, including any
that a pole–zero cancellation between G and C would hide, and must have all its roots
strictly inside the unit circle.

The error of a trial with feedforward f is eq. (10) of the paper,

    e = S r − S G0 f,

evaluated with :func:`scipy.signal.lfilter`, O(N) per axis; never an N×N matrix.

Numerics: S and SG0 are kept in factors — the numerator factors of a_G, a_C (or b_G, a_C)
with the plant's and the integrator's roots at z = 1 as exact differences, over real
second-order sections of the closed-loop poles.  The characteristic polynomial is formed in
exact rational arithmetic and its roots are Newton-polished against it.  Multiplying
everything out instead loses about seven digits (3.8e-7 relative seen), and rounding the
characteristic polynomial's coefficients alone costs up to ~1e-9 relative when a
closed-loop pole lies near z = 1; factored, the error stays within ~1e-12 of an
extended-precision per-sample simulation of the loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from typing import Any, Sequence

import numpy as np
from scipy import optimize, signal

from .._validation import as_float_array, as_signal, as_vector, check_int
from ..errors import InputError, InputTypeError, ShapeError, UnstableClosedLoopError
from .lti import DiscreteTF, same_Ts
from .trial import TrialRecord

__all__ = ["ClosedLoop", "StabilityMargins", "LinearTrial", "per_axis", "make_rng", "noise_levels"]


def per_axis(obj: Any, name: str, n_axes: int | None = None, Ts: float | None = None) -> list[DiscreteTF]:
    """Read one system or a list/tuple of per-axis systems as a list of :class:`DiscreteTF`.

    A list, or a tuple holding system objects, is read as one system per axis; anything
    else (a system, a ``(num, den)`` tuple of coefficient arrays, a gain) is one system,
    repeated for ``n_axes`` axes when ``n_axes`` is given.
    """
    def _is_system(o: Any) -> bool:
        return isinstance(o, DiscreteTF) or hasattr(o, "den") or hasattr(o, "to_tf")

    if isinstance(obj, list) or (isinstance(obj, tuple) and any(_is_system(o) for o in obj)):
        if len(obj) == 0:
            raise ShapeError(f"{name}: expected at least one system, got an empty sequence")
        systems = [DiscreteTF.from_any(o, Ts) for o in obj]
        if n_axes is not None and len(systems) != n_axes:
            raise ShapeError(f"{name}: expected {n_axes} per-axis systems, got {len(systems)}")
    else:  # one system: a DiscreteTF, a scipy/python-control object, a (num, den) tuple, a gain
        one = DiscreteTF.from_any(obj, Ts)
        systems = [one] * (1 if n_axes is None else n_axes)
    for i, s in enumerate(systems[1:], start=1):
        if not same_Ts(s.Ts, systems[0].Ts):
            raise InputError(f"{name}[{i}]: Ts = {s.Ts!r} differs from Ts = {systems[0].Ts!r} of axis 0")
    return systems


def _exact_characteristic(gain: float, num_factors: Sequence[np.ndarray],
                          den_factors: Sequence[np.ndarray]) -> list[Fraction]:
    """Π den + gain·Π num in exact rational arithmetic (ascending powers of q⁻¹).

    The coefficients of a_G a_C + b_G b_C computed in floating point carry rounding of a few
    ulp; with closed-loop poles near z = 1 that moved the simulated error by ~1e-9
    relative.  Exact products (the inputs are floats, hence rationals) avoid it.
    """
    def prod(factors: Sequence[np.ndarray]) -> list[Fraction]:
        out = [Fraction(1)]
        for fac in factors:
            c = [Fraction(float(v)) for v in fac]
            new = [Fraction(0)] * (len(out) + len(c) - 1)
            for i, x in enumerate(out):
                for j, y in enumerate(c):
                    new[i + j] += x * y
            out = new
        return out

    a, b = prod(den_factors), prod(num_factors)
    g = Fraction(float(gain))
    out = a + [Fraction(0)] * max(0, len(b) - len(a))
    for i, x in enumerate(b):
        out[i] += g * x
    while len(out) > 1 and out[-1] == 0:
        out.pop()
    return out


def _polished_roots(c: list[Fraction], iterations: int = 3) -> np.ndarray:
    """Roots in z of Σ c_i z^{n−i} (``c`` ascending in q⁻¹ = descending in z).

    ``numpy.roots`` of the rounded coefficients, then Newton steps with the exact
    polynomial (complex Horner in rationals), keeping the best iterate.
    """
    if len(c) <= 1:
        return np.zeros(0, complex)
    roots = np.roots([float(x) for x in c]).astype(complex)

    def horner(zr: Fraction, zi: Fraction) -> tuple[Fraction, Fraction, Fraction, Fraction]:
        pr = pi = dr = di = Fraction(0)
        for ck in c:
            dr, di = dr * zr - di * zi + pr, dr * zi + di * zr + pi
            pr, pi = pr * zr - pi * zi + ck, pr * zi + pi * zr
        return pr, pi, dr, di

    out = np.empty_like(roots)
    for k, z0 in enumerate(roots):
        zr, zi = Fraction(float(z0.real)), Fraction(float(z0.imag))
        pr, pi, dr, di = horner(zr, zi)
        best, best_res = complex(z0), abs(complex(float(pr), float(pi)))
        for _ in range(iterations):
            den = dr * dr + di * di
            if den == 0:
                break
            zr = Fraction(float(zr - (pr * dr + pi * di) / den))
            zi = Fraction(float(zi - (pi * dr - pr * di) / den))
            pr, pi, dr, di = horner(zr, zi)
            res = abs(complex(float(pr), float(pi)))
            if res < best_res:
                best, best_res = complex(float(zr), float(zi)), res
        out[k] = best
    return out


def _real_sections(poles: np.ndarray) -> list[np.ndarray]:
    """Monic real first/second-order factors Π (1 − p q⁻¹) in ascending powers of q⁻¹."""
    if poles.size == 0:
        return []
    tol = 1e-12 * max(1.0, float(np.max(np.abs(poles))))
    upper = [p for p in poles if p.imag > tol]
    real = sorted(float(p.real) for p in poles if abs(p.imag) <= tol)
    if 2 * len(upper) + len(real) != poles.size:  # not conjugate-symmetric: let scipy pair them
        sos = signal.zpk2sos([], poles, 1.0)
        return [np.asarray(s[3:], float) for s in sos]
    sections = [np.array([1.0, -2.0 * p.real, abs(p) ** 2]) for p in upper]
    for j in range(0, len(real) - 1, 2):
        p1, p2 = real[j], real[j + 1]
        sections.append(np.array([1.0, -(p1 + p2), p1 * p2]))
    if len(real) % 2:
        sections.append(np.array([1.0, -real[-1]]))
    return sections


def make_rng(seed: Any) -> np.random.Generator:
    """A :class:`numpy.random.Generator` from an int seed, a Generator, or None."""
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is None or (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool)):
        return np.random.default_rng(seed)
    raise InputTypeError(f"seed: expected an int, a numpy Generator or None, got {type(seed).__name__}")


def noise_levels(noise_std: Any, n_axes: int) -> np.ndarray:
    """Per-axis measurement-noise standard deviations (m), shape (n_axes,), all ≥ 0."""
    std = as_float_array(noise_std, "noise_std")
    if std.ndim == 0:
        std = np.full(n_axes, float(std))
    std = as_vector(std, "noise_std", length=n_axes)
    if np.any(std < 0):
        raise InputError(f"noise_std: expected standard deviations >= 0, got {std.tolist()}")
    return std


@dataclass(frozen=True)
class StabilityMargins:
    """Robustness margins of one axis, evaluated on a frequency grid.

    Attributes
    ----------
    modulus_margin : float
        1/‖S‖∞, the smallest distance of the loop gain L = G C to the point −1.
    peak_sensitivity : float
        ‖S‖∞ (on the grid).
    peak_frequency_hz : float
        Frequency of the sensitivity peak (Hz).
    crossover_hz : float
        First frequency where |L| = 1 (Hz), refined by root finding; NaN if none.
    phase_margin_deg : float
        180° + ∠L at the crossover (degrees); NaN if no crossover.
    gain_margin : float
        1/|L| at the first phase crossover (∠L = −180°) above the crossover; inf if none.
    """

    modulus_margin: float
    peak_sensitivity: float
    peak_frequency_hz: float
    crossover_hz: float
    phase_margin_deg: float
    gain_margin: float


class ClosedLoop:
    """Per-axis feedback loops of plant G and controller C (paper Fig. 2, eq. (10)).

    Parameters
    ----------
    plant : DiscreteTF or sequence of DiscreteTF
        One plant per (decoupled) axis, or one plant for a single axis.  Anything
        :meth:`DiscreteTF.from_any` accepts.
    controller : DiscreteTF or sequence of DiscreteTF
        One controller per axis, or one controller used on every axis.

    Raises
    ------
    UnstableClosedLoopError
        If a loop has a closed-loop pole on or outside the unit circle (message names the
        axis and the largest |pole|).
    InputError
        Sampling times disagree, the axis counts disagree, or a loop is ill-posed.

    Examples
    --------
    >>> from gpff_opt.plant import lti, controllers
    >>> G = lti.mass_damper(2.0, 10.0, 1e-4)
    >>> C = controllers.pid_lowpass(200.0, 2.0, 1e-4)
    >>> cl = ClosedLoop(G, C)
    >>> cl.n_axes
    1
    """

    def __init__(self, plant: Any, controller: Any) -> None:
        plants = per_axis(plant, "plant")
        ctrls = per_axis(controller, "controller", n_axes=len(plants), Ts=plants[0].Ts)
        self._Ts = plants[0].Ts
        self._plants = plants
        self._ctrls = ctrls
        self._S: list[DiscreteTF] = []
        self._SG0: list[DiscreteTF] = []
        self._T: list[DiscreteTF] = []
        self._poles: list[np.ndarray] = []
        for i, (G, C) in enumerate(zip(plants, ctrls)):
            gG, nG, dG = G.factors()
            gC, nC, dC = C.factors()
            char = _exact_characteristic(gG * gC, nG + nC, dG + dC)
            if char[0] == 0:
                raise InputError(
                    f"axis {i}: the feedback loop is ill-posed (1 + G(∞)·C(∞) = 0, an unsolvable algebraic loop)"
                )
            poles = _polished_roots(char)
            rmax = float(np.max(np.abs(poles))) if poles.size else 0.0
            if rmax >= 1.0:
                raise UnstableClosedLoopError(
                    f"axis {i}: the closed loop is unstable, largest closed-loop |pole| = {rmax:.12g} (>= 1)"
                )
            self._poles.append(poles)
            # factored: S = a_G a_C / char, SG0 = b_G a_C / char, T = b_G b_C / char, with
            # char = char[0]·Π (real first/second-order sections of the polished poles)
            sections = _real_sections(poles)
            c0 = float(char[0])
            self._S.append(DiscreteTF.from_factors(dG + dC, sections, self._Ts, gain=1.0 / c0))
            self._SG0.append(DiscreteTF.from_factors(nG + dC, sections, self._Ts, gain=gG / c0))
            self._T.append(DiscreteTF.from_factors(nG + nC, sections, self._Ts, gain=gG * gC / c0))

    # ------------------------------------------------------------------ description
    @property
    def n_axes(self) -> int:
        """Number of decoupled axes."""
        return len(self._plants)

    @property
    def Ts(self) -> float:
        """Sampling time (s)."""
        return self._Ts

    def _axis(self, axis: int) -> int:
        a = check_int(axis, "axis", minimum=0)
        if a >= self.n_axes:
            raise InputError(f"axis: expected an index in 0..{self.n_axes - 1}, got {a}")
        return a

    def plant(self, axis: int = 0) -> DiscreteTF:
        """Plant G of ``axis``.

        Parameters
        ----------
        axis : int
            Axis index, 0 … n_axes − 1 (default 0).

        Returns
        -------
        DiscreteTF
            G: force (N) → position (m).
        """
        return self._plants[self._axis(axis)]

    def controller(self, axis: int = 0) -> DiscreteTF:
        """Controller C of ``axis``.

        Parameters
        ----------
        axis : int
            Axis index, 0 … n_axes − 1 (default 0).

        Returns
        -------
        DiscreteTF
            C: error (m) → force (N).
        """
        return self._ctrls[self._axis(axis)]

    def sensitivity(self, axis: int = 0) -> DiscreteTF:
        """S = 1/(1 + G C) of ``axis``.

        Parameters
        ----------
        axis : int
            Axis index, 0 … n_axes − 1 (default 0).

        Returns
        -------
        DiscreteTF
            S: reference (m) → error (m).
        """
        return self._S[self._axis(axis)]

    def process_sensitivity(self, axis: int = 0) -> DiscreteTF:
        """SG0 = G/(1 + G C) of ``axis``, the map from feedforward f to −e in eq. (10).

        Parameters
        ----------
        axis : int
            Axis index, 0 … n_axes − 1 (default 0).

        Returns
        -------
        DiscreteTF
            SG0: feedforward force (N) → −error (m).
        """
        return self._SG0[self._axis(axis)]

    def to_control(self, axis: int = 0, form: str = "tf") -> dict:
        """The loop of ``axis`` as python-control objects (keys ``plant``, ``controller``,
        ``sensitivity``, ``process_sensitivity``, ``complementary_sensitivity``); see
        :func:`gpff_opt.plant.lti.to_control`.

        Parameters
        ----------
        axis : int
        form : {"tf", "ss"}

        Returns
        -------
        dict of control.TransferFunction or control.StateSpace
        """
        from .lti import to_control

        return to_control(self, axis=axis, form=form)

    def complementary_sensitivity(self, axis: int = 0) -> DiscreteTF:
        """T = G C/(1 + G C) = 1 − S of ``axis``.

        Parameters
        ----------
        axis : int
            Axis index, 0 … n_axes − 1 (default 0).

        Returns
        -------
        DiscreteTF
            T: reference (m) → output (m).
        """
        return self._T[self._axis(axis)]

    def loop_gain(self, axis: int = 0) -> DiscreteTF:
        """Open-loop gain L = G C of ``axis``.

        Parameters
        ----------
        axis : int
            Axis index, 0 … n_axes − 1 (default 0).

        Returns
        -------
        DiscreteTF
            L, dimensionless.
        """
        a = self._axis(axis)
        return self._plants[a] * self._ctrls[a]

    def poles(self, axis: int = 0) -> np.ndarray:
        """Closed-loop poles of ``axis`` (roots of a_G a_C + b_G b_C, Newton-polished).

        Parameters
        ----------
        axis : int
            Axis index, 0 … n_axes − 1 (default 0).

        Returns
        -------
        ndarray of complex, shape (n_poles,)
            Poles in the z-plane (a copy).
        """
        return self._poles[self._axis(axis)].copy()

    def __repr__(self) -> str:
        return f"ClosedLoop(n_axes={self.n_axes}, Ts={self._Ts!r})"

    # ------------------------------------------------------------------ time domain
    def _signals(self, r: Any, f: Any) -> tuple[np.ndarray, np.ndarray]:
        r = as_signal(r, "r", n_channels=self.n_axes)
        if f is None:
            f = np.zeros_like(r)
        else:
            f = as_signal(f, "f", n_samples=r.shape[0], n_channels=self.n_axes)
        return r, f

    def error(self, r: Any, f: Any = None) -> np.ndarray:
        """Linear prediction of the error, eq. (10): e = S r − S G0 f.

        Parameters
        ----------
        r : array_like, shape (N, n_axes) or (N,) for one axis
            Reference (m), zero before k = 0.
        f : array_like, shape (N, n_axes) or (N,), optional
            Feedforward force (N); zero when omitted.

        Returns
        -------
        ndarray, shape (N, n_axes)
            Error (m).
        """
        r, f = self._signals(r, f)
        e = np.empty_like(r)
        for i in range(self.n_axes):
            e[:, i] = self._S[i].lsim(r[:, i]) - self._SG0[i].lsim(f[:, i])
        return e

    def output(self, r: Any, f: Any = None) -> np.ndarray:
        """Plant output y = r − e = T r + S G0 f.

        Parameters
        ----------
        r : array_like, shape (N, n_axes) or (N,) for one axis
            Reference (m), zero before k = 0.
        f : array_like, shape (N, n_axes) or (N,), optional
            Feedforward force (N); zero when omitted.

        Returns
        -------
        ndarray, shape (N, n_axes)
            Output (m).
        """
        r, f = self._signals(r, f)
        return r - self.error(r, f)

    def control_input(self, r: Any, f: Any = None) -> np.ndarray:
        """Total plant input u = f + C e.

        Parameters
        ----------
        r : array_like, shape (N, n_axes) or (N,) for one axis
            Reference (m), zero before k = 0.
        f : array_like, shape (N, n_axes) or (N,), optional
            Feedforward force (N); zero when omitted.

        Returns
        -------
        ndarray, shape (N, n_axes)
            Plant input (N).
        """
        r, f = self._signals(r, f)
        e = self.error(r, f)
        return f + np.column_stack([self._ctrls[i].lsim(e[:, i]) for i in range(self.n_axes)])

    def filter_process_sensitivity(self, x: Any, axis: int = 0) -> np.ndarray:
        """Filter each column of ``x`` through SG0 of ``axis`` (lfilter, O(N) per column).

        This is how the ILCBF update (paper eq. (12)) gets G0 S Ψ without lifted matrices.

        Parameters
        ----------
        x : array_like, shape (N,) or (N, k)
            Signals sampled at Ts, e.g. basis columns Ψ (force units, N).
        axis : int
            Axis index, 0 … n_axes − 1 (default 0).

        Returns
        -------
        ndarray, same shape as ``x``
            SG0 x (position units, m, for a force input).
        """
        return self._SG0[self._axis(axis)].lsim(x)

    def filter_sensitivity(self, x: Any, axis: int = 0) -> np.ndarray:
        """Filter each column of ``x`` through S of ``axis`` (factored, O(N)).

        Parameters
        ----------
        x : array_like, shape (N,) or (N, k)
            Signals sampled at Ts (e.g. a reference or measurement noise, m).
        axis : int
            Axis index, 0 … n_axes − 1 (default 0).

        Returns
        -------
        ndarray, same shape as ``x``
            S x, in the units of ``x``.
        """
        return self._S[self._axis(axis)].lsim(x)

    # ------------------------------------------------------------------ robustness
    def stability_margins(self, axis: int = 0, n_freq: int = 4000) -> StabilityMargins:
        """Modulus, phase and gain margin of ``axis`` on a log frequency grid.

        The grid spans 1e-5 … (1 − 1e-9) times the Nyquist frequency with ``n_freq``
        points; the crossover and phase crossover are refined with Brent's method.

        Parameters
        ----------
        axis : int
            Axis index, 0 … n_axes − 1 (default 0).
        n_freq : int
            Number of grid frequencies, ≥ 10 (default 4000).

        Returns
        -------
        StabilityMargins
            Modulus margin 1/‖S‖∞, peak sensitivity and its frequency (Hz), crossover (Hz), phase
            margin (degrees) and gain margin (NaN or inf where the crossing does not exist).
        """
        a = self._axis(axis)
        n = check_int(n_freq, "n_freq", minimum=10)
        fn = 0.5 / self._Ts
        f = np.geomspace(fn * 1e-5, fn * (1.0 - 1e-9), n)
        S = self._S[a].freqresp(f)
        k = int(np.argmax(np.abs(S)))
        ms = float(np.abs(S[k]))
        L = self.loop_gain(a)

        def mag1(fr: float) -> float:
            return float(np.log(np.abs(L.freqresp(np.array([fr]))[0])))

        def imag(fr: float) -> float:
            return float(np.imag(L.freqresp(np.array([fr]))[0]))

        Lf = L.freqresp(f)
        lm = np.log(np.abs(Lf))
        fc = pm = np.nan
        idx = np.flatnonzero((lm[:-1] > 0) & (lm[1:] <= 0))
        if idx.size:
            i = int(idx[0])
            fc = optimize.brentq(mag1, f[i], f[i + 1], xtol=1e-12 * f[i], rtol=1e-14)
            ang = np.degrees(np.angle(L.freqresp(np.array([fc]))[0]))
            pm = float((ang + 180.0 + 180.0) % 360.0 - 180.0)
        gm = np.inf
        im = np.imag(Lf)
        jdx = np.flatnonzero((np.sign(im[:-1]) != np.sign(im[1:])) & (np.real(Lf[:-1]) < 0))
        if np.isfinite(fc):
            jdx = jdx[f[jdx] >= fc]
        if jdx.size:
            j = int(jdx[0])
            try:
                fp = optimize.brentq(imag, f[j], f[j + 1], xtol=1e-12 * f[j], rtol=1e-14)
                gm = float(1.0 / np.abs(L.freqresp(np.array([fp]))[0]))
            except ValueError:  # sign change through a pole/zero: keep the grid value
                gm = float(1.0 / np.abs(Lf[j]))
        return StabilityMargins(
            modulus_margin=1.0 / ms, peak_sensitivity=ms, peak_frequency_hz=float(f[k]),
            crossover_hz=float(fc), phase_margin_deg=float(pm), gain_margin=gm,
        )


class LinearTrial:
    """A :class:`~gpff_opt.plant.trial.Trial` that returns the linear closed-loop error.

    One call ``trial(f)`` returns e = S (r − n) − S G0 f (eq. (10) of the paper plus
    measurement noise n on the measured output, white, per-axis std ``noise_std``), the
    measured output y = r − e and the plant input u = f + C e.  Each call draws fresh noise
    from one :class:`numpy.random.Generator`, so a sequence of trials is reproducible from
    ``seed``.

    Parameters
    ----------
    closed_loop : ClosedLoop
    r : array_like, shape (N, n_axes) or (N,)
        Reference (m), relative to the start position and zero before k = 0.
    position : array_like, shape (n_pos,)
        Start position ρ (m); a label only — the linear loop does not depend on it.
    noise_std : float or array_like, shape (n_axes,)
        Standard deviation of the measurement noise (m), ≥ 0.
    seed : int, numpy Generator or None
    """

    def __init__(self, closed_loop: ClosedLoop, r: Any, position: Any = 0.0,
                 noise_std: Any = 0.0, seed: Any = None) -> None:
        if not isinstance(closed_loop, ClosedLoop):
            raise InputTypeError(f"closed_loop: expected a ClosedLoop, got {type(closed_loop).__name__}")
        self.closed_loop = closed_loop
        self.r = as_signal(r, "r", n_channels=closed_loop.n_axes)
        self.Ts = closed_loop.Ts
        self.position = as_vector(position, "position")
        self.noise_std = noise_levels(noise_std, closed_loop.n_axes)
        self._rng = make_rng(seed)
        self._count = 0
        # the noise-free part S r is the same in every trial
        self._Sr = np.column_stack([closed_loop.filter_sensitivity(self.r[:, i], i)
                                    for i in range(closed_loop.n_axes)])

    @property
    def n_samples(self) -> int:
        return self.r.shape[0]

    def at(self, position: Any, r: Any = None) -> "LinearTrial":
        """The same loop at another start position (and optionally another reference).

        The new trial draws its noise from the same generator.

        Parameters
        ----------
        position : array_like, shape (n_pos,)
            Start position ρ (m).
        r : array_like, shape (N, n_axes) or (N,), optional
            Reference (m) of the new trial; this trial's when omitted.

        Returns
        -------
        LinearTrial
        """
        return LinearTrial(self.closed_loop, self.r if r is None else r, position,
                           self.noise_std, self._rng)

    def __call__(self, f: Any = None, theta: Any = None) -> TrialRecord:
        """Run one trial with feedforward ``f``.

        Parameters
        ----------
        f : array_like, shape (N, n_axes) or (N,), optional
            Feedforward force (N); zero when omitted.
        theta : array_like, shape (n_theta,), optional
            The parameters that produced ``f``, stored in the record (not used by the simulation).

        Returns
        -------
        TrialRecord
            Measured error e (m), output y = r − e (m), plant input u = f + C e (N), with
            ``meta["e_true"]`` the noise-free error.
        """
        N, n = self.r.shape
        f = np.zeros((N, n)) if f is None else as_signal(f, "f", n_samples=N, n_channels=n)
        cl = self.closed_loop
        e_true = self._Sr - np.column_stack([cl.filter_process_sensitivity(f[:, i], i) for i in range(n)])
        if np.any(self.noise_std > 0):
            noise = self._rng.standard_normal((N, n)) * self.noise_std
            e = e_true - np.column_stack([cl.filter_sensitivity(noise[:, i], i) for i in range(n)])
        else:
            e = e_true
        u = f + np.column_stack([cl.controller(i).lsim(e[:, i]) for i in range(n)])
        rec = TrialRecord(position=self.position, Ts=self.Ts, r=self.r, f=f, e=e, u=u,
                          y=self.r - e, repeat=self._count, theta=theta,
                          meta={"simulator": "LinearTrial", "noise_std": self.noise_std.copy(),
                                "e_true": e_true})
        self._count += 1
        return rec
