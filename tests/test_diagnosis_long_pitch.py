"""A periodic effect whose pitch the start positions cannot resolve is said as "pitch ≥ X".

An independent-family machine (benchmarks/independent_family.py: its own integrator and PD
controller, no library code) with a force-constant ripple of 140 mm pitch, measured from five
start positions over 60 mm: the scan reaches 1.5 × that span (90 mm), so the data can show a
periodic effect but not its pitch.  The reference is the scan's own limit: the message must give
a lower bound at the end of the scan, below the true pitch, and ask for wider start positions.
(A much longer pitch, 250 mm over these 72 mm, is a smooth change of the force constant over
the range and is diagnosed as a position-dependent mass — the same thing for m ẍ = k(x) u.)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import independent_family as fam  # noqa: E402

from gpff_opt.diagnosis import diagnose  # noqa: E402

TS, M, D, FC = 2e-4, 2.0, 12.0, 100.0
PITCH = 0.14


def _case(tmp_path):
    ctrl = fam.design_controller("pd", M, D, FC, TS)
    mach = fam.Machine(Ts=TS, mass=M, damping=D, gain=1.0, delay=1.0, controller=ctrl, m_nom=M * 1.02,
                       d_nom=D * 0.9, delay_nom=1.0, plant_file="zoh", x_lo=0.0, x_hi=0.06, resolution=1e-9,
                       noise_std=1e-8, offset_force=0.0,
                       effects={"force_constant_ripple": {"amplitude": 0.04, "pitch": PITCH, "phase": 0.4}})
    rng = np.random.default_rng(5)
    N, stroke = 2250, 0.012
    rho, R, F, rep = [], [], [], []
    starts = np.linspace(0.0, 0.06, 5) + rng.uniform(-0.002, 0.002, 5)
    for k in range(2):
        for p in starts:
            sign = 1.0 if p < 0.03 else -1.0
            for T in (0.16, 0.08):
                r, rd, rdd = fam.reference("poly7", stroke, T, TS, N)
                rho.append(p)
                R.append(sign * r)
                F.append(sign * (mach.m_nom * rdd + mach.d_nom * rd))
                rep.append(k)
    rho, R, F = np.array(rho), np.array(R).T, np.array(F).T
    sim = fam.simulate(mach, rho, R, F, rng)
    trials = {"position": rho[:, None], "Ts": TS, "r": R.T[:, :, None], "f": F.T[:, :, None],
              "e": sim["e"].T[:, :, None], "u": sim["u"].T[:, :, None], "y": sim["y"].T[:, :, None],
              "repeat": np.array(rep, dtype=np.int64)}
    case = {"model": fam.model_document(mach, "long-pitch"), "trials": trials, "truth": {}}
    return fam.write_case(case, tmp_path), float(np.ptp(starts))


def test_unresolved_long_pitch_is_said_with_its_lower_bound(tmp_path):
    paths, span = _case(tmp_path)
    d = diagnose(paths["model"], paths["trials"])
    assert d.long_pitch, d.verdict_text
    lp = d.long_pitch[0]
    # the bound is the end of the scan (1.5 × the span of the starts), below the true pitch
    assert 0.9 * 1.5 * span <= lp["pitch_min"] <= PITCH
    assert lp["start_span"] == np.float64(span) or abs(lp["start_span"] - span) < 1e-12
    assert "pitch ≥" in d.verdict_text and "widen the start positions" in d.verdict_text
    assert any("twice the suspected pitch" in x for x in d.experiments)
