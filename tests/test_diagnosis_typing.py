"""Errors that mypy's Optional checks made explicit (issue #12, typing of the diagnosis modules).

Before, these inputs reached numpy with ``None`` and failed with its messages (a concatenation
mismatch, ``ufunc 'isfinite' not supported``) instead of naming the argument.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from gpff_opt.diagnosis import synthetic as sy
from gpff_opt.diagnosis.data import Batch, TrialData
from gpff_opt.diagnosis.effects import Candidate
from gpff_opt.diagnosis.theta import theta_analysis
from gpff_opt.errors import InputError, InputTypeError
from gpff_opt.plant.trial import TrialRecord


def _rec(pos: float, theta: np.ndarray | None) -> TrialRecord:
    N = 200
    r = np.zeros((N, 1))
    r[:, 0] = np.linspace(0.0, 1e-3, N)
    rec = TrialRecord(position=np.full(1, pos), Ts=sy.TS, r=r, f=np.zeros((N, 1)), e=np.zeros((N, 1)))
    return rec if theta is None else rec.with_(theta=theta)


@pytest.mark.parametrize("missing", [[2], [0, 1, 2, 3, 4, 5]])
def test_theta_analysis_names_the_trials_without_theta(missing):
    nominal = sy.test_machine(1)
    recs = [_rec(p, None if t in missing else np.array([10.0, 2.0]))
            for t, p in enumerate(np.linspace(0.0, 0.2, 6))]
    data = TrialData(recs, nominal)
    with pytest.raises(InputError, match=re.escape(f"(TrialRecord.theta), trial(s) {missing} have none")):
        theta_analysis(data, nominal, nominal)


def test_batch_without_weights_or_phases_says_so():
    z = np.zeros((4, 2, 1))
    b = Batch(np.arange(2), z, z, z, np.zeros((2, 1)))
    with pytest.raises(InputError, match="Batch.w"):
        b.weights()
    with pytest.raises(InputError, match="Batch.phases"):
        b.phase_labels()
    w, ph = np.array([1.0, 3.0]), np.zeros((4, 2, 1), np.int8)
    full = Batch(np.arange(2), z, z, z, np.zeros((2, 1)), ph, w)
    assert full.weights() is w and full.phase_labels() is ph


def test_screen_scale_candidate_without_offset_says_so():
    # a candidate screened with a freely scaled offset (screen_scale) that defines no offset():
    # before, indexing the None raised "'NoneType' object is not subscriptable"
    class NoOffset(Candidate):
        name = "no_offset"
        screen_scale = True

    with pytest.raises(InputTypeError, match=r"NoOffset.screen: screen_scale is set, so offset\(\) must return"):
        NoOffset(0).screen([], {})
