"""The one report writer: ``report.json`` (+ ``report.md`` and figures) in an output folder.

Every job of the package (``gpff run …``, ``gpff diagnose``) writes through :func:`write_report`, so
JSON encoding of numpy values, folder creation and the file names live in one place.

``report.json`` is strict JSON (no NaN) with two keys added to the job's own content:
``"report_format": {"name": "gpff_opt.report", "version": 1}`` and ``"sha256"``, the SHA-256
digest of the canonical form of everything else (:func:`gpff_opt.fileformat.json_digest`), so
that :func:`read_report` can validate a report and detect a changed digit.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import FileFormatError, OutputError
from .fileformat import DIGEST_KEY, FileKind, atomic_write, json_digest, parse_json, read_bytes, verify_digest

__all__ = ["to_jsonable", "write_report", "read_report", "default_output_dir", "new_figure", "save_figure", "REPORT_KIND"]

#: The envelope key of report.json.
ENVELOPE_KEY = "report_format"


def to_jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays, enums, tuples and dataclass-like objects to JSON types.

    Non-finite floats become ``None`` only where they stand for "not available" — callers should
    not put NaN where a number is expected; here they are written as ``null`` with the key kept.
    """
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if hasattr(obj, "value") and type(obj).__module__.startswith("gpff_opt") and hasattr(type(obj), "__members__"):
        return obj.value  # an Enum of this package
    if hasattr(obj, "to_dict"):
        return to_jsonable(obj.to_dict())
    return obj


def default_output_dir(job: str) -> Path:
    """``./gpff_runs/<job>`` (created on demand), overridable with ``GPFF_OUT``."""
    base = Path(os.environ.get("GPFF_OUT", "gpff_runs"))
    return base / job


def new_figure(**kwargs: Any):
    """A :class:`matplotlib.figure.Figure` outside pyplot's figure manager.

    Library figures are built this way so that they touch no global state: no backend is
    selected (``matplotlib.use`` is never called), nothing is added to pyplot's list of open
    figures, and a notebook's inline backend keeps working. The figure is returned to the
    caller (``fig.subplots(...)`` adds axes; in Jupyter, ``display(fig)`` shows it) and
    :func:`save_figure` writes it.

    Parameters
    ----------
    **kwargs
        Passed to :class:`matplotlib.figure.Figure` (``figsize``, ``layout``, …).
    """
    from matplotlib.figure import Figure

    return Figure(**kwargs)


def save_figure(fig, out_dir: Path, name: str) -> str:
    """Save a matplotlib figure as PNG in ``out_dir``; returns the file name.

    A figure created through pyplot is closed afterwards (so that scripts do not accumulate
    open figures); a :func:`new_figure` figure is left to the caller, who may still show it.
    """
    path = Path(out_dir) / f"{name}.png"
    fig.savefig(path, dpi=120, bbox_inches="tight")
    if getattr(fig.canvas, "manager", None) is not None:  # managed by pyplot
        import matplotlib.pyplot as plt

        plt.close(fig)
    return path.name


def write_report(out_dir: str | os.PathLike, report: Mapping[str, Any], markdown: str | None = None) -> dict:
    """Write ``report.json`` (and ``report.md`` when given) into ``out_dir``.

    Parameters
    ----------
    out_dir : str or os.PathLike
        Output folder, created if missing.
    report : mapping
        The job's content (made JSON-compatible by :func:`to_jsonable`); the keys
        ``report_format`` and ``sha256`` are added.
    markdown : str, optional

    Returns
    -------
    dict
        Paths written, ``{"json": …, "markdown": …}``.

    Raises
    ------
    OutputError
        ``out_dir`` cannot be created (e.g. it is an existing file or lies below one) or a file
        cannot be written; the message names the folder or file.
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"out_dir: cannot create the output folder {str(out)!r} "
                          f"({exc.strerror or exc}{'; it is an existing file' if out.is_file() else ''})") from exc
    doc = to_jsonable(report)
    if not isinstance(doc, dict):
        raise FileFormatError(f"report: expected a mapping, got {type(report).__name__}")
    doc = {k: v for k, v in doc.items() if k not in (ENVELOPE_KEY, DIGEST_KEY)}
    doc[ENVELOPE_KEY] = {"name": REPORT_KIND.name, "version": REPORT_KIND.current}
    doc[DIGEST_KEY] = json_digest(doc)
    text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    paths = {}
    jpath = out / "report.json"
    atomic_write(jpath, lambda fh: fh.write(text.encode("utf-8")), what="out_dir")
    paths["json"] = str(jpath)
    if markdown is not None:
        mpath = out / "report.md"
        atomic_write(mpath, lambda fh: fh.write(markdown.encode("utf-8")), what="out_dir")
        paths["markdown"] = str(mpath)
    return paths


def _read_v1(doc: dict, where: str) -> dict:
    if DIGEST_KEY not in doc:
        raise FileFormatError(f"{where}: missing field {DIGEST_KEY!r}")
    verify_digest(doc[DIGEST_KEY], json_digest(doc), where)
    return doc


#: Run reports: format name, version and reader.
REPORT_KIND = FileKind("gpff_opt.report", current=1, readers={1: _read_v1})


def read_report(path: str | os.PathLike) -> dict:
    """Read and validate a ``report.json`` written by :func:`write_report`.

    Raises
    ------
    FileFormatError
        Not UTF-8 strict JSON, not an object, no ``report_format`` envelope, an unknown
        version; :class:`~gpff_opt.errors.ChecksumError` if the content was changed.
    FileNotFoundError
        If ``path`` does not exist.
    """
    p = Path(path)
    where = f"path: {str(p)!r}"
    doc = parse_json(read_bytes(p), where, allow_nan=False)
    if not isinstance(doc, dict):
        raise FileFormatError(f"{where}: expected a JSON object, got {type(doc).__name__}")
    env = doc.get(ENVELOPE_KEY)
    if not isinstance(env, dict) or env.get("name") != REPORT_KIND.name:
        raise FileFormatError(f"{where}: field {ENVELOPE_KEY!r}: expected {{'name': {REPORT_KIND.name!r}, "
                              f"'version': ...}} (a report written by gpff_opt.report.write_report), got {env!r}")
    return REPORT_KIND.reader(env.get("version"), where)(doc, where)
