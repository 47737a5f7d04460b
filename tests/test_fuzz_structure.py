"""Structural fuzzing: well-formed containers with wrong *content*, past the checksum.

Byte mutations (test_fuzz_loaders.py) are mostly stopped by the container or the checksum.
Here the content itself is mutated — one field of a feedforward-model dict replaced by an
arbitrary JSON value (and the digest recomputed, as a buggy writer would), one member of a
trial file replaced by an arbitrary array — so that the schema checks are what stands between
the file and the user.  Every outcome must be a named gpff_opt error or a load that satisfies
the documented invariants (finite values, consistent shapes; a model that predicts finite θ
with a non-negative standard deviation at any position).
"""

from __future__ import annotations

import collections
import copy
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from gpff_opt.errors import GpffError
from gpff_opt.feedforward import PositionDependentFeedforward
from gpff_opt.fileformat import json_digest
from gpff_opt.io import FORMAT_TAG_V1, load_trials

SETTINGS = dict(derandomize=True, deadline=None, database=None, suppress_health_check=list(HealthCheck))

JSON_LEAF = st.one_of(
    st.none(), st.booleans(), st.integers(-3, 3), st.integers(-2**70, 2**70),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, -0.0, 1e-300, 1e300, -1.0]),
    st.text(max_size=5), st.sampled_from(["fixed", "casadi-ipopt", "SquaredExponential", "zero", "derivative"]),
)
JSON_VALUE = st.recursive(JSON_LEAF, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                             st.dictionaries(st.text(max_size=4), inner, max_size=3)),
                          max_leaves=6)


def _paths(x, prefix=()):
    """Every path to a value inside nested dicts/lists (containers included)."""
    out = [prefix] if prefix else []
    if isinstance(x, dict):
        for k, v in x.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(x, list):
        for i, v in enumerate(x):
            out += _paths(v, prefix + (i,))
    return out


def _replace(doc, path, value):
    x = doc
    for k in path[:-1]:
        x = x[k]
    if value is _DROP:
        del x[path[-1]]
    else:
        x[path[-1]] = value


_DROP = object()


@pytest.fixture(scope="module")
def model_doc():
    from gpff_opt.reference.basis import acceleration, velocity

    rng = np.random.default_rng(1)
    rho = np.repeat(np.linspace(-0.03, 0.03, 5), 2)
    Y = np.column_stack([10 + 20 * rho, 2 + 0.05 * np.sin(100 * rho)]) + 1e-3 * rng.standard_normal((10, 2))
    m = PositionDependentFeedforward(velocity(0) + acceleration(0), n_restarts=1).fit(rho, Y)
    d = m.to_dict()
    return d, [p for p in _paths(d) if p != ("sha256",)]


def _check_model_mutation(doc, paths, index, value, counter):
    d = copy.deepcopy(doc)
    path = paths[index % len(paths)]
    _replace(d, path, value)
    try:
        d["sha256"] = json_digest(d)
    except GpffError:
        counter["not digestible"] += 1
        return
    try:
        m = PositionDependentFeedforward.from_dict(d)
    except GpffError:
        counter["named error"] += 1
        return
    with np.errstate(all="ignore"):
        mean, std = m.predict(np.array([-0.05, -0.01, 0.0, 0.02, 0.3]))
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(std)) and np.all(std >= 0), (path, value)
    counter["valid load"] += 1


def _model_test(n):
    @settings(max_examples=n, **SETTINGS)
    @given(index=st.integers(0, 10**6), value=st.one_of(JSON_VALUE, st.just(_DROP)))
    def run(model_doc, counter, index, value):
        _check_model_mutation(*model_doc, index, value, counter)

    return run


def test_model_dict_structure_fuzz(model_doc):
    counter = collections.Counter()
    _model_test(100)(model_doc, counter)
    print(f"\nstructural fuzz of the model dict (100): {counter}")
    assert counter["named error"] > 50


@pytest.mark.slow
def test_model_dict_structure_fuzz_slow(model_doc):
    counter = collections.Counter()
    _model_test(1000)(model_doc, counter)
    print(f"\nstructural fuzz of the model dict (1000): {counter}")


# ------------------------------------------------------------------------------------------
# trial files: one member replaced by an arbitrary array
# ------------------------------------------------------------------------------------------

ARRAY = st.one_of(
    st.tuples(st.sampled_from(["f8", "f4", "i8", "u1", "b1", "c16"]),
              st.lists(st.integers(0, 4), max_size=3),
              st.sampled_from([0.0, 1.0, -1.0, 1.5, np.nan, np.inf, 1e-4, 7.0, 3.0])),
    st.text(max_size=8),
)


def _base_trials():
    rng = np.random.default_rng(4)
    d = {"format": FORMAT_TAG_V1, "n_trials": 2, "metadata_json": "{}"}
    for i in range(2):
        d.update({f"trial{i}_position": rng.random(2), f"trial{i}_Ts": 1e-4, f"trial{i}_r": rng.random((4, 2)),
                  f"trial{i}_f": rng.random((4, 1)), f"trial{i}_e": rng.random((4, 2)),
                  f"trial{i}_u": rng.random((4, 1)), f"trial{i}_theta": rng.random(3),
                  f"trial{i}_repeat": i, f"trial{i}_meta_json": '{"k": 1}'})
    return d


def _trial_test(n, tmp_path, counter):
    keys = sorted(_base_trials())

    @settings(max_examples=n, **SETTINGS)
    @given(index=st.integers(0, 10**6), value=ARRAY, drop=st.booleans())
    def run(index, value, drop):
        d = _base_trials()
        key = keys[index % len(keys)]
        if drop and index % 3 == 0:
            del d[key]
        elif isinstance(value, str):
            d[key] = value
        else:
            dtype, shape, fill = value
            with np.errstate(all="ignore"):
                d[key] = np.full(shape, fill).astype(dtype)
        p = tmp_path / "s.npz"
        np.savez(p, **{k: np.asarray(v) for k, v in d.items()})
        try:
            ts = load_trials(p)
        except GpffError:
            counter["named error"] += 1
            return
        for rec in ts:  # whatever loads satisfies the documented invariants
            for name in ("r", "f", "e", "u", "y", "theta", "position"):
                a = getattr(rec, name)
                assert a is None or (a.dtype == np.float64 and np.all(np.isfinite(a))), name
            assert rec.f.shape[0] == rec.r.shape[0] == rec.e.shape[0] and rec.e.shape == rec.r.shape
            assert math.isfinite(rec.Ts) and rec.Ts > 0
        counter["valid load"] += 1

    run()


def test_trial_file_structure_fuzz(tmp_path):
    counter = collections.Counter()
    _trial_test(100, tmp_path, counter)
    print(f"\nstructural fuzz of trial files (100): {counter}")
    assert counter["named error"] > 50


@pytest.mark.slow
def test_trial_file_structure_fuzz_slow(tmp_path):
    counter = collections.Counter()
    _trial_test(1000, tmp_path, counter)
    print(f"\nstructural fuzz of trial files (1000): {counter}")
