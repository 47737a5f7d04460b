"""Exception hierarchy of gpff_opt.

Every exception raised on purpose by the library derives from :class:`GpffError` *and* from
the builtin that a Python user would expect (``ValueError`` for bad values, ``TypeError`` for
wrong types, ``RuntimeError`` for failures of a numerical method), so that
``except ValueError`` keeps working for callers that do not know this module.

Messages name the offending argument (or constraint) and say what was expected.
"""

from __future__ import annotations

__all__ = [
    "GpffError",
    "InputError",
    "ShapeError",
    "NonFiniteError",
    "InputTypeError",
    "UnstableClosedLoopError",
    "InfeasibleError",
    "SolverError",
    "SolverUnavailableError",
    "FitError",
    "FileFormatError",
    "ChecksumError",
    "OutputError",
    "OptionalDependencyError",
    "DiscretisationMismatchWarning",
    "SchedulerError",
    "ExtraNotInstalledError",
]


class GpffError(Exception):
    """Base class of every error raised deliberately by gpff_opt."""


class InputError(GpffError, ValueError):
    """An argument has a value the function cannot use (range, shape, consistency)."""


class ShapeError(InputError):
    """An array argument has the wrong number of dimensions or the wrong length."""


class NonFiniteError(InputError):
    """An array argument contains NaN or infinity."""


class InputTypeError(GpffError, TypeError):
    """An argument has the wrong type (or an unknown keyword argument was passed)."""


class UnstableClosedLoopError(GpffError, ValueError):
    """The feedback loop formed by plant and controller is not stable."""


class InfeasibleError(GpffError, RuntimeError):
    """The constraints of an optimisation problem admit no solution."""


class SolverError(GpffError, RuntimeError):
    """A numerical solver failed or did not reach the requested accuracy."""


class SolverUnavailableError(GpffError, RuntimeError):
    """A solver was requested whose Python modules are not installed."""


class FitError(GpffError, RuntimeError):
    """A hyperparameter fit failed (for example on every start of a multi-start)."""


class FileFormatError(InputError):
    """A file is not what it claims to be: corrupted, truncated, of an unknown format or
    version, too large, or malformed (messages start with the file and the member/field)."""


class ChecksumError(FileFormatError):
    """A file's stored SHA-256 digest does not match its content: it was changed after writing."""


class OutputError(GpffError, OSError):
    """A file or folder could not be written (missing or read-only folder, an existing file in
    the way, disk full); the message names the option or argument and the path."""


class OptionalDependencyError(GpffError, ImportError):
    """A feature needs an optional package that is not installed (the message says which and how)."""


class DiscretisationMismatchWarning(UserWarning):
    """The nominal model's discretisation (ZOH, Tustin, extra delays) does not match the
    finite-difference basis, so ILCBF would learn biased parameters (see
    :mod:`gpff_opt.reference.alignment`, which names the fix)."""


class SchedulerError(GpffError, RuntimeError):
    """A Dask scheduler (``--scheduler`` / ``scheduler=``) could not be started or reached, or
    has no workers; the message names the address and what was tried."""


#: the same error under the name the sweep uses: one class for "an optional package is missing"
ExtraNotInstalledError = OptionalDependencyError