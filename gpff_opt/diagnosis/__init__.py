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
* :mod:`.targeted` — the targeted randomization test of a candidate where the omnibus gap test sees the noise floor;
* :mod:`.ladder` — the withheld ladder; :mod:`.theta` — θ(ρ) against the model;
* :mod:`.engine` — :func:`diagnose`; :mod:`.report` — report.json/report.md/figures;
* :mod:`.synthetic` — test machines and hidden-truth machines; :mod:`.cli` — ``gpff diagnose``.
"""

import importlib as _importlib
from typing import TYPE_CHECKING, Any

#: public name → defining submodule; loaded on first use, so that ``gpff --help`` (which builds
#: the ``diagnose`` sub-command from :mod:`.cli`) does not import the numerical stack
_EXPORTS = {
    **{n: ".data" for n in ("PHASES", "TrialData")},
    **{n: ".effects" for n in ("Candidate", "default_library", "library_context")},
    **{n: ".engine" for n in ("VERDICTS", "Diagnosis", "diagnose")},
    **{n: ".model" for n in ("MODEL_FORMAT", "MachineModel", "ModelChecksumError", "ModelFileError", "load_model",
                             "model_from_problem", "register_model", "save_model")},
    **{n: ".report" for n in ("REPORT_FORMAT", "diagnosis_markdown", "diagnosis_to_dict", "write_diagnosis")},
}

__all__ = [
    "diagnose", "Diagnosis", "VERDICTS", "write_diagnosis", "diagnosis_to_dict", "diagnosis_markdown",
    "REPORT_FORMAT", "MachineModel", "MODEL_FORMAT", "load_model", "save_model", "model_from_problem",
    "register_model", "ModelFileError", "ModelChecksumError",
    "TrialData", "PHASES", "Candidate", "default_library", "library_context",
]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        # a submodule accessed as an attribute (``gpff_opt.diagnosis.engine``), as when the
        # package imported them eagerly
        try:
            return _importlib.import_module(f".{name}", __name__)
        except ModuleNotFoundError:
            raise AttributeError(f"module 'gpff_opt.diagnosis' has no attribute {name!r}") from None
    value = getattr(_importlib.import_module(module, __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


if TYPE_CHECKING:
    from .data import PHASES, TrialData
    from .effects import Candidate, default_library, library_context
    from .engine import VERDICTS, Diagnosis, diagnose
    from .model import (MODEL_FORMAT, MachineModel, ModelChecksumError, ModelFileError, load_model,
                        model_from_problem, register_model, save_model)
    from .report import REPORT_FORMAT, diagnosis_markdown, diagnosis_to_dict, write_diagnosis
