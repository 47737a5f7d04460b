"""Reference side of the data flow: setpoints r(t) with exact derivatives, basis functions Ψ(r), and the
alignment of a basis to the nominal model's discretisation (:mod:`gpff_opt.reference.alignment`)."""

from .alignment import (
    AxisAlignment,
    DiscretisationMismatchWarning,
    aligned_basis,
    check_alignment,
    warn_if_misaligned,
)
from .basis import (
    AlignedTerm,
    Basis,
    BasisMatrix,
    BasisTerm,
    CallableTerm,
    CoulombTerm,
    DerivativeTerm,
    acceleration,
    as_basis,
    coulomb,
    jerk,
    rigid_body_basis,
    snap,
    velocity,
)
from .differences import difference_polynomial, finite_difference
from .trajectory import ProfileTimes, Trajectory, back_and_forth, fourth_order_setpoint, fourth_order_times

__all__ = [
    "AlignedTerm", "AxisAlignment", "DiscretisationMismatchWarning", "aligned_basis", "check_alignment",
    "warn_if_misaligned", "Basis", "BasisMatrix", "as_basis", "BasisTerm", "CallableTerm", "CoulombTerm", "DerivativeTerm", "acceleration",
    "coulomb", "jerk", "rigid_body_basis", "snap", "velocity", "difference_polynomial", "finite_difference",
    "ProfileTimes", "Trajectory", "back_and_forth", "fourth_order_setpoint", "fourth_order_times",
]
