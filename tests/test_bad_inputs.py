"""The bad-input catalogue: every bad input through the API, the files and the CLI gets a named
gpff_opt error whose message names the argument, key or field (and the file).

Each case asserts the exception class (from :mod:`gpff_opt.errors`) and a pattern that must
appear in the message.  Files are written by independent writers (``numpy.savez``,
``scipy.io.savemat``, ``zipfile``, ``json``, ``h5py``, raw bytes), not by the code under test,
except where a file written by gpff_opt is then changed on purpose (checksum cases).
"""

from __future__ import annotations

import copy
import io
import json
import re
import struct
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
import scipy.io as sio

from gpff_opt import _validation as V
from gpff_opt.errors import (ChecksumError, FileFormatError, GpffError, InputError, InputTypeError, NonFiniteError,
                             OutputError, ShapeError)
from gpff_opt.feedforward import PositionDependentFeedforward
from gpff_opt.fileformat import json_digest
from gpff_opt.io import FORMAT_TAG, FORMAT_TAG_V1, TrialSet, load_trials, save_trials
from gpff_opt.plant.trial import TrialRecord
from gpff_opt.report import read_report, write_report

rng0 = np.random.default_rng(0)
N, N_OUT, N_IN, N_POS = 7, 2, 1, 2


def _fields(rng):
    return {"position": rng.random(N_POS), "Ts": 1e-4, "r": rng.standard_normal((N, N_OUT)),
            "f": rng.standard_normal((N, N_IN)), "e": rng.standard_normal((N, N_OUT)),
            "u": rng.standard_normal((N, N_IN)), "y": rng.standard_normal((N, N_OUT)),
            "theta": rng.standard_normal(3), "repeat": 0}


def _per_trial_dict():
    rng = np.random.default_rng(1)
    d = {"format": FORMAT_TAG_V1, "n_trials": 3, "metadata_json": '{"machine": "m1"}'}
    for i in range(3):
        for k, v in _fields(rng).items():
            d[f"trial{i}_{k}"] = v
    return d


def _stacked_dict():
    rng = np.random.default_rng(2)
    f = [_fields(rng) for _ in range(3)]
    return {"position": np.vstack([x["position"] for x in f]), "Ts": 1e-4,
            **{k: np.stack([x[k] for x in f]) for k in ("r", "f", "e", "u", "y")},
            "theta": np.vstack([x["theta"] for x in f]), "repeat": np.array([0, 1, 2])}


def _write(path: Path, d: dict) -> Path:
    if path.suffix == ".npz":
        np.savez(path, **{k: np.asarray(v) for k, v in d.items()})
    else:
        sio.savemat(path, d)
    return path


def _deep(n):
    return "[" * n + "]" * n


def _set(**kw):
    return lambda d: d.update(kw)


def _pop(*keys):
    def f(d):
        for k in keys:
            d.pop(k)
    return f


def _with_nan(key, value=np.nan, index=(0, 0)):
    def f(d):
        a = np.array(d[key], dtype=float)
        a[index if a.ndim == len(index) else index[: a.ndim]] = value
        d[key] = a
    return f


# ------------------------------------------------------------------------------------------
# trial files, per-trial layout: (id, mutation, exception, pattern in the message)
# ------------------------------------------------------------------------------------------

PER_TRIAL = [
    ("no format", _pop("format"), InputError, r"missing key 'format'"),
    ("unknown format", _set(format="gpff-trials-9"), FileFormatError, r"'format'.*gpff-trials-9"),
    ("format a number", _set(format=np.array([3.0])), InputTypeError, r"'format'"),
    ("no n_trials", _pop("n_trials"), InputError, r"'n_trials'"),
    ("n_trials 0", _set(n_trials=0), InputError, r"'n_trials'.*>= 1"),
    ("n_trials 1e9", _set(n_trials=10**9), InputError, r"trial3_position"),
    ("n_trials fraction", _set(n_trials=1.5), InputError, r"'n_trials'.*whole"),
    ("n_trials nan", _set(n_trials=np.nan), NonFiniteError, r"'n_trials'"),
    ("n_trials string", _set(n_trials="three"), InputTypeError, r"'n_trials'"),
    ("n_trials vector", _set(n_trials=np.array([1, 2])), ShapeError, r"'n_trials'"),
    ("n_trials too small", _set(n_trials=2), InputError, r"unexpected key.*trial2_"),
    *[(f"missing trial1_{k}", _pop(f"trial1_{k}"), InputError, rf"trial 1.*missing key 'trial1_{k}'")
      for k in ("position", "Ts", "r", "f", "e")],
    ("Ts zero", _set(trial0_Ts=0.0), InputError, r"'trial0_Ts'"),
    ("Ts negative", _set(trial0_Ts=-1e-4), InputError, r"'trial0_Ts'"),
    ("Ts nan", _set(trial0_Ts=np.nan), NonFiniteError, r"'trial0_Ts'"),
    ("Ts inf", _set(trial1_Ts=np.inf), NonFiniteError, r"'trial1_Ts'"),
    ("Ts vector", _set(trial0_Ts=np.array([1e-4, 1e-4])), ShapeError, r"'trial0_Ts'"),
    ("Ts string", _set(trial0_Ts="fast"), InputTypeError, r"'trial0_Ts'"),
    ("Ts differs", _set(trial2_Ts=2e-4), InputError, r"'trial2_Ts'.*differs"),
    *[(f"{k} nan", _with_nan(f"trial0_{k}"), NonFiniteError, rf"'trial0_{k}'.*sample 0")
      for k in ("r", "f", "e", "u", "y")],
    *[(f"{k} inf", _with_nan(f"trial2_{k}", np.inf, (3, 0)), NonFiniteError, rf"'trial2_{k}'.*sample 3")
      for k in ("r", "f", "e", "u", "y")],
    ("position nan", _with_nan("trial1_position"), NonFiniteError, r"'trial1_position'"),
    ("theta nan", _with_nan("trial1_theta"), NonFiniteError, r"'trial1_theta'"),
    ("r 3-D", _set(trial0_r=np.zeros((N, N_OUT, 2))), ShapeError, r"'trial0_r'"),
    ("f one sample", _set(trial0_f=np.zeros((1, N_IN))), ShapeError, r"'trial0_f'.*7 samples"),
    ("f short", _set(trial1_f=np.zeros((N - 1, N_IN))), ShapeError, r"'trial1_f'"),
    ("e channels", _set(trial0_e=np.zeros((N, 3))), ShapeError, r"'trial0_e'"),
    ("e samples", _set(trial0_e=np.zeros((N + 1, N_OUT))), ShapeError, r"'trial0_e'"),
    ("u shape", _set(trial0_u=np.zeros((N, 2))), ShapeError, r"'trial0_u'"),
    ("y shape", _set(trial2_y=np.zeros((N - 2, N_OUT))), ShapeError, r"'trial2_y'"),
    ("position matrix", _set(trial0_position=np.zeros((2, 2))), ShapeError, r"'trial0_position'"),
    ("position 3-D", _set(trial0_position=np.zeros((1, 2, 2))), ShapeError, r"'trial0_position'"),
    ("position count differs", _set(trial1_position=np.zeros(3)), ShapeError, r"'trial1_position'.*trial 0 has 2"),
    ("output channels differ", _set(trial1_r=np.zeros((N, 1)), trial1_e=np.zeros((N, 1)), trial1_y=np.zeros((N, 1))),
     ShapeError, r"'trial1_r'"),
    ("input channels differ", _set(trial2_f=np.zeros((N, 2)), trial2_u=np.zeros((N, 2))), ShapeError, r"'trial2_f'"),
    ("r empty", _set(trial0_r=np.zeros((0, N_OUT)), trial0_e=np.zeros((0, N_OUT)), trial0_y=np.zeros((0, N_OUT))),
     ShapeError, r"'trial0_r'"),
    ("r text", _set(trial0_r="zeros"), InputTypeError, r"'trial0_r'.*real numbers"),
    ("r complex", _set(trial0_r=np.zeros((N, N_OUT)) + 1j), InputTypeError, r"'trial0_r'"),
    ("f text", _set(trial1_f="ones"), InputTypeError, r"'trial1_f'"),
    ("theta matrix", _set(trial0_theta=np.zeros((2, 2))), ShapeError, r"'trial0_theta'"),
    ("theta text", _set(trial0_theta="abc"), InputTypeError, r"'trial0_theta'"),
    ("repeat fraction", _set(trial1_repeat=1.5), InputError, r"'trial1_repeat'.*whole"),
    ("repeat nan", _set(trial1_repeat=np.nan), NonFiniteError, r"'trial1_repeat'"),
    ("repeat vector", _set(trial1_repeat=np.array([1, 2])), ShapeError, r"'trial1_repeat'"),
    ("metadata invalid", _set(metadata_json="{not json"), FileFormatError, r"'metadata_json'.*JSON"),
    ("metadata list", _set(metadata_json="[1, 2]"), InputError, r"'metadata_json'.*object"),
    ("metadata number", _set(metadata_json=np.array(3.0)), InputTypeError, r"'metadata_json'"),
    ("metadata nested 100000", _set(metadata_json='{"a": ' + _deep(100_000) + "}"), FileFormatError,
     r"'metadata_json'.*nested"),
    ("metadata duplicate key", _set(metadata_json='{"a": 1, "a": 2}'), FileFormatError,
     r"'metadata_json'.*duplicate.*'a'"),
    ("metadata object array", _set(metadata_json='{"x": {"__ndarray__": [1], "dtype": "object", "shape": [1]}}'),
     FileFormatError, r"'metadata_json'.*dtype 'object'"),
    ("metadata array shape", _set(metadata_json='{"x": {"__ndarray__": [1, 2], "dtype": "float64", "shape": [3]}}'),
     FileFormatError, r"'metadata_json'.*shape"),
    ("metadata array negative shape",
     _set(metadata_json='{"x": {"__ndarray__": [], "dtype": "float64", "shape": [-1]}}'),
     FileFormatError, r"'metadata_json'.*shape"),
    ("metadata array text dtype", _set(metadata_json='{"x": {"__ndarray__": ["a"], "dtype": "<U5", "shape": [1]}}'),
     FileFormatError, r"'metadata_json'.*dtype"),
    ("metadata array extra key",
     _set(metadata_json='{"x": {"__ndarray__": [1], "dtype": "float64", "shape": [1], "z": 0}}'),
     FileFormatError, r"'metadata_json'.*malformed"),
    ("metadata array values", _set(metadata_json='{"x": {"__ndarray__": [[1]], "dtype": "float64", "shape": [1]}}'),
     FileFormatError, r"'metadata_json'.*values"),
    ("metadata int overflow", _set(metadata_json='{"x": {"__ndarray__": [300], "dtype": "int8", "shape": [1]}}'),
     FileFormatError, r"'metadata_json'"),
    ("meta_json list", _set(trial0_meta_json="[]"), InputError, r"'trial0_meta_json'.*object"),
    ("meta_json invalid", _set(trial2_meta_json="{"), FileFormatError, r"'trial2_meta_json'"),
    ("meta_json deep", _set(trial1_meta_json=_deep(5000)), FileFormatError, r"'trial1_meta_json'.*nested"),
    ("unexpected key", _set(junk=1.0), InputError, r"unexpected key.*junk"),
    ("misspelt field", _set(trial0_U=np.zeros((N, 1))), InputError, r"unexpected key.*trial0_U"),
    ("trial beyond n_trials", _set(trial3_r=np.zeros((N, 2))), InputError, r"unexpected key.*trial3_r"),
    ("leading zero index", _set(trial01_r=np.zeros((N, 2))), InputError, r"unexpected key.*trial01_r"),
    ("both layouts", _set(r=np.zeros((1, N, 2))), InputError, r"one layout"),
    ("v2 without checksum", _set(format=FORMAT_TAG), ChecksumError, r"'sha256'"),
    ("checksum not hex", _set(sha256="xyz"), ChecksumError, r"'sha256'.*hex"),
    ("checksum wrong", _set(sha256="0" * 64), ChecksumError, r"'sha256'.*mismatch"),
]

STACKED = [
    *[(f"missing {k}", _pop(k), InputError, rf"missing key '{k}'") for k in ("position", "Ts", "r", "f", "e")],
    ("f trials", _set(f=np.zeros((2, N, N_IN))), ShapeError, r"'f'.*2 trial"),
    ("e length", _set(e=np.zeros((3, N + 1, N_OUT))), ShapeError, r"'e'.*N = 8"),
    ("n_trials wrong", _set(n_trials=5), ShapeError, r"'n_trials'.*5"),
    ("Ts shape", _set(Ts=np.array([1e-4, 1e-4])), ShapeError, r"'Ts'"),
    ("Ts per trial nan", _set(Ts=np.array([1e-4, np.nan, 1e-4])), NonFiniteError, r"'Ts'.*trial 1"),
    ("Ts per trial differ", _set(Ts=np.array([1e-4, 1e-4, 3e-4])), InputError, r"'Ts'.*trial 2"),
    ("position trials", _set(position=np.zeros((4, 2))), ShapeError, r"'position'"),
    ("position nan", _with_nan("position"), NonFiniteError, r"'position'"),
    ("repeat fraction", _set(repeat=np.array([0.0, 0.5, 1.0])), InputError, r"'repeat'.*trial 1"),
    ("repeat columns", _set(repeat=np.zeros((3, 2))), ShapeError, r"'repeat'"),
    ("theta trials", _set(theta=np.zeros((2, 3))), ShapeError, r"'theta'"),
    ("meta_json count", _set(meta_json="[{}, {}]"), InputError, r"'meta_json'.*3 objects"),
    ("meta_json object", _set(meta_json="{}"), InputError, r"'meta_json'.*list"),
    ("junk variable", _set(workspace_junk=1.0), InputError, r"unexpected key.*workspace_junk"),
    ("r 4-D", _set(r=np.zeros((3, N, 2, 2))), ShapeError, r"'r'"),
    ("r nan", _with_nan("r", index=(1, 2, 0)), NonFiniteError, r"'r'.*trial 1, sample 2"),
    ("u text", _set(u="none"), InputTypeError, r"'u'"),
    ("format unknown", _set(format="gpff-trials-0"), FileFormatError, r"'format'"),
    ("checksum wrong", _set(sha256="f" * 64), ChecksumError, r"mismatch"),
]


def _case_ids(cases):
    return [c[0] for c in cases]


@pytest.mark.parametrize("suffix", [".npz", ".mat"])
@pytest.mark.parametrize("name,mutate,exc,pattern", PER_TRIAL, ids=_case_ids(PER_TRIAL))
def test_per_trial_file(tmp_path, suffix, name, mutate, exc, pattern):
    d = _per_trial_dict()
    mutate(d)
    p = _write(tmp_path / f"bad{suffix}", d)
    with pytest.raises(exc) as info:
        load_trials(p)
    msg = str(info.value)
    assert str(p) in msg and re.search(pattern, msg), msg


@pytest.mark.parametrize("suffix", [".npz", ".mat"])
@pytest.mark.parametrize("name,mutate,exc,pattern", STACKED, ids=_case_ids(STACKED))
def test_stacked_file(tmp_path, suffix, name, mutate, exc, pattern):
    d = _stacked_dict()
    mutate(d)
    p = _write(tmp_path / f"bad{suffix}", d)
    with pytest.raises(exc) as info:
        load_trials(p)
    msg = str(info.value)
    assert str(p) in msg and re.search(pattern, msg), msg


def test_the_unmutated_files_load(tmp_path):
    """The catalogue's base files are valid: every failure above is the mutation's."""
    for suffix in (".npz", ".mat"):
        assert len(load_trials(_write(tmp_path / f"a{suffix}", _per_trial_dict()))) == 3
        assert len(load_trials(_write(tmp_path / f"b{suffix}", _stacked_dict()))) == 3


# ------------------------------------------------------------------------------------------
# trial containers: npz
# ------------------------------------------------------------------------------------------


def _npz_bytes(d=None) -> bytes:
    b = io.BytesIO()
    np.savez(b, **{k: np.asarray(v) for k, v in (d or _per_trial_dict()).items()})
    return b.getvalue()


def _zip_with(members: list[tuple[str, bytes]], compress=zipfile.ZIP_STORED) -> bytes:
    b = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # zipfile warns on the duplicate name we write on purpose
        with zipfile.ZipFile(b, "w", compression=compress) as z:
            for name, data in members:
                z.writestr(name, data)
    return b.getvalue()


def _npy(a) -> bytes:
    b = io.BytesIO()
    np.save(b, np.asarray(a), allow_pickle=True)
    return b.getvalue()


def _members(d=None):
    return [(k + ".npy", _npy(v)) for k, v in (d or _per_trial_dict()).items()]


def _replace_member(name, data):
    return [(n, data if n == name else b) for n, b in _members()]


def _patch(data: bytes, old: bytes, new: bytes) -> bytes:
    assert old in data
    return data.replace(old, new, 1)


def _bad_crc() -> bytes:
    data = bytearray(_zip_with(_members()))
    i = data.index(b"trial0_r.npy") + len("trial0_r.npy") + 200  # inside the stored member's data
    data[i] ^= 0xFF
    return bytes(data)


def _huge_header(shape) -> bytes:
    hdr = io.BytesIO()
    np.lib.format.write_array_header_1_0(hdr, {"descr": "<f8", "fortran_order": False, "shape": shape})
    return b"\x93NUMPY\x01\x00" + hdr.getvalue()[8:] + b"\x00" * 64


def _end_record_field(data: bytes, offset: int, value: bytes) -> bytes:
    """Overwrite a field of the end-of-central-directory record (directory offset at +16)."""
    b = bytearray(data)
    i = b.rindex(b"PK\x05\x06") + offset
    b[i:i + len(value)] = value
    return bytes(b)


def _central_field(data: bytes, offset: int, value: bytes) -> bytes:
    """Overwrite a field of the first central-directory entry (flags at +8, method at +10)."""
    b = bytearray(data)
    i = b.index(b"PK\x01\x02") + offset
    b[i:i + len(value)] = value
    return bytes(b)


NPZ_CONTAINER = [
    ("garbage", lambda: b"this is not a zip archive at all" * 4, FileFormatError, r"not a readable \.npz"),
    ("empty file", lambda: b"", FileFormatError, r"not a readable \.npz"),
    ("truncated", lambda: _npz_bytes()[: len(_npz_bytes()) // 2], FileFormatError, r"not a readable \.npz"),
    ("truncated end", lambda: _npz_bytes()[:-30], FileFormatError, r"not a readable \.npz"),
    ("bad CRC", _bad_crc, FileFormatError, r"key 'trial0_r'.*CRC"),
    ("bad member magic", lambda: _zip_with(_replace_member("trial0_r.npy", b"NOTNUMPY" + _npy(np.zeros(3))[8:])),
     FileFormatError, r"key 'trial0_r'.*header"),
    ("malformed header dict", lambda: _zip_with(_replace_member("trial0_r.npy", _patch(
        _npy(np.zeros((N, 2))), b"'descr'", b"'dexcr'"))), FileFormatError, r"key 'trial0_r'.*header"),
    ("header claims 1e13 rows", lambda: _zip_with(_replace_member("trial0_r.npy", _huge_header((10**13, 2)))),
     FileFormatError, r"key 'trial0_r'.*declares shape \(10000000000000, 2\)"),
    ("header claims fewer bytes", lambda: _zip_with(_replace_member("trial0_r.npy", _huge_header((1, 2)))),
     FileFormatError, r"key 'trial0_r'.*declares shape"),
    ("object dtype member", lambda: _zip_with(_replace_member("trial0_theta.npy",
                                                             _npy(np.array([1.0, "x", None], dtype=object)))),
     InputTypeError, r"'trial0_theta'.*pickle"),
    ("duplicate member", lambda: _zip_with(_members() + [("trial0_r.npy", _npy(np.ones((N, 2))))]),
     FileFormatError, r"'trial0_r\.npy' appears more than once"),
    ("member not npy", lambda: _zip_with(_members() + [("readme.txt", b"hello")]), FileFormatError,
     r"'readme\.txt' is not an \.npy"),
    ("single npy", lambda: _npy(np.zeros(3)), FileFormatError, r"single \.npy array"),
    ("unknown compression", lambda: _central_field(_zip_with(_members()), 10, b"\x63\x00"), FileFormatError,
     r"key 'format'.*cannot be read.*compression"),
    ("encrypted flag", lambda: _central_field(_zip_with(_members()), 8, b"\x01\x00"), FileFormatError,
     r"key 'format'.*cannot be read.*encrypted"),
    ("deflate stream broken", lambda: _patch(_zip_with(_members(), zipfile.ZIP_DEFLATED), b"trial0_r.npy",
                                             b"trial0_r.npy"[:-1] + b"y")[:-200] + b"\x00" * 200,
     FileFormatError, r"not a readable|key"),
    ("metadata not UTF-8", lambda: _zip_with(_replace_member("metadata_json.npy", _npy(np.array(b"\xff\xfe{}")))),
     FileFormatError, r"'metadata_json'.*UTF-8"),
    ("metadata nested 100000", lambda: _npz_bytes({**_per_trial_dict(), "metadata_json": _deep(100_000)}),
     FileFormatError, r"'metadata_json'.*nested 100000"),
    ("n_trials 1e9", lambda: _npz_bytes({**_per_trial_dict(), "n_trials": np.int64(10**9)}), InputError,
     r"trial3_position"),
    ("EINVAL central directory offset", lambda: _end_record_field(_npz_bytes(), 16, struct.pack("<I", 0xFFFFFF00)),
     FileFormatError, r"key 'format'.*Errno 22|not a readable"),
    ("local header beyond the end", lambda: _central_field(_npz_bytes(), 42, struct.pack("<I", 0xFFFFFFF0)),
     FileFormatError, r"key 'format'.*cannot be read"),
    ("structured member", lambda: _zip_with(_replace_member("trial0_r.npy", _npy(np.zeros(3, dtype=[("a", "f8")])))),
     InputTypeError, r"'trial0_r'"),
]


@pytest.mark.parametrize("name,make,exc,pattern", NPZ_CONTAINER, ids=_case_ids(NPZ_CONTAINER))
def test_npz_container(tmp_path, name, make, exc, pattern):
    p = tmp_path / "bad.npz"
    p.write_bytes(make())
    with pytest.raises(exc) as info:
        load_trials(p)
    msg = str(info.value)
    assert str(p) in msg and re.search(pattern, msg), msg


def test_changed_digit_in_a_saved_trial_file_is_detected(tmp_path):
    rng = np.random.default_rng(3)
    recs = [TrialRecord(**_fields(rng)) for _ in range(2)]
    for suffix in (".npz", ".mat"):
        p = tmp_path / f"t{suffix}"
        save_trials(p, recs)
        assert load_trials(p)[1].r.tobytes() == recs[1].r.tobytes()
        raw = dict(np.load(p)) if suffix == ".npz" else {k: v for k, v in sio.loadmat(p).items()
                                                         if not k.startswith("__")}
        r = np.array(raw["trial1_r"], dtype=float)
        r[2, 1] = np.nextafter(r[2, 1], np.inf)  # one changed digit (the last bit)
        raw["trial1_r"] = r
        _write(p, raw)
        with pytest.raises(ChecksumError, match=re.escape(str(p)) + r".*'sha256'.*mismatch"):
            load_trials(p)


# ------------------------------------------------------------------------------------------
# trial containers: MAT
# ------------------------------------------------------------------------------------------


def _mat_bytes(d) -> bytes:
    b = io.BytesIO()
    sio.savemat(b, d)
    return b.getvalue()


def _crash(seed):
    from test_fuzz_loaders import _crash_base, _crash_file

    import tempfile

    with tempfile.TemporaryDirectory() as t:
        return _crash_file(_crash_base(Path(t)), seed)


def _two_variables_same_name() -> bytes:
    a, b = _mat_bytes({"r": np.zeros(3)}), _mat_bytes({"r": np.ones(3)})
    return a + b[128:]


def _v73(**datasets) -> bytes:
    import h5py

    b = io.BytesIO()
    with h5py.File(b, "w", userblock_size=512) as h5:
        for k, (v, cls) in datasets.items():
            ds = h5.create_dataset(k, data=v)
            ds.attrs["MATLAB_class"] = np.bytes_(cls)
    data = bytearray(b.getvalue())
    data[:128] = b"MATLAB 7.3 MAT-file".ljust(124) + b"\x00\x02IM"
    return bytes(data)


MAT_CONTAINER = [
    *[(f"scipy crash {s}", (lambda s=s: _crash(s)), FileFormatError, r"not a readable MATLAB") for s in
      (62, 2094, 4122, 6018, 8044)],
    ("garbage", lambda: b"this is not a MATLAB file either" * 8, FileFormatError, r"MATLAB"),
    ("short header", lambda: _mat_bytes({"r": np.zeros(2)})[:100], FileFormatError, r"128-byte"),
    ("bad byte order mark", lambda: _mat_bytes({"r": np.zeros(2)})[:126] + b"XX" + _mat_bytes({"r": np.zeros(2)})[128:],
     FileFormatError, r"byte-order"),
    ("truncated", lambda: _mat_bytes(_per_trial_dict())[:1000], FileFormatError, r"not a readable MATLAB"),
    ("v4 file", lambda: (lambda b: (sio.savemat(b, {"r": np.zeros((2, 2))}, format="4"), b.getvalue())[1])(io.BytesIO()),
     FileFormatError, r"v4"),
    ("sparse variable", lambda: _mat_bytes({"r": __import__("scipy.sparse").sparse.eye(3)}), FileFormatError,
     r"'r'.*sparse"),
    ("duplicate variable", _two_variables_same_name, FileFormatError, r"'r' appears more than once"),
    ("struct array", lambda: _mat_bytes({"s": np.zeros((1, 2), dtype=[("r", object)])}), ShapeError,
     r"variable 's'.*1×1 struct"),
    ("cell variable", lambda: _mat_bytes({**_stacked_dict(), "r": np.array([np.zeros(2), "x"], dtype=object)}),
     InputTypeError, r"'r'"),
    ("v7.3 not HDF5", lambda: b"MATLAB 7.3 MAT-file".ljust(124) + b"\x00\x02IM" + b"\x00" * 600, FileFormatError,
     r"v7\.3.*-v7"),
    ("v7.3 unknown class", lambda: _v73(r=(np.zeros((2, 7)), "cell")), FileFormatError, r"'r'.*cell"),
    ("v7.3 nan", lambda: _v73(**{k: (np.atleast_2d(np.asarray(v, float)).T if np.ndim(v) else np.asarray(v),
                                     "double") for k, v in _stacked_dict().items() if k != "repeat"}
                              | {"r": (np.full((2, 7, 3), np.nan), "double")}), NonFiniteError, r"'r'"),
]


@pytest.mark.parametrize("name,make,exc,pattern", MAT_CONTAINER, ids=_case_ids(MAT_CONTAINER))
def test_mat_container(tmp_path, name, make, exc, pattern):
    p = tmp_path / "bad.mat"
    p.write_bytes(make())
    with pytest.raises(exc) as info:
        load_trials(p)
    msg = str(info.value)
    assert str(p) in msg and re.search(pattern, msg), msg


# ------------------------------------------------------------------------------------------
# loader and writer arguments
# ------------------------------------------------------------------------------------------


def _good_npz(tmp_path):
    return _write(tmp_path / "ok.npz", _per_trial_dict())


API_TRIALS = [
    ("path int", lambda t: load_trials(3), InputTypeError, r"path"),
    ("path suffix", lambda t: load_trials(t / "x.csv"), InputError, r"path.*\.npz, \.mat"),
    ("path directory", lambda t: (t / "d.npz").mkdir() or load_trials(t / "d.npz"), FileFormatError,
     r"d\.npz.*directory"),
    ("expected_Ts negative", lambda t: load_trials(_good_npz(t), expected_Ts=-1.0), InputError, r"expected_Ts"),
    ("expected_Ts text", lambda t: load_trials(_good_npz(t), expected_Ts="fast"), InputTypeError, r"expected_Ts"),
    ("expected_Ts mismatch", lambda t: load_trials(_good_npz(t), expected_Ts=2e-4), InputError, r"expected_Ts"),
    ("n_outputs zero", lambda t: load_trials(_good_npz(t), n_outputs=0), InputError, r"n_outputs"),
    ("n_outputs float", lambda t: load_trials(_good_npz(t), n_outputs=2.0), InputTypeError, r"n_outputs"),
    ("n_outputs mismatch", lambda t: load_trials(_good_npz(t), n_outputs=3), ShapeError, r"n_outputs=3"),
    ("n_inputs mismatch", lambda t: load_trials(_good_npz(t), n_inputs=2), ShapeError, r"n_inputs=2"),
    ("n_inputs bool", lambda t: load_trials(_good_npz(t), n_inputs=True), InputTypeError, r"n_inputs"),
    ("save layout", lambda t: save_trials(t / "a.npz", [TrialRecord(**_fields(rng0))], layout="rows"), InputError,
     r"layout"),
    ("save no records", lambda t: save_trials(t / "a.npz", []), InputError, r"records"),
    ("save not records", lambda t: save_trials(t / "a.npz", [{"r": 1}]), InputTypeError, r"records\[0\]"),
    ("save metadata text", lambda t: save_trials(t / "a.npz", [TrialRecord(**_fields(rng0))], "m3"),
     InputTypeError, r"metadata"),
    ("save metadata object", lambda t: save_trials(t / "a.npz", [TrialRecord(**_fields(rng0))], {"x": object()}),
     InputTypeError, r"metadata\['x'\]"),
    ("save reserved key", lambda t: save_trials(t / "a.npz", [TrialRecord(**_fields(rng0))], {"__ndarray__": 1}),
     InputError, r"__ndarray__"),
    ("save suffix", lambda t: save_trials(t / "a.csv", [TrialRecord(**_fields(rng0))]), InputError, r"path"),
    ("save into missing folder", lambda t: save_trials(t / "no" / "a.npz", [TrialRecord(**_fields(rng0))]),
     OutputError, r"a\.npz"),
    ("save below a file", lambda t: (t / "f").write_text("x") and save_trials(t / "f" / "a.mat",
                                                                           [TrialRecord(**_fields(rng0))]),
     OutputError, r"a\.mat"),
    ("trial set Ts mismatch", lambda t: TrialSet([TrialRecord(**_fields(rng0)),
                                                  TrialRecord(**{**_fields(rng0), "Ts": 1e-3})]), InputError,
     r"records\[1\]\.Ts"),
    ("group decimals", lambda t: TrialSet([TrialRecord(**_fields(rng0))]).group_by_position(decimals=1.5),
     InputTypeError, r"decimals"),
]

API_VALIDATION = [
    ("as_vector None", lambda t: V.as_vector(None, "theta0"), InputTypeError, r"theta0"),
    ("as_vector text", lambda t: V.as_vector("abc", "theta0"), InputTypeError, r"theta0"),
    ("as_vector matrix", lambda t: V.as_vector(np.zeros((2, 2)), "theta0"), ShapeError, r"theta0"),
    ("as_vector length", lambda t: V.as_vector([1, 2], "theta0", length=3), ShapeError, r"theta0.*length 3"),
    ("as_vector nan", lambda t: V.as_vector([1, np.nan], "theta0"), NonFiniteError, r"theta0"),
    ("as_signal 3-D", lambda t: V.as_signal(np.zeros((2, 2, 2)), "reference"), ShapeError, r"reference"),
    ("as_signal empty", lambda t: V.as_signal(np.zeros((0, 1)), "reference"), ShapeError, r"reference"),
    ("as_signal samples", lambda t: V.as_signal(np.zeros(5), "reference", n_samples=4), ShapeError, r"reference"),
    ("as_signal channels", lambda t: V.as_signal(np.zeros((5, 2)), "reference", n_channels=1), ShapeError,
     r"reference"),
    ("as_signal inf", lambda t: V.as_signal([0.0, np.inf], "reference"), NonFiniteError, r"reference"),
    ("check_positive zero", lambda t: V.check_positive(0, "Ts"), InputError, r"Ts"),
    ("check_positive nan", lambda t: V.check_positive(np.nan, "Ts"), InputError, r"Ts"),
    ("check_positive text", lambda t: V.check_positive("x", "Ts"), InputTypeError, r"Ts"),
    ("check_nonnegative", lambda t: V.check_nonnegative(-1, "noise_std"), InputError, r"noise_std"),
    ("check_int fraction", lambda t: V.check_int(1.5, "n_trials"), InputTypeError, r"n_trials"),
    ("check_int bool", lambda t: V.check_int(True, "n_trials"), InputTypeError, r"n_trials"),
    ("check_int minimum", lambda t: V.check_int(0, "n_trials", minimum=1), InputError, r"n_trials.*>= 1"),
]


def _training(n_trials=20):
    from types import SimpleNamespace

    from gpff_opt.framework import TrainingData

    hist = SimpleNamespace(theta=np.zeros((n_trials, 2)))
    return TrainingData(positions=np.zeros((2, 1)), histories=[hist, hist], names=_basis().names)


def _basis():
    from gpff_opt.reference.basis import acceleration, velocity

    return velocity(0) + acceleration(0)


def _fit(**kw):
    from gpff_opt.framework import fit_position_dependent

    return fit_position_dependent(**{"training": _training(), "basis": _basis(), **kw})


def _learn(**kw):
    from gpff_opt.framework import learn_at_positions

    return learn_at_positions(**{"trial_at": lambda p: None, "tuner_at": lambda p: None, "positions": [0.0], **kw})


API_FRAMEWORK = [
    ("trials scalar", lambda t: _fit(trials=13), InputTypeError, r"trials"),
    ("trials floats", lambda t: _fit(trials=(13.0, 20.0)), InputTypeError, r"trials"),
    ("trials zero", lambda t: _fit(trials=(0, 5)), InputError, r"trials.*1 <= first"),
    ("trials beyond", lambda t: _fit(trials=(13, 99)), InputError, r"trials.*<= 20"),
    ("trials reversed", lambda t: _fit(trials=(8, 3)), InputError, r"trials"),
    ("training dict", lambda t: _fit(training={"theta": 1}), InputTypeError, r"training"),
    ("basis names", lambda t: _fit(basis=__import__("gpff_opt.reference.basis").reference.basis.velocity(0)),
     InputError, r"basis: parameters"),
    ("n_trials zero", lambda t: _learn(n_trials=0), InputError, r"n_trials"),
    ("n_trials text", lambda t: _learn(n_trials="20"), InputTypeError, r"n_trials"),
    ("tuner_at number", lambda t: _learn(tuner_at=3), InputTypeError, r"tuner_at"),
    ("positions nan", lambda t: _learn(positions=[np.nan]), InputError, r"positions"),
]


@pytest.mark.parametrize("name,call,exc,pattern", API_TRIALS + API_VALIDATION + API_FRAMEWORK,
                         ids=_case_ids(API_TRIALS + API_VALIDATION + API_FRAMEWORK))
def test_api_arguments(tmp_path, name, call, exc, pattern):
    with pytest.raises(exc, match=pattern):
        call(tmp_path)


# ------------------------------------------------------------------------------------------
# feedforward model files
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def model():
    from gpff_opt.reference.basis import acceleration, velocity

    rng = np.random.default_rng(1)
    rho = np.repeat(np.linspace(-0.03, 0.03, 5), 2)
    Y = np.column_stack([10 + 20 * rho, 2 + 0.05 * np.sin(100 * rho)]) + 1e-3 * rng.standard_normal((10, 2))
    return PositionDependentFeedforward(velocity(0) + acceleration(0), n_restarts=1).fit(rho, Y)


def _g(i, *path):
    """A mutation setting gps[i].<path…> (last element of ``path`` is the value)."""
    *keys, value = path

    def f(d):
        x = d["gps"][i]
        for k in keys[:-1]:
            x = x[k]
        if value is _DELETE:
            del x[keys[-1]]
        else:
            x[keys[-1]] = value
    return f


def _top(key, value):
    def f(d):
        if value is _DELETE:
            del d[key]
        else:
            d[key] = value
    return f


_DELETE = object()
NAN, INF = float("nan"), float("inf")

MODEL_DICT = [
    ("format wrong", _top("format", "gpff_opt.GaussianProcess"), FileFormatError, r"'format'"),
    ("format missing", _top("format", _DELETE), FileFormatError, r"'format'"),
    ("version missing", _top("version", _DELETE), FileFormatError, r"'version'"),
    ("version 99", _top("version", 99), FileFormatError, r"'version'.*99"),
    ("version text", _top("version", "2"), FileFormatError, r"'version'.*integer"),
    ("version bool", _top("version", True), FileFormatError, r"'version'"),
    ("version 0", _top("version", 0), FileFormatError, r"'version'.*0"),
    *[(f"missing {k}", _top(k, _DELETE), FileFormatError, rf"missing field.*{k}")
      for k in ("basis", "n_pos", "gps", "shared_fit", "nominal_theta")],
    ("extra field", _top("comment", "hi"), FileFormatError, r"unexpected field.*comment"),
    ("n_pos 0", _top("n_pos", 0), FileFormatError, r"'n_pos'.*>= 1"),
    ("n_pos 2", _top("n_pos", 2), FileFormatError, r"'n_pos' says 2"),
    ("n_pos text", _top("n_pos", "1"), FileFormatError, r"'n_pos'.*integer"),
    ("n_pos float", _top("n_pos", 1.0), FileFormatError, r"'n_pos'.*integer"),
    ("gps not list", _top("gps", {"a": 1}), FileFormatError, r"'gps'"),
    ("gps too few", lambda d: d["gps"].pop(), FileFormatError, r"'gps'.*2 GPs"),
    ("gps entry not object", lambda d: d["gps"].__setitem__(0, 3), FileFormatError, r"gps\[0\]"),
    ("nominal_theta length", _top("nominal_theta", [1.0]), FileFormatError, r"'nominal_theta'.*2 value"),
    ("nominal_theta nan", _top("nominal_theta", [1.0, NAN]), FileFormatError, r"'nominal_theta'\[1\].*finite"),
    ("nominal_theta text", _top("nominal_theta", "ab"), FileFormatError, r"'nominal_theta'"),
    ("shared_fit number", _top("shared_fit", 3), FileFormatError, r"'shared_fit'"),
    ("basis garbage", _top("basis", {"terms": 3}), FileFormatError, r"'basis'"),
    ("basis not object", _top("basis", [1, 2]), FileFormatError, r"'basis'"),
    ("y_scale nan", _g(0, "y_scale", NAN), FileFormatError, r"gps\[0\]\.y_scale.*finite"),
    ("y_scale inf", _g(1, "y_scale", INF), FileFormatError, r"gps\[1\]\.y_scale.*finite"),
    ("y_scale negative", _g(0, "y_scale", -1.0), FileFormatError, r"gps\[0\]\.y_scale.*> 0"),
    ("y_scale zero", _g(1, "y_scale", 0), FileFormatError, r"gps\[1\]\.y_scale.*> 0"),
    ("y_scale text", _g(0, "y_scale", "1"), FileFormatError, r"gps\[0\]\.y_scale.*number"),
    ("y_scale null", _g(0, "y_scale", None), FileFormatError, r"gps\[0\]\.y_scale"),
    ("y_scale missing", _g(0, "y_scale", _DELETE), FileFormatError, r"gps\[0\].*missing.*y_scale"),
    ("y_mean nan", _g(1, "train", "y_mean", [NAN] * 5), FileFormatError, r"gps\[1\]\.train\.y_mean\[0\]"),
    ("y_mean length", _g(0, "train", "y_mean", [1.0]), FileFormatError, r"gps\[0\]\.train\.y_mean.*5 value"),
    ("X length", _g(0, "train", "X", [[0.0]]), FileFormatError, r"gps\[0\]\.train\.X"),
    ("X nan", _g(0, "train", "X", [[NAN]] * 5), FileFormatError, r"gps\[0\]\.train\.X\[0\]"),
    ("counts zero", _g(0, "train", "counts", [0, 2, 2, 2, 2]), FileFormatError, r"gps\[0\]\.train\.counts\[0\]"),
    ("counts empty", _g(0, "train", "counts", []), FileFormatError, r"gps\[0\]\.train\.counts"),
    ("n_obs mismatch", _g(0, "train", "n_obs", 11), FileFormatError, r"gps\[0\]\.train\.n_obs"),
    ("scatter negative", _g(0, "train", "scatter", -1.0), FileFormatError, r"gps\[0\]\.train\.scatter"),
    ("train missing", _g(0, "train", _DELETE), FileFormatError, r"gps\[0\].*missing.*train"),
    ("train field missing", _g(0, "train", "counts", _DELETE), FileFormatError, r"gps\[0\]\.train.*counts"),
    ("noise_variance negative", _g(0, "noise_variance", -1e-3), FileFormatError, r"gps\[0\]\.noise_variance"),
    ("noise_variance nan", _g(1, "noise_variance", NAN), FileFormatError, r"gps\[1\]\.noise_variance"),
    ("noise bounds", _g(0, "noise_variance_bounds", "free"), FileFormatError, r"gps\[0\]\.noise_variance_bounds"),
    ("theta length", _g(0, "theta", [1.0]), FileFormatError, r"gps\[0\].*theta"),
    ("theta nan", _g(0, "theta", [NAN, 0.0, -3.0]), FileFormatError, r"gps\[0\]\.theta\[0\]"),
    ("theta overflow", _g(0, "theta", [1e300, 0.0, -3.0]), FileFormatError, r"gps\[0\]"),
    ("kernel type", _g(0, "kernel", "type", "Bogus"), FileFormatError, r"gps\[0\].*Bogus"),
    ("kernel not object", _g(1, "kernel", 3), FileFormatError, r"gps\[1\]\.kernel"),
    ("mean type", _g(0, "mean", "type", 3), FileFormatError, r"gps\[0\].*mean"),
    ("fit_result seconds", _g(0, "fit_result", "seconds", "x"), FileFormatError, r"gps\[0\]\.fit_result\.seconds"),
    ("fit_result field", _g(0, "fit_result", "lml", _DELETE), FileFormatError, r"gps\[0\].*lml"),
    ("fitter number", _g(0, "fitter", 3), FileFormatError, r"gps\[0\]\.fitter"),
    ("fitter unknown", _g(0, "fitter", "nope"), FileFormatError, r"gps\[0\].*nope"),
    ("n_restarts negative", _g(0, "n_restarts", -1), FileFormatError, r"gps\[0\]\.n_restarts"),
    ("normalize_y text", _g(0, "normalize_y", "yes"), FileFormatError, r"gps\[0\]\.normalize_y"),
    ("seed text", _g(0, "seed", "a"), FileFormatError, r"gps\[0\]\.seed"),
    ("gp format", _g(0, "format", "x"), FileFormatError, r"gps\[0\]"),
]


@pytest.mark.parametrize("name,mutate,exc,pattern", MODEL_DICT, ids=_case_ids(MODEL_DICT))
def test_model_dict(model, name, mutate, exc, pattern):
    """A malformed model is refused by from_dict (before any prediction), even when its digest
    was recomputed after the change (a buggy writer): the schema, not only the checksum."""
    d = copy.deepcopy(model.to_dict())
    mutate(d)
    d["sha256"] = json_digest(d)
    with pytest.raises(exc, match=pattern):
        PositionDependentFeedforward.from_dict(d)
    d.pop("sha256")  # the same as a version-1 file (written before checksums)
    if d.get("version") == 2:
        d["version"] = 1
    with pytest.raises(exc, match=pattern):
        PositionDependentFeedforward.from_dict(d)


def _model_file(model, tmp_path, suffix):
    p = tmp_path / f"m{suffix}"
    model.save(p)
    return p


def _json_text(model):
    return json.dumps(model.to_dict())


def _changed_digit(text: str) -> str:
    i = text.index('"y_scale": ') + len('"y_scale": ') + 3
    return text[:i] + ("1" if text[i] != "1" else "2") + text[i + 1:]


MODEL_FILE = [
    ("json not UTF-8", lambda m: b"\xff\xfe" + _json_text(m).encode(), ".json", FileFormatError, r"UTF-8"),
    ("json truncated", lambda m: _json_text(m)[:500].encode(), ".json", FileFormatError, r"not valid JSON"),
    ("json empty", lambda m: b"", ".json", FileFormatError, r"not valid JSON"),
    ("json nested", lambda m: _deep(100_000).encode(), ".json", FileFormatError, r"nested 100000"),
    ("json duplicate key", lambda m: ('{"format": 1, ' + _json_text(m)[1:]).encode(), ".json", FileFormatError,
     r"duplicate JSON key 'format'"),
    ("json list", lambda m: b"[1, 2]", ".json", FileFormatError, r"expected a JSON object"),
    ("json changed digit", lambda m: _changed_digit(_json_text(m)).encode(), ".json", ChecksumError, r"mismatch"),
    ("json NaN token", lambda m: _json_text(m).replace('"scatter": ', '"scatter": NaN, "x": ', 1).encode(), ".json",
     ChecksumError, r"mismatch"),
    ("json checksum removed", lambda m: json.dumps({k: v for k, v in m.to_dict().items() if k != "sha256"}).encode(),
     ".json", ChecksumError, r"'sha256'"),
    ("npz extra member", lambda m: _npz_bytes({"model_json": _json_text(m), "x": 1.0}), ".npz", FileFormatError,
     r"'model_json'"),
    ("npz member numeric", lambda m: _npz_bytes({"model_json": 3.0}), ".npz", FileFormatError, r"'model_json'"),
    ("npz garbage", lambda m: b"PK\x03\x04garbage", ".npz", FileFormatError, r"not a readable \.npz"),
    ("npz changed digit", lambda m: _npz_bytes({"model_json": _changed_digit(_json_text(m))}), ".npz",
     ChecksumError, r"mismatch"),
    ("npz invalid JSON", lambda m: _npz_bytes({"model_json": "{"}), ".npz", FileFormatError, r"'model_json'.*JSON"),
]


@pytest.mark.parametrize("name,make,suffix,exc,pattern", MODEL_FILE, ids=_case_ids(MODEL_FILE))
def test_model_file(model, tmp_path, name, make, suffix, exc, pattern):
    p = tmp_path / f"bad{suffix}"
    p.write_bytes(make(model))
    with pytest.raises(exc) as info:
        PositionDependentFeedforward.load(p)
    msg = str(info.value)
    assert str(p) in msg and re.search(pattern, msg), msg


MODEL_API = [
    ("load int", lambda m, t: PositionDependentFeedforward.load(3), InputTypeError, r"path"),
    ("load suffix", lambda m, t: PositionDependentFeedforward.load(t / "m.txt"), InputError, r"path"),
    ("save suffix", lambda m, t: m.save(t / "m.txt"), InputError, r"path"),
    ("save missing folder", lambda m, t: m.save(t / "no" / "m.json"), OutputError, r"m\.json"),
    ("save below a file", lambda m, t: (t / "f").write_text("x") and m.save(t / "f" / "m.npz"), OutputError,
     r"m\.npz"),
    ("from_dict list", lambda m, t: PositionDependentFeedforward.from_dict([1]), FileFormatError, r"dict"),
    ("from_dict changed digit", lambda m, t: PositionDependentFeedforward.from_dict(
        {**m.to_dict(), "n_pos": 2}), ChecksumError, r"sha256.*mismatch"),
    ("from_dict bad basis arg", lambda m, t: PositionDependentFeedforward.from_dict(m.to_dict(), basis=3),
     InputTypeError, r"basis"),
]


@pytest.mark.parametrize("name,call,exc,pattern", MODEL_API, ids=_case_ids(MODEL_API))
def test_model_api(model, tmp_path, name, call, exc, pattern):
    with pytest.raises(exc, match=pattern):
        call(model, tmp_path)


def test_model_files_written_before_checksums_still_load(model, tmp_path):
    """A version-1 file (the previous release's to_dict: no digest) loads and predicts the same."""
    d = model.to_dict()
    d.pop("sha256")
    d["version"] = 1
    p = tmp_path / "old.json"
    p.write_text(json.dumps(d))
    x = np.linspace(-0.03, 0.03, 7)
    a, b = model.predict(x), PositionDependentFeedforward.load(p).predict(x)
    assert a[0].tobytes() == b[0].tobytes() and a[1].tobytes() == b[1].tobytes()


# ------------------------------------------------------------------------------------------
# run reports
# ------------------------------------------------------------------------------------------


def _report(t):
    write_report(t / "out", {"a": [1.0, 2.0], "n": 3})
    return t / "out" / "report.json"


def _edit(p: Path, old: str, new: str) -> Path:
    p.write_text(p.read_text().replace(old, new, 1))
    return p


REPORTS = [
    ("out is a file", lambda t: (t / "f").write_text("x") and write_report(t / "f", {}), OutputError,
     r"out_dir.*existing file"),
    ("out below a file", lambda t: (t / "f").write_text("x") and write_report(t / "f" / "sub", {}), OutputError,
     r"out_dir.*f/sub"),
    ("changed digit", lambda t: read_report(_edit(_report(t), "2.0", "2.5")), ChecksumError, r"mismatch"),
    ("no envelope", lambda t: read_report(_edit(_report(t), '"report_format"', '"something"')), FileFormatError,
     r"'report_format'"),
    ("unknown version", lambda t: read_report(_edit(_report(t), '"version": 1', '"version": 9')), FileFormatError,
     r"'version'.*9"),
    ("NaN token", lambda t: read_report(_edit(_report(t), "2.0", "NaN")), FileFormatError, r"not valid JSON"),
    ("not an object", lambda t: (t / "r.json").write_text("[]") and read_report(t / "r.json"), FileFormatError,
     r"JSON object"),
    ("not a mapping", lambda t: write_report(t / "o", [1, 2]), FileFormatError, r"report"),
]


@pytest.mark.parametrize("name,call,exc,pattern", REPORTS, ids=_case_ids(REPORTS))
def test_reports(tmp_path, name, call, exc, pattern):
    with pytest.raises(exc, match=pattern):
        call(tmp_path)


def test_report_round_trip(tmp_path):
    write_report(tmp_path, {"a": np.arange(3), "x": float("nan"), "format": "job-1"})
    rep = read_report(tmp_path / "report.json")
    assert rep["a"] == [0, 1, 2] and rep["x"] is None and rep["format"] == "job-1"
    assert rep["report_format"] == {"name": "gpff_opt.report", "version": 1}


def test_every_catalogue_error_is_a_gpff_error():
    """The classes used above all derive from GpffError and a builtin (ValueError/TypeError/OSError)."""
    for exc in (ChecksumError, FileFormatError, InputError, InputTypeError, NonFiniteError, OutputError, ShapeError):
        assert issubclass(exc, GpffError) and issubclass(exc, (ValueError, TypeError, OSError))


def test_catalogue_size():
    n = (2 * len(PER_TRIAL) + 2 * len(STACKED) + len(NPZ_CONTAINER) + len(MAT_CONTAINER) + len(API_TRIALS)
         + len(API_VALIDATION) + len(API_FRAMEWORK) + len(MODEL_DICT) + len(MODEL_FILE) + len(MODEL_API) + len(REPORTS))
    from test_bad_inputs_cli import CLI_CASES

    print(f"\nbad-input catalogue: {n} API/file cases + {len(CLI_CASES)} CLI cases = {n + len(CLI_CASES)}")
    assert n + len(CLI_CASES) >= 250, n
