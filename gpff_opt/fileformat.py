"""One small layer shared by every file kind of gpff_opt: names, versions, digests, safe parsing.

A file kind (trial data, feedforward model, run report, diagnosis model) has a *format name*
and an integer *version*; :class:`FileKind` maps each readable version to its reader, so that
files written before a change still load (or are refused with a message saying how to convert
them).  Payloads carry a SHA-256 digest written on save and verified on load
(:func:`json_digest`, :func:`arrays_digest`), so that a changed digit is reported, not used.

The container parsers never let an exception of the underlying library escape and never
allocate what a header merely claims:

* :func:`parse_json` — size and nesting depth checked before the parse (no ``RecursionError``),
  bytes must be UTF-8, duplicate object keys are refused;
* :func:`read_npz` — a zip archive of ``.npy`` members read member by member: duplicate names,
  bad CRC, truncation, pickled objects, and headers claiming more bytes than the member holds
  are named errors raised before any array is allocated;
* :func:`check_mat5` — a checked pre-parse of a MATLAB level-5 file (header, every data
  element's tag, sizes and nesting, compressed elements inflated with a size limit) before the
  bytes are handed to ``scipy.io.loadmat``, whose compiled reader can crash the process
  (segmentation fault) on inconsistent sizes.

Every error is a :class:`~gpff_opt.errors.FileFormatError` (an ``InputError``, hence a
``ValueError``) whose message starts with the file (and member or field) it concerns.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import struct
import uuid
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from .errors import ChecksumError, FileFormatError, InputError, InputTypeError, OutputError

__all__ = [
    "MAX_FILE_BYTES",
    "MAX_JSON_DEPTH",
    "FileKind",
    "json_digest",
    "arrays_digest",
    "verify_digest",
    "check_size",
    "parse_json",
    "read_bytes",
    "read_npz",
    "check_mat5",
    "atomic_write",
]

#: Largest file (and largest single array or inflated MAT element) read, in bytes (4 GiB).
MAX_FILE_BYTES = 4 * 1024**3
#: Deepest nesting of JSON arrays/objects accepted.
MAX_JSON_DEPTH = 200
#: Name of the digest entry (a JSON key or an npz/MAT member).
DIGEST_KEY = "sha256"


# ------------------------------------------------------------------------------------------
# format names, versions, digests
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FileKind:
    """A file kind: format name, current version and one reader per readable version.

    Parameters
    ----------
    name : str
        Format name stored in every file (e.g. ``"gpff_opt.PositionDependentFeedforward"``).
    current : int
        Version written by this release.
    readers : dict of int -> callable
        ``readers[v](payload, where)`` reads a payload of version ``v``.
    convert_hint : dict of int -> str, optional
        For versions no longer read: how to convert such a file.
    """

    name: str
    current: int
    readers: Mapping[int, Callable[..., Any]] = field(default_factory=dict)
    convert_hint: Mapping[int, str] = field(default_factory=dict)

    def reader(self, version: Any, where: str) -> Callable[..., Any]:
        """The reader of ``version``; a named error for unknown or retired versions."""
        if isinstance(version, bool) or not isinstance(version, int):
            raise FileFormatError(f"{where}: field 'version': expected an integer, got {version!r}")
        if version in self.readers:
            return self.readers[version]
        if version in self.convert_hint:
            raise FileFormatError(f"{where}: field 'version': {self.name} version {version} is no longer "
                                  f"read; {self.convert_hint[version]}")
        known = ", ".join(str(v) for v in sorted(self.readers))
        raise FileFormatError(f"{where}: field 'version': unknown {self.name} version {version} "
                              f"(this gpff_opt reads version(s) {known}; a newer gpff_opt may have written it)")


def json_digest(doc: Mapping[str, Any], key: str = DIGEST_KEY) -> str:
    """SHA-256 (hex) of a JSON document without its ``key`` entry, in canonical form.

    Canonical form: ``json.dumps(doc, sort_keys=True, separators=(',', ':'), allow_nan=False)``
    encoded as UTF-8 — independent of whitespace, key order and float spelling on disk.  A
    document holding NaN/inf (which strict JSON cannot) is digested with the ``NaN``/``Infinity``
    tokens; for every strict document the two forms are the same text.
    """
    body = {k: v for k, v in doc.items() if k != key}
    try:
        text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    except ValueError:
        try:
            text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=True)
        except (TypeError, ValueError, RecursionError) as exc:
            raise InputError(f"document: cannot be digested as JSON ({exc})") from exc
    except (TypeError, RecursionError) as exc:
        raise InputError(f"document: cannot be digested as JSON ({exc})") from exc
    return hashlib.sha256(text.encode()).hexdigest()


def _canonical_array(a: np.ndarray) -> tuple[str, tuple[int, ...], bytes]:
    """(dtype, shape, bytes) of an array independent of the container's conventions.

    Singleton dimensions are dropped from the shape (MATLAB stores every array at least 2-D) and
    an empty array has shape (0,); strings are hashed as their UTF-8 text, numbers as
    little-endian C-order bytes.
    """
    a = np.asarray(a)
    if a.dtype.kind in "US":
        text = "".join(s.decode("utf-8", "replace") if isinstance(s, bytes) else str(s) for s in a.reshape(-1))
        return "str", (), text.encode("utf-8")
    # scipy writes an empty (0,) as (0, 0): every empty array has the canonical shape (0,)
    shape = tuple(int(n) for n in a.shape if n != 1) if a.size else (0,)
    dt = a.dtype.newbyteorder("<") if a.dtype.byteorder not in "|=" else a.dtype
    return dt.str, shape, np.ascontiguousarray(a, dtype=dt).tobytes()


def arrays_digest(arrays: Mapping[str, Any], key: str = DIGEST_KEY) -> str:
    """SHA-256 (hex) over named arrays in sorted name order: names, dtypes, shapes and bytes.

    The ``key`` member itself is left out. See :func:`_canonical_array` for the canonical form.
    """
    h = hashlib.sha256()
    for name in sorted(arrays):
        if name == key:
            continue
        dt, shape, data = _canonical_array(arrays[name])
        head = json.dumps([name, dt, list(shape), len(data)], separators=(",", ":")).encode()
        h.update(struct.pack("<Q", len(head)) + head + data)
    return h.hexdigest()


def verify_digest(stored: Any, computed: str, where: str) -> None:
    """Raise :class:`ChecksumError` unless ``stored`` is the hex digest ``computed``."""
    if not isinstance(stored, str) or not re.fullmatch(r"[0-9a-f]{64}", stored):
        raise ChecksumError(f"{where}: field '{DIGEST_KEY}': expected 64 lower-case hex digits, got {stored!r}")
    if stored != computed:
        raise ChecksumError(
            f"{where}: field '{DIGEST_KEY}': checksum mismatch (stored {stored[:12]}…, content gives "
            f"{computed[:12]}…): the file was changed or corrupted after it was written"
        )


def check_size(nbytes: int, where: str, limit: int = MAX_FILE_BYTES) -> None:
    """Raise :class:`FileFormatError` if ``nbytes`` exceeds ``limit`` (checked before allocating)."""
    if nbytes > limit:
        raise FileFormatError(f"{where}: needs {nbytes:,} bytes, more than the limit of {limit:,} bytes")


# ------------------------------------------------------------------------------------------
# JSON
# ------------------------------------------------------------------------------------------

_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.S)


def _json_depth(data: bytes) -> int:
    """Deepest bracket nesting of JSON text (strings removed), in one vectorised pass."""
    stripped = _JSON_STRING.sub(b'""', data)
    b = np.frombuffer(stripped, dtype=np.uint8)
    step = np.isin(b, (ord("["), ord("{"))).astype(np.int64) - np.isin(b, (ord("]"), ord("}")))
    return int(np.cumsum(step).max(initial=0))


def parse_json(text: str | bytes, where: str, *, object_hook: Callable[[dict], Any] | None = None,
               max_depth: int = MAX_JSON_DEPTH, max_bytes: int = MAX_FILE_BYTES,
               allow_nan: bool = True) -> Any:
    """Parse JSON text so that every failure is a :class:`FileFormatError` naming ``where``.

    Parameters
    ----------
    text : str or bytes
        The document; bytes must be UTF-8.
    where : str
        File and field, put at the start of every message.
    object_hook : callable, optional
        Applied to every object (a dict) after duplicate keys were checked; a ``ValueError``
        or ``TypeError`` it raises becomes a :class:`FileFormatError`.
    max_depth, max_bytes : int
        Nesting and size limits, checked before parsing.
    allow_nan : bool
        Accept the non-standard ``NaN``/``Infinity`` tokens.
    """
    if isinstance(text, str):
        try:
            data = text.encode("utf-8")
        except UnicodeEncodeError as exc:  # lone surrogates
            raise FileFormatError(f"{where}: not valid text ({exc.reason} at character {exc.start})") from exc
    elif isinstance(text, (bytes, bytearray)):
        data = bytes(text)
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise FileFormatError(f"{where}: not UTF-8 text (byte {exc.start}: {exc.reason})") from exc
    else:
        raise InputTypeError(f"{where}: expected JSON text, got {type(text).__name__}")
    check_size(len(data), where, max_bytes)
    depth = _json_depth(data)
    if depth > max_depth:
        raise FileFormatError(f"{where}: JSON nested {depth} levels deep, more than the limit of {max_depth}")

    def pairs(items: list[tuple[str, Any]]) -> Any:
        d: dict = {}
        for k, v in items:
            if k in d:
                raise _DuplicateKey(k)
            d[k] = v
        return object_hook(d) if object_hook is not None else d

    def constant(name: str) -> float:
        if not allow_nan:
            raise ValueError(f"non-standard number {name}")
        return {"NaN": float("nan"), "Infinity": float("inf"), "-Infinity": float("-inf")}[name]

    try:
        return json.loads(text, object_pairs_hook=pairs, parse_constant=constant)
    except _DuplicateKey as exc:
        raise FileFormatError(f"{where}: duplicate JSON key {exc.args[0]!r}") from exc
    except (ValueError, TypeError, KeyError, RecursionError, OverflowError) as exc:
        raise FileFormatError(f"{where}: not valid JSON ({type(exc).__name__}: {exc})") from exc


class _DuplicateKey(Exception):
    pass


# ------------------------------------------------------------------------------------------
# raw bytes, npz
# ------------------------------------------------------------------------------------------


def read_bytes(path: Path, limit: int = MAX_FILE_BYTES) -> bytes:
    """The whole file; ``FileNotFoundError`` passes, other OS errors become named errors."""
    try:
        size = os.stat(path).st_size
        if os.path.isdir(path):
            raise FileFormatError(f"path: {str(path)!r} is a directory, not a file")
        check_size(size, f"path: {str(path)!r}", limit)
        with open(path, "rb") as fh:
            return fh.read()
    except FileNotFoundError:
        raise
    except OSError as exc:
        raise FileFormatError(f"path: {str(path)!r} cannot be read ({exc.strerror or exc})") from exc


_ZIP_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, NotImplementedError,
               RuntimeError, struct.error, UnicodeDecodeError, OverflowError, IndexError, KeyError,
               TypeError)


def read_npz(source: bytes | Path, where: str, limit: int = MAX_FILE_BYTES) -> dict[str, np.ndarray]:
    """Named arrays of an ``.npz`` archive (never pickle), every member checked before allocation.

    Parameters
    ----------
    source : bytes or Path
        The archive, or its file (read member by member: memory for one member at a time,
        beyond the arrays returned).
    where : str
        The file, used at the start of every message.
    limit : int
        Largest total of array bytes accepted.

    Raises
    ------
    FileFormatError
        Not a zip archive, a bad CRC, a truncated or encrypted member, a duplicate member, a
        member that is not ``.npy``, a malformed array header, or a header whose shape and dtype
        need more (or fewer) bytes than the member holds.
    InputTypeError
        A member holding Python objects (would need pickle, which is refused).
    FileNotFoundError
        If ``source`` is a path that does not exist.
    """
    if isinstance(source, (bytes, bytearray)):
        fh: Any = io.BytesIO(source)
    else:
        fh = _open(Path(source))
    with fh:
        return _read_npz(fh, where, limit)


def _open(path: Path):
    try:
        if path.is_dir():
            raise FileFormatError(f"path: {str(path)!r} is a directory, not a file")
        return open(path, "rb")
    except FileNotFoundError:
        raise
    except OSError as exc:
        raise FileFormatError(f"path: {str(path)!r} cannot be read ({exc.strerror or exc})") from exc


def _read_npz(fh: Any, where: str, limit: int) -> dict[str, np.ndarray]:
    try:
        single = fh.read(6) == b"\x93NUMPY"
        fh.seek(0)
    except OSError as exc:
        raise FileFormatError(f"{where} cannot be read ({exc.strerror or exc})") from exc
    if single:
        raise FileFormatError(f"{where} holds a single .npy array, not an .npz archive of named arrays")
    try:
        zf = zipfile.ZipFile(fh)
        infos = zf.infolist()
    except _ZIP_ERRORS as exc:
        raise FileFormatError(f"{where} is not a readable .npz archive ({type(exc).__name__}: {exc})") from exc
    names = [i.filename for i in infos]
    seen: set[str] = set()
    for n in names:
        if n in seen:
            raise FileFormatError(f"{where}: member {n!r} appears more than once in the archive")
        seen.add(n)
    total = sum(i.file_size for i in infos)
    check_size(total, f"{where}: members", limit)
    out: dict[str, np.ndarray] = {}
    with zf:
        for info in infos:
            if not info.filename.endswith(".npy"):
                raise FileFormatError(f"{where}: member {info.filename!r} is not an .npy array")
            key = info.filename[:-4]
            mwhere = f"{where}: key {key!r}"
            try:
                raw = zf.read(info)
            except _ZIP_ERRORS as exc:
                raise FileFormatError(f"{mwhere}: the archive member cannot be read "
                                      f"({type(exc).__name__}: {exc})") from exc
            out[key] = _npy_from_bytes(raw, mwhere)
    return out


def _npy_from_bytes(raw: bytes, where: str) -> np.ndarray:
    fmt = np.lib.format
    fh = io.BytesIO(raw)
    try:
        version = fmt.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, fortran, dtype = fmt.read_array_header_2_0(fh)
        else:
            shape, fortran, dtype = fmt._read_array_header(fh, version)  # type: ignore[attr-defined]  # (3, 0): utf-8 names; private
    except (ValueError, TypeError, SyntaxError, KeyError, OverflowError, struct.error, UnicodeDecodeError,
            MemoryError, RecursionError) as exc:
        raise FileFormatError(f"{where}: malformed .npy array header ({type(exc).__name__}: {exc})") from exc
    if dtype.hasobject:
        raise InputTypeError(f"{where} holds Python objects (needs pickle, which is refused); "
                             "store numeric arrays and strings only")
    count = 1
    for n in shape:
        count *= int(n)
    need = count * dtype.itemsize
    have = len(raw) - fh.tell()
    if need != have:
        raise FileFormatError(f"{where}: the array header declares shape {tuple(shape)} of {dtype} "
                              f"({need:,} bytes) but the member holds {have:,} bytes")
    arr = np.frombuffer(raw, dtype=dtype, count=count, offset=fh.tell())
    if fortran:
        arr = arr.reshape(tuple(shape)[::-1]).transpose()
    else:
        arr = arr.reshape(shape)
    return arr.copy()


# ------------------------------------------------------------------------------------------
# MATLAB level 5: a checked pre-parse
# ------------------------------------------------------------------------------------------

_MI_SIZE = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 9: 8, 12: 8, 13: 8, 16: 1, 17: 2, 18: 4}
_MI_MATRIX, _MI_COMPRESSED = 14, 15
_MX_NUMERIC = {6, 7, 8, 9, 10, 11, 12, 13, 14, 15}
_MX_CELL, _MX_STRUCT, _MX_OBJECT, _MX_CHAR, _MX_SPARSE = 1, 2, 3, 4, 5
_MX_NAMES = {16: "function handle", 17: "opaque (MATLAB object, string or table)", _MX_OBJECT: "object",
             _MX_SPARSE: "sparse matrix"}
_MAX_MAT_DEPTH = 32


class _MatError(Exception):
    pass


class _Mat5:
    """Walks every data element of a MAT level-5 file, checking tags, sizes and nesting."""

    def __init__(self, data: bytes, where: str, limit: int) -> None:
        self.where, self.limit = where, limit
        self.inflated = 0
        if len(data) < 128:
            raise _MatError(f"shorter ({len(data)} bytes) than the 128-byte MAT-file header")
        endian = data[126:128]
        if endian == b"IM":
            self.e = "<"
        elif endian == b"MI":
            self.e = ">"
        else:
            raise _MatError(f"bad MAT-file header (byte-order mark {endian!r}, expected b'IM' or b'MI')")
        version = struct.unpack(self.e + "H", data[124:126])[0]
        if version != 0x0100:
            raise _MatError(f"bad MAT-file header (version 0x{version:04x}, expected 0x0100)")
        self.names: list[str] = []
        self.compressed = False

    def tag(self, buf: bytes, pos: int, end: int) -> tuple[int, int, int, int]:
        """(type, nbytes, data start, next element position) of the element at ``pos``."""
        if pos + 8 > end:
            raise _MatError(f"truncated data element tag at byte {pos}")
        first, second = struct.unpack(self.e + "II", buf[pos:pos + 8])
        if first >> 16:  # small data element: type and size in the first word, data in the second
            mtype, nbytes = first & 0xFFFF, first >> 16
            if nbytes > 4:
                raise _MatError(f"small data element at byte {pos} claims {nbytes} bytes (at most 4)")
            return mtype, nbytes, pos + 4, pos + 8
        mtype, nbytes = first, second
        nxt = pos + 8 + nbytes
        if nxt > end:
            raise _MatError(f"data element at byte {pos} claims {nbytes:,} bytes, only {end - pos - 8:,} remain")
        return mtype, nbytes, pos + 8, pos + 8 + nbytes + (-nbytes % 8)

    def walk(self, data: bytes) -> bytes:
        """Check every variable; returns the file with every compressed element inflated."""
        parts: list[bytes | memoryview] = [data[:128]]
        pos, end = 128, len(data)
        while pos < end:
            if end - pos < 8 and not any(data[pos:end]):
                break  # trailing padding
            mtype, nbytes, start, _ = self.tag(data, pos, end)
            if nbytes == 0:
                raise _MatError(f"empty top-level data element at byte {pos}")
            nxt = start + nbytes
            if mtype == _MI_COMPRESSED:
                self.compressed = True
                buf = self.inflate(data[start:nxt], pos)
                stop = self.variable(buf, 0, len(buf), top=True)
                parts.append(buf[:stop])
            elif mtype == _MI_MATRIX:
                self.variable(data, pos, nxt, top=True)
                parts.append(memoryview(data)[pos:nxt])
            else:
                raise _MatError(f"top-level data element at byte {pos} has type {mtype}, expected a matrix")
            pos = nxt
        if not self.compressed:
            return data  # nothing inflated: the file as it is (no copy)
        return b"".join(parts)

    def inflate(self, comp: bytes, pos: int) -> bytes:
        d = zlib.decompressobj()
        try:
            out = d.decompress(comp, self.limit - self.inflated + 1)
        except zlib.error as exc:
            raise _MatError(f"compressed element at byte {pos} cannot be inflated ({exc})") from exc
        self.inflated += len(out)
        if self.inflated > self.limit:
            raise _MatError(f"compressed elements inflate to more than the limit of {self.limit:,} bytes")
        return out

    def variable(self, buf: bytes, pos: int, end: int, top: bool = False, depth: int = 0) -> int:
        """Check the miMATRIX element at ``pos``; returns the position after it."""
        if depth > _MAX_MAT_DEPTH:
            raise _MatError(f"cells/structs nested more than {_MAX_MAT_DEPTH} deep")
        mtype, nbytes, start, nxt = self.tag(buf, pos, end)
        if mtype != _MI_MATRIX:
            raise _MatError(f"element at byte {pos} has type {mtype}, expected a matrix (14)")
        if nbytes == 0:
            if top:
                raise _MatError(f"empty variable at byte {pos}")
            return nxt
        stop = start + nbytes
        # array flags
        t, n, s, p = self.tag(buf, start, stop)
        if t != 6 or n != 8:
            raise _MatError(f"array flags at byte {start}: expected 8 bytes of uint32, got type {t}, {n} bytes")
        flags = struct.unpack(self.e + "I", buf[s:s + 4])[0]
        cls, complex_ = flags & 0xFF, bool(flags & 0x800)
        # dimensions
        t, n, s, p = self.tag(buf, p, stop)
        if t != 5 or n % 4 or n < 8:
            raise _MatError(f"dimensions at byte {s - 8}: expected at least two int32, got type {t}, {n} bytes")
        dims = struct.unpack(f"{self.e}{n // 4}i", buf[s:s + n])
        if min(dims) < 0:
            raise _MatError(f"negative dimension in {dims}")
        count = 1
        for k in dims:
            count *= k
        # name
        t, n, s, p = self.tag(buf, p, stop)
        if t not in (1, 2):
            raise _MatError(f"array name at byte {s - 8}: expected int8 characters, got type {t}")
        name = buf[s:s + n].decode("latin1")
        if top and name:  # (MATLAB's unnamed function workspace is read by scipy as __function_workspace__)
            if name in self.names:
                raise _MatError(f"variable {name!r} appears more than once")
            self.names.append(name)
        label = f"variable {name!r}" if name else f"element at byte {pos}"
        if cls in _MX_NUMERIC:
            for part in ("real", "imaginary")[: 1 + complex_]:
                t, n, s, p = self.tag(buf, p, stop)
                if t not in _MI_SIZE or t >= 16:
                    raise _MatError(f"{label}: {part} part has data type {t}, expected a numeric type")
                if n != count * _MI_SIZE[t]:
                    raise _MatError(f"{label}: {part} part holds {n:,} bytes, dimensions {dims} need "
                                    f"{count * _MI_SIZE[t]:,}")
            check_size(count * 16, f"{self.where}: {label}", self.limit)
        elif cls == _MX_CHAR:
            t, n, s, p = self.tag(buf, p, stop)
            if t not in (1, 2, 4, 16, 17, 18):
                raise _MatError(f"{label}: character data has data type {t}")
            if t == 16:
                try:
                    chars = len(buf[s:s + n].decode("utf-8"))
                except UnicodeDecodeError as exc:
                    raise _MatError(f"{label}: character data is not UTF-8 ({exc.reason})") from exc
            else:
                chars, rem = divmod(n, _MI_SIZE[t])
                if rem:
                    raise _MatError(f"{label}: {n} bytes of character data do not divide into characters")
            if chars != count:
                raise _MatError(f"{label}: holds {chars} characters, dimensions {dims} need {count}")
        elif cls == _MX_CELL:
            for _ in range(count):
                p = self.variable(buf, p, stop, depth=depth + 1)
        elif cls == _MX_STRUCT:
            t, n, s, p = self.tag(buf, p, stop)
            if t != 5 or n != 4:
                raise _MatError(f"{label}: struct field-name length is not one int32")
            width = struct.unpack(self.e + "i", buf[s:s + 4])[0]
            t, n, s, p = self.tag(buf, p, stop)
            if t not in (1, 2):
                raise _MatError(f"{label}: struct field names are not int8 characters")
            if n and (width <= 0 or n % width):
                raise _MatError(f"{label}: struct field names of {n} bytes do not divide into width {width}")
            n_fields = n // width if n else 0
            for _ in range(count * n_fields):
                p = self.variable(buf, p, stop, depth=depth + 1)
        elif cls in _MX_NAMES:
            raise _MatError(f"{label} is a MATLAB {_MX_NAMES[cls]}, which is not supported")
        else:
            raise _MatError(f"{label} has unknown array class {cls}")
        if p > stop:
            raise _MatError(f"{label}: contents run past the end of its element")
        return nxt


def check_mat5(data: bytes, where: str, limit: int = MAX_FILE_BYTES) -> bytes:
    """Checked pre-parse of a MATLAB level-5 (v6/v7) file; returns it with compression undone.

    Every data element's tag must fit inside its parent, numeric and character data must hold
    exactly the bytes their dimensions need, compressed elements are inflated with a size limit,
    variable names must be unique, and classes scipy cannot turn into plain arrays (objects,
    sparse, function handles, opaque MATLAB classes) are refused — so that the bytes handed to
    ``scipy.io.loadmat`` afterwards are consistent.  The returned file holds the same variables
    uncompressed (each inflated once, here; scipy then reads plain elements).

    Raises
    ------
    FileFormatError
        Naming ``where`` and the variable or byte offset at fault.
    """
    try:
        return _Mat5(data, where, limit).walk(data)
    except _MatError as exc:
        raise FileFormatError(f"{where} is not a readable MATLAB .mat file ({exc})") from exc
    except struct.error as exc:  # defensive: every unpack is bounds-checked above
        raise FileFormatError(f"{where} is not a readable MATLAB .mat file (truncated: {exc})") from exc


# ------------------------------------------------------------------------------------------
# writing
# ------------------------------------------------------------------------------------------


def atomic_write(path: Path, write: Callable[[Any], None], what: str = "path") -> None:
    """Write through ``write(fh)`` into a temporary file beside ``path``, then rename it.

    Never leaves a half-written file.  An ``OSError`` (folder missing, not writable, ``path``
    a directory, disk full) becomes an :class:`~gpff_opt.errors.OutputError` naming ``what``
    and the file.
    """
    p = Path(path)
    # opened with "xb" rather than mkstemp so that the file gets the usual umask permissions
    tmp = p.parent / f".{p.name}.{os.getpid()}.{uuid.uuid4().hex}.tmp"
    try:
        with open(tmp, "xb") as fh:
            write(fh)
        os.replace(tmp, p)
    except OSError as exc:
        _remove_quietly(tmp)
        raise OutputError(f"{what}: cannot write {str(p)!r} ({exc.strerror or exc})") from exc
    except BaseException:
        _remove_quietly(tmp)
        raise


def _remove_quietly(p: Path) -> None:
    try:
        if os.path.exists(p):
            os.remove(p)
    except OSError:
        pass
