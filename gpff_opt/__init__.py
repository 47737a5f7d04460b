"""gpff_opt — Gaussian-process position-dependent feedforward.

Data flow (the paper's Fig. 3): reference → plant/trial → tuning at a fixed position (ILCBF)
→ GP over position → feedforward anywhere; the sim-to-real diagnosis sits beside it.

The names a control engineer needs are importable from the top level::

    from gpff_opt import (back_and_forth, velocity, acceleration, pid_lowpass, mass_damper,
                          ClosedLoop, LinearTrial, ILCBFProblem, ILCBF, learn,
                          GaussianProcess, PositionDependentFeedforward, diagnose)

They are loaded on first use (``import gpff_opt`` itself imports no numerical library), so the
command line starts fast and importing one name does not pull in CasADi or cvxpy.
"""

from __future__ import annotations

import importlib
import logging
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

# Progress and diagnostics go to the ``gpff_opt`` logger hierarchy (INFO for progress); the
# library configures no output — the ``gpff`` command line attaches a handler, a script calls
# e.g. ``logging.basicConfig(level=logging.INFO)``.
logging.getLogger(__name__).addHandler(logging.NullHandler())

# The problem catalogue is ``gpff_opt.problems``: a sub-package when installed; in a source
# checkout (folder ``problems/`` beside this package) a finder provides the same name, with the
# checkout's short name ``problems`` as an alias of it (one copy of each module).
from . import _source_catalogue  # noqa: E402

_source_catalogue.install()

#: public name → the module that defines it (the one obvious place for each concept)
_EXPORTS: dict[str, str] = {
    # reference: setpoints and basis functions Ψ(r)
    **{name: "gpff_opt.reference" for name in (
        "Trajectory", "back_and_forth", "fourth_order_setpoint", "Basis", "BasisMatrix", "as_basis",
        "velocity", "acceleration", "jerk", "snap", "coulomb", "rigid_body_basis", "finite_difference")},
    # the basis against the nominal model's discretisation (ZOH, Tustin, delays)
    **{name: "gpff_opt.reference.alignment" for name in ("aligned_basis", "check_alignment")},
    # python-control / scipy.signal systems in and out
    **{name: "gpff_opt.plant.lti" for name in ("as_discrete_tf", "to_control", "to_scipy")},
    # plant: models, controllers, closed loop, trials
    **{name: "gpff_opt.plant" for name in (
        "DiscreteTF", "mass", "mass_damper", "pid_lowpass", "ClosedLoop", "LinearTrial", "AxisPlant",
        "TrialSimulator", "CallableTrial", "Trial", "TrialRecord")},
    # tuning at a fixed position: ILCBF, criterion (9)
    **{name: "gpff_opt.tuning" for name in (
        "ILCBFProblem", "ILCBF", "ILCBFWeights", "learn", "LearningHistory", "TuningResult", "Status",
        "get_solver", "register_solver", "available_solvers")},
    # GP over position
    **{name: "gpff_opt.gp" for name in (
        "GaussianProcess", "GPFitResult", "ConstantKernel", "SquaredExponential", "Matern32", "Matern52",
        "Periodic", "LocallyPeriodic", "get_fitter", "register_fitter", "available_fitters")},
    # feedforward anywhere
    **{name: "gpff_opt.feedforward" for name in ("PositionDependentFeedforward", "LookupTable")},
    **{name: "gpff_opt.framework" for name in ("learn_at_positions", "fit_position_dependent", "TrainingData")},
    # files
    **{name: "gpff_opt.io" for name in ("save_trials", "load_trials", "TrialSet")},
    # diagnosis beside it
    **{name: "gpff_opt.diagnosis" for name in ("diagnose", "write_diagnosis", "Diagnosis", "MachineModel",
                                               "load_model", "save_model")},
    # errors
    **{name: "gpff_opt.errors" for name in (
        "GpffError", "InputError", "ShapeError", "NonFiniteError", "InputTypeError",
        "UnstableClosedLoopError", "InfeasibleError", "SolverError", "SolverUnavailableError", "FitError")},
    **{name: "gpff_opt.errors" for name in ("OptionalDependencyError", "DiscretisationMismatchWarning")},
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'gpff_opt' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


if TYPE_CHECKING:  # what type checkers and IDEs see; nothing is imported at run time
    from .diagnosis import Diagnosis, MachineModel, diagnose, load_model, save_model, write_diagnosis
    from .errors import (FitError, GpffError, InfeasibleError, InputError, InputTypeError, NonFiniteError,
                         ShapeError, SolverError, SolverUnavailableError, UnstableClosedLoopError)
    from .errors import DiscretisationMismatchWarning, OptionalDependencyError
    from .feedforward import LookupTable, PositionDependentFeedforward
    from .framework import TrainingData, fit_position_dependent, learn_at_positions
    from .gp import (ConstantKernel, GaussianProcess, GPFitResult, LocallyPeriodic, Matern32, Matern52,
                     Periodic, SquaredExponential, available_fitters, get_fitter, register_fitter)
    from .io import TrialSet, load_trials, save_trials
    from .plant.lti import as_discrete_tf, to_control, to_scipy
    from .reference.alignment import aligned_basis, check_alignment
    from .plant import (AxisPlant, CallableTrial, ClosedLoop, DiscreteTF, LinearTrial, Trial, TrialRecord,
                        TrialSimulator, mass, mass_damper, pid_lowpass)
    from .reference import (Basis, BasisMatrix, Trajectory, acceleration, as_basis, back_and_forth, coulomb,
                            finite_difference, fourth_order_setpoint, jerk, rigid_body_basis, snap, velocity)
    from .tuning import (ILCBF, ILCBFProblem, ILCBFWeights, LearningHistory, Status, TuningResult,
                         available_solvers, get_solver, learn, register_solver)
