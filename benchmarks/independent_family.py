"""An independent machine family for the diagnosis benchmark (issue #10).

Written with numpy/scipy only: nothing here imports ``gpff_opt`` (not the simulator, the effect
classes, the reference generator nor the diagnosis' synthetic machines), so a diagnosis scored on
these machines is not scored on data made by its own code.  Each case is what a user would hand
to ``gpff diagnose``:

* a nominal model file (``gpff-model`` version 2, JSON) as the user writes it: mass and damping a
  few per cent off the truth, the controller as num/den in q⁻¹, the computational delay the user
  believes, the plant as ``"mass-damper"``/``"zoh"`` or as a ``"tf"`` from ``scipy.signal.cont2discrete``;
* a trial file (``gpff-trials-1``, stacked layout, written with numpy);
* a truth record: which effects are hidden, with their parameters in the diagnosis' vocabulary.

The machines
------------
One axis.  A continuous-time mass–damper m ẍ = F − d ẋ (optionally a second body m₂ on a
spring–damper: a flexible mode) integrated over every sample interval by an exponential
Runge–Kutta scheme (ETDRK4, Cox & Matthews 2002): the linear part exactly through the matrix
exponential (so the linear loop *is* the exact ZOH discretisation, tested against
``scipy.signal.cont2discrete``), the nonlinear forces to fourth order with sub-steps sized by their
stiffness (tested against ``scipy.integrate.solve_ivp``).  The controller runs at the samples
t_k = k·Ts: the encoder reads y(k) = Q(x(t_k) + encoder error + noise) − ρ (quantised, 1–10 nm),
e(k) = r(k) − y(k), u(k) = f(k) + (C e)(k), and the amplifier produces F(t) = g·u(k) on
[t_k + τ, t_{k+1} + τ) (τ = computational delay, fractional, applied exactly in continuous time).
Controllers: PD (lead), parallel PID with a derivative filter, PI-lead with a low-pass, designed in
continuous time for a crossover of fs/70…fs/35 and discretised by Tustin (own code).  Sampling
2–20 kHz.  Every trial starts at rest at the machine's own static equilibrium at ρ (PD: a static
error F(ρ)/k_p under a static force; with integral action the integrator holds the force), then a
settling period of 20 ms is simulated before recording.  Machines with integral action carry a
static offset force (invisible at rest, as on a real stage).

Effects (force terms act on the machine as they are, at the true position):

=========================== ==================================================================
in library                  force-constant ripple g(1 + A sin(2πx/p + φ)) on the *delayed*
                            amplifier force; cogging −A sin(2πx/p + φ); Coulomb F_c tanh(v/v_ε),
                            v_ε = 0.1–0.2 mm/s; Stribeck (F_c + (F_s − F_c) e^{−(v/v_s)²}) tanh(v/v_ε),
                            v_s = 1–20 mm/s; amplifier gain; extra delay; cable slab
                            −(k_mid (x − x_c) + ½ k' (x − x_c)²) with the cable's neutral point x_c
                            off the range centre; position-dependent mass m (1 + c₁ξ + c₂ξ²);
                            flexible mode
out of library              drag c v|v|; position-dependent damping d + Δd ξ; Dahl friction
                            ż = σ (v − |v| z/F_c); encoder error (periodic measurement error);
                            slow amplifier-gain drift over the trials
=========================== ==================================================================

Pitches are drawn up to the span of the start positions.

Experiment (as in ``benchmarks/diagnosis.py``'s own family): 5 jittered start positions over the
range × 2 speeds × 2 repeats (the whole sweep run twice) = 20 trials; back-and-forth moves toward
the range centre (7th-order polynomial or jerk-limited S-curve), a dwell at rest ≥ 30 ms before
each move and after; N = 0.45 s·fs samples, clipped to 1000–6000; feedforward f = m̂ r̈ + d̂ ṙ of the
nominal model from the reference's analytic derivatives.

Run ``python benchmarks/independent_family.py --out DIR [--quick]`` to write the cases' files.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import scipy.linalg
import scipy.signal

__all__ = ["IN_LIBRARY", "OUT_OF_LIBRARY", "Machine", "tustin", "design_controller", "draw_machine",
           "add_effect", "reference", "simulate", "make_case", "write_case", "plan", "model_document",
           "closed_loop_poles"]

IN_LIBRARY = ("force_constant_ripple", "cogging", "coulomb_friction", "stribeck_friction", "amplifier_gain",
              "time_delay", "cable_slab", "position_dependent_mass", "flexible_mode")
OUT_OF_LIBRARY = ("quadratic_drag", "position_dependent_damping", "dahl_friction", "encoder_error", "gain_drift")
SETTLE_S = 0.02


# ------------------------------------------------------------------------------------------ controllers
def tustin(num_s: Sequence[float], den_s: Sequence[float], Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Tustin (bilinear) discretisation s = (2/Ts)(1 − q⁻¹)/(1 + q⁻¹).

    Parameters
    ----------
    num_s, den_s : sequence of float
        Continuous-time polynomials in s, **descending** powers (numpy convention).
    Ts : float
        Sampling time (s).

    Returns
    -------
    num_q, den_q : ndarray
        Ascending powers of q⁻¹, normalised to den_q[0] = 1.
    """
    num_s, den_s = np.atleast_1d(np.asarray(num_s, float)), np.atleast_1d(np.asarray(den_s, float))
    n = max(len(num_s), len(den_s)) - 1
    P = np.polynomial.polynomial
    minus, plus = np.array([1.0, -1.0]), np.array([1.0, 1.0])

    def conv(c_desc):
        c = c_desc[::-1]                              # ascending powers of s
        out = np.zeros(n + 1)
        for i, ci in enumerate(c):
            term = ci * (2.0 / Ts) ** i * P.polymul(P.polypow(minus, i), P.polypow(plus, n - i))
            out[:len(term)] += term
        return out

    b, a = conv(num_s), conv(den_s)
    return b / a[0], a / a[0]


def design_controller(kind: str, m: float, d: float, fc: float, Ts: float) -> dict:
    """A continuous-time design for the crossover ``fc`` (Hz) of 1/(m s² + d s), Tustin-discretised.

    kind : ``"pd"`` (lead K(1 + s/ω_z)/(1 + s/ω_p), ω_z = ω_c/3, ω_p = 3ω_c — a PD with a derivative
    filter), ``"pid"`` (parallel k_p + k_i/s + k_d s/(1 + s/ω_p)) or ``"pi-lead"`` (K(1 + ω_i/s) ×
    lead(ω_c/2.5, 2.5ω_c) × 1/(1 + s/(6ω_c))).  The gain K is set so that |C G|(jω_c) = 1.

    Returns a dict with ``num``/``den`` (ascending q⁻¹), the continuous ``num_s``/``den_s``,
    ``kind`` and ``integral`` (whether C has a pole at s = 0).
    """
    wc = 2.0 * math.pi * fc
    if kind == "pd":
        wz, wp = wc / 3.0, 3.0 * wc
        num_s, den_s = np.array([1.0 / wz, 1.0]), np.array([1.0 / wp, 1.0])
    elif kind == "pid":
        wz, wp, wi = wc / 3.0, 3.0 * wc, wc / 8.0
        kd = 1.0 / wz - 1.0 / wp          # per unit k_p
        # k_p + k_i/s + k_d s/(1 + s/ω_p)  over the common denominator s (1 + s/ω_p)
        num_s = np.polyadd(np.polymul([1.0, wi], [1.0 / wp, 1.0]), [kd, 0.0, 0.0])
        den_s = np.array([1.0 / wp, 1.0, 0.0])
    elif kind == "pi-lead":
        wz, wp, wi, wl = wc / 2.5, 2.5 * wc, wc / 6.0, 6.0 * wc
        num_s = np.polymul([1.0, wi], [1.0 / wz, 1.0])
        den_s = np.polymul([1.0, 0.0], np.polymul([1.0 / wp, 1.0], [1.0 / wl, 1.0]))
    else:
        raise ValueError(f"kind: expected 'pd', 'pid' or 'pi-lead', got {kind!r}")
    s = 1j * wc
    mag = abs(np.polyval(num_s, s) / np.polyval(den_s, s) / (m * s * s + d * s))
    num_s = num_s / mag
    b, a = tustin(num_s, den_s, Ts)
    return {"kind": kind, "num": b, "den": a, "num_s": num_s, "den_s": den_s, "fc": fc,
            "integral": bool(abs(den_s[-1]) == 0.0)}


# ------------------------------------------------------------------------------------------ machine
@dataclass
class Machine:
    """A one-axis machine (the truth) and what its user believes (the nominal model).

    Units SI.  ``effects`` maps an effect name to its parameters (see the module docstring);
    ``mass`` is the total (rigid-body) mass including a flexible mode's m2.
    """

    Ts: float
    mass: float
    damping: float
    gain: float
    delay: float                   # true computational delay (samples)
    controller: dict
    m_nom: float
    d_nom: float
    delay_nom: float               # the delay the user believes (samples)
    plant_file: str                # "zoh" or "tf" (how the user writes the plant)
    x_lo: float
    x_hi: float
    resolution: float              # encoder quantum (m)
    noise_std: float               # sensor noise before quantisation (m)
    offset_force: float = 0.0      # static force pushing the machine (N)
    effects: dict = field(default_factory=dict)

    @property
    def integral(self) -> bool:
        return bool(self.controller["integral"])


def _loguniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def draw_machine(rng: np.random.Generator, quick: bool = False) -> Machine:
    """A random nominal machine (no effects yet)."""
    fs = _loguniform(rng, 2e3, 2e4) if not quick else _loguniform(rng, 2e3, 1e4)
    Ts = 1.0 / fs
    m = _loguniform(rng, 0.5, 8.0)
    d = m * rng.uniform(1.0, 10.0)
    fc = float(np.clip(fs / rng.uniform(35.0, 70.0), 25.0, 300.0))
    kind = str(rng.choice(["pd", "pid", "pi-lead"]))
    delay = float(rng.choice([0.0, 1.0])) if rng.uniform() < 0.5 else float(rng.uniform(0.0, 1.5))
    ctrl = design_controller(kind, m, d, fc, Ts)
    centre, span = rng.uniform(-0.1, 0.2), rng.uniform(0.06, 0.3)
    mach = Machine(Ts=Ts, mass=m, damping=d, gain=1.0, delay=delay, controller=ctrl,
                   m_nom=m * (1.0 + float(rng.choice([-1, 1])) * rng.uniform(0.01, 0.04)),
                   d_nom=d * (1.0 + float(rng.choice([-1, 1])) * rng.uniform(0.05, 0.2)),
                   delay_nom=delay, plant_file=str(rng.choice(["zoh", "zoh", "tf"])),
                   x_lo=centre - span / 2, x_hi=centre + span / 2,
                   resolution=_loguniform(rng, 1e-9, 1e-8), noise_std=rng.uniform(5e-9, 3e-8))
    return mach


def add_effect(mach: Machine, name: str, rng: np.random.Generator, F_peak: float, v_fast: float,
               pitch_max: float, stroke: float) -> dict:
    """Add effect ``name`` with random parameters to ``mach``; returns its truth parameters.

    ``F_peak`` (N): peak inertial force of the fast move; ``v_fast`` (m/s): its peak speed;
    ``pitch_max`` (m): the span of the start positions (longest pitch drawn); ``stroke`` (m): the
    move distance (a cable's stiffness is scaled to give 2–6 % of F_peak over it).
    """
    sgn = float(rng.choice([-1.0, 1.0]))
    S = mach.x_hi - mach.x_lo
    c = 0.5 * (mach.x_lo + mach.x_hi)
    if name == "force_constant_ripple":
        p = {"amplitude": rng.uniform(0.015, 0.05), "pitch": _loguniform(rng, 0.01, max(pitch_max, 0.011)),
             "phase": rng.uniform(-np.pi, np.pi)}
    elif name == "cogging":
        p = {"amplitude": rng.uniform(0.01, 0.03) * F_peak, "pitch": _loguniform(rng, 0.008, max(pitch_max, 0.009)),
             "phase": rng.uniform(-np.pi, np.pi)}
    elif name == "coulomb_friction":
        p = {"level": rng.uniform(0.01, 0.04) * F_peak, "v_eps": rng.uniform(1e-4, 2e-4)}
    elif name == "stribeck_friction":
        fc = rng.uniform(0.01, 0.03) * F_peak
        p = {"coulomb": fc, "static": fc * rng.uniform(1.5, 3.0), "v_stribeck": _loguniform(rng, 1e-3, 2e-2),
             "v_eps": rng.uniform(1e-4, 2e-4)}
    elif name == "amplifier_gain":
        p = {"relative_gain": sgn * rng.uniform(0.03, 0.08)}
        mach.gain *= 1.0 + p["relative_gain"]
    elif name == "time_delay":
        p = {"delay_samples": rng.uniform(0.4, 1.5)}
        mach.delay += p["delay_samples"]
    elif name == "cable_slab":
        D = stroke
        k_mid = rng.uniform(0.02, 0.06) * F_peak / D
        x_mid = c + rng.uniform(-0.25, 0.25) * S
        far = max(abs(mach.x_hi + D - x_mid), abs(mach.x_lo - D - x_mid))
        p = {"k_mid": k_mid, "k_slope": sgn * rng.uniform(0.3, 0.8) * k_mid / far, "x_mid": x_mid}
    elif name == "position_dependent_mass":
        p = {"slope": sgn * rng.uniform(0.1, 0.3), "curvature": float(rng.choice([-1, 1])) * rng.uniform(0.0, 0.15),
             "center": c, "half_range": S / 2}
    elif name == "flexible_mode":
        fs = 1.0 / mach.Ts
        lo = max(4.0 * mach.controller["fc"], 0.03 * fs)
        p = {"m2": mach.mass * rng.uniform(0.05, 0.15), "freq_hz": rng.uniform(lo, max(lo * 1.2, 0.12 * fs)),
             "zeta": rng.uniform(0.03, 0.1)}
    elif name == "quadratic_drag":
        p = {"coefficient": rng.uniform(0.02, 0.05) * F_peak / v_fast**2}
    elif name == "position_dependent_damping":
        dd = rng.uniform(0.02, 0.05) * F_peak / v_fast
        mach.damping = max(mach.damping, 1.5 * dd)
        p = {"slope": sgn * dd, "center": c, "half_range": S / 2}
    elif name == "dahl_friction":
        p = {"level": rng.uniform(0.01, 0.04) * F_peak, "x_c": rng.uniform(2e-5, 6e-5)}
    elif name == "encoder_error":
        # a periodic measurement error the loop cannot follow: at the fast speed its frequency
        # v/pitch lies between the crossover and 4x it (a slower one is tracked, invisible in e)
        p = {"amplitude": rng.uniform(3e-7, 1e-6),
             "pitch": v_fast / (mach.controller["fc"] * _loguniform(rng, 1.0, 4.0)),
             "phase": rng.uniform(-np.pi, np.pi)}
    elif name == "gain_drift":
        p = {"total": sgn * rng.uniform(0.04, 0.08)}
    else:
        raise ValueError(f"unknown effect kind {name!r}")
    p = {k: float(v) for k, v in p.items()}
    mach.effects[name] = p
    return p


# ------------------------------------------------------------------------------------------ references
def _poly7(D: float, T: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """7th-order point-to-point polynomial (zero velocity, acceleration, jerk at both ends)."""
    tau = np.clip(t / T, 0.0, 1.0)
    s = 35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7
    ds = (140 * tau**3 - 420 * tau**4 + 420 * tau**5 - 140 * tau**6) / T
    dds = (420 * tau**2 - 1680 * tau**3 + 2100 * tau**4 - 840 * tau**5) / T**2
    inside = (t > 0) & (t < T)
    return D * s, D * ds * inside, D * dds * inside


def _scurve(D: float, T: float, t: np.ndarray, tj: float, ta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Jerk-limited (S-curve) move of distance D in time T: phases [Tj, Ta, Tj, Tv, Tj, Ta, Tj]
    with Tj = tj·T, Ta = ta·T; piecewise-constant jerk, integrated exactly."""
    Tj, Ta = tj * T, ta * T
    Tv = T - 4 * Tj - 2 * Ta
    v = D / (T * (1.0 - 2 * tj - ta))
    a = v / (Ta + Tj)
    j = a / Tj
    segs = [(Tj, j), (Ta, 0.0), (Tj, -j), (Tv, 0.0), (Tj, -j), (Ta, 0.0), (Tj, j)]
    p = np.zeros_like(t)
    vv = np.zeros_like(t)
    aa = np.zeros_like(t)
    t0, p0, v0, a0 = 0.0, 0.0, 0.0, 0.0
    for dur, jj in segs:
        m = (t >= t0) & (t < t0 + dur)
        s = t[m] - t0
        p[m] = p0 + v0 * s + a0 * s**2 / 2 + jj * s**3 / 6
        vv[m] = v0 + a0 * s + jj * s**2 / 2
        aa[m] = a0 + jj * s
        p0, v0, a0 = p0 + v0 * dur + a0 * dur**2 / 2 + jj * dur**3 / 6, v0 + a0 * dur + jj * dur**2 / 2, a0 + jj * dur
        t0 += dur
    p[t >= T] = D
    return p, vv, aa


def reference(kind: str, D: float, T_move: float, Ts: float, N: int, dwell: float = 0.035,
              shape: tuple = (0.08, 0.1)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Back-and-forth reference r(t_k) (displacement from the start), ṙ and r̈, shape (N,).

    A dwell at rest ``dwell`` (s, ≥ 0.03) before the move out, 0.03 s between, and at least 0.03 s
    after the move back.  ``kind``: ``"poly7"`` or ``"scurve"`` (``shape`` = jerk/accel fractions).
    """
    t = np.arange(N) * Ts
    t1 = dwell
    t2 = t1 + T_move + 0.03
    if t2 + T_move + 0.03 > t[-1] + 1e-12:
        raise ValueError(f"moves of {T_move} s do not fit in {N} samples")
    mv = (lambda tt: _poly7(D, T_move, tt)) if kind == "poly7" else (lambda tt: _scurve(D, T_move, tt, *shape))
    a1, a2 = mv(t - t1), mv(t - t2)
    return a1[0] - a2[0], a1[1] - a2[1], a1[2] - a2[2]


# ------------------------------------------------------------------------------------------ simulation
def _phi(Z: np.ndarray) -> list[np.ndarray]:
    """φ₀…φ₃ of a square matrix Z from one exponential of a block matrix (φ₀ = e^Z)."""
    n = Z.shape[0]
    M = np.zeros((4 * n, 4 * n))
    M[:n, :n] = Z
    for i in range(3):
        M[i * n:(i + 1) * n, (i + 1) * n:(i + 2) * n] = np.eye(n)
    E = scipy.linalg.expm(M)
    return [E[:n, i * n:(i + 1) * n] for i in range(4)]


class _ETD:
    """ETDRK4 coefficients (Cox & Matthews) for x' = L x + N(x) over a step h."""

    def __init__(self, L: np.ndarray, h: float) -> None:
        p0, p1, p2, p3 = _phi(L * h)
        q0, q1, _, _ = _phi(L * h / 2)
        self.E, self.E2, self.Q = p0, q0, h / 2 * q1
        self.f1 = h * (p1 - 3 * p2 + 4 * p3)
        self.f2 = h * (2 * p2 - 4 * p3)
        self.f3 = h * (4 * p3 - p2)

    def step(self, X: np.ndarray, N) -> np.ndarray:
        Nu = N(X)
        EX = self.E2 @ X
        a = EX + self.Q @ Nu
        Na = N(a)
        b = EX + self.Q @ Na
        Nb = N(b)
        c = self.E2 @ a + self.Q @ (2 * Nb - Nu)
        Nc = N(c)
        return self.E @ X + self.f1 @ Nu + self.f2 @ (Na + Nb) + self.f3 @ Nc


def _layout(mach: Machine) -> dict:
    fl = "flexible_mode" in mach.effects
    dahl = "dahl_friction" in mach.effects
    idx = {"x": 0, "v": 1}
    n = 2
    if fl:
        idx.update(x2=2, v2=3)
        n = 4
    if dahl:
        idx["z"] = n
        n += 1
    return {"n": n, "idx": idx, "flex": fl, "dahl": dahl}


def linear_matrix(mach: Machine) -> np.ndarray:
    """The linear part L of the continuous plant (constant mass/damping; state layout of _layout)."""
    lay = _layout(mach)
    n, I = lay["n"], lay["idx"]
    L = np.zeros((n, n))
    L[I["x"], I["v"]] = 1.0
    if lay["flex"]:
        p = mach.effects["flexible_mode"]
        m2, w, z = p["m2"], 2 * math.pi * p["freq_hz"], p["zeta"]
        m1 = mach.mass - m2
        k2, c2 = m2 * w * w, 2 * z * w * m2
        L[I["v"], I["x"]], L[I["v"], I["v"]] = -k2 / m1, -(mach.damping + c2) / m1
        L[I["v"], I["x2"]], L[I["v"], I["v2"]] = k2 / m1, c2 / m1
        L[I["x2"], I["v2"]] = 1.0
        L[I["v2"], I["x"]], L[I["v2"], I["v"]] = k2 / m2, c2 / m2
        L[I["v2"], I["x2"]], L[I["v2"], I["v2"]] = -k2 / m2, -c2 / m2
    else:
        L[I["v"], I["v"]] = -mach.damping / mach.mass
    return L


def _static_force(mach: Machine, x: np.ndarray) -> np.ndarray:
    """Position-only forces pushing the machine (N): offset, cogging, cable slab."""
    F = np.full_like(x, mach.offset_force, dtype=float)
    e = mach.effects
    if "cogging" in e:
        p = e["cogging"]
        F = F - p["amplitude"] * np.sin(2 * np.pi * x / p["pitch"] + p["phase"])
    if "cable_slab" in e:
        p = e["cable_slab"]
        dx = x - p["x_mid"]
        F = F - (p["k_mid"] * dx + 0.5 * p["k_slope"] * dx * dx)
    return F


def _ripple(mach: Machine, x: np.ndarray) -> np.ndarray:
    if "force_constant_ripple" not in mach.effects:
        return np.ones_like(x)
    p = mach.effects["force_constant_ripple"]
    return 1.0 + p["amplitude"] * np.sin(2 * np.pi * x / p["pitch"] + p["phase"])


def _encoder(mach: Machine, x: np.ndarray) -> np.ndarray:
    if "encoder_error" not in mach.effects:
        return x
    p = mach.effects["encoder_error"]
    return x + p["amplitude"] * np.sin(2 * np.pi * x / p["pitch"] + p["phase"])


def _rhs_factory(mach: Machine, L: np.ndarray, gains: np.ndarray):
    """N(X; u) = f(X, u) − L X for the ETD scheme; X shape (n_state, n_trials)."""
    lay = _layout(mach)
    I = lay["idx"]
    e = mach.effects
    m1 = mach.mass - (e["flexible_mode"]["m2"] if lay["flex"] else 0.0)

    def full(X, u):
        x, v = X[I["x"]], X[I["v"]]
        F = gains * u * _ripple(mach, x) + _static_force(mach, x)
        dmp = mach.damping
        if "position_dependent_damping" in e:
            p = e["position_dependent_damping"]
            dmp = dmp + p["slope"] * (x - p["center"]) / p["half_range"]
        F = F - dmp * v
        if "coulomb_friction" in e:
            p = e["coulomb_friction"]
            F = F - p["level"] * np.tanh(v / p["v_eps"])
        if "stribeck_friction" in e:
            p = e["stribeck_friction"]
            F = F - (p["coulomb"] + (p["static"] - p["coulomb"]) * np.exp(-(v / p["v_stribeck"]) ** 2)) \
                * np.tanh(v / p["v_eps"])
        if "quadratic_drag" in e:
            F = F - e["quadratic_drag"]["coefficient"] * v * np.abs(v)
        out = np.zeros_like(X)
        out[I["x"]] = v
        if lay["flex"]:
            p = e["flexible_mode"]
            m2, w, z = p["m2"], 2 * math.pi * p["freq_hz"], p["zeta"]
            Fc = m2 * w * w * (X[I["x2"]] - x) + 2 * z * w * m2 * (X[I["v2"]] - v)
            F = F + Fc
            out[I["x2"]] = X[I["v2"]]
            out[I["v2"]] = -Fc / m2
        if lay["dahl"]:
            p = e["dahl_friction"]
            z_ = X[I["z"]]
            F = F - z_
            out[I["z"]] = p["level"] / p["x_c"] * (v - np.abs(v) * z_ / p["level"])
        mass = m1
        if "position_dependent_mass" in e:
            p = e["position_dependent_mass"]
            xi = (x - p["center"]) / p["half_range"]
            mass = m1 * (1.0 + p["slope"] * xi + p["curvature"] * xi * xi)
        out[I["v"]] = F / mass
        return out

    return lambda X, u: full(X, u) - L @ X


def _rate(mach: Machine, v_lo: np.ndarray, v_hi: np.ndarray, acc: np.ndarray) -> float:
    """Largest rate (1/s) of the nonlinear terms over the trials, for the sub-step size.

    ``v_lo``/``v_hi``: smallest and largest speed |v| a trial may reach in the coming step, ``acc``
    its |acceleration|.  A tanh friction is stiff (F_c/(m v_ε)) only near v = 0 (factor
    sech²(v/v_ε)), and a trial whose velocity may cross zero in the step crosses the band of
    width v_ε in v_ε/|a| (rate |a|/v_ε); Dahl's rate is |v|/x_c plus the friction spring's √(σ/m).
    """
    e, lam = mach.effects, 0.0
    crossing = v_lo <= 0.0
    for key in ("coulomb_friction", "stribeck_friction"):
        if key in e and np.any(crossing):
            lam = max(lam, H_RATE / H_CROSS * float(np.max(acc[crossing])) / e[key]["v_eps"])
    if "coulomb_friction" in e:
        p = e["coulomb_friction"]
        lam = max(lam, float(np.max(p["level"] / (mach.mass * p["v_eps"]) / np.cosh(np.minimum(v_lo / p["v_eps"], 300)) ** 2)))
    if "stribeck_friction" in e:
        p = e["stribeck_friction"]
        lam = max(lam, float(np.max(p["static"] / (mach.mass * p["v_eps"]) / np.cosh(np.minimum(v_lo / p["v_eps"], 300)) ** 2))
                  + 2.0 * (p["static"] - p["coulomb"]) / (mach.mass * p["v_stribeck"]))
    if "dahl_friction" in e:
        p = e["dahl_friction"]
        lam = max(lam, float(np.max(v_hi)) / p["x_c"] + math.sqrt(p["level"] / (p["x_c"] * mach.mass)))
    return lam


#: largest h·rate of an ETD sub-step, and largest h·|a|/v_ε where the velocity may cross zero
#: (tested: the error against solve_ivp is then ~1e-6 of the signal)
H_RATE = 0.15
H_CROSS = 1.0


def controller_c1(ctrl: dict) -> float:
    """C(q = 1) (the static gain; inf with integral action)."""
    sa = float(np.sum(ctrl["den"]))
    return math.inf if abs(sa) < 1e-12 * np.sum(np.abs(ctrl["den"])) else float(np.sum(ctrl["num"])) / sa


def equilibrium(mach: Machine, rho: np.ndarray, gains: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Static rest state at the start positions ρ: (x, u, e) with f = 0, r = 0 (noise-free).

    PD: g·(1 + ripple(x))·C(1)·e + F_static(x) = 0 with e = −(encoder(x) − ρ), solved by fixed-point
    iteration (a contraction: C(1) ≫ dF/dx).  Integral action: the measured position is ρ and the
    integrator holds u = −F_static/(g(1 + ripple)).
    """
    c1 = controller_c1(mach.controller)
    rho = np.asarray(rho, float)
    if math.isinf(c1):
        x = rho.copy()
        for _ in range(60):                      # encoder(x) = ρ
            x = x - (_encoder(mach, x) - rho)
        u = -_static_force(mach, x) / (gains * _ripple(mach, x))
        return x, u, np.zeros_like(rho)
    x = rho.copy()
    if c1 == 0.0:                                # no feedback at all: only a free machine rests anywhere
        return x, np.zeros_like(rho), -(_encoder(mach, x) - rho)
    for _ in range(200):
        e = -(_encoder(mach, x) - rho)
        x_new = x + (gains * _ripple(mach, x) * c1 * e + _static_force(mach, x)) / (gains * c1)
        if np.max(np.abs(x_new - x)) < 1e-15:
            x = x_new
            break
        x = x_new
    e = -(_encoder(mach, x) - rho)
    return x, c1 * e, e


def simulate(mach: Machine, rho: np.ndarray, r: np.ndarray, f: np.ndarray, rng: np.random.Generator | None = None,
             gains: np.ndarray | None = None, settle: float = SETTLE_S, noise: bool = True, quantise: bool = True,
             substeps: int | None = None) -> dict:
    """Run trials (all at once, one column each) on the machine.

    Parameters
    ----------
    rho : ndarray, shape (n_tr,)
        Start positions (m).
    r, f : ndarray, shape (N, n_tr)
        Reference (m, displacement from ρ) and feedforward (N, amplifier input).
    gains : ndarray, shape (n_tr,), optional
        Amplifier gain per trial (default ``mach.gain``; a drifting gain differs per trial).
    settle : float
        Time at rest simulated before recording (s).
    substeps : int, optional
        ETD steps per sub-interval (default from the stiffness of the friction terms).

    Returns
    -------
    dict with ``y`` (measured, relative to ρ), ``e`` = r − y, ``u`` (amplifier input), ``x`` (true
    position), all shape (N, n_tr), and ``x0``/``u0``/``e0`` of the equilibrium.
    """
    rho = np.asarray(rho, float)
    N, n_tr = r.shape
    Ts = mach.Ts
    gains = np.full(n_tr, mach.gain) if gains is None else np.asarray(gains, float)
    n_set = int(round(settle / Ts))
    K = n_set + N
    R = np.vstack([np.zeros((n_set, n_tr)), r])
    Fw = np.vstack([np.zeros((n_set, n_tr)), f])
    lay = _layout(mach)
    I = lay["idx"]
    L = linear_matrix(mach)
    Nf = _rhs_factory(mach, L, gains)
    x0, u0, e0 = equilibrium(mach, rho, gains)
    X = np.zeros((lay["n"], n_tr))
    X[I["x"]] = x0
    if lay["flex"]:
        X[I["x2"]] = x0
    b, a = np.asarray(mach.controller["num"], float), np.asarray(mach.controller["den"], float)
    e_hist = np.tile(e0, (len(b), 1))            # e(k), e(k−1), …
    c_hist = np.tile(u0, (max(len(a) - 1, 1), 1))  # u_c(k−1), u_c(k−2), …
    nd = int(math.floor(mach.delay + 1e-12))
    al = mach.delay - nd
    U = np.empty((K, n_tr))
    lengths = [al * Ts, (1 - al) * Ts] if al > 1e-12 else [Ts]
    adaptive = substeps is None and any(k in mach.effects for k in ("coulomb_friction", "stribeck_friction",
                                                                      "dahl_friction"))
    etd: dict = {}

    def coeffs(h, n):
        if (h, n) not in etd:
            etd[(h, n)] = _ETD(L, h / n)
        return etd[(h, n)]

    v_prev = X[I["v"]].copy()
    a_fric = 2.0 * sum(mach.effects[k][f] for k, f in (("coulomb_friction", "level"), ("stribeck_friction", "static"),
                                                       ("dahl_friction", "level")) if k in mach.effects) / mach.mass
    noise_s = (rng.standard_normal((K, n_tr)) * mach.noise_std) if (noise and rng is not None) else np.zeros((K, n_tr))
    out_y = np.empty((N, n_tr))
    out_u = np.empty((N, n_tr))
    out_x = np.empty((N, n_tr))

    def u_at(j):
        return U[j] if j >= 0 else u0

    for k in range(K):
        y_abs = _encoder(mach, X[I["x"]]) + noise_s[k]
        if quantise:
            y_abs = np.round(y_abs / mach.resolution) * mach.resolution
        y = y_abs - rho
        e_hist = np.roll(e_hist, 1, axis=0)
        e_hist[0] = R[k] - y
        uc = (b @ e_hist - (a[1:] @ c_hist[:len(a) - 1] if len(a) > 1 else 0.0)) / a[0]
        if len(a) > 1:
            c_hist = np.roll(c_hist, 1, axis=0)
            c_hist[0] = uc
        U[k] = Fw[k] + uc
        if k >= n_set:
            out_y[k - n_set], out_u[k - n_set], out_x[k - n_set] = y, U[k], X[I["x"]]
        held = [u_at(k - nd - 1), u_at(k - nd)] if len(lengths) == 2 else [u_at(k - nd)]
        if adaptive:   # sub-steps from the stiffness the coming step may meet
            v = X[I["v"]]
            acc = np.abs(v - v_prev) / Ts + a_fric           # the friction itself may flip in the step
            dv = 2.0 * acc * Ts
            lam = _rate(mach, np.maximum(np.abs(v) - dv, 0.0), np.abs(v) + dv, acc)
            n_sub = max(1, int(math.ceil(max(lengths) * lam / H_RATE)))
            n_sub = 1 << (n_sub - 1).bit_length()        # a power of two: few coefficient sets
            v_prev = v.copy()
        else:
            n_sub = substeps or 1
        for h, uh in zip(lengths, held):
            step = coeffs(h, n_sub)
            Nfun = (lambda XX, uh=uh: Nf(XX, uh))
            for _ in range(n_sub):
                X = step.step(X, Nfun)
    return {"y": out_y, "e": r - out_y, "u": out_u, "x": out_x, "x0": x0, "u0": u0, "e0": e0}


# ------------------------------------------------------------------------------------------ loop check
def closed_loop_poles(mach: Machine) -> np.ndarray:
    """Poles of the sampled linear loop (plant with its flexible mode, true delay and gain, controller)."""
    lay = _layout(mach)
    L = linear_matrix(mach)
    if lay["dahl"]:                            # the friction state is not part of the linear loop
        keep = [i for i in range(L.shape[0]) if i != lay["idx"]["z"]]
        L = L[np.ix_(keep, keep)]
    n = L.shape[0]
    I = lay["idx"]
    B = np.zeros((n, 1))
    m1 = mach.mass - (mach.effects["flexible_mode"]["m2"] if "flexible_mode" in mach.effects else 0.0)
    B[I["v"], 0] = mach.gain / m1
    Ts = mach.Ts
    nd = int(math.floor(mach.delay + 1e-12))
    al = mach.delay - nd

    def gamma(h):
        M = np.zeros((n + 1, n + 1))
        M[:n, :n], M[:n, n:] = L * h, B * h
        E = scipy.linalg.expm(M)
        return E[:n, :n], E[:n, n:]

    Phi, _ = gamma(Ts)
    Pb, Gb = gamma((1 - al) * Ts)              # the later part: u(k − nd)
    _, Ga = gamma(al * Ts)
    G1 = Pb @ Ga                               # the earlier part: u(k − nd − 1)
    G0 = Gb
    # state: [X, u(k−1), …, u(k−nd−1)], controller in observer form
    nb = nd + 1
    num, den = np.asarray(mach.controller["num"], float), np.asarray(mach.controller["den"], float)
    Ac, Bc, Cc, Dc = scipy.signal.tf2ss(*_qinv_to_z(num, den))
    nc = Ac.shape[0]
    Cy = np.zeros((1, n))
    Cy[0, I["x"]] = 1.0
    dim = n + nb + nc
    A = np.zeros((dim, dim))
    # u(k) = Cc xc + Dc (−y(k))
    u_row = np.zeros(dim)
    u_row[:n] = -(Dc @ Cy).ravel()
    u_row[n + nb:] = Cc.ravel()
    # X(k+1) = Φ X + G0 u(k − nd) + G1 u(k − nd − 1)
    A[:n, :n] = Phi

    def u_lag(j):                               # row giving u(k − j)
        if j == 0:
            return u_row
        rr = np.zeros(dim)
        rr[n + j - 1] = 1.0
        return rr

    A[:n] += np.outer(G0.ravel(), u_lag(nd)) + np.outer(G1.ravel(), u_lag(nd + 1))
    A[n] = u_row
    for j in range(1, nb):
        A[n + j, n + j - 1] = 1.0
    A[n + nb:, :n] = -(Bc @ Cy)
    A[n + nb:, n + nb:] = Ac
    return np.linalg.eigvals(A)


def _qinv_to_z(num: np.ndarray, den: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ascending-q⁻¹ coefficients → descending-z polynomials of equal length."""
    n = max(len(num), len(den))
    return np.pad(num, (0, n - len(num))), np.pad(den, (0, n - len(den)))


# ------------------------------------------------------------------------------------------ cases
def model_document(mach: Machine, name: str) -> dict:
    """The nominal model as the user writes it (``gpff-model`` version 2)."""
    ctrl = {"num": [float(c) for c in mach.controller["num"]], "den": [float(c) for c in mach.controller["den"]]}
    if mach.plant_file == "tf":
        A = np.array([[0.0, 1.0], [0.0, -mach.d_nom / mach.m_nom]])
        B = np.array([[0.0], [1.0 / mach.m_nom]])
        Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((A, B, np.array([[1.0, 0.0]]), np.zeros((1, 1))), mach.Ts, "zoh")
        num_z, den_z = scipy.signal.ss2tf(Ad, Bd, Cd, Dd)
        num_z, den_z = np.ravel(num_z), np.ravel(den_z)
        num_z[np.abs(num_z) < 1e-12 * np.max(np.abs(num_z))] = 0.0   # ZOH: no direct feed-through
        # descending z → ascending q⁻¹ (equal lengths: divide by z^n)
        plant = {"type": "tf", "num": [float(c) for c in num_z], "den": [float(c) for c in den_z]}
    else:
        plant = {"type": "mass-damper", "mass": float(mach.m_nom), "damping": float(mach.d_nom), "gain": 1.0,
                 "discretisation": "zoh"}
    doc = {"format": "gpff-model", "version": 2, "name": name, "Ts": float(mach.Ts),
           "axes": [{"plant": plant, "delay_samples": float(mach.delay_nom), "controller": ctrl, "effects": []}],
           "meta": {"family": "independent", "controller_kind": mach.controller["kind"]}}
    doc["sha256"] = hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":"),
                                              allow_nan=False).encode()).hexdigest()
    return doc


def _jittered(n: int, lo: float, hi: float, rng: np.random.Generator) -> np.ndarray:
    step = (hi - lo) / n
    return lo + step * (np.arange(n) + 0.5) + rng.uniform(-0.3, 0.3, n) * step


def make_case(spec: dict) -> dict:
    """Build one case from ``{"kind", "effects", "seed", "quick", "signatures"}``.

    With ``signatures`` (default True) every hidden effect's truth entry also gets its signature:
    the rms/max change it makes in the noise-free measured error (m), to compare with
    ``truth["noise_std"]`` (an effect far below the noise cannot be expected to be found).

    Returns a dict with ``model`` (the model document), ``trials`` (dict of stacked arrays:
    position (n_tr, 1), r, f, e, u, y (n_tr, N, 1), repeat (n_tr,), Ts), ``truth`` (JSON-able)
    and ``machine`` (the :class:`Machine`).
    """
    rng = np.random.default_rng(spec["seed"])
    for _ in range(20):
        mach = draw_machine(rng, bool(spec.get("quick", False)))
        fs = 1.0 / mach.Ts
        N = int(np.clip(round(0.45 * fs), 1000, 6000))
        T_trial = N * mach.Ts
        dwell = 0.035
        T_slow = (T_trial - dwell - 0.03 - 0.035) / 2
        T_fast = T_slow / 2
        ref_kind = str(rng.choice(["poly7", "scurve"]))
        shape = (float(rng.uniform(0.06, 0.12)), float(rng.uniform(0.05, 0.15)))
        S = mach.x_hi - mach.x_lo
        D = float(min(rng.uniform(0.01, 0.025), S / 4))
        P = _jittered(5, mach.x_lo, mach.x_hi, rng)
        refs = {T: reference(ref_kind, D, T, mach.Ts, N, dwell, shape) for T in (T_slow, T_fast)}
        a_peak = float(np.max(np.abs(refs[T_fast][2])))
        v_fast = float(np.max(np.abs(refs[T_fast][1])))
        F_peak = mach.mass * a_peak
        if mach.integral:
            mach.offset_force = float(rng.uniform(-0.02, 0.02) * F_peak)
        truth_eff = []
        for name in spec["effects"]:
            truth_eff.append({"name": name, "axis": 0,
                              "parameters": add_effect(mach, name, rng, F_peak, v_fast, float(np.ptp(P)), D)})
        poles = closed_loop_poles(mach)
        if np.max(np.abs(poles)) < 0.999:
            break
    else:
        raise RuntimeError("could not draw a stable machine")
    # conditions: repeats outermost (the sweep run twice), then positions × speeds
    rho, R, Fw, rep, spd = [], [], [], [], []
    centre = 0.5 * (mach.x_lo + mach.x_hi)
    for k in range(2):
        for p in P:
            sign = 1.0 if p < centre else -1.0
            for T in (T_slow, T_fast):
                rr, rd, rdd = refs[T]
                rho.append(p)
                R.append(sign * rr)
                Fw.append(sign * (mach.m_nom * rdd + mach.d_nom * rd))
                rep.append(k)
                spd.append(v_fast * T_fast / T)
    rho, R, Fw = np.array(rho), np.array(R).T, np.array(Fw).T
    gains = np.full(len(rho), mach.gain)
    if "gain_drift" in mach.effects:
        tot = mach.effects["gain_drift"]["total"]
        gains = mach.gain * (1.0 + tot * (np.arange(len(rho)) / (len(rho) - 1) - 0.5))
    sim = simulate(mach, rho, R, Fw, rng, gains)
    if spec.get("signatures", True):
        for te in truth_eff:
            te.update(_signature(mach, te["name"], rho, R, Fw, gains))
    trials = {"position": rho[:, None], "Ts": mach.Ts, "r": R.T[:, :, None], "f": Fw.T[:, :, None],
              "e": sim["e"].T[:, :, None], "u": sim["u"].T[:, :, None], "y": sim["y"].T[:, :, None],
              "repeat": np.array(rep, dtype=np.int64)}
    name = f"indep-{spec['kind']}-{'+'.join(spec['effects']) or 'none'}-{spec['seed']}"
    truth = {"family": "independent", "kind": spec["kind"], "effects": truth_eff,
             "mass_error": mach.mass / mach.m_nom - 1.0, "damping_error": mach.damping / mach.d_nom - 1.0,
             "machine": _machine_record(mach), "reference": ref_kind, "stroke": D, "n_samples": N,
             "speeds": sorted(set(map(float, spd))), "noise_std": mach.noise_std, "resolution": mach.resolution,
             "equilibrium_static_error_max": float(np.max(np.abs(sim["e0"])))}
    return {"model": model_document(mach, name), "trials": trials, "truth": truth, "machine": mach,
            "noise_std": mach.noise_std}


def _without(mach: Machine, name: str, gains: np.ndarray) -> tuple[Machine, np.ndarray]:
    """The machine with effect ``name`` removed (and the per-trial gains it then has)."""
    m = copy.deepcopy(mach)
    p = m.effects.pop(name)
    if name == "amplifier_gain":
        m.gain /= 1.0 + p["relative_gain"]
        gains = gains / (1.0 + p["relative_gain"])
    elif name == "time_delay":
        m.delay -= p["delay_samples"]
    elif name == "gain_drift":
        gains = np.full_like(gains, m.gain)
    return m, gains


def _signature(mach: Machine, name: str, rho, R, Fw, gains) -> dict:
    """How visible effect ``name`` is: rms and max over all samples of the change it makes in the
    measured error (noise-free, unquantised), in m; for Stribeck friction also the change of its
    excess over Coulomb friction at the same Coulomb level (what tells the two apart)."""
    full = simulate(mach, rho, R, Fw, None, gains, noise=False, quantise=False)["e"]
    m0, g0 = _without(mach, name, gains)
    d = full - simulate(m0, rho, R, Fw, None, g0, noise=False, quantise=False)["e"]
    out = {"signature_rms": float(np.sqrt(np.mean(d * d))), "signature_max": float(np.max(np.abs(d)))}
    if name == "stribeck_friction":
        p = mach.effects[name]
        m0.effects["coulomb_friction"] = {"level": p["coulomb"], "v_eps": p["v_eps"]}
        d = full - simulate(m0, rho, R, Fw, None, g0, noise=False, quantise=False)["e"]
        out.update(excess_signature_rms=float(np.sqrt(np.mean(d * d))), excess_signature_max=float(np.max(np.abs(d))))
    return out


def _machine_record(mach: Machine) -> dict:
    d = asdict(mach)
    c = d.pop("controller")
    d["controller"] = {"kind": c["kind"], "fc": c["fc"], "integral": c["integral"],
                       "num": [float(v) for v in c["num"]], "den": [float(v) for v in c["den"]]}
    return d


def write_case(case: dict, folder: str | Path) -> dict:
    """Write ``model.json``, ``trials.npz`` (gpff-trials-1, stacked) and ``truth.json``; returns the paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    pm, pt, pr = folder / "model.json", folder / "trials.npz", folder / "truth.json"
    pm.write_text(json.dumps(case["model"], indent=1, allow_nan=False), encoding="utf-8")
    t = case["trials"]
    np.savez(pt, format=np.array("gpff-trials-1"), n_trials=np.array(t["r"].shape[0], dtype=np.int64),
             metadata_json=np.array(json.dumps({"family": "independent", "name": case["model"]["name"]})),
             position=t["position"], Ts=np.array(float(t["Ts"])), r=t["r"], f=t["f"], e=t["e"], u=t["u"],
             y=t["y"], repeat=t["repeat"])
    pr.write_text(json.dumps(case["truth"], indent=1, allow_nan=False), encoding="utf-8")
    return {"model": str(pm), "trials": str(pt), "truth": str(pr)}


PAIRS_FIXED = [("force_constant_ripple", "coulomb_friction"), ("cogging", "cable_slab"),
               ("amplifier_gain", "position_dependent_mass"), ("time_delay", "coulomb_friction")]
PAIR_POOL = ["force_constant_ripple", "cogging", "coulomb_friction", "time_delay", "cable_slab",
             "position_dependent_mass", "flexible_mode", "amplifier_gain", "stribeck_friction"]


def plan(quick: bool, seed: int) -> list[dict]:
    """The independent family's cases: null, single (each in-library kind), pairs, out-of-library.

    Full: 100 null, 9 kinds × 11 single, 40 pairs (4 fixed × 5 + 20 random), 27 out-of-library
    (266 cases, the issue's count).  Quick: 3 null, 6 single, 2 pairs, 2 out-of-library.
    """
    rng = np.random.default_rng(seed + 7919)
    base = 500000 + seed * 100000
    if quick:
        groups = ([("null", [])] * 3
                  + [("single", [k]) for k in ("force_constant_ripple", "coulomb_friction", "cogging", "time_delay",
                                                 "cable_slab", "amplifier_gain")]
                  + [("pair", list(p)) for p in PAIRS_FIXED[:2]]
                  + [("out_of_library", ["quadratic_drag"]), ("out_of_library", ["encoder_error"])])
    else:
        pairs = [p for p in PAIRS_FIXED for _ in range(5)]
        while len(pairs) < 40:
            a, b = rng.choice(PAIR_POOL, 2, replace=False)
            if {a, b} != {"coulomb_friction", "stribeck_friction"}:
                pairs.append((str(a), str(b)))
        groups = ([("null", [])] * 100 + [("single", [k]) for k in IN_LIBRARY for _ in range(11)]
                  + [("pair", list(p)) for p in pairs]
                  + [("out_of_library", [OUT_OF_LIBRARY[j % 5]]) for j in range(27)])
    return [{"family": "independent", "kind": k, "effects": e, "n_axes": 1, "seed": base + i, "quick": quick,
             "signatures": not quick} for i, (k, e) in enumerate(groups)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Write the independent machine family's cases (model, trials, truth).")
    ap.add_argument("--out", type=Path, required=True, help="folder; one sub-folder per case")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--limit", type=int, default=None)
    args = ap.parse_args(argv)
    cases = plan(args.quick, args.seed)[:args.limit]
    for c in cases:
        case = make_case(c)
        paths = write_case(case, args.out / case["model"]["name"])
        print(paths["model"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
