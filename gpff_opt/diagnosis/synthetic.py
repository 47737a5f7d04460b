"""Test machines, experiment designs and hidden-truth machines for checking the diagnosis.

Used by the tests and by ``benchmarks/diagnosis.py``: a nominal mass–damper machine with PID
feedback (one or two axes), an experiment (start positions × speeds × repeats, back-and-forth
moves with the nominal model's feedforward) and "measured" trials from a higher-fidelity
simulator whose effects and parameters are drawn at random (:func:`draw_truth`).

The experiment the diagnosis needs (and the user must run on the machine):

* several start positions spread over the operating range, jittered (not on a regular grid,
  which would alias position-periodic effects), covering at least one period of any
  position-periodic effect to be found;
* at least two speeds (separates Coulomb friction from damping, and speed-dependent from
  position-dependent effects);
* every condition repeated at least twice (the noise floor);
* for two axes: moves of each axis alone and together (separates cross-axis coupling from the
  own mass).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import numpy as np

from ..plant import effects as pe
from ..plant.closed_loop import make_rng
from ..plant.controllers import pid_lowpass
from ..plant.simulator import AxisPlant
from ..plant.trial import TrialRecord
from ..reference.differences import finite_difference
from ..reference.trajectory import back_and_forth
from ..plant import machine_effects as de
from .model import MachineModel

__all__ = ["TS", "test_machine", "Condition", "design", "measure", "TruthEffect", "Truth", "draw_truth",
           "EFFECT_KINDS", "OUT_OF_LIBRARY_KINDS", "build_truth"]

TS = 2e-4
N_SAMPLES = 2000
POSITION_RANGE = (0.0, 0.2)


def test_machine(n_axes: int = 1, Ts: float = TS, masses: Sequence[float] = (2.0, 1.2),
                 dampings: Sequence[float] = (10.0, 6.0), bandwidths_hz: Sequence[float] = (100.0, 120.0)) -> MachineModel:
    """Nominal mass–damper axes (kg, N·s/m) with a PID + low-pass each (crossover in Hz)."""
    axes = tuple(AxisPlant(float(masses[i]), float(dampings[i])) for i in range(n_axes))
    ctrls = tuple(pid_lowpass(float(bandwidths_hz[i]), float(masses[i]), Ts) for i in range(n_axes))
    return MachineModel(axes, ctrls, Ts, name=f"test-machine-{n_axes}ax")


@dataclass
class Condition:
    """One experiment: start position, reference and feedforward (repeated ``repeats`` times)."""

    position: np.ndarray
    r: np.ndarray
    f: np.ndarray
    speed: float
    moving: tuple


def _move(distance: float, v: float, a: float, Ts: float, N: int, lead_in: float = 0.0) -> np.ndarray:
    t = back_and_forth(distance, v, a, 2000.0 * a / 10.0, 5e5 * a / 10.0, Ts, dwell=0.03)
    r = np.asarray(t.r[:, 0])
    r = np.concatenate([np.full(int(round(lead_in / Ts)), r[0]), r])
    if r.shape[0] > N:
        raise ValueError(f"move of {r.shape[0]} samples does not fit in N = {N}")
    return np.concatenate([r, np.full(N - r.shape[0], r[-1])]) - r[0]


def design(model: MachineModel, positions: np.ndarray, speeds: Sequence[float] = (0.15, 0.3),
           a_max: float = 10.0, distance: float = 0.02, n_samples: int = N_SAMPLES,
           moves: Sequence[tuple] | None = None, feedforward: str = "nominal", lead_in: float = 0.0
           ) -> list[Condition]:
    """Conditions: every start position × speed × move pattern.

    Parameters
    ----------
    positions : ndarray, shape (n_pos, n_axes)
        Start positions ρ (m).
    speeds : peak velocities (m/s)
    moves : sequence of tuples of axis indices moving together; default all axes together,
        plus each axis alone for two or more axes.
    feedforward : ``"nominal"`` (f = m/k·δ²r + d/k·δr of the nominal model) or ``"none"``.
    lead_in : float
        Time at rest before the first motion (s).  Without repeated trials the noise floor
        comes from these initial dwells (:func:`~gpff_opt.diagnosis.residual.estimate_noise`).
    """
    n = model.n_axes
    positions = np.atleast_2d(np.asarray(positions, float))
    if moves is None:
        moves = [tuple(range(n))] + ([(i,) for i in range(n)] if n > 1 else [])
    out = []
    for p in positions:
        for v in speeds:
            for mv in moves:
                r = np.zeros((n_samples, n))
                for i in mv:
                    sign = 1.0 if (p[i] - POSITION_RANGE[0]) < 0.5 * (POSITION_RANGE[1] - POSITION_RANGE[0]) else -1.0
                    r[:, i] = sign * _move(distance, v, a_max, model.Ts, n_samples, lead_in)
                f = np.zeros_like(r)
                if feedforward == "nominal":
                    for i, ax in enumerate(model.axes):
                        f[:, i] = (ax.mass * finite_difference(r[:, i], 2, model.Ts)
                                   + ax.damping * finite_difference(r[:, i], 1, model.Ts)) / ax.gain
                out.append(Condition(p.copy(), r, f, float(v), tuple(mv)))
    return out


def jittered_positions(n_pos: int, n_axes: int, rng: np.random.Generator,
                       lo: float = POSITION_RANGE[0], hi: float = POSITION_RANGE[1]) -> np.ndarray:
    """``n_pos`` start positions per axis, evenly spread over [lo, hi] with ±30 % jitter of the spacing."""
    step = (hi - lo) / n_pos
    base = lo + step * (np.arange(n_pos) + 0.5)
    P = np.empty((n_pos, n_axes))
    for i in range(n_axes):
        P[:, i] = base + rng.uniform(-0.3, 0.3, n_pos) * step
        if i > 0:
            P[:, i] = rng.permutation(P[:, i])
    return P


def measure(truth: MachineModel, conditions: Sequence[Condition], noise_std: Any = 2e-8, repeats: int = 2,
            seed: Any = 0) -> list[TrialRecord]:
    """Run every condition ``repeats`` times on ``truth`` with white sensor noise (m)."""
    rng = make_rng(seed)
    recs = []
    sim = None
    for c in conditions:
        if sim is None:
            sim = truth.trial(c.r, c.position, noise_std=noise_std, seed=rng)
        s = sim.at(c.position, c.r)
        for k in range(repeats):
            rec = s(c.f)
            recs.append(rec.with_(repeat=k, meta={}))
    return recs


# ------------------------------------------------------------------------------ hidden truth
#: In-library effect kinds drawn by :func:`draw_truth`.
EFFECT_KINDS = ("force_constant_ripple", "cogging", "coulomb_friction", "stribeck_friction", "amplifier_gain",
                "time_delay", "cable_slab", "position_dependent_mass", "flexible_mode", "cross_axis_coupling")
#: Effects outside the diagnosis library.
OUT_OF_LIBRARY_KINDS = ("quadratic_drag", "position_dependent_damping", "actuator_hysteresis")


@dataclass
class TruthEffect:
    """One hidden effect: library name, axis and physical parameters."""

    name: str
    axis: int
    parameters: dict

    def to_dict(self) -> dict:
        return {"name": self.name, "axis": self.axis, "parameters": self.parameters}


@dataclass
class Truth:
    """A hidden-truth machine and what is hidden in it."""

    model: MachineModel
    effects: list
    mass_error: list
    damping_error: list
    kind: str
    notes: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"kind": self.kind, "effects": [e.to_dict() for e in self.effects],
                "mass_error": self.mass_error, "damping_error": self.damping_error}


def _loguniform(rng, lo, hi):
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def _draw(name: str, axis: int, nominal: MachineModel, rng: np.random.Generator) -> TruthEffect:
    ax = nominal.axes[axis]
    sgn = lambda: float(rng.choice([-1.0, 1.0]))  # noqa: E731
    if name == "force_constant_ripple":
        p = {"amplitude": rng.uniform(0.01, 0.05), "pitch": rng.uniform(0.015, 0.04), "phase": rng.uniform(-np.pi, np.pi)}
    elif name == "cogging":
        p = {"amplitude": rng.uniform(0.15, 0.6), "pitch": rng.uniform(0.008, 0.03), "phase": rng.uniform(-np.pi, np.pi)}
    elif name == "coulomb_friction":
        p = {"level": rng.uniform(0.2, 1.0), "v_eps": _loguniform(rng, 2e-3, 8e-3)}
    elif name == "stribeck_friction":
        fc = rng.uniform(0.2, 0.8)
        p = {"coulomb": fc, "static": fc * rng.uniform(1.8, 3.0), "v_stribeck": _loguniform(rng, 0.02, 0.05),
             "v_eps": _loguniform(rng, 2e-3, 5e-3)}
    elif name == "amplifier_gain":
        p = {"relative_gain": sgn() * rng.uniform(0.02, 0.08)}
    elif name == "time_delay":
        p = {"delay_samples": rng.uniform(0.5, 3.0)}
    elif name == "cable_slab":
        p = {"k_mid": rng.uniform(60.0, 250.0), "k_slope": sgn() * rng.uniform(300.0, 1200.0),
             "x_mid": float(np.mean(POSITION_RANGE))}
    elif name == "position_dependent_mass":
        p = {"slope": sgn() * rng.uniform(0.1, 0.3), "curvature": sgn() * rng.uniform(0.0, 0.15),
             "center": float(np.mean(POSITION_RANGE))}
    elif name == "flexible_mode":
        p = {"m2": ax.mass * rng.uniform(0.05, 0.15), "freq_hz": rng.uniform(250.0, 500.0),
             "zeta": rng.uniform(0.03, 0.1)}
    elif name == "cross_axis_coupling":
        p = {"source_axis": 1 - axis, "coefficient": sgn() * rng.uniform(0.03, 0.1)}
    elif name == "quadratic_drag":
        p = {"coefficient": rng.uniform(10.0, 30.0)}
    elif name == "position_dependent_damping":
        p = {"slope": sgn() * rng.uniform(0.4, 0.8) * ax.damping, "center": float(np.mean(POSITION_RANGE))}
    elif name == "actuator_hysteresis":
        p = {"level": rng.uniform(0.3, 0.8), "width": rng.uniform(2.0, 6.0)}
    else:
        raise ValueError(f"unknown effect kind {name!r}")
    return TruthEffect(name, axis, {k: float(v) for k, v in p.items()})


def _apply(e: TruthEffect, axis_spec: dict, nominal: MachineModel) -> None:
    p = e.parameters
    effs = axis_spec["effects"]
    half = 0.5 * (POSITION_RANGE[1] - POSITION_RANGE[0])
    if e.name == "force_constant_ripple":
        effs.append(pe.ForceConstantRipple(p["amplitude"], p["pitch"], p["phase"]))
    elif e.name == "cogging":
        effs.append(de.CoggingForce(p["amplitude"] * np.cos(p["phase"]), p["amplitude"] * np.sin(p["phase"]),
                                       p["pitch"]))
    elif e.name == "coulomb_friction":
        effs.append(de.SignedCoulomb(p["level"], p["v_eps"]))
    elif e.name == "stribeck_friction":
        effs.append(de.StribeckFriction(p["coulomb"], p["static"] - p["coulomb"], p["v_stribeck"], p["v_eps"]))
    elif e.name == "amplifier_gain":
        axis_spec["gain"] *= 1.0 + p["relative_gain"]
    elif e.name == "time_delay":
        axis_spec["delay"] += p["delay_samples"]      # the amplifier acts later (ripple on the delayed force)
    elif e.name == "cable_slab":
        effs.append(de.CableForce(p["k_mid"], p["k_slope"], p["x_mid"]))
    elif e.name == "position_dependent_mass":
        effs.append(pe.PositionDependentMass(pe.Polynomial([0.0, p["slope"] / half, p["curvature"] / half ** 2],
                                                           center=p["center"])))
    elif e.name == "flexible_mode":
        axis_spec["mass"] -= p["m2"]
        effs.append(de.FlexibleMode(p["m2"], p["freq_hz"], p["zeta"]))
    elif e.name == "cross_axis_coupling":
        effs.append(pe.CrossAxisCoupling(int(p["source_axis"]), p["coefficient"]))
    elif e.name == "quadratic_drag":
        effs.append(de.QuadraticDrag(p["coefficient"]))
    elif e.name == "position_dependent_damping":
        effs.append(pe.DampingChange(p["slope"], pe.Polynomial([0.0, 1.0 / half], center=p["center"])))
    elif e.name == "actuator_hysteresis":
        effs.append(de.ActuatorHysteresis(p["level"], p["width"]))
    else:
        raise ValueError(f"unknown effect kind {e.name!r}")


def build_truth(nominal: MachineModel, effects: Sequence[TruthEffect], mass_error: Sequence[float],
                damping_error: Sequence[float], kind: str = "custom") -> Truth:
    """The nominal machine with relative mass/damping errors and the given effects."""
    specs = [{"mass": ax.mass * (1.0 + mass_error[i]), "damping": ax.damping * (1.0 + damping_error[i]),
              "gain": ax.gain, "effects": list(ax.effects), "delay": ax.delay} for i, ax in enumerate(nominal.axes)]
    # a gain error first, so that a delay uses the true force constant
    order = sorted(effects, key=lambda e: 0 if e.name == "amplifier_gain" else 1)
    for e in order:
        _apply(e, specs[e.axis], nominal)
    axes = tuple(replace(ax, mass=s["mass"], damping=s["damping"], gain=s["gain"], effects=tuple(s["effects"]),
                         delay=s["delay"]) for ax, s in zip(nominal.axes, specs))
    model = MachineModel(axes, nominal.controllers, nominal.Ts, name=f"truth-{kind}")
    return Truth(model, list(effects), list(map(float, mass_error)), list(map(float, damping_error)), kind)


def draw_truth(nominal: MachineModel, kind: str, rng: Any = None, effects: Sequence[str] | None = None,
               axis: int | None = None, mismatch: float = 1.0) -> Truth:
    """A random hidden-truth machine.

    Parameters
    ----------
    kind : {"null", "single", "pair", "out_of_library"}
    effects : names to use (default: drawn from :data:`EFFECT_KINDS` / :data:`OUT_OF_LIBRARY_KINDS`)
    mismatch : scale of the nominal mass (±5 %) and damping (±20 %) errors
    """
    rng = make_rng(rng)
    n = nominal.n_axes
    mass_err = [float(rng.uniform(-0.05, 0.05) * mismatch) for _ in range(n)]
    damp_err = [float(rng.uniform(-0.2, 0.2) * mismatch) for _ in range(n)]
    if effects is None:
        pool = [k for k in EFFECT_KINDS if n > 1 or k != "cross_axis_coupling"]
        if kind == "null":
            effects = []
        elif kind == "single":
            effects = [str(rng.choice(pool))]
        elif kind == "pair":
            a = str(rng.choice(pool))
            rest = [k for k in pool if k != a and {a, k} != {"coulomb_friction", "stribeck_friction"}]
            b = str(rng.choice(rest))
            effects = [a, b]
        elif kind == "out_of_library":
            effects = [str(rng.choice(OUT_OF_LIBRARY_KINDS))]
        else:
            raise ValueError(f"kind: expected null, single, pair or out_of_library, got {kind!r}")
    ax = int(rng.integers(0, n)) if axis is None else axis
    drawn = [_draw(name, ax, nominal, rng) for name in effects]
    return build_truth(nominal, drawn, mass_err, damp_err, kind)
