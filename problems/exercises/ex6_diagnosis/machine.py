"""The hidden machines of exercise 6: one per student, drawn from a seed.

The seed is a hash of the student id and an optional lecturer's secret, so the answer is in no
source file: this module holds only the *generator*. Without a secret anyone can regenerate a
machine (fine for self-study); a lecturer who grades passes the same ``--secret`` to
``gpff exercise start`` and ``gpff exercise check``, and students cannot recompute the truth.

Each machine is the one-axis test machine of :mod:`gpff_opt.diagnosis.synthetic` (a mass–damper,
2 kg, 10 N·s/m, PID feedback, Ts = 0.2 ms) with a few per cent of mass and some damping error and
one unmodelled effect drawn from :data:`EFFECTS`, measured at six jittered start positions, two
speeds, every condition twice, with 20 nm sensor noise.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from gpff_opt.diagnosis import synthetic as syn
from gpff_opt.io import save_trials

__all__ = ["EFFECTS", "key_value", "seed_for", "hidden_machine", "write_data", "DATA_FILE", "MODEL_FILE"]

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


def seed_for(student_id: str, secret: str = "") -> int:
    """A 64-bit seed from the student id (and the lecturer's secret)."""
    h = hashlib.sha256(f"gpff-exercise-6\x00{secret}\x00{student_id}".encode()).hexdigest()
    return int(h[:16], 16)


def hidden_machine(student_id: str, secret: str = ""):
    """The nominal model, the measured trials and the hidden truth of one student.

    Returns
    -------
    nominal : MachineModel
    trials : list of TrialRecord
    truth : gpff_opt.diagnosis.synthetic.Truth
        ``truth.effects[0]`` is the hidden effect (name, axis, parameters).
    """
    rng = np.random.default_rng(seed_for(student_id, secret))
    nominal = syn.test_machine(1)
    name = str(rng.choice(sorted(EFFECTS)))
    truth = syn.draw_truth(nominal, "single", rng, effects=[name], axis=0)
    positions = syn.jittered_positions(6, 1, rng)
    conditions = syn.design(nominal, positions)
    trials = syn.measure(truth.model, conditions, noise_std=NOISE_STD, repeats=2, seed=rng)
    return nominal, trials, truth


def write_data(directory, student_id: str, secret: str = "") -> list[Path]:
    """Write ``measured6.npz`` (the trials, gpff-trials-1) and ``nominal6.json`` (the model,
    gpff-model-1) of one student into ``directory``."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    nominal, trials, _ = hidden_machine(student_id, secret)
    data = d / DATA_FILE
    save_trials(data, trials, metadata={"exercise": 6, "student_id": student_id,
                                        "note": "measured on your machine; the nominal model is nominal6.json"})
    model = Path(nominal.save(d / MODEL_FILE))
    return [data, model]
