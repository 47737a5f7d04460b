"""The hidden machines of exercise 6: one per student, drawn from a seed.

The seed of a graded machine is a hash of the student id and the lecturer's secret
(:func:`seed_for`, which refuses an empty secret), so the answer is in no source file and only the
secret reaches it: a lecturer passes the same ``--secret`` to ``gpff exercise start`` (which writes
the student's data) and ``gpff exercise check``. Without a secret, ``start`` writes the practice
machine of the student id (the seed :func:`problems.exercises.framework.seeds_for` gives with an
empty secret) — the one the practice check grades; anyone can regenerate it, so it grades nothing.

The public names give data only (:func:`measured_machine`: the nominal model and the trials); the
truth is drawn by the private ``_hidden_machine``, which the checker uses.

Each machine is the one-axis test machine of :mod:`gpff_opt.diagnosis.synthetic` (a mass–damper,
2 kg, 10 N·s/m, PID feedback, Ts = 0.2 ms) with a few per cent of mass and some damping error and
one unmodelled effect drawn from :data:`EFFECTS`, measured at six jittered start positions, two
speeds, every condition twice, with 20 nm sensor noise. Three fixed *puzzle* machines
(:func:`puzzle`, the same for everyone) are what the graded predictions ask about.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from gpff_opt.diagnosis import synthetic as syn
from gpff_opt.io import save_trials

__all__ = ["EFFECTS", "CANDIDATES", "TRUTH_TO_CANDIDATE", "key_value", "seed_for", "measured_machine", "puzzle",
           "PUZZLES", "write_data", "nominal_loop", "DATA_FILE", "MODEL_FILE", "X_REF", "V_EPS", "PITCH_RANGE"]

#: effect name → (key parameter, relative tolerance of the answer, unit, what it is). The tolerances
#: reflect how well these experiments determine each parameter: a resonance far above the feedback
#: bandwidth is seen only through its low-frequency tail, F ≈ M·a − (m2/ω²)·d²a/dt² (the snap term
#: of a two-mass system, m2/ω² = m2²/k2), so m2/(2πf)² is graded, not m2 and f apart (each alone is
#: uncertain by tens of per cent, as the diagnosis's confidence intervals say); for a
#: position-dependent mass the whole profile m(x)/m − 1 over the measured positions is compared
#: (its constant part is the mass itself, recalibrated separately).
EFFECTS = {
    "force_constant_ripple": ("pitch", 0.05, "m", "magnet-pitch ripple of the motor's force constant"),
    "cogging": ("pitch", 0.05, "m", "detent force, periodic in position"),
    "coulomb_friction": ("level", 0.10, "N", "friction force opposing the motion"),
    "time_delay": ("delay_samples", 0.20, "samples", "delay between the controller and the actuator force"),
    "cable_slab": ("k_slope", 0.20, "N/m²", "position-dependent spring force of a cable slab"),
    "position_dependent_mass": ("profile", 0.25, "-", "moving mass that changes with position"),
    "flexible_mode": ("m2_over_omega2", 0.10, "kg·s²", "a resonance: a second body on a spring (graded: m2/(2πf)²)"),
}

#: the candidates of the student's own diagnosis (name → what its force regressors are, with
#: x = start + r the position, v = δr, a = δ²r, u the control input, p a pitch)
CANDIDATES = {
    "friction": "tanh(v/V_EPS): a force opposing the motion",
    "cogging": "sin(2πx/p) − sin(2πρ/p), cos(2πx/p) − cos(2πρ/p): a detent force periodic in position (its "
               "value at the start ρ is held by the integrator before the trial)",
    "ripple": "u·sin(2πx/p), u·cos(2πx/p): a force constant periodic in position",
    "position_mass": "(x − x̄)·a, (x − x̄)²·a: a moving mass that changes with position",
    "spring": "(x − x̄) − (ρ − x̄), (x − x̄)² − (ρ − x̄)²: a position-dependent spring force (cable slab), "
              "from its value at the start",
    "snap": "δ⁴r: the low-frequency tail of a resonance",
    "delay": "δu: a small delay of the actuator force, u(t − τ) ≈ u − τ·δu",
}
#: the hidden effect's class → the candidate that models it
TRUTH_TO_CANDIDATE = {"coulomb_friction": "friction", "cogging": "cogging", "force_constant_ripple": "ripple",
                      "position_dependent_mass": "position_mass", "cable_slab": "spring", "flexible_mode": "snap",
                      "time_delay": "delay"}
#: the regressors every candidate is fitted with: a mass and a damping error (the recalibration)
BASE = "mass_damping"
#: x̄ of the position regressors (m): the middle of the start positions
X_REF = 0.1
#: velocity scale of the friction regressor tanh(v/V_EPS) (m/s)
V_EPS = 5e-3
#: pitches a periodic effect may have on these machines (m)
PITCH_RANGE = (0.006, 0.05)
#: the puzzle machines of the graded predictions: letter → seed (their effects are drawn like every machine's)
PUZZLES = {"A": 101, "B": 105, "C": 104}


def key_value(name: str, params: dict) -> float | None:
    """The graded key parameter of effect ``name`` from its physical parameters (None if missing)."""
    key = EFFECTS[name][0]
    try:
        if key == "m2_over_omega2":
            return float(params["m2"]) / (2.0 * np.pi * float(params["freq_hz"])) ** 2
        return None if params.get(key) is None else float(params[key])
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        return None


DATA_FILE = "measured6.npz"
MODEL_FILE = "nominal6.json"
NOISE_STD = 2e-8


def seed_for(student_id: str, secret: str) -> int:
    """The seed of a graded machine: a hash of the student id and the lecturer's secret (the same
    as the checker's shown instance, :func:`problems.exercises.framework.seeds_for`)."""
    if not secret:
        raise ValueError("secret: a graded machine needs the lecturer's secret (--secret S or $GPFF_EXERCISE_SECRET)")
    from ..framework import seeds_for

    return seeds_for(6, str(student_id), str(secret))[0]


def _hidden_machine(seed: int):
    """The nominal model, the measured trials and the hidden truth of the machine of ``seed``
    (the checker's).

    Returns
    -------
    nominal : MachineModel
    trials : list of TrialRecord
    truth : gpff_opt.diagnosis.synthetic.Truth
        ``truth.effects[0]`` is the hidden effect (name, axis, parameters).
    """
    rng = np.random.default_rng(int(seed))
    nominal = syn.test_machine(1)
    name = str(rng.choice(sorted(EFFECTS)))
    truth = syn.draw_truth(nominal, "single", rng, effects=[name], axis=0)
    positions = syn.jittered_positions(6, 1, rng)
    conditions = syn.design(nominal, positions)
    trials = syn.measure(truth.model, conditions, noise_std=NOISE_STD, repeats=2, seed=rng)
    return nominal, trials, truth


def measured_machine(seed: int):
    """The nominal model (MachineModel) and the measured trials (list of TrialRecord) of the
    machine of ``seed`` — data only."""
    nominal, trials, _ = _hidden_machine(seed)
    return nominal, trials


def puzzle(letter: str):
    """The nominal model and measured trials of puzzle machine ``letter`` ("A", "B", "C"): the same
    for every student; the graded predictions ask which effect their residuals show."""
    if letter not in PUZZLES:
        raise ValueError(f"letter: expected one of {', '.join(PUZZLES)}, got {letter!r}")
    return measured_machine(PUZZLES[letter])


def nominal_loop(model):
    """The linear closed loop (gpff_opt.plant.ClosedLoop) of a one-axis nominal model: its
    ``filter_process_sensitivity(F)`` is the error −ε a force F at the plant input adds (eq. (10))."""
    from gpff_opt.plant import ClosedLoop, mass_damper

    ax = model.axes[0]
    return ClosedLoop(ax.gain * mass_damper(ax.mass, ax.damping, model.Ts), model.controllers[0])


def write_data(directory, student_id: str, secret: str = "") -> list[Path]:
    """Write ``measured6.npz`` (the trials, gpff-trials-1) and ``nominal6.json`` (the model,
    gpff-model-1) of one student into ``directory``: the graded machine with a secret, the student
    id's practice machine (the practice check's) without."""
    from ..framework import seeds_for

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    seed = seed_for(student_id, secret) if secret else seeds_for(6, str(student_id), "")[0]
    nominal, trials = measured_machine(seed)
    data = d / DATA_FILE
    save_trials(data, trials, metadata={"exercise": 6, "student_id": student_id,
                                        "note": "measured on your machine; the nominal model is nominal6.json"})
    model = Path(nominal.save(d / MODEL_FILE))
    return [data, model]
