"""Plant side of the data flow: discrete models (the paper's δ = (1 − q⁻¹)/Ts, exact ZOH, any discrete
transfer function; computational delay), controllers, the closed loop (S, SG0, SGF), linear and
nonlinear position-dependent trial simulators starting from the loop's static equilibrium, the
machine effects, and the trial interface.  Timing convention: :mod:`gpff_opt.plant.axis`."""

from .closed_loop import ClosedLoop, LinearTrial, StabilityMargins
from .controllers import as_controller, pid_lowpass, tustin
from .effects import (
    Cogging,
    CoulombFriction,
    CrossAxisCoupling,
    DampingChange,
    Effect,
    EffectTerms,
    ForceConstantRipple,
    PositionDependentMass,
    PositionEffect,
    Polynomial,
    Sinusoid,
    StepContext,
    Tabulated,
)
from .axis import AxisPlant
from .fast_loop import FastLoop
from .lti import DiscreteTF, as_discrete_tf, mass, mass_damper
from .simulator import RestSolver, TrialSimulator
from .trial import CallableTrial, Trial, TrialRecord, as_trial

__all__ = [
    "ClosedLoop", "LinearTrial", "StabilityMargins", "as_controller", "pid_lowpass", "tustin", "Cogging",
    "CoulombFriction", "CrossAxisCoupling", "DampingChange", "Effect", "EffectTerms", "ForceConstantRipple",
    "PositionDependentMass", "PositionEffect", "Polynomial", "Sinusoid", "StepContext", "Tabulated", "DiscreteTF",
    "mass", "mass_damper", "as_discrete_tf", "AxisPlant", "FastLoop", "RestSolver", "TrialSimulator", "CallableTrial", "Trial", "TrialRecord", "as_trial",
]
