"""Parameter sweeps of catalogue problems, serial or on a Dask cluster (``gpff sweep``).

>>> import problems                                                              # doctest: +SKIP
>>> from gpff_opt.sweep import build_spec, run_sweep                               # doctest: +SKIP
>>> spec = build_spec("wire-bonder", ["magnet_pitch=0.020,0.024"], "0:10", catalogue=problems,
...                   quick=True)                                                  # doctest: +SKIP
>>> doc = run_sweep(spec, "sweep_out", scheduler="local:2")                       # doctest: +SKIP

Each task (one problem run: parameter values and a seed) depends on its description alone, so
the table is the same — θ bit for bit, every figure except timings — whether the tasks ran
serially, on ``local:N`` or on a remote cluster. :func:`as_mapper` is the executor seam of
:func:`gpff_opt.framework.learn_at_positions` and of the sequential design's batches.
Dask (``dask.distributed``) is the optional ``[dask]`` extra, imported only when a scheduler is
asked for.
"""

from importlib import import_module
from typing import Any

# names resolved on first use, so that `gpff --help` (which builds the sweep's parser) imports no numpy
_NAMES = {"as_mapper": "executor", "cluster_info": "executor", "open_scheduler": "executor",
          "parse_scheduler": "executor", "SWEEP_FORMAT": "runner", "read_sweep_csv": "runner", "run_sweep": "runner",
          "SweepSpec": "spec", "build_spec": "spec", "parse_seeds": "spec", "parse_sweep_params": "spec"}

__all__ = ["SweepSpec", "build_spec", "parse_seeds", "parse_sweep_params", "run_sweep", "read_sweep_csv",
           "SWEEP_FORMAT", "as_mapper", "open_scheduler", "parse_scheduler", "cluster_info"]


def __getattr__(name: str) -> Any:
    if name in _NAMES:
        return getattr(import_module(f".{_NAMES[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list:
    return sorted(set(globals()) | set(__all__))
