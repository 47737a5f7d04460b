"""Sim-to-real gap diagnosis: where the gap between a nominal model and measured trials lies,
which unmodelled effect causes it, and how far it shrinks once that effect is added.

The paper's Section IV-C is such a diagnosis done by hand (θ₂ varies with the magnet pitch, so
the gap is force-constant ripple); this package makes it systematic:

>>> from gpff_opt.diagnosis import diagnose, write_diagnosis
>>> d = diagnose("mass-damper", "trials.npz")            # doctest: +SKIP
>>> write_diagnosis(d, "runs/diagnosis")                   # doctest: +SKIP

Layout (PySINDy-like: a library of candidate terms and a selector):

* :mod:`.model` — :class:`MachineModel` (plants, delay, controllers, equilibrium start); :mod:`.modelfile` — the
  model file format (``gpff-model`` version 2);
* :mod:`.data` — trials validated against the model, batches, repeats, folds, phases;
* :mod:`.residual` — residuals, the repeat-noise floor, the gap map and the gap test;
* :mod:`.effects` — the candidate library (the simulator's effects are in :mod:`gpff_opt.plant.machine_effects`);
* :mod:`.selection` — nonlinear fit, screening, forward selection, aliasing;
* :mod:`.ladder` — the withheld ladder; :mod:`.theta` — θ(ρ) against the model;
* :mod:`.engine` — :func:`diagnose`; :mod:`.report` — report.json/report.md/figures;
* :mod:`.synthetic` — test machines and hidden-truth machines; :mod:`.cli` — ``gpff diagnose``.
"""

from .data import PHASES, TrialData
from .effects import Candidate, default_library, library_context
from .engine import VERDICTS, Diagnosis, diagnose
from .model import (MODEL_FORMAT, MachineModel, ModelChecksumError, ModelFileError, load_model, model_from_problem,
                    register_model, save_model)
from .report import REPORT_FORMAT, diagnosis_markdown, diagnosis_to_dict, write_diagnosis

__all__ = [
    "diagnose", "Diagnosis", "VERDICTS", "write_diagnosis", "diagnosis_to_dict", "diagnosis_markdown",
    "REPORT_FORMAT", "MachineModel", "MODEL_FORMAT", "load_model", "save_model", "model_from_problem",
    "register_model", "ModelFileError", "ModelChecksumError",
    "TrialData", "PHASES", "Candidate", "default_library", "library_context",
]
