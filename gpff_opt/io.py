"""Trial data files: measured trials from a machine (or a simulator) in ``.npz`` or ``.mat``.

:func:`save_trials` writes a sequence of :class:`~gpff_opt.plant.trial.TrialRecord` to a file,
:func:`load_trials` reads it back as a validated :class:`TrialSet`.  The file type is chosen by
the suffix: ``.npz`` (numpy archive, read member by member — never pickle) or ``.mat``
(MATLAB level 5 / v7 via ``scipy.io``, written and read; MATLAB v7.3 = HDF5 files are read with
``h5py``, the optional extra ``gpff_opt[mat73]``).  A ``.mat`` file holding one MATLAB struct
variable (``save(file, 's')``) is read field by field, as if saved with ``-struct``.

Robustness: every failure of the container (zip: bad CRC, truncation, duplicate members,
malformed or lying ``.npy`` headers, pickled objects; MAT: inconsistent element sizes — on
which ``scipy.io.loadmat`` can crash the process —, sparse/object/opaque classes; HDF5;
JSON: invalid, non-UTF-8, duplicate keys, nested too deep) is a named
:class:`~gpff_opt.errors.FileFormatError` naming the file and key, raised before anything a
header merely claims is allocated (see :mod:`gpff_opt.fileformat`).

Versions and checksum: :func:`save_trials` writes format ``"gpff-trials-2"``, which adds the key
``sha256``: the SHA-256 digest of every other key's name, dtype, shape (singleton dimensions
dropped) and bytes (:func:`gpff_opt.fileformat.arrays_digest`, the same for the ``.npz``, the
``.mat`` and a v7.3 copy of one content).  It is verified on load, so a changed digit is
reported.  Format ``"gpff-trials-1"`` (files written before checksums, and files written by
hand or by MATLAB) has no digest and is still read (a ``sha256`` key, if present, is verified).

File format ``"gpff-trials-2"`` (and ``"gpff-trials-1"``)
---------------------------------------------------------
A file is a flat set of named arrays (npz members or MATLAB variables).  Units are SI: m, N, s.
``N`` is the number of samples of a trial, ``n_out`` the number of outputs (measured axes),
``n_in`` the number of actuator inputs, ``n_pos`` the number of position coordinates.

**Per-trial layout** (what :func:`save_trials` writes by default; trials may differ in length).
For trial ``i = 0, 1, …, n_trials − 1`` (decimal index, no zero padding):

========================= ==================== ========= ===========================================
key                       shape                required  meaning
========================= ==================== ========= ===========================================
``trial{i}_position``     (n_pos,)             yes       start position ρ of the trial (m)
``trial{i}_Ts``           scalar               yes       sampling time (s), > 0
``trial{i}_r``            (N, n_out)           yes       reference (m)
``trial{i}_f``            (N, n_in)            yes       feedforward force applied (N)
``trial{i}_e``            (N, n_out)           yes       measured error e = r − y (m)
``trial{i}_u``            (N, n_in)            no        total plant input (N)
``trial{i}_y``            (N, n_out)           no        measured output (m)
``trial{i}_repeat``       scalar integer       no        repeat index among identical trials (0)
``trial{i}_theta``        (n_theta,)           no        feedforward parameters that produced f
``trial{i}_meta_json``    string               no        the record's ``meta`` dict as JSON
========================= ==================== ========= ===========================================

plus the file-level keys

========================= ==================== ========= ===========================================
``format``                string               yes       ``"gpff-trials-2"`` (or ``"gpff-trials-1"``)
``n_trials``              scalar integer       yes       number of trials, >= 1
``metadata_json``         string               no        a JSON object (machine id, date, …); ``{}``
``sha256``                string               v2 only   SHA-256 digest of all other keys (hex)
========================= ==================== ========= ===========================================

**Stacked layout** (natural in MATLAB; every trial has the same length N and the same fields):

===================== ======================== ===== ========================================
``position``          (n_trials, n_pos)        yes   start position of each trial (m)
``Ts``                scalar (or n_trials)     yes   sampling time (s)
``r``, ``e``          (n_trials, N, n_out)     yes   reference, error (m)
``f``                 (n_trials, N, n_in)      yes   feedforward (N)
``u``                 (n_trials, N, n_in)      no    plant input (N)
``y``                 (n_trials, N, n_out)     no    measured output (m)
``repeat``            (n_trials,)              no    repeat indices (0)
``theta``             (n_trials, n_theta)      no    feedforward parameters
``meta_json``         string                   no    JSON list of n_trials objects (records' meta)
``format``            string                   no    ``"gpff-trials-2"``/``"gpff-trials-1"``
``sha256``            string                   v2    digest of all other keys (hex)
``n_trials``          scalar integer           no    must equal ``r.shape[0]`` if present
``metadata_json``     string                   no    a JSON object
===================== ======================== ===== ========================================

Reading rules (the same for npz and mat):

* A file holds either per-trial keys (``trial{i}_…``) or stacked keys, never both; any other
  key is an error (MATLAB's own ``__header__``, ``__version__``, ``__globals__`` are ignored),
  so a typo or a stray workspace variable is reported instead of silently dropped.
* Vectors (position, theta, stacked repeat) may be stored as rows or columns, ``(n,)``,
  ``(1, n)`` or ``(n, 1)`` — MATLAB has no 1-D arrays.  Scalars may be ``()``, ``(1,)`` or
  ``(1, 1)``.  A signal must be 2-D ``(N, n_channels)`` and is never squeezed, so a one-channel
  signal stays ``(N, 1)``; a 1-D npz signal ``(N,)`` is read as ``(N, 1)``.  A stacked signal of
  shape ``(n_trials, N)`` is read as one channel, ``(n_trials, N, 1)`` (MATLAB drops trailing
  singleton dimensions).  In the stacked layout a ``(1, n_trials)`` row is accepted for a
  per-trial scalar (``position`` with n_pos = 1, ``repeat``).
* Numbers must be real (integer or floating point; MATLAB doubles for ``repeat`` must be whole
  numbers); signals, positions, theta and Ts must be finite; Ts must be the same for every trial
  (relative tolerance 1e-9); every trial must have the same n_pos, n_out and n_in.
* Strings are numpy unicode/bytes scalars (npz) or char arrays (mat).

JSON values (``metadata_json``, ``meta_json``) hold dicts with string keys, lists, strings,
numbers, booleans and None; numpy arrays are stored as
``{"__ndarray__": [flat values], "dtype": "float64", "shape": [...]}`` and come back as arrays
with the same dtype, shape and bits (floats are written with Python's round-trip repr).
Tuples come back as lists and numpy scalars as Python scalars.

Saving and loading loses nothing: every float of every field comes back bit-identical, in both
file types and both layouts.

Examples
--------
Python::

    from gpff_opt.io import save_trials, load_trials
    save_trials("trials.npz", records, {"machine": "wire bonder 3"})
    ts = load_trials("trials.npz", expected_Ts=1e-4, n_outputs=2, n_inputs=2)
    groups = ts.group_by_position()          # {(rho,): [TrialRecord, ...], ...}

MATLAB, stacked layout (three trials of one axis, N samples each)::

    position = [0.1; 0.2; 0.3];              % n_trials x n_pos
    Ts = 1e-4;
    r = zeros(3, N); f = zeros(3, N); e = zeros(3, N);   % n_trials x N (x n_channels)
    save('trials.mat', 'position', 'Ts', 'r', 'f', 'e', '-v7');

MATLAB, per-trial layout (trials of different lengths)::

    s = struct('format', 'gpff-trials-1', 'n_trials', 2);
    s.trial0_position = 0.1; s.trial0_Ts = 1e-4; s.trial0_r = r0; s.trial0_f = f0; s.trial0_e = e0;
    s.trial1_position = 0.2; s.trial1_Ts = 1e-4; s.trial1_r = r1; s.trial1_f = f1; s.trial1_e = e1;
    save('trials.mat', '-struct', 's', '-v7');
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from . import errors as errors_module
from ._validation import check_int, check_positive
from .errors import ChecksumError, FileFormatError, GpffError, InputError, InputTypeError, NonFiniteError, ShapeError
from .fileformat import (DIGEST_KEY, arrays_digest, atomic_write, check_mat5, check_size, parse_json, read_bytes,
                         read_npz, verify_digest)
from .plant.trial import TrialRecord

__all__ = ["FORMAT_TAG", "FORMAT_TAG_V1", "SUFFIXES", "TrialSet", "save_trials", "load_trials"]

#: Value of the ``format`` key written by :func:`save_trials` (version 2: with a SHA-256 digest).
FORMAT_TAG = "gpff-trials-2"
#: Version 1 (files written before checksums, and files written by hand or by MATLAB): no digest.
FORMAT_TAG_V1 = "gpff-trials-1"
_FORMAT_VERSIONS = {FORMAT_TAG_V1: 1, FORMAT_TAG: 2}
_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
_TRIAL_KEY = re.compile(r"trial(0|[1-9][0-9]*)_(.+)")
#: File suffixes understood by :func:`save_trials` and :func:`load_trials`.
SUFFIXES = (".npz", ".mat")
#: Relative tolerance on sampling times (between trials, and against ``expected_Ts``).
TS_RTOL = 1e-9

_LAYOUTS = ("per-trial", "stacked")
_FIELDS_REQUIRED = ("position", "Ts", "r", "f", "e")
_FIELDS_OPTIONAL = ("u", "y", "repeat", "theta", "meta_json")
_FILE_KEYS = ("format", "n_trials", "metadata_json", DIGEST_KEY)
_ND = "__ndarray__"
_FIELD_DOC = {
    "position": "start position, shape (n_pos,)",
    "Ts": "sampling time, a scalar",
    "r": "reference, shape (N, n_out)",
    "f": "feedforward, shape (N, n_in)",
    "e": "measured error, shape (N, n_out)",
    "n_trials": "number of trials, a scalar integer",
    "format": f"the format tag {FORMAT_TAG!r} or {FORMAT_TAG_V1!r}",
}


# ------------------------------------------------------------------------------------------
# the trial set
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TrialSet:
    """A validated collection of trials sharing one sampling time and channel layout.

    Parameters
    ----------
    records : sequence of TrialRecord
        At least one; all with the same ``Ts`` (relative tolerance 1e-9), the same number of
        position coordinates, outputs and inputs.  Lengths N may differ.
    metadata : dict, optional
        File-level annotations (machine id, date, operator, …).

    Attributes
    ----------
    positions : ndarray, shape (n_trials, n_pos)
        Start position of every trial (m).
    repeats : ndarray of int, shape (n_trials,)
    Ts : float
        The common sampling time (s), that of the first record.
    """

    records: tuple[TrialRecord, ...]
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if isinstance(self.records, TrialRecord):
            raise InputTypeError("records: expected a sequence of TrialRecord, got a single TrialRecord")
        try:
            recs = tuple(self.records)
        except TypeError as exc:
            raise InputTypeError(
                f"records: expected a sequence of TrialRecord, got {type(self.records).__name__}"
            ) from exc
        if not recs:
            raise InputError("records: expected at least one TrialRecord, got none")
        for i, rec in enumerate(recs):
            if not isinstance(rec, TrialRecord):
                raise InputTypeError(f"records[{i}]: expected a TrialRecord, got {type(rec).__name__}")
        r0 = recs[0]
        for i, rec in enumerate(recs[1:], start=1):
            if not _same_Ts(rec.Ts, r0.Ts):
                raise InputError(
                    f"records[{i}].Ts: {rec.Ts!r} s differs from records[0].Ts = {r0.Ts!r} s; "
                    f"a trial set has one sampling time (relative tolerance {TS_RTOL:g})"
                )
            for what, k, k0 in (("position", rec.position.shape[0], r0.position.shape[0]),
                                ("r", rec.n_outputs, r0.n_outputs), ("f", rec.n_inputs, r0.n_inputs)):
                if k != k0:
                    unit = "coordinate(s)" if what == "position" else "channel(s)"
                    raise ShapeError(f"records[{i}].{what}: has {k} {unit}, records[0].{what} has {k0}")
        if self.metadata is None:
            meta: dict = {}
        elif isinstance(self.metadata, dict):
            meta = dict(self.metadata)
        else:
            raise InputTypeError(f"metadata: expected a dict or None, got {type(self.metadata).__name__}")
        object.__setattr__(self, "records", recs)
        object.__setattr__(self, "metadata", meta)

    # -- sizes ---------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.records)

    def __iter__(self) -> Iterator[TrialRecord]:
        return iter(self.records)

    def __getitem__(self, i: int) -> TrialRecord:
        return self.records[i]

    @property
    def n_trials(self) -> int:
        return len(self.records)

    @property
    def n_outputs(self) -> int:
        return self.records[0].n_outputs

    @property
    def n_inputs(self) -> int:
        return self.records[0].n_inputs

    @property
    def Ts(self) -> float:
        """Common sampling time (s)."""
        return self.records[0].Ts

    @property
    def positions(self) -> np.ndarray:
        """Start positions, shape (n_trials, n_pos) (m)."""
        return np.vstack([rec.position for rec in self.records])

    @property
    def repeats(self) -> np.ndarray:
        """Repeat index of every trial, shape (n_trials,)."""
        return np.array([rec.repeat for rec in self.records], dtype=int)

    def group_by_position(self, decimals: int = 9) -> dict[tuple[float, ...], list[TrialRecord]]:
        """Trials grouped by start position, rounded to ``decimals`` decimal places.

        Parameters
        ----------
        decimals : int
            Positions equal after ``numpy.round(position, decimals)`` form one group
            (default 9: nanometres for positions in metres).  Note that rounding puts two
            nearly equal positions on either side of a rounding boundary in different groups.

        Returns
        -------
        dict
            Key: the rounded position as a tuple of floats; value: the records at that
            position, in file order.  Groups appear in order of their first trial.
        """
        decimals = check_int(decimals, "decimals")
        groups: dict[tuple[float, ...], list[TrialRecord]] = {}
        for rec in self.records:
            # + 0.0 turns −0.0 into 0.0 so that the key prints as it compares
            key = tuple(float(v) + 0.0 for v in np.round(rec.position, decimals))
            groups.setdefault(key, []).append(rec)
        return groups


def _same_Ts(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=TS_RTOL, abs_tol=0.0)


# ------------------------------------------------------------------------------------------
# JSON values with exact numpy arrays
# ------------------------------------------------------------------------------------------


def _to_json(obj: Any, where: str) -> Any:
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise InputTypeError(f"{where}: dictionary keys must be strings to be stored, got {k!r}")
            if k == _ND:
                raise InputError(f"{where}: the key {_ND!r} is reserved by the file format")
            out[k] = _to_json(v, f"{where}[{k!r}]")
        return out
    if isinstance(obj, (list, tuple)):
        return [_to_json(v, f"{where}[{j}]") for j, v in enumerate(obj)]
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind not in "biuf":
            raise InputTypeError(f"{where}: cannot store an array of dtype {obj.dtype} (real numbers only)")
        return {_ND: obj.ravel().tolist(), "dtype": obj.dtype.name, "shape": list(obj.shape)}
    if isinstance(obj, np.generic):
        return _to_json(obj.item(), where)
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise InputTypeError(
        f"{where}: cannot store a {type(obj).__name__} (JSON values and numpy arrays only)"
    )


def _dump_json(obj: Any, where: str) -> str:
    return json.dumps(_to_json(obj, where), ensure_ascii=True, allow_nan=True)


_ND_DTYPES = {np.dtype(t).name for t in (bool, np.int8, np.int16, np.int32, np.int64, np.uint8, np.uint16,
                                           np.uint32, np.uint64, np.float16, np.float32, np.float64)}


def _json_hook(d: dict) -> Any:
    """Turn a stored ``{"__ndarray__": …}`` entry back into the array (real dtypes only)."""
    if _ND not in d:
        return d
    if set(d) != {_ND, "dtype", "shape"}:
        raise ValueError(f"malformed array entry with keys {sorted(d)}")
    dtype, shape, values = d["dtype"], d["shape"], d[_ND]
    if dtype not in _ND_DTYPES:
        raise ValueError(f"array entry: dtype {dtype!r} is not one of the real dtypes {sorted(_ND_DTYPES)}")
    if (not isinstance(shape, list) or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0
                                                for n in shape)):
        raise ValueError(f"array entry: shape {shape!r} is not a list of non-negative integers")
    if not isinstance(values, list) or not all(isinstance(v, (int, float)) for v in values):
        raise ValueError("array entry: values must be a flat list of numbers")
    if math.prod(shape) != len(values):
        raise ValueError(f"array entry: shape {shape} needs {math.prod(shape)} values, got {len(values)}")
    return np.array(values, dtype=np.dtype(dtype)).reshape(shape)


def _load_json(text: str, where: str, expect: type) -> Any:
    value = parse_json(text, where, object_hook=_json_hook)
    if not isinstance(value, expect):
        kind = "an object {...}" if expect is dict else "a list [...]"
        raise InputError(f"{where}: expected a JSON {kind}, got {type(value).__name__}")
    return value


# ------------------------------------------------------------------------------------------
# raw file access
# ------------------------------------------------------------------------------------------


def _check_path(path: Any) -> Path:
    if not isinstance(path, (str, os.PathLike)):
        raise InputTypeError(f"path: expected a file name (str or os.PathLike), got {type(path).__name__}")
    p = Path(path)
    if p.suffix.lower() not in SUFFIXES:
        raise InputError(
            f"path: {str(p)!r} is neither an .npz nor a .mat file; expected one of the suffixes "
            f"{', '.join(SUFFIXES)}"
        )
    return p


def _read_raw(p: Path) -> dict[str, np.ndarray]:
    """The named arrays of a trial file; every failure of the container is a named error."""
    where = f"path: {str(p)!r}"
    if p.suffix.lower() == ".npz":
        return read_npz(p, where)
    data = read_bytes(p)
    if data[512:520] == _HDF5_MAGIC or data[124:128] in (b"\x00\x02IM", b"MI\x02\x00"):
        return _read_mat73(p, data, where)
    if len(data) >= 4 and 0 in data[:4]:
        raise FileFormatError(f"{where} is a MATLAB v4 file (or not a .mat file at all), which is not "
                              "supported; save it with save(file, ..., '-v7')")
    data = check_mat5(data, where)  # scipy's compiled reader can crash on inconsistent sizes: check first
    import scipy.io

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", scipy.io.matlab.MatReadWarning)
            mat = scipy.io.loadmat(io.BytesIO(data), appendmat=False)  # squeeze_me=False: shapes stay 2-D
    except Exception as exc:  # scipy raises ValueError, TypeError, MatReadError, … on bad files
        raise FileFormatError(f"{where} is not a readable MATLAB .mat file ({type(exc).__name__}: {exc})") from exc
    raw = {k: v for k, v in mat.items() if not k.startswith("__")}
    return _unpack_struct(raw, where)


def _read_raw_isolated(p: Path, timeout: float) -> dict[str, np.ndarray]:
    """:func:`_read_raw` in a child interpreter with a time limit; the arrays come back through a
    plain ``.npz`` the child writes (read here with the checked :func:`read_npz`)."""
    import subprocess
    import sys
    import tempfile

    if not p.exists():
        raise FileNotFoundError(f"path: {str(p)!r} does not exist")
    code = "import sys; from gpff_opt.io import _isolated_main; sys.exit(_isolated_main(sys.argv[1], sys.argv[2]))"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(x for x in sys.path if x))  # the child's copy only
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "raw.npz"
        try:
            res = subprocess.run([sys.executable, "-c", code, str(p), str(out)], capture_output=True, text=True,
                                 timeout=timeout, env=env)
        except subprocess.TimeoutExpired as exc:
            raise FileFormatError(f"path: {str(p)!r}: reading took longer than timeout = {timeout:g} s "
                                  "(child process stopped); the file was not read") from exc
        if res.returncode == 0:
            return read_npz(out, f"path: {str(p)!r} (as read by the child process)")
        try:
            err = json.loads(res.stdout.strip().splitlines()[-1])
            cls = getattr(errors_module, err["class"], FileFormatError)
            cls = cls if isinstance(cls, type) and issubclass(cls, GpffError) else FileFormatError
            message = str(err["message"])
        except (ValueError, IndexError, KeyError, TypeError):
            raise FileFormatError(f"path: {str(p)!r}: the file reader died (exit status {res.returncode}); the "
                                  "file is corrupted") from None
        raise cls(message)


def _isolated_main(src: str, out: str) -> int:
    """Entry point of the child process of ``load_trials(..., isolate=True)``."""
    try:
        raw = _read_raw(Path(src))
        np.savez(out, **raw)  # type: ignore[arg-type]  # the keys are trial-file keys, never savez's own
        return 0
    except GpffError as exc:
        print(json.dumps({"class": type(exc).__name__, "message": str(exc)}))
        return 2


def _unpack_struct(raw: dict[str, Any], where: str) -> dict[str, Any]:
    """A file holding one MATLAB struct variable (``save(file, 's')``) is read field by field."""
    if len(raw) != 1:
        return raw
    (name, s), = raw.items()
    s = np.asarray(s)
    if s.dtype.names is None:
        return raw
    if s.shape != (1, 1):
        raise ShapeError(f"{where}: variable {name!r}: expected a 1×1 struct whose fields are the file's keys, "
                         f"got a struct array of shape {s.shape}")
    return {f: np.asarray(s[f][0, 0]) for f in s.dtype.names}


def _read_mat73(p: Path, data: bytes, where: str) -> dict[str, np.ndarray]:
    """MATLAB v7.3 (HDF5) variables: numeric and char datasets, and one level of struct groups."""
    try:
        import h5py
    except ImportError as exc:
        raise FileFormatError(f"{where} is a MATLAB v7.3 (HDF5) file; reading it needs h5py (pip install "
                              "'gpff_opt[mat73]'), or save it with save(file, ..., '-v7')") from exc
    try:
        with h5py.File(io.BytesIO(data), "r") as h5:
            raw = {}
            for name, obj in h5.items():
                if name.startswith("#"):  # MATLAB's #refs# / #subsystem# groups
                    continue
                if isinstance(obj, h5py.Group):
                    if _h5_class(obj) != "struct":
                        raise FileFormatError(f"{where}: variable {name!r} is a MATLAB {_h5_class(obj)!r} "
                                              "group; only numeric, char and struct variables are read")
                    if len(h5) - sum(k.startswith("#") for k in h5) != 1:
                        raise FileFormatError(f"{where}: variable {name!r}: a struct must be the file's only variable")
                    for fname, fobj in obj.items():
                        raw[fname] = _h5_value(fobj, f"{where}: variable {name!r}, field {fname!r}")
                else:
                    raw[name] = _h5_value(obj, f"{where}: variable {name!r}")
            return raw
    except GpffError:
        raise
    except Exception as exc:  # h5py raises OSError, KeyError, ValueError, TypeError, … on bad files
        raise FileFormatError(f"{where} is a MATLAB v7.3 (HDF5) file that cannot be read ({type(exc).__name__}: "
                              f"{exc}); save it with save(file, ..., '-v7')") from exc


def _h5_class(obj: Any) -> str:
    c = obj.attrs.get("MATLAB_class", b"")
    return c.decode("ascii", "replace") if isinstance(c, bytes) else str(c)


_H5_NUMERIC = {"double", "single", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64"}


def _h5_value(ds: Any, where: str) -> np.ndarray:
    import h5py

    if not isinstance(ds, h5py.Dataset):
        raise FileFormatError(f"{where}: nested groups are not read (store plain arrays)")
    cls = _h5_class(ds)
    check_size(int(np.prod(ds.shape, dtype=object)) * ds.dtype.itemsize, where)
    if ds.attrs.get("MATLAB_empty", 0):
        return np.zeros((0, 0)) if cls != "char" else np.array("")
    a = ds[()]
    if cls == "char":
        codes = np.asarray(a).T.reshape(-1) if np.ndim(a) else np.asarray(a).reshape(-1)
        try:
            return np.array("".join(chr(int(c)) for c in codes))
        except (ValueError, OverflowError) as exc:
            raise FileFormatError(f"{where}: character codes out of range") from exc
    if cls not in _H5_NUMERIC and cls != "logical":
        raise FileFormatError(f"{where}: MATLAB class {cls!r} is not read (numeric, logical, char and struct only)")
    a = np.asarray(a)
    if a.dtype.kind not in "biuf":
        raise InputTypeError(f"{where}: expected real numbers, got HDF5 data of dtype {a.dtype}")
    return np.ascontiguousarray(a.T)  # HDF5 holds MATLAB's column-major data with the dimensions reversed


def _write_raw(p: Path, data: dict[str, Any], compress: bool) -> None:
    # write to a temporary file in the same folder, then rename: never a half-written file
    def write(fh) -> None:
        if p.suffix.lower() == ".npz":
            (np.savez_compressed if compress else np.savez)(fh, **data)
        else:
            import scipy.io

            scipy.io.savemat(fh, data, format="5", do_compression=compress, oned_as="row")

    atomic_write(p, write)


# ------------------------------------------------------------------------------------------
# saving
# ------------------------------------------------------------------------------------------


def save_trials(path: str | os.PathLike, records: Sequence[TrialRecord], metadata: dict | None = None,
                *, layout: str = "per-trial", compress: bool = False) -> None:
    """Write trials to an ``.npz`` or ``.mat`` file (format in the module docstring).

    Parameters
    ----------
    path : str or os.PathLike
        Output file; the suffix (``.npz`` or ``.mat``) selects the file type.  An existing
        file is replaced (atomically: written to a temporary file first).
    records : sequence of TrialRecord
        At least one trial; all with one sampling time and the same channel counts.
    metadata : dict, optional
        File-level annotations, stored as JSON (see the module docstring for the values allowed).
    layout : {"per-trial", "stacked"}
        ``"stacked"`` needs trials of equal length that all have (or all lack) ``u``, ``y``
        and ``theta``, with theta of one length.
    compress : bool
        Compress the arrays (zip deflate for npz, zlib for mat).  Lossless either way.

    Raises
    ------
    InputError, InputTypeError, ShapeError
        For a suffix other than .npz/.mat, an unknown ``layout``, records that do not form a
        trial set (see :class:`TrialSet`), records that do not fit the stacked layout, or
        metadata/meta that cannot be stored as JSON.
    OutputError
        The file cannot be written (missing or read-only folder, a file in the way).
    """
    p = _check_path(path)
    if layout not in _LAYOUTS:
        raise InputError(f"layout: expected one of {_LAYOUTS}, got {layout!r}")
    ts = TrialSet(records, metadata)  # type: ignore[arg-type]  # TrialSet validates and converts both
    data: dict[str, Any] = {
        "format": np.array(FORMAT_TAG),
        "n_trials": np.array(ts.n_trials, dtype=np.int64),
        "metadata_json": np.array(_dump_json(ts.metadata, "metadata")),
    }
    if layout == "per-trial":
        for i, rec in enumerate(ts.records):
            pre = f"trial{i}_"
            data[pre + "position"] = rec.position
            data[pre + "Ts"] = np.array(rec.Ts, dtype=float)
            data[pre + "r"] = rec.r
            data[pre + "f"] = rec.f
            data[pre + "e"] = rec.e
            for name in ("u", "y", "theta"):
                if getattr(rec, name) is not None:
                    data[pre + name] = getattr(rec, name)
            data[pre + "repeat"] = np.array(rec.repeat, dtype=np.int64)
            if rec.meta:
                data[pre + "meta_json"] = np.array(_dump_json(rec.meta, f"records[{i}].meta"))
    else:
        data.update(_stack(ts))
    data[DIGEST_KEY] = np.array(arrays_digest(data))
    _write_raw(p, data, bool(compress))


def _stack(ts: TrialSet) -> dict[str, Any]:
    recs = ts.records
    r0 = recs[0]
    for i, rec in enumerate(recs):
        if rec.n_samples != r0.n_samples:
            raise ShapeError(
                f"records[{i}]: has {rec.n_samples} samples, records[0] has {r0.n_samples}; the stacked "
                "layout needs trials of equal length (use layout='per-trial')"
            )
        for name in ("u", "y", "theta"):
            if (getattr(rec, name) is None) != (getattr(r0, name) is None):
                has = "has" if getattr(r0, name) is not None else "lacks"
                raise InputError(
                    f"records[{i}].{name}: records[0] {has} '{name}' but records[{i}] does not match; the "
                    "stacked layout needs every trial to have the same fields (use layout='per-trial')"
                )
        if r0.theta is not None and rec.theta.shape != r0.theta.shape:  # type: ignore[union-attr]  # same fields checked above
            raise ShapeError(
                f"records[{i}].theta: has length {rec.theta.shape[0]}, records[0].theta has "  # type: ignore[union-attr]
                f"{r0.theta.shape[0]}; the stacked layout needs one theta length (use layout='per-trial')"
            )
    out: dict[str, Any] = {
        "position": np.vstack([rec.position for rec in recs]),
        # one scalar Ts when all are identical, else every trial's own (bit-exact round trip)
        "Ts": (np.array(r0.Ts, dtype=float) if all(rec.Ts == r0.Ts for rec in recs)
               else np.array([rec.Ts for rec in recs], dtype=float)),
        "repeat": np.array([rec.repeat for rec in recs], dtype=np.int64),
    }
    for name in ("r", "f", "e", "u", "y"):
        if getattr(r0, name) is not None:
            out[name] = np.stack([getattr(rec, name) for rec in recs])
    if r0.theta is not None:
        out["theta"] = np.vstack([rec.theta for rec in recs])  # type: ignore[misc]  # every record has theta (checked above)
    if any(rec.meta for rec in recs):
        out["meta_json"] = np.array(_dump_json([rec.meta for rec in recs], "records[].meta"))
    return out


# ------------------------------------------------------------------------------------------
# loading: conversion of one stored value
# ------------------------------------------------------------------------------------------


def _numeric(arr: Any, where: str) -> np.ndarray:
    arr = np.asarray(arr)
    if arr.dtype.kind not in "iuf":
        raise InputTypeError(f"{where}: expected real numbers, got an array of dtype {arr.dtype}")
    return arr.astype(float, copy=False)


def _first_nonfinite(arr: np.ndarray, where: str, axes: tuple[str, ...]) -> None:
    """Raise NonFiniteError naming the first NaN/inf entry, axes named e.g. ('sample', 'channel')."""
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = np.argwhere(bad)[0]
        at = ", ".join(f"{a} {int(k)}" for a, k in zip(axes, idx))
        raise NonFiniteError(
            f"{where}: expected finite values, found NaN/inf at {at} ({int(bad.sum())} non-finite value(s))"
        )


def _string(arr: Any, where: str) -> str:
    arr = np.asarray(arr)
    if arr.dtype.kind not in "US":
        raise InputTypeError(f"{where}: expected a string, got an array of dtype {arr.dtype}")
    if arr.size == 0:
        return ""
    if arr.size != 1:
        raise ShapeError(f"{where}: expected one string, got an array of shape {arr.shape}")
    s = arr.reshape(-1)[0]
    if isinstance(s, bytes):
        try:
            return s.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise FileFormatError(f"{where}: not UTF-8 text (byte {exc.start}: {exc.reason})") from exc
    return str(s)


def _scalar(arr: Any, where: str) -> float:
    a = _numeric(arr, where)
    if a.size != 1:
        raise ShapeError(f"{where}: expected a scalar, got shape {a.shape}")
    v = float(a.reshape(-1)[0])
    if not math.isfinite(v):
        raise NonFiniteError(f"{where}: expected a finite number, got {v!r}")
    return v


def _integer(arr: Any, where: str, minimum: int | None = None) -> int:
    v = _scalar(arr, where)
    if v != round(v):
        raise InputError(f"{where}: expected a whole number, got {v!r}")
    if minimum is not None and v < minimum:
        raise InputError(f"{where}: expected an integer >= {minimum}, got {int(v)}")
    return int(v)


def _vector(arr: Any, where: str) -> np.ndarray:
    a = _numeric(arr, where)
    if a.ndim == 0:
        a = a.reshape(1)
    elif a.ndim == 2 and (a.shape[0] == 1 or a.shape[1] == 1 or a.size == 0):
        a = a.reshape(-1)  # MATLAB row or column vector
    elif a.ndim != 1:
        raise ShapeError(f"{where}: expected a vector (n,), (1, n) or (n, 1), got shape {a.shape}")
    _first_nonfinite(a, where, ("element",))
    return a


def _signal(arr: Any, where: str) -> np.ndarray:
    a = _numeric(arr, where)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise ShapeError(f"{where}: expected a signal of shape (N, n_channels), got shape {a.shape}")
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise ShapeError(f"{where}: expected at least one sample and one channel, got shape {a.shape}")
    _first_nonfinite(a, where, ("sample", "channel"))
    return a


def _stacked_signal(arr: Any, where: str) -> np.ndarray:
    a = _numeric(arr, where)
    if a.ndim == 2:
        a = a[:, :, None]  # MATLAB drops a trailing singleton channel dimension
    if a.ndim != 3:
        raise ShapeError(f"{where}: expected shape (n_trials, N, n_channels), got shape {a.shape}")
    if 0 in a.shape:
        raise ShapeError(f"{where}: expected at least one trial, sample and channel, got shape {a.shape}")
    _first_nonfinite(a, where, ("trial", "sample", "channel"))
    return a


def _stacked_rows(arr: Any, where: str, n_trials: int) -> np.ndarray:
    """A per-trial vector field of the stacked layout as shape (n_trials, k)."""
    a = _numeric(arr, where)
    if a.ndim == 0 and n_trials == 1:
        a = a.reshape(1, 1)
    elif a.ndim == 1:
        if a.shape[0] == n_trials:
            a = a[:, None]
        elif n_trials == 1:
            a = a[None, :]
    elif a.ndim == 2 and a.shape[0] != n_trials and a.shape == (1, n_trials):
        a = a.T  # a MATLAB row with one value per trial
    if a.ndim != 2 or a.shape[0] != n_trials:
        raise ShapeError(
            f"{where}: expected shape (n_trials, k) with n_trials = {n_trials} (from 'r'), got shape {a.shape}"
        )
    _first_nonfinite(a, where, ("trial", "element"))
    return a


# ------------------------------------------------------------------------------------------
# loading
# ------------------------------------------------------------------------------------------


class _Loader:
    """Checks shared by both layouts; ``self.where(i, key)`` prefixes every message."""

    def __init__(self, p: Path, expected_Ts, n_outputs, n_inputs) -> None:
        self.p = p
        self.expected_Ts = None if expected_Ts is None else check_positive(expected_Ts, "expected_Ts")
        self.n_outputs = None if n_outputs is None else check_int(n_outputs, "n_outputs", minimum=1)
        self.n_inputs = None if n_inputs is None else check_int(n_inputs, "n_inputs", minimum=1)
        self.first: TrialRecord | None = None

    def check_Ts(self, i: int, Ts: float, where: str) -> float:
        try:
            Ts = check_positive(Ts, "Ts")
        except GpffError as exc:
            raise type(exc)(f"{where}: {exc}") from exc
        if self.expected_Ts is not None and not _same_Ts(Ts, self.expected_Ts):
            raise InputError(
                f"{where}: Ts = {Ts!r} s does not match expected_Ts = {self.expected_Ts!r} s "
                f"(relative tolerance {TS_RTOL:g})"
            )
        if self.first is not None and not _same_Ts(Ts, self.first.Ts):
            raise InputError(
                f"{where}: Ts = {Ts!r} s differs from trial 0's Ts = {self.first.Ts!r} s; all trials "
                f"of a file must share one sampling time (relative tolerance {TS_RTOL:g})"
            )
        return Ts

    def check_shapes(self, i: int, fields: dict[str, Any], where) -> None:
        r, f = fields["r"], fields["f"]
        N = r.shape[0]
        if f.shape[0] != N:  # before u is compared with f, so that a short f is blamed, not u
            raise ShapeError(f"{where('f')}: expected {N} samples like 'r', got shape {f.shape}")
        for name, like in (("e", "r"), ("y", "r"), ("u", "f")):
            x = fields.get(name)
            ref = fields[like]
            if x is not None and x.shape != ref.shape:
                raise ShapeError(
                    f"{where(name)}: expected shape {ref.shape} like '{like}' (N, "
                    f"{'n_out' if like == 'r' else 'n_in'}), got {x.shape}"
                )
        for name, x, want, arg in (("r", r, self.n_outputs, "n_outputs"), ("f", f, self.n_inputs, "n_inputs")):
            if want is not None and x.shape[1] != want:
                raise ShapeError(
                    f"{where(name)}: has {x.shape[1]} channel(s), but {arg}={want} was expected"
                )
        if self.first is not None:
            f0 = self.first
            for name, k, k0, unit in (("position", fields["position"].shape[0], f0.position.shape[0], "coordinate(s)"),
                                      ("r", r.shape[1], f0.n_outputs, "output channel(s)"),
                                      ("f", f.shape[1], f0.n_inputs, "input channel(s)")):
                if k != k0:
                    raise ShapeError(f"{where(name)}: has {k} {unit}, trial 0 has {k0}; all trials must match")

    def record(self, i: int, fields: dict[str, Any], where) -> TrialRecord:
        fields["Ts"] = self.check_Ts(i, fields["Ts"], where("Ts"))
        self.check_shapes(i, fields, where)
        try:
            rec = TrialRecord(**fields)
        except GpffError as exc:  # TrialRecord validates too; add file and trial
            raise type(exc)(f"{self.p}: trial {i}: {exc}") from exc
        if self.first is None:
            self.first = rec
        return rec


def load_trials(path: str | os.PathLike, expected_Ts: float | None = None, n_outputs: int | None = None,
                n_inputs: int | None = None, *, isolate: bool = False, timeout: float = 60.0) -> TrialSet:
    """Read and validate a trial file written by :func:`save_trials`, MATLAB or by hand.

    Parameters
    ----------
    path : str or os.PathLike
        An ``.npz`` or ``.mat`` file in the format of the module docstring (either layout).
    expected_Ts : float, optional
        Required sampling time (s); every trial's Ts must match it to a relative 1e-9.
    n_outputs, n_inputs : int, optional
        Required numbers of output channels (columns of r, e, y) and input channels
        (columns of f, u).
    isolate : bool
        Read the container in a child Python process with a time limit (for files from
        untrusted sources): should a reader still crash or hang on a corrupted file, the
        child dies, not the caller, and a named error is raised.  Costs the start of a Python
        interpreter (about 1 s); the default path relies on the checked pre-parse instead.
    timeout : float
        Time limit of the child process (s), with ``isolate``.

    Returns
    -------
    TrialSet

    Raises
    ------
    InputError
        Unknown suffix, unreadable file, unknown format tag, missing or unexpected key, Ts not
        matching ``expected_Ts`` or differing between trials, invalid JSON.  Messages name the
        file, the key and, where there is one, the trial index.
    ShapeError
        A field of the wrong shape, trials of different lengths in the stacked layout, channel
        counts differing between trials or from ``n_outputs`` / ``n_inputs``.
    NonFiniteError
        NaN or inf in a field (message gives trial, field and first sample index).
    InputTypeError
        A field that is not real numbers (or not a string where one is expected), or an npz
        member holding Python objects (pickle is refused).
    FileFormatError
        The container is not readable (zip, MAT, HDF5 or JSON failure, too large, truncated,
        a bad CRC, duplicate members, an array header that does not match its data).
    ChecksumError
        The stored ``sha256`` does not match the content, or a ``gpff-trials-2`` file lacks it.
    FileNotFoundError
        If ``path`` does not exist.
    """
    p = _check_path(path)
    loader = _Loader(p, expected_Ts, n_outputs, n_inputs)
    raw = _read_raw_isolated(p, check_positive(timeout, "timeout")) if isolate else _read_raw(p)
    per_trial = sorted(k for k in raw if k.startswith("trial") and "_" in k)
    stacked = sorted(k for k in raw if k in _FIELDS_REQUIRED + _FIELDS_OPTIONAL)
    if per_trial and stacked:
        raise InputError(
            f"{p}: holds both per-trial keys ({', '.join(per_trial[:3])}, …) and stacked keys "
            f"({', '.join(stacked)}); a file must use one layout"
        )
    if not per_trial and not stacked:
        raise InputError(
            f"{p}: no trials found; expected per-trial keys trial0_position, trial0_Ts, trial0_r, "
            f"trial0_f, trial0_e, … or stacked keys position, Ts, r, f, e (found {sorted(raw) or 'no keys'})"
        )
    version = 1
    if "format" in raw:
        tag = _string(raw["format"], f"{p}: key 'format'")
        if tag not in _FORMAT_VERSIONS:
            raise FileFormatError(f"{p}: key 'format': unknown format tag {tag!r}, expected {FORMAT_TAG!r} "
                                  f"(or {FORMAT_TAG_V1!r}, written before checksums and by hand)")
        version = _FORMAT_VERSIONS[tag]
    elif per_trial:
        raise InputError(f"{p}: missing key 'format' ({_FIELD_DOC['format']})")
    if DIGEST_KEY in raw:  # verified whenever present; required from version 2 on
        verify_digest(_string(raw[DIGEST_KEY], f"{p}: key {DIGEST_KEY!r}"), arrays_digest(raw), str(p))
    elif version >= 2:
        raise ChecksumError(f"{p}: missing key {DIGEST_KEY!r}: a {FORMAT_TAG!r} file carries the SHA-256 digest "
                            "of its content (a file without one is written as format "
                            f"{FORMAT_TAG_V1!r})")
    metadata = {}
    if "metadata_json" in raw:
        metadata = _load_json(_string(raw["metadata_json"], f"{p}: key 'metadata_json'"),
                              f"{p}: key 'metadata_json'", dict)
    records = _load_per_trial(p, raw, loader) if per_trial else _load_stacked(p, raw, loader)
    return TrialSet(tuple(records), metadata)


def _load_per_trial(p: Path, raw: dict, loader: _Loader) -> list[TrialRecord]:
    if "n_trials" not in raw:
        raise InputError(f"{p}: missing key 'n_trials' ({_FIELD_DOC['n_trials']})")
    n = _integer(raw["n_trials"], f"{p}: key 'n_trials'", minimum=1)
    fields_known = set(_FIELDS_REQUIRED + _FIELDS_OPTIONAL)
    unexpected = []
    for k in raw:
        if k in _FILE_KEYS:
            continue
        m = _TRIAL_KEY.fullmatch(k)
        if m is None or m.group(2) not in fields_known or int(m.group(1)) >= n:
            unexpected.append(k)
    if unexpected:
        raise InputError(
            f"{p}: unexpected key(s) {sorted(unexpected)}; a per-trial file holds format, n_trials, "
            f"metadata_json, {DIGEST_KEY} and trial{{i}}_<field> for i = 0 … n_trials − 1 = {n - 1} with <field> in "
            f"{_FIELDS_REQUIRED + _FIELDS_OPTIONAL}"
        )
    records = []
    for i in range(n):
        def where(name: str, i: int = i) -> str:
            return f"{p}: key 'trial{i}_{name}' (trial {i}, field '{name}')"

        for name in _FIELDS_REQUIRED:
            if f"trial{i}_{name}" not in raw:
                raise InputError(f"{p}: trial {i}: missing key 'trial{i}_{name}' ({_FIELD_DOC[name]})")
        get = lambda name, i=i: raw.get(f"trial{i}_{name}")  # noqa: E731
        fields: dict[str, Any] = {
            "position": _vector(get("position"), where("position")),
            "Ts": _scalar(get("Ts"), where("Ts")),
            "r": _signal(get("r"), where("r")),
            "f": _signal(get("f"), where("f")),
            "e": _signal(get("e"), where("e")),
        }
        for name in ("u", "y"):
            if get(name) is not None:
                fields[name] = _signal(get(name), where(name))
        if get("theta") is not None:
            fields["theta"] = _vector(get("theta"), where("theta"))
        if get("repeat") is not None:
            fields["repeat"] = _integer(get("repeat"), where("repeat"))
        if get("meta_json") is not None:
            fields["meta"] = _load_json(_string(get("meta_json"), where("meta_json")), where("meta_json"), dict)
        records.append(loader.record(i, fields, where))
    return records


def _load_stacked(p: Path, raw: dict, loader: _Loader) -> list[TrialRecord]:
    allowed = set(_FILE_KEYS) | set(_FIELDS_REQUIRED) | set(_FIELDS_OPTIONAL)
    unexpected = sorted(set(raw) - allowed)
    if unexpected:
        raise InputError(
            f"{p}: unexpected key(s) {unexpected}; a stacked file holds {sorted(allowed)}"
        )
    for name in _FIELDS_REQUIRED:
        if name not in raw:
            raise InputError(f"{p}: missing key '{name}' (stacked layout, {_FIELD_DOC[name]} per trial)")

    def key(name: str) -> str:
        return f"{p}: key '{name}' (stacked layout)"

    sig = {name: _stacked_signal(raw[name], key(name)) for name in ("r", "f", "e", "u", "y") if name in raw}
    n, N = sig["r"].shape[:2]
    for name, a in sig.items():
        if a.shape[0] != n:
            raise ShapeError(f"{key(name)}: holds {a.shape[0]} trial(s), 'r' holds {n}")
        if a.shape[1] != N:
            raise ShapeError(
                f"{key(name)}: has N = {a.shape[1]} samples per trial, 'r' has N = {N}; the stacked layout "
                "needs every trial and signal to have the same length (store trials of different lengths "
                "in the per-trial layout trial{i}_*)"
            )
    if "n_trials" in raw:
        n_file = _integer(raw["n_trials"], key("n_trials"), minimum=1)
        if n_file != n:
            raise ShapeError(f"{key('n_trials')}: says {n_file} trial(s), but 'r' holds {n}")
    position = _stacked_rows(raw["position"], key("position"), n)
    Ts_arr = _numeric(raw["Ts"], key("Ts"))
    if Ts_arr.size == 1:
        Ts = np.full(n, float(Ts_arr.reshape(-1)[0]))
    elif Ts_arr.size == n and (Ts_arr.ndim == 1 or (Ts_arr.ndim == 2 and 1 in Ts_arr.shape)):
        Ts = Ts_arr.reshape(-1)
    else:
        raise ShapeError(f"{key('Ts')}: expected a scalar (or one value per trial, {n}), got shape {Ts_arr.shape}")
    theta = _stacked_rows(raw["theta"], key("theta"), n) if "theta" in raw else None
    repeat = None
    if "repeat" in raw:
        repeat = _stacked_rows(raw["repeat"], key("repeat"), n)
        if repeat.shape[1] != 1:
            raise ShapeError(f"{key('repeat')}: expected one value per trial, shape ({n},), got {repeat.shape}")
        frac = np.flatnonzero(repeat[:, 0] != np.round(repeat[:, 0]))
        if frac.size:
            raise InputError(f"{key('repeat')}: expected whole numbers, trial {frac[0]} has {repeat[frac[0], 0]!r}")
    metas = None
    if "meta_json" in raw:
        metas = _load_json(_string(raw["meta_json"], key("meta_json")), key("meta_json"), list)
        if len(metas) != n or not all(isinstance(m, dict) for m in metas):
            raise InputError(f"{key('meta_json')}: expected a JSON list of {n} objects, one per trial")

    records = []
    for i in range(n):
        def where(name: str, i: int = i) -> str:
            return f"{p}: key '{name}' (stacked layout), trial {i}"

        if not math.isfinite(Ts[i]):
            raise NonFiniteError(f"{where('Ts')}: expected a finite number, got {Ts[i]!r}")
        fields: dict[str, Any] = {"position": position[i], "Ts": float(Ts[i])}
        fields.update({name: a[i] for name, a in sig.items()})
        if theta is not None:
            fields["theta"] = theta[i]
        if repeat is not None:
            fields["repeat"] = int(repeat[i, 0])
        if metas is not None:
            fields["meta"] = metas[i]
        records.append(loader.record(i, fields, where))
    return records
