"""Tests of gpff_opt.io (trial data files, format "gpff-trials-1").

Round trips are checked bit for bit (the float64 bit patterns, not just values); files in the
MATLAB shapes (row/column vectors, (1, 1) scalars, doubles for integers, dropped trailing
singleton dimensions) are written directly with ``scipy.io.savemat`` / ``numpy.savez`` as an
independent writer; every validation error is provoked on purpose and its message checked for
the file, the key, the trial index and (for NaN) the first bad sample.
"""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path

import numpy as np
import pytest
import scipy.io as sio
from hypothesis import HealthCheck, given, settings, strategies as st

from gpff_opt.errors import InputError, InputTypeError, NonFiniteError, ShapeError
from gpff_opt.io import FORMAT_TAG, FORMAT_TAG_V1, TrialSet, load_trials, save_trials
from gpff_opt.plant.trial import TrialRecord

SUFFIXES = (".npz", ".mat")
LAYOUTS = ("per-trial", "stacked")


# ------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------


def _records(seed=0, n_trials=3, N=(7, 7, 7), n_out=2, n_in=1, n_pos=2, Ts=1e-4, optional=True):
    rng = np.random.default_rng(seed)
    recs = []
    for i in range(n_trials):
        n = N[i]
        kw = {}
        if optional:
            kw = dict(u=rng.standard_normal((n, n_in)), y=rng.standard_normal((n, n_out)) * 1e-3,
                      theta=rng.standard_normal(4) * np.array([1e-9, 1.0, 10.0, 1e3]),
                      meta={"simulator": "test", "noise_std": rng.random(n_out), "k": i,
                            "nested": {"ok": True, "list": [1, 2.5, None, "µm"]}})
        recs.append(TrialRecord(position=rng.random(n_pos), Ts=Ts, r=rng.standard_normal((n, n_out)) * 1e-3,
                                f=rng.standard_normal((n, n_in)) * 10.0,
                                e=rng.standard_normal((n, n_out)) * 1e-6, repeat=i % 2, **kw))
    return recs


def _bits_equal(a, b):
    """Same shape, dtype float64 and identical bit patterns."""
    a, b = np.asarray(a), np.asarray(b)
    return (a.shape == b.shape and a.dtype == b.dtype == np.float64
            and np.array_equal(a.view(np.uint64), b.view(np.uint64)))


def _same_meta(a, b):
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same_meta(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return isinstance(b, list) and len(a) == len(b) and all(_same_meta(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return (isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape
                and a.tobytes() == b.tobytes())
    return type(a) is type(b) and a == b


def _assert_same_records(saved, loaded):
    assert len(saved) == len(loaded)
    for a, b in zip(saved, loaded):
        for name in ("position", "r", "f", "e"):
            assert _bits_equal(getattr(a, name), getattr(b, name)), name
        for name in ("u", "y", "theta"):
            x, y = getattr(a, name), getattr(b, name)
            assert (x is None and y is None) or _bits_equal(x, y), name
        assert isinstance(b.Ts, float) and np.float64(a.Ts).tobytes() == np.float64(b.Ts).tobytes()
        assert type(b.repeat) is int and a.repeat == b.repeat
        assert _same_meta(a.meta, b.meta)


def _raw_per_trial(recs, metadata="{}"):
    """An independent writer of the per-trial layout (plain dict of arrays)."""
    d = {"format": FORMAT_TAG_V1, "n_trials": len(recs), "metadata_json": metadata}
    for i, rec in enumerate(recs):
        d.update({f"trial{i}_position": rec.position, f"trial{i}_Ts": rec.Ts, f"trial{i}_r": rec.r,
                  f"trial{i}_f": rec.f, f"trial{i}_e": rec.e})
    return d


def _write(path, d):
    path = Path(path)
    if path.suffix == ".npz":
        np.savez(path, **{k: np.asarray(v) for k, v in d.items()})
    else:
        sio.savemat(path, d)
    return path


# ------------------------------------------------------------------------------------------
# round trips
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", SUFFIXES)
@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_round_trip_bit_identical(tmp_path, suffix, layout, seed):
    recs = _records(seed)
    meta = {"machine": "wire bonder 3", "date": "2024-05-01", "gains": np.array([1.5, 2.25e-7]),
            "counts": np.arange(4, dtype=np.int64), "flags": np.array([True, False]), "tol": 1e-9}
    path = tmp_path / f"trials{suffix}"
    save_trials(path, recs, meta, layout=layout)
    ts = load_trials(path)
    assert isinstance(ts, TrialSet)
    _assert_same_records(recs, ts.records)
    assert _same_meta(meta, ts.metadata)
    # the written file uses the documented keys
    keys = set(np.load(path).files) if suffix == ".npz" else set(sio.loadmat(path))
    if layout == "per-trial":
        assert {"format", "n_trials", "metadata_json", "trial0_position", "trial0_Ts", "trial2_e"} <= keys
    else:
        assert {"position", "Ts", "r", "f", "e", "u", "y", "repeat", "theta"} <= keys


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_round_trip_different_lengths_and_no_optional_fields(tmp_path, suffix):
    recs = _records(5, N=(1, 4, 9), n_out=1, n_in=3, n_pos=1, optional=False)
    path = tmp_path / f"t{suffix}"
    save_trials(path, recs)
    ts = load_trials(path)
    _assert_same_records(recs, ts.records)
    assert ts[0].r.shape == (1, 1) and ts[2].r.shape == (9, 1)  # one channel stays (N, 1)
    assert ts[1].u is None and ts[1].theta is None and ts[1].meta == {} and ts.metadata == {}
    with pytest.raises(ShapeError, match=r"records\[1\].*per-trial"):
        save_trials(tmp_path / f"s{suffix}", recs, layout="stacked")


finite = st.floats(allow_nan=False, allow_infinity=False, allow_subnormal=True, width=64)


@st.composite
def trial_sets(draw):
    n_trials = draw(st.integers(1, 3))
    N, n_out, n_in, n_pos = (draw(st.integers(1, 4)) for _ in range(4))
    with_opt = draw(st.booleans())
    n_theta = draw(st.integers(0, 3))

    def arr(shape):
        return np.array(draw(st.lists(finite, min_size=int(np.prod(shape)), max_size=int(np.prod(shape)))),
                        dtype=float).reshape(shape)

    Ts = draw(st.floats(1e-7, 1.0))
    recs = []
    for i in range(n_trials):
        kw = dict(u=arr((N, n_in)), y=arr((N, n_out)), theta=arr((n_theta,))) if with_opt else {}
        recs.append(TrialRecord(position=arr((n_pos,)), Ts=Ts, r=arr((N, n_out)), f=arr((N, n_in)),
                                e=arr((N, n_out)), repeat=draw(st.integers(0, 10**6)), **kw))
    return recs


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(recs=trial_sets(), suffix=st.sampled_from(SUFFIXES), layout=st.sampled_from(LAYOUTS))
def test_round_trip_property(recs, suffix, layout):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"x{suffix}"
        save_trials(path, recs, layout=layout)
        _assert_same_records(recs, load_trials(path).records)


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_stacked_round_trip_with_slightly_different_Ts(tmp_path, suffix):
    recs = _records(3, optional=False)
    recs[1] = recs[1].with_(Ts=1e-4 * (1 + 1e-12))  # within the 1e-9 tolerance, different bits
    path = tmp_path / f"t{suffix}"
    save_trials(path, recs, layout="stacked")
    _assert_same_records(recs, load_trials(path).records)


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_save_replaces_file_and_leaves_no_temporary(tmp_path, suffix):
    path = tmp_path / f"t{suffix}"
    save_trials(path, _records(0))
    save_trials(path, _records(1, n_trials=1, N=(3,)), compress=True)
    assert load_trials(path).n_trials == 1
    assert sorted(os.listdir(tmp_path)) == [path.name]


# ------------------------------------------------------------------------------------------
# files written by MATLAB-like tools
# ------------------------------------------------------------------------------------------


def test_matlab_per_trial_shapes(tmp_path):
    """Column vectors, (1, 1) scalars, doubles for integers, (N, 1) signals."""
    rng = np.random.default_rng(7)
    N = 6
    r, f, e = rng.random((N, 1)), rng.random((N, 2)), rng.random((N, 1))
    d = {"format": FORMAT_TAG_V1, "n_trials": 1.0, "metadata_json": '{"operator": "jv"}',
         "trial0_position": np.array([[0.25], [0.5]]), "trial0_Ts": np.array([[1e-3]]),
         "trial0_r": r, "trial0_f": f, "trial0_e": e, "trial0_repeat": 3.0,
         "trial0_theta": np.array([[1.0], [2.0], [3.0]])}
    path = _write(tmp_path / "m.mat", d)
    ts = load_trials(path, expected_Ts=1e-3, n_outputs=1, n_inputs=2)
    rec = ts[0]
    assert _bits_equal(rec.position, np.array([0.25, 0.5]))
    assert rec.Ts == 1e-3 and rec.repeat == 3 and ts.metadata == {"operator": "jv"}
    assert _bits_equal(rec.r, r) and _bits_equal(rec.f, f) and _bits_equal(rec.e, e)
    assert _bits_equal(rec.theta, np.array([1.0, 2.0, 3.0]))


def test_matlab_stacked_single_channel(tmp_path):
    """MATLAB's zeros(n_trials, N, 1) is stored as (n_trials, N); vectors as rows."""
    rng = np.random.default_rng(8)
    n, N = 4, 5
    r, f, e = rng.random((n, N)), rng.random((n, N)), rng.random((n, N))
    d = {"position": np.array([[0.1, 0.2, 0.3, 0.4]]), "Ts": 2e-4, "r": r, "f": f, "e": e,
         "repeat": np.array([[0.0, 1.0, 0.0, 1.0]]), "theta": rng.random((n, 2))}
    path = _write(tmp_path / "s.mat", d)
    ts = load_trials(path)
    assert ts.n_trials == n and ts.Ts == 2e-4
    np.testing.assert_array_equal(ts.positions, [[0.1], [0.2], [0.3], [0.4]])
    np.testing.assert_array_equal(ts.repeats, [0, 1, 0, 1])
    for i, rec in enumerate(ts):
        assert rec.r.shape == (N, 1)
        assert _bits_equal(rec.r[:, 0], r[i]) and _bits_equal(rec.f[:, 0], f[i]) and _bits_equal(rec.e[:, 0], e[i])
        assert _bits_equal(rec.theta, d["theta"][i])


def test_npz_by_hand_one_dimensional_signals(tmp_path):
    d = {"format": FORMAT_TAG_V1, "n_trials": 1, "trial0_position": 0.3, "trial0_Ts": 1e-4,
         "trial0_r": np.arange(5.0), "trial0_f": np.ones(5), "trial0_e": np.zeros(5)}
    ts = load_trials(_write(tmp_path / "h.npz", d))
    assert ts[0].r.shape == (5, 1) and ts[0].position.shape == (1,) and ts[0].repeat == 0
    assert ts.metadata == {}


def test_stacked_npz_per_trial_Ts_vector(tmp_path):
    recs = _records(4, optional=False)
    d = {"position": np.vstack([r.position for r in recs]), "Ts": np.full(3, 1e-4),
         "r": np.stack([r.r for r in recs]), "f": np.stack([r.f for r in recs]),
         "e": np.stack([r.e for r in recs])}
    ts = load_trials(_write(tmp_path / "v.npz", d))
    _assert_same_records([r.with_(repeat=0) for r in recs], ts.records)


# ------------------------------------------------------------------------------------------
# TrialSet
# ------------------------------------------------------------------------------------------


def test_trial_set_properties_and_grouping():
    base = _records(0, n_trials=1, n_pos=1, optional=False)[0]
    pos = [0.1, 0.2, 0.1 + 1e-12, 0.2, -1e-12, 0.0]
    recs = [base.with_(position=[p], repeat=k) for k, p in enumerate(pos)]
    ts = TrialSet(recs, {"a": 1})
    assert ts.n_trials == len(ts) == 6 and ts.Ts == base.Ts and ts.n_outputs == 2 and ts.n_inputs == 1
    np.testing.assert_array_equal(ts.positions, np.array(pos)[:, None])
    np.testing.assert_array_equal(ts.repeats, np.arange(6))
    groups = ts.group_by_position(decimals=9)
    assert list(groups) == [(0.1,), (0.2,), (0.0,)]  # order of first appearance
    assert [[r.repeat for r in g] for g in groups.values()] == [[0, 2], [1, 3], [4, 5]]
    assert str(list(groups)[2]) == "(0.0,)"  # −0.0 normalised
    fine = ts.group_by_position(decimals=13)
    assert len(fine) == 5  # 0.1 and 0.1 + 1e-12 now apart; −1e-12 apart from 0
    assert [r.repeat for r in ts] == list(range(6)) and ts[3].repeat == 3


def test_trial_set_validation():
    recs = _records(0, optional=False)
    with pytest.raises(InputError, match="records"):
        TrialSet([])
    with pytest.raises(InputTypeError, match=r"records\[1\]"):
        TrialSet([recs[0], "trial"])
    with pytest.raises(InputTypeError, match="single TrialRecord"):
        TrialSet(recs[0])
    with pytest.raises(InputError, match=r"records\[2\]\.Ts"):
        TrialSet([recs[0], recs[1], recs[2].with_(Ts=2e-4)])
    with pytest.raises(ShapeError, match=r"records\[1\]\.position"):
        TrialSet([recs[0], recs[1].with_(position=[0.0, 0.0, 0.0])])
    with pytest.raises(ShapeError, match=r"records\[1\]\.f"):
        TrialSet([recs[0], recs[1].with_(f=np.zeros((7, 2)))])
    with pytest.raises(InputTypeError, match="metadata"):
        TrialSet(recs, metadata=[1, 2])
    with pytest.raises(InputTypeError, match="decimals"):
        TrialSet(recs).group_by_position(decimals=1.5)


# ------------------------------------------------------------------------------------------
# validation on load
# ------------------------------------------------------------------------------------------


@pytest.fixture(params=SUFFIXES)
def suffix(request):
    return request.param


def _per_trial_file(tmp_path, suffix, edit=None, n_trials=3):
    d = _raw_per_trial(_records(11, n_trials=n_trials, N=(7,) * n_trials, optional=False))
    if edit:
        edit(d)
    return _write(tmp_path / f"bad{suffix}", d)


def _stacked_dict(n=3, N=7):
    recs = _records(12, n_trials=n, N=(N,) * n, optional=False)
    return {"position": np.vstack([r.position for r in recs]), "Ts": 1e-4,
            "r": np.stack([r.r for r in recs]), "f": np.stack([r.f for r in recs]),
            "e": np.stack([r.e for r in recs])}


def _stacked_file(tmp_path, suffix, edit=None):
    d = _stacked_dict()
    if edit:
        edit(d)
    return _write(tmp_path / f"bad{suffix}", d)


def _raises(exc, path, *patterns, **kw):
    with pytest.raises(exc) as info:
        load_trials(path, **kw)
    msg = str(info.value)
    assert str(path) in msg, msg
    for pat in patterns:
        assert re.search(pat, msg), (pat, msg)
    return msg


def test_missing_keys(tmp_path, suffix):
    p = _per_trial_file(tmp_path, suffix, lambda d: d.pop("trial1_e"))
    _raises(InputError, p, r"trial 1", r"'trial1_e'")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.pop("trial0_Ts"))
    _raises(InputError, p, r"trial 0", r"'trial0_Ts'")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.pop("format"))
    _raises(InputError, p, r"missing key 'format'")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.pop("n_trials"))
    _raises(InputError, p, r"missing key 'n_trials'")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(n_trials=4))
    _raises(InputError, p, r"trial 3", r"missing key 'trial3_position'")
    p = _stacked_file(tmp_path, suffix, lambda d: d.pop("position"))
    _raises(InputError, p, r"missing key 'position'")
    p = _stacked_file(tmp_path, suffix, lambda d: d.pop("Ts"))
    _raises(InputError, p, r"missing key 'Ts'")


def test_wrong_shapes(tmp_path, suffix):
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(trial1_e=np.zeros((7, 3))))
    _raises(ShapeError, p, r"trial 1", r"field 'e'", r"\(7, 2\)")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(trial2_f=np.zeros((6, 1))))
    _raises(ShapeError, p, r"trial 2", r"field 'f'", r"7 samples")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(trial0_position=np.zeros((2, 2))))
    _raises(ShapeError, p, r"trial 0", r"field 'position'")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(trial1_Ts=np.array([1e-4, 1e-4])))
    _raises(ShapeError, p, r"trial 1", r"field 'Ts'", r"scalar")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(trial0_r=np.zeros((7, 2, 2))))
    _raises(ShapeError, p, r"trial 0", r"field 'r'")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(trial1_u=np.zeros((7, 2))))
    _raises(ShapeError, p, r"trial 1", r"field 'u'")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(trial2_position=np.zeros(3)))
    _raises(ShapeError, p, r"trial 2", r"field 'position'", r"trial 0 has 2")
    p = _stacked_file(tmp_path, suffix, lambda d: d.update(position=np.zeros((2, 2))))
    _raises(ShapeError, p, r"'position'", r"n_trials = 3")
    p = _stacked_file(tmp_path, suffix, lambda d: d.update(e=d["e"][:2]))
    _raises(ShapeError, p, r"'e'", r"2 trial")


def test_stacked_lengths_must_agree(tmp_path, suffix):
    p = _stacked_file(tmp_path, suffix, lambda d: d.update(f=d["f"][:, :5]))
    _raises(ShapeError, p, r"'f'", r"N = 5", r"N = 7", r"same length")
    p = _stacked_file(tmp_path, suffix, lambda d: d.update(n_trials=2))
    _raises(ShapeError, p, r"n_trials")


def test_nonfinite_values_name_trial_field_and_sample(tmp_path, suffix):
    def nan_e(d):
        e = d["trial2_e"].copy()
        e[5, 1] = np.nan
        e[6, 0] = np.inf
        d["trial2_e"] = e

    p = _per_trial_file(tmp_path, suffix, nan_e)
    _raises(NonFiniteError, p, r"trial 2", r"field 'e'", r"sample 5, channel 1", r"2 non-finite")

    def inf_pos(d):
        d["trial1_position"] = np.array([0.1, np.inf])

    _raises(NonFiniteError, _per_trial_file(tmp_path, suffix, inf_pos), r"trial 1", r"'position'", r"element 1")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(trial0_Ts=np.nan))
    _raises(NonFiniteError, p, r"trial 0", r"'Ts'")

    def nan_stacked(d):
        f = d["f"].copy()
        f[1, 4, 0] = -np.inf
        d["f"] = f

    _raises(NonFiniteError, _stacked_file(tmp_path, suffix, nan_stacked), r"'f'", r"trial 1, sample 4, channel 0")


def test_sampling_time_checks(tmp_path, suffix):
    p = _per_trial_file(tmp_path, suffix)
    assert load_trials(p, expected_Ts=1e-4 * (1 + 1e-10)).Ts == 1e-4  # inside the 1e-9 tolerance
    _raises(InputError, p, r"trial 0", r"expected_Ts", expected_Ts=1e-4 * (1 + 1e-8))
    _raises(InputError, p, r"expected_Ts", expected_Ts=1e-3)
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(trial2_Ts=1e-4 * (1 + 1e-8)))
    _raises(InputError, p, r"trial 2", r"'Ts'", r"differs from trial 0")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(trial1_Ts=-1e-4))
    _raises(InputError, p, r"trial 1", r"'Ts'", r"> 0")
    p = _stacked_file(tmp_path, suffix, lambda d: d.update(Ts=np.array([1e-4, 1e-4, 2e-4])))
    _raises(InputError, p, r"trial 2", r"'Ts'", r"differs from trial 0")
    with pytest.raises(InputError, match="expected_Ts"):
        load_trials(p, expected_Ts=-1.0)


def test_channel_count_arguments(tmp_path, suffix):
    p = _per_trial_file(tmp_path, suffix)
    ts = load_trials(p, n_outputs=2, n_inputs=1)
    assert ts.n_outputs == 2 and ts.n_inputs == 1
    _raises(ShapeError, p, r"trial 0", r"n_outputs=3", n_outputs=3)
    _raises(ShapeError, p, r"trial 0", r"n_inputs=2", n_inputs=2)
    p = _stacked_file(tmp_path, suffix)
    _raises(ShapeError, p, r"trial 0", r"n_outputs=1", n_outputs=1)
    with pytest.raises(InputError, match="n_inputs"):
        load_trials(p, n_inputs=0)
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(trial1_r=np.zeros((7, 1)), trial1_e=np.zeros((7, 1))))
    _raises(ShapeError, p, r"trial 1", r"'r'", r"trial 0 has 2")


def test_format_tag_and_keys(tmp_path, suffix):
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(format="gpff-trials-3"))
    _raises(InputError, p, r"unknown format tag 'gpff-trials-3'", FORMAT_TAG)
    p = _stacked_file(tmp_path, suffix, lambda d: d.update(format="something"))
    _raises(InputError, p, r"unknown format tag")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(format=np.array([1.0])))
    _raises(InputTypeError, p, r"'format'")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(trial0_U=np.zeros((7, 1))))
    _raises(InputError, p, r"unexpected key", r"trial0_U")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(trial3_r=np.zeros((7, 2))))
    _raises(InputError, p, r"unexpected key", r"trial3_r")
    p = _stacked_file(tmp_path, suffix, lambda d: d.update(workspace_junk=1.0))
    _raises(InputError, p, r"unexpected key", r"workspace_junk")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(r=np.zeros((1, 7, 2))))
    _raises(InputError, p, r"one layout")
    p = _write(tmp_path / f"empty{suffix}", {"format": FORMAT_TAG_V1, "n_trials": 1})
    _raises(InputError, p, r"no trials found")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(n_trials=0))
    _raises(InputError, p, r"n_trials", r">= 1")


def test_bad_values(tmp_path, suffix):
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(trial1_repeat=1.5))
    _raises(InputError, p, r"trial 1", r"'repeat'", r"whole number")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(trial0_f="ones"))
    _raises(InputTypeError, p, r"trial 0", r"'f'", r"real numbers")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(metadata_json="{not json"))
    _raises(InputError, p, r"'metadata_json'", r"JSON")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(metadata_json="[1, 2]"))
    _raises(InputError, p, r"'metadata_json'", r"object")
    p = _per_trial_file(tmp_path, suffix, lambda d: d.update(trial2_meta_json='{"a": {"__ndarray__": [1]}}'))
    _raises(InputError, p, r"trial 2", r"'meta_json'")
    p = _stacked_file(tmp_path, suffix, lambda d: d.update(repeat=np.array([0.0, 0.5, 1.0])))
    _raises(InputError, p, r"'repeat'", r"trial 1")
    p = _stacked_file(tmp_path, suffix, lambda d: d.update(meta_json='[{}, {}]'))
    _raises(InputError, p, r"'meta_json'", r"3 objects")


def test_not_a_trial_file(tmp_path):
    for name in ("trials.csv", "trials", "trials.npy", "trials.h5"):
        p = tmp_path / name
        p.write_bytes(b"1,2,3\n")
        with pytest.raises(InputError, match=re.escape(str(p)) + r".*\.npz, \.mat"):
            load_trials(p)
    with pytest.raises(InputError, match=r"\.npz, \.mat"):
        save_trials(tmp_path / "out.csv", _records(0))
    assert not (tmp_path / "out.csv").exists()
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"this is not a zip archive at all" * 4)
    _raises(InputError, garbage, r"not a readable \.npz")
    garbage = tmp_path / "garbage.mat"
    garbage.write_bytes(b"this is not a MATLAB file either" * 8)
    _raises(InputError, garbage, r"not a readable MATLAB")
    npy = tmp_path / "array.npz"
    with open(npy, "wb") as fh:
        np.save(fh, np.zeros(3))
    _raises(InputError, npy, r"single \.npy array")
    v73 = tmp_path / "v73.mat"  # header of a MATLAB v7.3 (HDF5) file
    v73.write_bytes(b"MATLAB 7.3 MAT-file".ljust(116) + b"\x00" * 8 + b"\x00\x02IM" + b"\x00" * 512)
    _raises(InputError, v73, r"v7\.3", r"-v7")
    with pytest.raises(FileNotFoundError):
        load_trials(tmp_path / "missing.npz")
    with pytest.raises(InputTypeError, match="path"):
        load_trials(3)


def test_pickle_is_refused(tmp_path):
    d = {k: np.asarray(v) for k, v in _raw_per_trial(_records(0, optional=False)).items()}
    d["trial0_theta"] = np.array([1.0, "x", None], dtype=object)
    p = tmp_path / "obj.npz"
    np.savez(p, **d)
    _raises(InputTypeError, p, r"'trial0_theta'", r"pickle")


# ------------------------------------------------------------------------------------------
# validation on save
# ------------------------------------------------------------------------------------------


def test_save_validation(tmp_path):
    recs = _records(0)
    p = tmp_path / "t.npz"
    with pytest.raises(InputError, match="layout"):
        save_trials(p, recs, layout="columns")
    with pytest.raises(InputError, match="records"):
        save_trials(p, [])
    with pytest.raises(InputTypeError, match=r"records\[0\]"):
        save_trials(p, [{"r": 1}])
    with pytest.raises(InputError, match=r"records\[1\]\.Ts"):
        save_trials(p, [recs[0], recs[1].with_(Ts=1e-3)])
    with pytest.raises(InputTypeError, match=r"metadata\['when'\]"):
        save_trials(p, recs, {"when": object()})
    with pytest.raises(InputTypeError, match=r"metadata.*keys must be strings"):
        save_trials(p, recs, {1: "a"})
    with pytest.raises(InputTypeError, match=r"records\[2\]\.meta\['z'\]"):
        save_trials(p, recs[:2] + [recs[2].with_(meta={"z": np.array([1j])})])
    with pytest.raises(InputError, match=r"records\[1\]\.u"):
        save_trials(p, [recs[0], recs[1].with_(u=None)], layout="stacked")
    with pytest.raises(ShapeError, match=r"records\[1\]\.theta"):
        save_trials(p, [recs[0], recs[1].with_(theta=np.zeros(2))], layout="stacked")
    with pytest.raises(InputTypeError, match="metadata"):
        save_trials(p, recs, metadata="machine 3")
    assert not p.exists() and os.listdir(tmp_path) == []


# ------------------------------------------------------------------------------------------
# MATLAB v7.3 (HDF5) and struct variables
# ------------------------------------------------------------------------------------------


def _write_v73(path, raw, struct_name=None):
    """An independent writer of MATLAB v7.3 files (h5py, MATLAB's layout): a 512-byte user block
    with the MAT header, one dataset per variable with the dimensions reversed (HDF5 is
    row-major, MATLAB column-major), ``MATLAB_class`` attributes, char arrays as uint16 codes;
    with ``struct_name`` the variables become the fields of one struct group."""
    import h5py

    with h5py.File(path, "w", userblock_size=512) as h5:
        where = h5.create_group(struct_name) if struct_name else h5
        if struct_name:
            where.attrs["MATLAB_class"] = np.bytes_("struct")
        for k, v in raw.items():
            v = np.asarray(v)
            if v.dtype.kind in "US":
                codes = np.array([ord(c) for c in str(v)], dtype=np.uint16)[None, :]  # MATLAB 1×n char
                ds = where.create_dataset(k, data=codes.T)
                ds.attrs["MATLAB_class"] = np.bytes_("char")
                continue
            m = v.reshape(1, 1) if v.ndim == 0 else (v[None, :] if v.ndim == 1 else v)  # MATLAB ≥ 2-D
            ds = where.create_dataset(k, data=np.ascontiguousarray(m.T))
            ds.attrs["MATLAB_class"] = np.bytes_({"f": "double", "i": "int64"}[v.dtype.kind])
    with open(path, "r+b") as fh:
        fh.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Thu Jan  1 00:00:00 2026 HDF5 schema 1.00 ."
                 .ljust(116) + b"\x00" * 8 + b"\x00\x02IM")


@pytest.mark.parametrize("layout", LAYOUTS)
def test_mat73_and_struct_load_bit_identically_to_npz(tmp_path, layout):
    """The same content as a v7.3 (HDF5) file, as one MATLAB struct variable (v7 and v7.3), and as
    the .npz: every load is bit-identical, and the checksum written with the .npz verifies in all
    of them (it is computed over the content, not over the container)."""
    recs = _records(5)
    save_trials(tmp_path / "t.npz", recs, {"machine": "m"}, layout=layout)
    ref = load_trials(tmp_path / "t.npz")
    raw = dict(np.load(tmp_path / "t.npz"))
    assert "sha256" in raw
    _write_v73(tmp_path / "v73.mat", raw)
    _write_v73(tmp_path / "v73_struct.mat", raw, struct_name="trials")
    sio.savemat(tmp_path / "struct.mat", {"trials": raw})
    for name in ("v73.mat", "v73_struct.mat", "struct.mat"):
        back = load_trials(tmp_path / name)
        _assert_same_records(ref.records, back.records)
        assert back.metadata == ref.metadata == {"machine": "m"}
    # a changed digit in the v7.3 file is caught by the same checksum
    raw["trial0_r" if layout == "per-trial" else "r"].flat[3] += 1e-12
    _write_v73(tmp_path / "changed.mat", raw)
    with pytest.raises(InputError, match=r"changed\.mat.*sha256.*mismatch"):
        load_trials(tmp_path / "changed.mat")


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_files_written_before_checksums_still_load(tmp_path, suffix):
    """A file as the previous release's save_trials wrote it (format gpff-trials-1, no sha256;
    written here key by key with numpy/scipy) loads bit-identically; the current save_trials
    writes gpff-trials-2 with the digest."""
    recs = _records(6)
    d = {"format": np.array(FORMAT_TAG_V1), "n_trials": np.array(3, dtype=np.int64), "metadata_json": np.array("{}")}
    for i, rec in enumerate(recs):
        d.update({f"trial{i}_position": rec.position, f"trial{i}_Ts": np.array(rec.Ts), f"trial{i}_r": rec.r,
                  f"trial{i}_f": rec.f, f"trial{i}_e": rec.e, f"trial{i}_u": rec.u, f"trial{i}_y": rec.y,
                  f"trial{i}_theta": rec.theta, f"trial{i}_repeat": np.array(rec.repeat, dtype=np.int64)})
    p = _write(tmp_path / f"old{suffix}", d)
    back = load_trials(p)
    _assert_same_records([r.with_(meta={}) for r in recs], back.records)
    save_trials(tmp_path / f"new{suffix}", recs)
    raw = (dict(np.load(tmp_path / f"new{suffix}")) if suffix == ".npz"
           else sio.loadmat(tmp_path / f"new{suffix}"))
    assert str(np.asarray(raw["format"]).reshape(-1)[0]) == FORMAT_TAG and "sha256" in raw


def test_isolated_reading_gives_the_same_result(tmp_path):
    """load_trials(..., isolate=True) reads in a child interpreter: the same records bit for bit,
    the same named error for a corrupted file, and a named error when the time limit is hit."""
    recs = _records(8)
    save_trials(tmp_path / "t.mat", recs, compress=True)
    _assert_same_records(load_trials(tmp_path / "t.mat").records,
                         load_trials(tmp_path / "t.mat", isolate=True).records)
    data = bytearray((tmp_path / "t.mat").read_bytes())
    data[200:204] = b"\xff\xff\xff\x7f"
    (tmp_path / "bad.mat").write_bytes(bytes(data))
    with pytest.raises(InputError) as direct:
        load_trials(tmp_path / "bad.mat")
    with pytest.raises(InputError) as isolated:
        load_trials(tmp_path / "bad.mat", isolate=True)
    assert type(direct.value) is type(isolated.value) and str(direct.value) == str(isolated.value)
    with pytest.raises(InputError, match=r"t\.mat.*timeout = 0\.01 s"):
        load_trials(tmp_path / "t.mat", isolate=True, timeout=0.01)
    with pytest.raises(InputError, match="timeout"):
        load_trials(tmp_path / "t.mat", isolate=True, timeout=-1)
