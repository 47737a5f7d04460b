"""Registry of hyperparameter fitters (ordered: the first available one is the default).

``get_fitter(spec)`` accepts a registered name (``"casadi-ipopt"``, ``"scipy-lbfgsb"``), a
:class:`Fitter` instance, or a scikit-learn-style callable
``optimizer(obj_func, initial_theta, bounds) -> (theta_opt, func_min)``.
"""

from __future__ import annotations

import importlib.util
from collections import OrderedDict
from typing import Any, Callable

from ...errors import InputError, InputTypeError, SolverUnavailableError
from .base import (
    FAILED,
    MAX_ITER,
    OPTIMAL,
    OPTIMAL_INACCURATE,
    SKIPPED,
    SUCCESS_STATUSES,
    CallableFitter,
    Fitter,
    GPFitResult,
    StartOutcome,
    make_starts,
    run_multistart,
    spectral_period,
)

__all__ = [
    "Fitter",
    "CallableFitter",
    "GPFitResult",
    "StartOutcome",
    "get_fitter",
    "register_fitter",
    "available_fitters",
    "make_starts",
    "run_multistart",
    "spectral_period",
    "OPTIMAL",
    "OPTIMAL_INACCURATE",
    "MAX_ITER",
    "FAILED",
    "SKIPPED",
    "SUCCESS_STATUSES",
]


def _casadi_ipopt(**kw):
    from .casadi_ipopt import CasadiIpoptFitter

    return CasadiIpoptFitter(**kw)


def _scipy_lbfgsb(**kw):
    from .scipy_lbfgsb import ScipyLbfgsbFitter

    return ScipyLbfgsbFitter(**kw)


# name -> (factory, required modules)
_REGISTRY: "OrderedDict[str, tuple[Callable[..., Fitter], tuple[str, ...]]]" = OrderedDict(
    [
        ("casadi-ipopt", (_casadi_ipopt, ("casadi",))),
        ("scipy-lbfgsb", (_scipy_lbfgsb, ("scipy",))),
    ]
)


def _installed(mods: tuple[str, ...]) -> bool:
    return all(importlib.util.find_spec(m) is not None for m in mods)


def register_fitter(name: str, factory: Callable[..., Fitter], required_modules: tuple[str, ...] = ()) -> None:
    """Register a fitter under ``name``.

    Parameters
    ----------
    name : str
    factory : callable
        ``factory(**options) -> Fitter`` (a :class:`Fitter` subclass works).
    required_modules : tuple of str
        Modules that must be importable for the fitter to be available.
    """
    if not isinstance(name, str) or not name:
        raise InputTypeError(f"name: expected a non-empty string, got {name!r}")
    if not callable(factory):
        raise InputTypeError(f"factory: expected a callable returning a Fitter, got {type(factory).__name__}")
    _REGISTRY[name] = (factory, tuple(required_modules))


def available_fitters() -> list[str]:
    """Registered fitters whose modules are installed, in order of preference.

    Returns
    -------
    list of str
        Names accepted by :func:`get_fitter`.
    """
    return [n for n, (_, mods) in _REGISTRY.items() if _installed(mods)]


def get_fitter(spec: Any = "casadi-ipopt", **options) -> Fitter:
    """Resolve a fitter specification.

    Parameters
    ----------
    spec : str, Fitter or callable
        Registered name, a fitter instance (returned as is; ``options`` must be empty), or a
        scikit-learn-style optimizer callable (wrapped in :class:`CallableFitter`).
    **options
        Passed to the fitter's constructor (names only).

    Returns
    -------
    Fitter

    Raises
    ------
    InputError
        Unknown name.
    SolverUnavailableError
        The fitter's modules are not installed.
    """
    if isinstance(spec, Fitter):
        if options:
            raise InputTypeError("fitter_options: not accepted together with a Fitter instance")
        return spec
    if isinstance(spec, str):
        if spec not in _REGISTRY:
            raise InputError(f"fitter: unknown fitter {spec!r}; registered: {list(_REGISTRY)}")
        factory, mods = _REGISTRY[spec]
        if not _installed(mods):
            raise SolverUnavailableError(f"fitter {spec!r} needs the module(s) {mods}, which are not installed")
        try:
            return factory(**options)
        except TypeError as exc:
            raise InputTypeError(f"fitter_options for {spec!r}: {exc}") from exc
    if callable(spec):
        return CallableFitter(spec, **options)
    raise InputTypeError(f"fitter: expected a name, a Fitter or a callable, got {type(spec).__name__}")
