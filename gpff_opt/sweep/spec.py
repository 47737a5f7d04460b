"""What a sweep runs: parameter values × seeds of one catalogue problem, as a list of tasks.

``--param KEY=V1,V2,...`` lists values of one field of the problem's ``Config``; each value is
checked by the catalogue's own parser (its ``configure``, the one ``gpff run --param`` uses)
before any task starts. The catalogue is passed in (``catalogue=``: a module with ``load(name)``,
``configure(module, params)`` and ``run_options(module, design, budget, params)``, as the
``problems`` package of this repository); the library names no catalogue itself. Commas inside brackets belong to a value, so tuple fields sweep
as ``--param move=(0.004,0.003),(0.002,0.003)``. ``--seeds A:B`` are the seeds A … B−1.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any, Sequence

from ..errors import InputError, InputTypeError

__all__ = ["SweepSpec", "split_values", "parse_sweep_params", "parse_seeds", "build_spec"]


@dataclass(frozen=True)
class SweepSpec:
    """A sweep: problem, swept values per configuration key, seeds and run options.

    Attributes
    ----------
    problem : str
        Catalogue name.
    catalogue : str
        Importable name of the catalogue module (workers import it to load the problem).
    params : dict of str to tuple of str
        Swept key → its values as command-line text (each checked against the field's type).
    seeds : tuple of int
        The seeds, in order.
    options : dict
        ``quick``, ``design``, ``budget``, ``solver``, ``fitter`` passed to every run.
    """

    problem: str
    catalogue: str
    params: dict
    seeds: tuple
    options: dict = field(default_factory=dict)

    def tasks(self) -> list[dict]:
        """The Cartesian product values × seeds (seeds innermost), one dict per task:
        ``{"task": id, "problem", "params": {key: text}, "seed", **options}``."""
        keys = list(self.params)
        combos = list(itertools.product(*(self.params[k] for k in keys))) if keys else [()]
        n = len(combos) * len(self.seeds)
        width = max(4, len(str(n - 1)))
        out: list[dict] = []
        for combo in combos:
            for seed in self.seeds:
                out.append({"task": f"{len(out):0{width}d}", "problem": self.problem, "catalogue": self.catalogue,
                            "params": dict(zip(keys, combo)), "seed": int(seed), **self.options})
        return out

    def cells(self) -> list[dict]:
        """The parameter combinations (cells of the sweep), in task order."""
        keys = list(self.params)
        return [dict(zip(keys, c)) for c in itertools.product(*(self.params[k] for k in keys))] if keys else [{}]

    def to_dict(self) -> dict:
        return {"problem": self.problem, "catalogue": self.catalogue, "params": {k: list(v) for k, v in self.params.items()},
                "seeds": list(self.seeds), "options": dict(self.options)}


def split_values(text: str) -> list[str]:
    """Split ``V1,V2,...`` at the commas outside brackets and quotes (values stripped)."""
    out: list[str] = []
    cur: list[str] = []
    depth, quote = 0, ""
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def parse_sweep_params(module: Any, items: Sequence[str], catalogue: Any, option: str = "--param") -> dict:
    """``["KEY=V1,V2", ...]`` → ``{KEY: (V1, V2), ...}``, every value checked by the catalogue's
    ``configure(module, ["KEY=V"])`` against the field's type.

    Raises
    ------
    InputError
        No ``=``, an unknown key (the message lists the valid keys), a key given twice, an
        empty value.
    InputTypeError
        A value that does not parse as the field's type (the message names key and value).
    """
    out: dict = {}
    for item in items:
        if not isinstance(item, str):
            raise InputTypeError(f"{option}: expected KEY=V1,V2,... text, got {type(item).__name__}")
        if "=" not in item:
            raise InputError(f"{option} {item!r}: expected KEY=V1,V2,...")
        key, text = (s.strip() for s in item.split("=", 1))
        if key in out:
            raise InputError(f"{option} {key}: given twice; list all its values in one {option} {key}=V1,V2,...")
        values = split_values(text)
        if any(v == "" for v in values):
            raise InputError(f"{option} {key}={text}: empty value; expected KEY=V1,V2,... (comma-separated)")
        for v in values:
            catalogue.configure(module, [f"{key}={v}"])  # the catalogue's parser: unknown key / wrong type
        if len(set(values)) != len(values):
            raise InputError(f"{option} {key}={text}: a value is listed twice")
        out[key] = tuple(values)
    return out


def parse_seeds(text: Any, option: str = "--seeds") -> tuple:
    """``"A:B"`` → the seeds A, A+1, …, B−1; ``"A"`` → (A,).

    Raises
    ------
    InputError
        Not ``A:B`` with non-negative integers, or an empty range (B ≤ A).
    """
    s = str(text).strip()
    parts = s.split(":")
    if len(parts) > 2 or not all(p.strip().isdigit() for p in parts):
        raise InputError(f"{option} {s!r}: expected A:B with non-negative integers (the seeds A … B−1), e.g. 0:20")
    a = int(parts[0])
    b = int(parts[1]) if len(parts) == 2 else a + 1
    if b <= a:
        raise InputError(f"{option} {s!r}: empty range; expected A:B with B > A (the seeds A … B−1)")
    return tuple(range(a, b))


def build_spec(problem: str, params: Sequence[str] = (), seeds: Any = "0:1", *, catalogue: Any, quick: bool = False,
               design: str | None = None, budget: int | None = None, solver: str | None = None,
               fitter: str | None = None) -> SweepSpec:
    """Check a sweep's input and build its :class:`SweepSpec` (no task runs).

    Parameters
    ----------
    problem : str
        Catalogue name (``gpff list``).
    catalogue : module
        The problem catalogue: ``load``, ``configure``, ``run_options`` (e.g. ``import problems``).
    params : sequence of str
        ``KEY=V1,V2,...`` per swept key (:func:`parse_sweep_params`).
    seeds : str or sequence of int
        ``"A:B"`` (:func:`parse_seeds`) or the seeds themselves.
    quick, design, budget, solver, fitter :
        As for ``gpff run``; ``design``/``budget`` are checked against the problem
        (the catalogue's ``run_options``).
    """
    if not all(callable(getattr(catalogue, f, None)) for f in ("load", "configure", "run_options")):
        raise InputTypeError("catalogue: expected the problem catalogue module (load, configure, run_options), "
                             f"got {type(catalogue).__name__}")
    module = catalogue.load(problem)
    swept = parse_sweep_params(module, params, catalogue)
    if isinstance(seeds, str):
        seed_list = parse_seeds(seeds)
    else:
        seed_list = tuple(seeds)
        if not seed_list:
            raise InputError("seeds: empty; expected at least one seed")
        if any(isinstance(s, bool) or not hasattr(s, "__index__") or int(s) < 0 for s in seed_list):
            raise InputTypeError(f"seeds: expected non-negative integers, got {list(seed_list)!r}")
        seed_list = tuple(int(s) for s in seed_list)
    catalogue.run_options(module, design=design, budget=budget)  # --design/--budget supported by this problem?
    options = {"quick": bool(quick), "design": design, "budget": budget, "solver": solver, "fitter": fitter}
    return SweepSpec(problem=problem, catalogue=catalogue.__name__, params=swept, seeds=seed_list, options=options)
