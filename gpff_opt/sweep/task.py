"""One task of a sweep: a catalogue problem run with its parameters and seed (worker side).

The task depends on its description alone (problem, ``KEY=VALUE`` texts, seed, options): it
parses the parameters with the catalogue's parser, runs the problem into a temporary folder with
one BLAS thread, and returns the report's files as bytes together with the headline figures —
so a remote worker needs no shared file system. A problem that raises gives a record with
status ``"error"`` and the error; it does not raise.
"""

from __future__ import annotations

import importlib
import json
import os
import socket
import tempfile
import time
import traceback
from pathlib import Path

__all__ = ["run_task", "blas_thread_count"]


def blas_thread_count() -> int | None:
    """Largest thread count of the BLAS libraries loaded in this process (threadpoolctl)."""
    try:
        from threadpoolctl import threadpool_info
    except ImportError:  # pragma: no cover - threadpoolctl is a core dependency
        return None
    n = [int(i["num_threads"]) for i in threadpool_info() if i.get("user_api") == "blas"]
    return max(n) if n else None


def run_task(task: dict) -> dict:
    """Run one sweep task; never raises for a failing problem.

    Parameters
    ----------
    task : dict
        ``{"task": id, "problem": name, "catalogue": module name, "params": {key: text}, "seed": int, "quick", "design",
        "budget", "solver", "fitter"}`` (:meth:`gpff_opt.sweep.SweepSpec.tasks`).

    Returns
    -------
    dict
        ``task``, ``params``, ``seed``, ``status`` ("ok" or "error"), ``metrics``, ``checks``,
        ``theta``, ``error`` and ``traceback`` (None when ok), ``blas_threads`` (BLAS threads while
        the problem ran), ``worker`` (host:pid), ``seconds`` (wall time, s) and ``files`` (name →
        bytes of everything the run wrote).
    """
    from ..gp.threads import blas_threads
    from .headline import headline

    t0 = time.perf_counter()
    rec: dict = {"task": task["task"], "params": dict(task["params"]), "seed": int(task["seed"]), "status": "ok",
                 "metrics": {}, "checks": {}, "theta": None, "error": None, "traceback": None, "blas_threads": None}
    files: dict = {}
    try:
        catalogue = importlib.import_module(task["catalogue"])  # the catalogue the caller named
        module = catalogue.load(task["problem"])
        opts = catalogue.run_options(module, design=task.get("design"), budget=task.get("budget"),
                                    params=[f"{k}={v}" for k, v in task["params"].items()])
        with tempfile.TemporaryDirectory(prefix="gpff-sweep-") as tmp, blas_threads(1):
            rec["blas_threads"] = blas_thread_count()
            module.run(tmp, seed=int(task["seed"]), quick=bool(task.get("quick")), solver=task.get("solver"),
                       fitter=task.get("fitter"), progress=False, **opts)
            for p in sorted(Path(tmp).rglob("*")):
                if p.is_file():
                    files[p.relative_to(tmp).as_posix()] = p.read_bytes()
        # the headline is read from the report as written (report.json), not from the in-memory dict
        report = json.loads(files["report.json"].decode("utf-8"))
        rec.update(headline(task["problem"], report, module))
    except Exception as exc:  # recorded: a failing run does not sink the sweep
        rec.update(status="error", error=f"{type(exc).__name__}: {' '.join(str(exc).split())}",
                   traceback=traceback.format_exc())
    rec["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    rec["seconds"] = time.perf_counter() - t0
    rec["files"] = files
    return rec
