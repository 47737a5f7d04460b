"""Seeded byte mutations of diagnosis model files (issue #11): every outcome is a named gpff_opt
error or a valid model — never a raw json/numpy/KeyError."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gpff_opt.diagnosis import load_model
from gpff_opt.errors import GpffError

TS = 1.25e-4


def _doc() -> dict:
    return {"format": "gpff-model", "version": 2, "name": "stage", "Ts": TS,
            "axes": [{"plant": {"type": "mass-damper", "mass": 2.0, "damping": 10.0, "gain": 1.0,
                                "discretisation": "zoh"},
                      "delay_samples": 1.0,
                      "controller": {"num": [4e4 + 300 / TS, -300 / TS], "den": [1.0]},
                      "effects": [{"type": "Cogging", "amplitude": 0.3, "pitch": 0.02, "phase": 0.1},
                                  {"type": "CableForce", "k_mid": 100.0, "k_slope": 50.0, "x_mid": 0.1,
                                   "preload": 0.2}]},
                     {"plant": {"type": "tf", "num": [0.0, 1e-9, 1e-9], "den": [1.0, -1.99, 0.99]},
                      "delay_samples": 0.5, "controller": {"num": [2e5, -1.9e5], "den": [1.0, -0.5]},
                      "effects": []}],
            "meta": {"note": "fuzz"}}


def _mutate(data: bytes, rng: np.random.Generator) -> bytes:
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 4))):
        op = int(rng.integers(0, 4))
        i = int(rng.integers(0, len(b)))
        if op == 0:
            b[i] = int(rng.integers(0, 256))
        elif op == 1:
            del b[i]
        elif op == 2:
            b.insert(i, int(rng.choice(list(b"0123456789.-e,:[]{}\" "))))
        else:
            j = min(len(b), i + int(rng.integers(1, 12)))
            b[i:j] = b""
    return bytes(b)


@pytest.mark.parametrize("n", [200, pytest.param(1000, marks=pytest.mark.slow)], ids=["200", "1000"])
@pytest.mark.parametrize("checksum", [False, True])
def test_mutated_model_files_give_named_errors_or_valid_models(tmp_path, checksum, n):
    from gpff_opt.diagnosis.modelfile import checksum as digest

    doc = _doc()
    if checksum:
        doc["sha256"] = digest(doc)
    data = json.dumps(doc, indent=1).encode()
    rng = np.random.default_rng((11 if checksum else 12) + n)
    p = tmp_path / "m.json"
    loaded = 0
    refused = 0
    for _ in range(n):
        mutated = _mutate(data, rng)
        p.write_bytes(mutated)
        try:
            model = load_model(p)
        except GpffError:
            refused += 1
            continue
        loaded += 1
        assert model.n_axes >= 1 and np.isfinite(model.Ts) and model.Ts > 0
        if checksum:   # with a checksum only an edit that leaves the content unchanged (whitespace) loads
            assert json.loads(mutated.decode()) == doc
    assert refused > n // 2


@pytest.mark.parametrize("n", [200, pytest.param(1000, marks=pytest.mark.slow)], ids=["200", "1000"])
def test_mutated_run_reports_give_named_errors_or_the_unchanged_report(tmp_path, n):
    """Run reports (``report.json`` with its SHA-256): a mutation is a named error, or a
    whitespace-only edit that reads back the very same report."""
    from gpff_opt.report import read_report, write_report

    write_report(tmp_path / "out", {"summary": ["θ1 = 2.0 kg"], "theta": [1.5, -2.25e-3], "n_trials": 20,
                                    "positions_m": [[-0.0245, 0.01], [0.0, 0.0]], "ok": True})
    src = tmp_path / "out" / "report.json"
    data, original = src.read_bytes(), read_report(src)
    rng = np.random.default_rng(21 + n)
    p = tmp_path / "r.json"
    refused = 0
    for _ in range(n):
        p.write_bytes(_mutate(data, rng))
        try:
            doc = read_report(p)
        except GpffError:
            refused += 1
            continue
        assert doc == original
    assert refused > n // 2
