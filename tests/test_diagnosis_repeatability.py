"""The test of the repeated trials for a machine that changed during the experiment.

The machines come from the independent family (benchmarks/independent_family.py: its own
integrator, controllers and timing, no library code), one whose amplifier gain drifts linearly
over the 20 trials and the same kind of machine without drift.  The reference for the size of
the change is the drift itself: the two repeats of a condition are 10 trials apart, so each
deviates from their mean by total·5/19 of the gain.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import independent_family as fam  # noqa: E402

from gpff_opt.diagnosis import diagnose  # noqa: E402
from gpff_opt.diagnosis.data import as_trial_data  # noqa: E402
from gpff_opt.diagnosis.model import load_model  # noqa: E402
from gpff_opt.diagnosis.repeatability import repeatability_test  # noqa: E402
from gpff_opt.diagnosis.residual import estimate_noise  # noqa: E402


def _case(tmp_path, kind, effects, seed):
    c = fam.make_case({"family": "independent", "kind": kind, "effects": effects, "n_axes": 1, "seed": seed,
                       "quick": True, "signatures": False})
    return c, fam.write_case(c, tmp_path / str(seed))


def _test(paths):
    nominal = load_model(paths["model"])
    data = as_trial_data(paths["trials"], nominal, n_folds=3)
    return repeatability_test(data, nominal, estimate_noise(data, nominal))


@pytest.mark.parametrize("seed", [7101, 7102])
def test_gain_drift_is_detected_and_sized(tmp_path, seed):
    c, paths = _case(tmp_path, "out_of_library", ["gain_drift"], seed)
    total = c["machine"].effects["gain_drift"]["total"]
    (rt,) = _test(paths)
    assert rt.significant and rt.p_value < 1e-12
    assert rt.energy_share > 0.5
    # a gain change δg shows as a common relative change of mass and damping of about −δg/(1+δg)
    expected = abs(total) * 5.0 / 19.0
    assert rt.relative_change == pytest.approx(expected, rel=0.15)


@pytest.mark.parametrize("seed,effects", [(7201, []), (7202, []), (7203, ["force_constant_ripple"]),
                                          (7204, ["coulomb_friction"])])
def test_machines_that_do_not_change_pass(tmp_path, seed, effects):
    _, paths = _case(tmp_path, "null" if not effects else "single", effects, seed)
    (rt,) = _test(paths)
    assert not rt.significant
    assert rt.energy_share < 0.01


def test_drift_makes_the_verdict_unexplained_and_names_nothing(tmp_path):
    c, paths = _case(tmp_path, "out_of_library", ["gain_drift"], 7101)
    d = diagnose(paths["model"], paths["trials"])
    assert d.verdict == "unexplained"
    assert d.effects == []
    assert "changed during the experiment" in d.verdict_text
    rep = d.to_dict()["repeatability"]
    assert rep[0]["significant"] is True and np.isfinite(rep[0]["wald"])
