"""A small demonstration data set for ``gpff diagnose --demo`` (package data).

``model.json`` — the nominal model as a user writes it (``gpff-model`` version 2): one axis,
2 kg / 10 N·s/m, exact ZOH plant with a one-sample computational delay, PID + low-pass at
100 Hz, 5 kHz.  ``trials.npz`` — ``gpff-trials-1``: 4 jittered start positions × 2 speeds ×
2 repeats of a back-and-forth move on the "real" machine, which has 4 % more mass, 10 % less
damping, a 0.3 N cogging force at an 18 mm pitch and 0.4 N of Coulomb friction (20 nm noise).

Both are generated, seeded, by :mod:`gpff_opt.diagnosis.demo.generate`
(``python -m gpff_opt.diagnosis.demo.generate``); the hidden truth is in ``truth.json``.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["demo_files"]


def demo_files() -> tuple[Path, Path]:
    """Paths of the demo's (model file, trial file)."""
    root = Path(str(resources.files(__name__)))
    return root / "model.json", root / "trials.npz"
