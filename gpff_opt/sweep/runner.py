"""Run a sweep: every task serially or on a Dask cluster, results gathered into one table.

Files in ``out_dir``:

* ``sweep.csv`` — one row per task: task id, parameters, seed, status, headline metrics and
  checks, seconds, worker, error; rewritten (atomically) after finished tasks (at most once a
  second) and at the end, so it is readable at any moment, complete after Ctrl-C, and after a
  killed client missing at most the last second's tasks;
* ``sweep.json`` — the same records plus the learned θ and tracebacks, the sweep's description,
  scheduler, worker count, wall time and the per-combination summary (format ``gpff-sweep`` 1);
* ``report.md`` and ``sweep_<metric>.png`` — the summary (:mod:`gpff_opt.sweep.summary`);
* ``runs/<task>/`` — each run's own report and figures, as the problem wrote them.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import time
import uuid
from pathlib import Path
from typing import Any, Callable

from ..errors import InputTypeError
from ..fileformat import atomic_write
from ..report import to_jsonable
from . import summary as _summary
from .executor import cluster_info, open_scheduler
from .headline import metric_names
from .spec import SweepSpec
from .task import run_task

logger = logging.getLogger(__name__)

__all__ = ["SWEEP_FORMAT", "run_sweep", "read_sweep_csv"]

# sweep.csv / sweep.json are rewritten after a finished task at most this often (s); always at the end
_REWRITE_SECONDS = 1.0

#: Name and version of ``sweep.json``.
SWEEP_FORMAT = {"name": "gpff-sweep", "version": 1}

def run_sweep(spec: SweepSpec, out_dir: Any, *, scheduler: Any = None, timeout: float = 5.0,
              on_record: Callable[[dict, int, int], None] | None = None) -> dict:
    """Run every task of ``spec`` and write the sweep's table, summary and figures to ``out_dir``.

    Parameters
    ----------
    spec : SweepSpec
        What to run (:func:`gpff_opt.sweep.build_spec`).
    out_dir : path
        Output folder, created if missing.
    scheduler : None, str or dask Client
        None: the tasks run one after the other in this process. ``"local:N"``: a LocalCluster of
        N worker processes; an address: a running Dask scheduler; a Client: its cluster
        (:func:`gpff_opt.sweep.executor.open_scheduler`).
    timeout : float
        Seconds to wait for a scheduler at an address (s).
    on_record : callable, optional
        ``on_record(record, k, n)`` after the k-th of n tasks finished (records as in
        ``sweep.json``).

    Returns
    -------
    dict
        The content of ``sweep.json``.

    Raises
    ------
    KeyboardInterrupt
        Passed on after the table, summary and figures of the finished tasks are written (the
        others are recorded with status ``"not run"``).
    SchedulerError, ExtraNotInstalledError
        As :func:`~gpff_opt.sweep.executor.open_scheduler`.
    """
    if not isinstance(spec, SweepSpec):
        raise InputTypeError(f"spec: expected a SweepSpec (gpff_opt.sweep.build_spec), got {type(spec).__name__}")
    out = Path(out_dir)
    tasks = spec.tasks()
    records: dict = {}
    state: dict[str, Any] = {"status": "running", "scheduler": "serial (this process)" if scheduler is None else str(scheduler),
             "info": cluster_info(None), "t0": time.perf_counter(), "written": -float("inf")}

    def store(rec: dict) -> None:
        files = rec.pop("files", {}) or {}
        run_dir = out / "runs" / rec["task"]
        for name, data in files.items():
            p = run_dir / name
            p.parent.mkdir(parents=True, exist_ok=True)
            _write_bytes(p, data)
        rec["files"] = sorted(files)
        records[rec["task"]] = rec
        now = time.perf_counter()
        if now - state["written"] >= _REWRITE_SECONDS:  # at most once a second: large sweeps stay O(n) in I/O
            _write_tables(out, spec, tasks, records, state)
            state["written"] = now
        k = len(records)
        logger.info("[%d/%d] task %s %s seed %d: %s (%.1f s, %s)", k, len(tasks), rec["task"],
                    _summary.cell_label(rec["params"]), rec["seed"],
                    "ok" if rec["status"] == "ok" else rec["error"], rec["seconds"], rec["worker"])
        if on_record is not None:
            on_record(rec, k, len(tasks))

    interrupted = False
    with open_scheduler(scheduler, timeout=timeout) as client:  # connected (or refused) before any file is written
        out.mkdir(parents=True, exist_ok=True)
        if client is not None:
            state["scheduler"] = scheduler if isinstance(scheduler, str) else f"client of {client.scheduler.address}"
            state["info"] = cluster_info(client)
        state["t0"] = time.perf_counter()
        _write_tables(out, spec, tasks, records, state)
        logger.info("sweep: %d tasks of %s on %s (%d worker(s))", len(tasks), spec.problem, state["scheduler"],
                    state["info"]["n_workers"])
        futures: list = []
        try:
            if client is None:
                for t in tasks:
                    store(run_task(t))
            else:
                from distributed import as_completed

                tag = uuid.uuid4().hex[:8]
                futures = [client.submit(run_task, t, key=f"gpff-sweep-{tag}-{t['task']}", pure=False) for t in tasks]
                by_key = {f.key: t for f, t in zip(futures, tasks)}
                for fut in as_completed(futures):
                    try:
                        rec = fut.result()
                    except Exception as exc:  # the worker died (KilledWorker) or the task could not be sent
                        t = by_key[fut.key]
                        rec = {"task": t["task"], "params": dict(t["params"]), "seed": t["seed"], "status": "error",
                               "metrics": {}, "checks": {}, "theta": None, "blas_threads": None,
                               "error": f"{type(exc).__name__}: {' '.join(str(exc).split())}", "traceback": None,
                               "worker": None, "seconds": None, "files": {}}
                    store(rec)
        except KeyboardInterrupt:
            interrupted = True
            if futures:
                try:
                    client.cancel(futures)
                except Exception:  # pragma: no cover - the cluster is going down anyway
                    pass
        finally:
            state["status"] = "interrupted" if interrupted else (
                "complete" if len(records) == len(tasks) else "incomplete")
            state["wall"] = time.perf_counter() - state["t0"]
            doc = _write_tables(out, spec, tasks, records, state)
            figs = _summary.figures(doc, out)
            atomic_write(out / "report.md", lambda fh: fh.write(_summary.markdown(doc, figs).encode("utf-8")),
                         what="--out")
    if interrupted:
        raise KeyboardInterrupt
    return doc


def _write_bytes(path: Path, data: bytes) -> None:
    atomic_write(path, lambda fh: fh.write(data), what="--out")


def _all_records(tasks: list, records: dict, status_missing: str) -> list:
    out = []
    for t in tasks:
        r = records.get(t["task"])
        if r is None:
            r = {"task": t["task"], "params": dict(t["params"]), "seed": t["seed"], "status": status_missing,
                 "metrics": {}, "checks": {}, "theta": None, "blas_threads": None, "error": None, "traceback": None,
                 "worker": None, "seconds": None, "files": []}
        out.append(r)
    return out


def _write_tables(out: Path, spec: SweepSpec, tasks: list, records: dict, state: dict) -> dict:
    missing = "pending" if state["status"] == "running" else "not run"
    recs = _all_records(tasks, records, missing)
    metrics, checks = metric_names(recs)
    wall = state.get("wall", time.perf_counter() - state["t0"])
    counts = {"ok": sum(r["status"] == "ok" for r in recs), "error": sum(r["status"] == "error" for r in recs),
              "not_run": sum(r["status"] not in ("ok", "error") for r in recs)}
    doc = {"format": SWEEP_FORMAT, "status": state["status"], "spec": spec.to_dict(), "n_tasks": len(tasks),
           "counts": counts, "scheduler": state["scheduler"], "n_workers": state["info"]["n_workers"],
           "n_threads": state["info"]["n_threads"], "workers": state["info"]["workers"], "wall_seconds": wall,
           "task_seconds": float(sum(r["seconds"] or 0.0 for r in recs)),
           "metrics": metrics, "checks": checks,
           "summary": _summary.summarise(spec.cells(), recs, metrics, checks), "records": recs}
    doc = to_jsonable(doc)
    text = json.dumps(doc, indent=1, allow_nan=False) + "\n"
    atomic_write(out / "sweep.json", lambda fh: fh.write(text.encode("utf-8")), what="--out")
    keys = list(spec.params)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["task", *keys, "seed", "status", *metrics, *checks, "seconds", "worker", "error"])
    for r in recs:
        w.writerow([r["task"], *(r["params"][k] for k in keys), r["seed"], r["status"],
                    *(_cell(r["metrics"].get(m)) for m in metrics), *(_cell(r["checks"].get(c)) for c in checks),
                    _cell(r["seconds"]), r["worker"] or "", r["error"] or ""])
    atomic_write(out / "sweep.csv", lambda fh: fh.write(buf.getvalue().encode("utf-8")), what="--out")
    return doc


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)  # shortest text that reads back as the same double
    return str(v)


def read_sweep_csv(path: Any) -> list[dict]:
    """The rows of a ``sweep.csv`` as dicts of text (``csv.DictReader``)."""
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))
