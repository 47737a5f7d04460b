"""Registry of tuning solvers by name; its order is the default preference.

>>> from gpff_opt.tuning import available_solvers, get_solver
>>> available_solvers()[:1]
['cvxpy-osqp']
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any, Callable

from ..errors import InputError, InputTypeError, SolverUnavailableError
from .solvers.base import QPSolver
from .solvers.callable import CallableSolver
from .solvers.closed_form import ClosedFormSolver
from .solvers.cvxpy_qp import CvxpyClarabelSolver, CvxpyOSQPSolver
from .solvers.daqp_qp import DAQPSolver
from .solvers.osqp_direct import OSQPDirectSolver
from .solvers.piqp_qp import PIQPSolver
from .solvers.proxqp_qp import ProxQPSolver
from .solvers.quadprog_qp import QuadprogSolver

__all__ = ["register_solver", "get_solver", "available_solvers", "registered_solvers", "DEFAULT_SOLVER"]

DEFAULT_SOLVER = "cvxpy-osqp"

_REGISTRY: "OrderedDict[str, Callable[..., QPSolver]]" = OrderedDict(
    [
        (CvxpyOSQPSolver.name, CvxpyOSQPSolver),
        (OSQPDirectSolver.name, OSQPDirectSolver),
        (CvxpyClarabelSolver.name, CvxpyClarabelSolver),
        (ClosedFormSolver.name, ClosedFormSolver),
        # optional extras (pip install gpff_opt[solvers]); listed by available_solvers() when installed
        (DAQPSolver.name, DAQPSolver),
        (QuadprogSolver.name, QuadprogSolver),
        (ProxQPSolver.name, ProxQPSolver),
        (PIQPSolver.name, PIQPSolver),
    ]
)


def register_solver(name: str, factory: Callable[..., QPSolver], overwrite: bool = False) -> None:
    """Add a solver under ``name``. ``factory(**options)`` must return a :class:`QPSolver`.

    Parameters
    ----------
    name : str
        Non-empty registry name, as later passed to :func:`get_solver`.
    factory : callable
        ``factory(**options) -> QPSolver``, typically a :class:`QPSolver` subclass.
    overwrite : bool
        Replace a solver already registered under ``name`` (default False: refuse).

    Raises
    ------
    InputTypeError
        If ``name`` is not a non-empty string or ``factory`` is not callable.
    InputError
        If ``name`` is already registered and ``overwrite`` is False.
    """
    if not isinstance(name, str) or not name:
        raise InputTypeError(f"name: expected a non-empty string, got {name!r}")
    if name in _REGISTRY and not overwrite:
        raise InputError(f"name: solver '{name}' is already registered (pass overwrite=True to replace it)")
    if not callable(factory):
        raise InputTypeError(f"factory: expected a callable returning a QPSolver, got {type(factory).__name__}")
    _REGISTRY[name] = factory


def registered_solvers() -> list[str]:
    """Names of all registered solvers, in preference order."""
    return list(_REGISTRY)


def available_solvers() -> list[str]:
    """Registered solvers whose required modules are installed, in preference order.

    Returns
    -------
    list of str
        Names accepted by :func:`get_solver` without :class:`SolverUnavailableError`.
    """
    out = []
    for name, factory in _REGISTRY.items():
        installed = getattr(factory, "is_installed", None)
        if installed is None or installed():
            out.append(name)
    return out


def get_solver(solver: Any = None, **options) -> QPSolver:
    """Return a solver instance.

    Parameters
    ----------
    solver : str, QPSolver, QPSolver subclass or callable, optional
        A registered name (default :data:`DEFAULT_SOLVER`), a solver object (returned as is),
        a solver class, or a user function ``fn(qp) -> x`` (wrapped in :class:`CallableSolver`).
    **options
        Passed to the solver's constructor (e.g. OSQP tolerances).

    Returns
    -------
    QPSolver
        A new instance (or ``solver`` itself when it already is a QPSolver instance; ``options``
        are then ignored).

    Raises
    ------
    InputError
        If ``solver`` is an unregistered name.
    SolverUnavailableError
        If the named solver's required modules are not installed.
    InputTypeError
        If ``solver`` is neither a name, a QPSolver (class) nor a callable.
    """
    if solver is None:
        solver = DEFAULT_SOLVER
    if isinstance(solver, QPSolver):
        return solver
    if isinstance(solver, str):
        if solver not in _REGISTRY:
            raise InputError(f"solver: unknown solver '{solver}'; registered: {', '.join(_REGISTRY)}")
        factory = _REGISTRY[solver]
        installed = getattr(factory, "is_installed", None)
        if installed is not None and not installed():
            raise SolverUnavailableError(
                f"solver '{solver}' needs the modules {factory.REQUIRED_MODULES}, which are not installed"  # type: ignore[attr-defined]  # a factory with is_installed is a QPSolver class
            )
        return factory(**options)
    if isinstance(solver, type) and issubclass(solver, QPSolver):
        return solver(**options)
    if callable(solver):
        return CallableSolver(solver)
    raise InputTypeError(f"solver: expected a name, a QPSolver or a callable, got {type(solver).__name__}")
