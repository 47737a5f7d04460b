"""The catalogue of benchmark and teaching problems.

Each entry names a module of this package with a ``run(out_dir, *, seed, quick, solver, fitter,
progress, cfg) -> dict`` function that runs the problem end to end and writes its report through
:func:`gpff_opt.report.write_report`, and a ``Config`` dataclass of the problem's settings with
typed fields (``gpff run NAME --param KEY=VALUE`` sets any of them, see :func:`configure`).
Problems whose training positions can be chosen by a sequential design also take
``design=`` and ``budget=``. ``gpff list`` prints this catalogue; ``gpff run NAME`` runs one entry.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import typing
from dataclasses import dataclass
from types import ModuleType
from typing import Any, Sequence

from gpff_opt.errors import InputError, InputTypeError

__all__ = ["Entry", "CATALOGUE", "DEFAULT_PROBLEM", "get_entry", "load", "configure", "parse_params", "run_options"]


@dataclass(frozen=True)
class Entry:
    """One catalogue entry."""

    name: str
    module: str
    summary: str
    kind: str = "benchmark"


CATALOGUE: tuple[Entry, ...] = (
    Entry("wire-bonder", "gpff_opt.problems.wire_bonder",
          "The paper's case study: a simulated two-axis wire bonder with magnet-pitch force ripple; "
          "centre vs GP vs local ILCBF feedforward at test positions (Figs. 5-10)", kind="benchmark"),
    Entry("mass-damper", "gpff_opt.problems.mass_damper",
          "One-axis ILCBF demo: a mass–damper with PID feedback, θ = [d, m] learned in a few trials, "
          "every registered QP solver compared", kind="demo"),
    Entry("example1", "gpff_opt.problems.example1",
          "The paper's Example 1: spatially distributed mass m(ρ) learned at 4 positions, one GP over ρ (Fig. 4)",
          kind="benchmark"),
    Entry("flexible-stage", "gpff_opt.problems.flexible_stage",
          "Journal version: snap feedforward of a stage whose flexible mode depends on the 2-D position; "
          "training positions by mutual information, max variance, grid and random designs", kind="benchmark"),
)

DEFAULT_PROBLEM = "wire-bonder"


def get_entry(name: str) -> Entry:
    for e in CATALOGUE:
        if e.name == name:
            return e
    names = ", ".join(e.name for e in CATALOGUE)
    raise ValueError(f"problem: unknown problem '{name}'; the catalogue has: {names}")


def load(name: str) -> ModuleType:
    """Import the module of catalogue entry ``name``."""
    return importlib.import_module(get_entry(name).module)


# ---------------------------------------------------------------------------------- --param
def _convert(value: str, typ: Any, key: str, default: Any) -> Any:
    """``value`` (command-line text) as the field type ``typ``; InputTypeError otherwise."""
    def fail(expected):
        raise InputTypeError(f"--param {key}={value}: expected {expected}")

    if typ is bool:
        low = value.strip().lower()
        if low in ("true", "1", "yes", "on"):
            return True
        if low in ("false", "0", "no", "off"):
            return False
        fail("a boolean (true/false)")
    if typ is str:
        return value
    try:
        v = ast.literal_eval(value.strip())
    except (ValueError, SyntaxError):
        v = value
    if typ is int:
        if isinstance(v, bool) or not isinstance(v, int):
            fail("an integer")
        return v
    if typ is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            fail("a number")
        return float(v)
    if typ is tuple or typing.get_origin(typ) is tuple:
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            v = (v,)
        if not isinstance(v, (list, tuple)):
            fail("a tuple, e.g. (0.1, 0.2) or ((0.0, 0.01), (0.02, 0.0))")

        as_float = not default or any(isinstance(d, float) for d in _flat(default))

        def tup(x):
            if isinstance(x, (list, tuple)):
                return tuple(tup(y) for y in x)
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                fail("a tuple of numbers")
            if not as_float and not isinstance(x, int):
                fail(f"a tuple of integers like the default {default}")
            return float(x) if as_float else x

        out = tup(v)
        nested = bool(default) and isinstance(default[0], tuple)
        if nested and not all(isinstance(x, tuple) for x in out):
            fail(f"a tuple of tuples like the default {default}")
        if bool(default) and not nested and any(isinstance(x, tuple) for x in out):
            fail(f"a flat tuple of numbers like the default {default}")
        return out
    fail(f"a value of type {getattr(typ, '__name__', typ)}")  # pragma: no cover - no other field types


def _flat(x):
    if isinstance(x, tuple):
        for y in x:
            yield from _flat(y)
    else:
        yield x


def parse_params(config: Any, params: Sequence[str]) -> Any:
    """Apply ``KEY=VALUE`` settings to a problem's configuration dataclass.

    Parameters
    ----------
    config : dataclass type or instance
        The problem's ``Config`` (its defaults), or a configuration to start from.
    params : sequence of str
        ``"KEY=VALUE"``; VALUE is parsed against the field's type (float, int, bool, str,
        tuple of numbers, tuple of tuples).

    Returns
    -------
    A new configuration instance.

    Raises
    ------
    InputError
        Text without ``=``, or an unknown KEY (the message lists the valid keys).
    InputTypeError
        A VALUE that does not parse as the field's type.
    """
    base = config() if isinstance(config, type) else config
    if not dataclasses.is_dataclass(base):
        raise InputTypeError(f"config: expected a dataclass, got {type(base).__name__}")
    hints = typing.get_type_hints(type(base))
    fields = {f.name: f for f in dataclasses.fields(base)}
    changes = {}
    for item in params:
        if "=" not in item:
            raise InputError(f"--param {item!r}: expected KEY=VALUE")
        key, value = item.split("=", 1)
        key = key.strip()
        if key not in fields:
            raise InputError(f"--param {key}: unknown key of {type(base).__name__}; valid keys: "
                             + ", ".join(f"{k} ({getattr(hints[k], '__name__', hints[k])})" for k in fields))
        changes[key] = _convert(value, hints[key], key, getattr(base, key))
    return dataclasses.replace(base, **changes)  # type: ignore[type-var]  # base is an instance (a class is called above)


def configure(module: ModuleType, params: Sequence[str]) -> Any:
    """The configuration of catalogue module ``module`` with ``params`` applied (its ``Config``)."""
    cls = getattr(module, "Config", None)
    if cls is None:
        raise InputError(f"--param: problem module {module.__name__} has no Config dataclass")
    return parse_params(cls, params)


def run_options(module: ModuleType, design: str | None = None, budget: int | None = None,
                params: Sequence[str] = ()) -> dict:
    """Keyword arguments of ``module.run`` for ``gpff run``'s --design, --budget and --param."""
    opts: dict = {}
    sig = inspect.signature(module.run).parameters
    if params:
        opts["cfg"] = configure(module, params)
    for name, v in (("design", design), ("budget", budget)):
        if v is None:
            continue
        if name not in sig:
            raise InputError(f"--{name}: problem module {module.__name__} has fixed training positions "
                             "(no sequential design)")
        opts[name] = v
    return opts
