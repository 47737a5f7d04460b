"""Seeded byte-mutation fuzzing of every loader of gpff_opt.io / gpff_opt.feedforward.

Each loader (trial ``.npz``, trial ``.mat``, feedforward-model ``.json`` and ``.npz``) reads
files made from one valid file (written by gpff_opt with its checksum) by a list of byte
mutations drawn by hypothesis (derandomised, so every run draws the same corpus): set a byte,
flip a bit, overwrite four bytes, truncate, delete, insert or duplicate a span.  Every outcome
must be either a named gpff_opt error (a :class:`~gpff_opt.errors.GpffError`) or a load equal
to the original bit for bit — never another exception, a hang, a crash of the process or a
changed value.  200 mutations per file kind run by default, 1,000 more in the ``slow`` tests.

The reference of "unchanged" is the original object (records / model predictions) compared
bit for bit; the mutations are independent of the code under test.
"""

from __future__ import annotations

import collections
import io
import json
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from gpff_opt.errors import GpffError
from gpff_opt.feedforward import PositionDependentFeedforward
from gpff_opt.fileformat import json_digest
from gpff_opt.io import load_trials, save_trials
from gpff_opt.plant.trial import TrialRecord

HERE = Path(__file__).parent
OUTCOMES: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)

#: one mutation: (kind, relative position, value); kinds 0-6 as in _mutate
MUTATION = st.tuples(st.integers(0, 6), st.floats(0.0, 1.0, exclude_max=True), st.integers(0, 2**32 - 1))
MUTATIONS = st.lists(MUTATION, min_size=1, max_size=4)


def _mutate(data: bytes, muts) -> bytes:
    b = bytearray(data)
    for kind, rel, val in muts:
        if not b:
            break
        pos = int(rel * len(b))
        if kind == 0:
            b[pos] = val & 0xFF
        elif kind == 1:
            b[pos] ^= 1 << (val % 8)
        elif kind == 2:
            b[pos:pos + 4] = val.to_bytes(4, "little")
        elif kind == 3:
            del b[pos:]
        elif kind == 4:
            del b[pos:pos + 1 + val % 64]
        elif kind == 5:
            b[pos:pos] = val.to_bytes(4, "little")[: 1 + val % 4]
        else:
            span = bytes(b[pos:pos + 1 + val % 64])
            b[pos:pos] = span
    return bytes(b)


def _settings(n):
    return settings(max_examples=n, derandomize=True, deadline=None, database=None,
                    suppress_health_check=list(HealthCheck))


# ------------------------------------------------------------------------------------------
# the valid originals
# ------------------------------------------------------------------------------------------


def _records():
    rng = np.random.default_rng(7)
    recs = []
    for i in range(3):
        n = 7
        recs.append(TrialRecord(position=rng.random(2), Ts=1e-4, r=rng.standard_normal((n, 2)) * 1e-3,
                                f=rng.standard_normal((n, 1)), e=rng.standard_normal((n, 2)) * 1e-6,
                                u=rng.standard_normal((n, 1)), theta=rng.standard_normal(3), repeat=i,
                                meta={"k": i, "a": rng.random(2)}))
    return recs


def _same_records(a, b) -> bool:
    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        for name in ("position", "r", "f", "e", "u", "y", "theta"):
            p, q = getattr(x, name), getattr(y, name)
            if (p is None) != (q is None):
                return False
            if p is not None and (p.shape != q.shape or p.tobytes() != q.tobytes()):
                return False
        if np.float64(x.Ts).tobytes() != np.float64(y.Ts).tobytes() or x.repeat != y.repeat:
            return False
        if json.dumps({k: np.asarray(v).tolist() for k, v in x.meta.items()}) != \
                json.dumps({k: np.asarray(v).tolist() for k, v in y.meta.items()}):
            return False
    return True


@pytest.fixture(scope="module")
def originals(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    recs = _records()
    files = {}
    for kind, (suffix, layout, compress) in {"trial_npz": (".npz", "per-trial", False),
                                             "trial_npz_stacked_deflate": (".npz", "stacked", True),
                                             "trial_mat": (".mat", "per-trial", False),
                                             "trial_mat_compressed": (".mat", "stacked", True)}.items():
        p = d / f"{kind}{suffix}"
        save_trials(p, recs, {"machine": "fuzz"}, layout=layout, compress=compress)
        files[kind] = _fixed_bytes(p.read_bytes(), suffix)
    model = _model()
    for suffix in (".json", ".npz"):
        p = d / f"model{suffix}"
        model.save(p)
        files[f"model{suffix}"] = _fixed_bytes(p.read_bytes(), suffix)
    probe = np.linspace(-0.04, 0.04, 9)
    return {"dir": d, "files": files, "records": recs, "model": model, "probe": probe,
            "prediction": model.predict(probe)}


def _fixed_bytes(data: bytes, suffix: str) -> bytes:
    """The same file without what changes from run to run (zip member times, the MAT header's
    creation date, the fit's wall time in a model), so that the corpus is the same every run."""
    if suffix == ".mat":
        return b"MATLAB 5.0 MAT-file, fixed header for the fuzz corpus".ljust(116) + data[116:]
    if suffix == ".json":
        doc = json.loads(data)
        for g in doc["gps"]:
            g["fit_result"]["seconds"] = 0.0
        doc["sha256"] = json_digest(doc)
        return json.dumps(doc).encode()
    src = zipfile.ZipFile(io.BytesIO(data))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        for info in src.infolist():
            body = src.read(info)
            if info.filename == "model_json.npy":  # the model's JSON text, as above
                text = str(np.load(io.BytesIO(body)))
                buf = io.BytesIO()
                np.save(buf, np.array(_fixed_bytes(text.encode(), ".json").decode()))
                body = buf.getvalue()
            z.writestr(zipfile.ZipInfo(info.filename, date_time=(1980, 1, 1, 0, 0, 0)), body,
                       compress_type=info.compress_type)
    return out.getvalue()


def _model():
    rng = np.random.default_rng(1)
    from gpff_opt.reference.basis import acceleration, velocity

    rho = np.repeat(np.linspace(-0.03, 0.03, 5), 2)
    Y = np.column_stack([10 + 20 * rho, 2 + 0.05 * np.sin(100 * rho)]) + 1e-3 * rng.standard_normal((10, 2))
    return PositionDependentFeedforward(velocity(0) + acceleration(0), n_restarts=1).fit(rho, Y)


# ------------------------------------------------------------------------------------------
# one fuzz step per file kind
# ------------------------------------------------------------------------------------------


def _fuzz_trials(orig, kind, muts, counter):
    suffix = ".npz" if "npz" in kind else ".mat"
    p = orig["dir"] / f"mutant{suffix}"
    p.write_bytes(_mutate(orig["files"][kind], muts))
    try:
        ts = load_trials(p)
    except GpffError as exc:
        counter[type(exc).__name__] += 1
        assert str(p) in str(exc), str(exc)  # the message names the file
        return
    assert _same_records(orig["records"], ts.records), f"mutation {muts} changed the loaded trials"
    counter["valid load (unchanged)"] += 1


def _fuzz_model(orig, kind, muts, counter):
    suffix = Path(kind).suffix
    p = orig["dir"] / f"mutant{suffix}"
    p.write_bytes(_mutate(orig["files"][kind], muts))
    try:
        m = PositionDependentFeedforward.load(p)
    except GpffError as exc:
        counter[type(exc).__name__] += 1
        assert str(p) in str(exc), str(exc)
        return
    mean, std = m.predict(orig["probe"])
    m0, s0 = orig["prediction"]
    assert mean.tobytes() == m0.tobytes() and std.tobytes() == s0.tobytes(), f"mutation {muts} changed the model"
    counter["valid load (unchanged)"] += 1


def _check_counter(counter, n):
    assert sum(counter.values()) >= n
    assert set(counter) - {"valid load (unchanged)"}, "no mutation was detected at all"


def _make_test(kind, n, step):
    @_settings(n)
    @given(muts=MUTATIONS)
    def run(orig, muts):
        step(orig, kind, muts, OUTCOMES[f"{kind} x{n}"])

    return run


@pytest.mark.parametrize("kind", ["trial_npz", "trial_npz_stacked_deflate"])
def test_fuzz_trial_npz(originals, kind):
    _make_test(kind, 100, _fuzz_trials)(originals)
    _check_counter(OUTCOMES[f"{kind} x100"], 100)


@pytest.mark.parametrize("kind", ["trial_mat", "trial_mat_compressed"])
def test_fuzz_trial_mat(originals, kind):
    _make_test(kind, 100, _fuzz_trials)(originals)
    _check_counter(OUTCOMES[f"{kind} x100"], 100)


@pytest.mark.parametrize("kind", ["model.json", "model.npz"])
def test_fuzz_feedforward_model(originals, kind):
    _make_test(kind, 200, _fuzz_model)(originals)
    _check_counter(OUTCOMES[f"{kind} x200"], 200)


@pytest.mark.slow
@pytest.mark.parametrize("kind,step", [("trial_npz", _fuzz_trials), ("trial_npz_stacked_deflate", _fuzz_trials),
                                       ("trial_mat", _fuzz_trials), ("trial_mat_compressed", _fuzz_trials),
                                       ("model.json", _fuzz_model), ("model.npz", _fuzz_model)])
def test_fuzz_slow(originals, kind, step):
    """1,000 mutations per file (2,000 per trial file kind: two originals each)."""
    _make_test(kind, 1000, step)(originals)
    _check_counter(OUTCOMES[f"{kind} x1000"], 1000)


def test_fuzz_outcomes_report(capsys):
    """Prints the outcome counts of the fuzz tests that ran before it in this session (-s shows them)."""
    with capsys.disabled():
        for key, c in sorted(OUTCOMES.items()):
            print(f"\nfuzz {key}: {dict(c)}")


# ------------------------------------------------------------------------------------------
# the .mat inputs that crash scipy.io.loadmat
# ------------------------------------------------------------------------------------------

CRASH_SEEDS = (62, 2094, 4122, 6018, 8044)


def _crash_file(base: bytes, seed: int) -> bytes:
    """The mutation of the issue's reproduction: 1–5 byte edits drawn from numpy's seeded generator."""
    data = bytearray(base)
    r = np.random.default_rng(seed)
    for _ in range(r.integers(1, 6)):
        kind = r.integers(0, 3)
        pos = int(r.integers(0, len(data)))
        if kind == 0:
            data[pos] = int(r.integers(0, 256))
        elif kind == 1:
            data[pos] ^= 1 << int(r.integers(0, 8))
        else:
            data[pos:pos + 4] = int(r.integers(0, 2**32)).to_bytes(4, "little")
    return bytes(data)


def _crash_base(tmp_path) -> bytes:
    """The file of the issue's reproduction: three trials as the previous release wrote them
    (format gpff-trials-1, no digest; same variables in the same order), via scipy.io.savemat."""
    import scipy.io

    rng = np.random.default_rng(0)
    d = {"format": np.array("gpff-trials-1"), "n_trials": np.array(3, dtype=np.int64),
         "metadata_json": np.array('{"m": "x"}')}
    for i in range(3):
        d.update({f"trial{i}_position": rng.random(2), f"trial{i}_Ts": np.array(1e-4),
                  f"trial{i}_r": rng.standard_normal((7, 2)), f"trial{i}_f": rng.standard_normal((7, 1)),
                  f"trial{i}_e": rng.standard_normal((7, 2)), f"trial{i}_repeat": np.array(0, dtype=np.int64),
                  f"trial{i}_meta_json": np.array('{"a": 1}')})
    p = tmp_path / "base.mat"
    scipy.io.savemat(p, d, format="5", do_compression=False, oned_as="row")
    return p.read_bytes()


def test_mat_files_that_crash_scipy_are_named_errors(tmp_path):
    """Mutated trial .mat files on which scipy.io.loadmat kills the process (segmentation fault,
    scipy 1.17.1) are refused by the checked pre-parse with a named error; the process survives."""
    base = _crash_base(tmp_path)
    crashed = 0
    for seed in CRASH_SEEDS:
        p = tmp_path / f"crash{seed}.mat"
        p.write_bytes(_crash_file(base, seed))
        # scipy alone, in a child process: does it crash on this file?
        code = textwrap.dedent(f"""
            import warnings, scipy.io
            warnings.simplefilter("ignore")
            try:
                scipy.io.loadmat({str(p)!r})
            except Exception:
                pass
        """)
        res = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=120)
        crashed += res.returncode < 0
        with pytest.raises(GpffError, match=str(p)):
            load_trials(p)
    print(f"\nscipy.io.loadmat crashed the process on {crashed} of {len(CRASH_SEEDS)} files")
