"""End-to-end checks of the gap diagnosis on seeded machines with withheld effects.

A reduced version of ``benchmarks/diagnosis.py``: the hidden truth is built by
:mod:`gpff_opt.diagnosis.synthetic` (the diagnosis only sees the nominal model and the trials),
and every assertion compares with the parameters of that truth.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from gpff_opt.diagnosis import MachineModel, diagnose, write_diagnosis
from gpff_opt.diagnosis import synthetic as sy
from gpff_opt.io import save_trials

TS = sy.TS


def _experiment(nominal, seed, n_pos=4):
    rng = np.random.default_rng(seed)
    P = sy.jittered_positions(n_pos, nominal.n_axes, rng)
    return sy.design(nominal, P, speeds=(0.2, 0.4), a_max=15.0, distance=0.012, n_samples=1200)


def _run(effects, seed, mass_error=0.02, damping_error=-0.1, noise=2e-8, n_axes=1, n_pos=4, **kw):
    nominal = sy.test_machine(n_axes)
    truth = sy.build_truth(nominal, effects, [mass_error] * n_axes, [damping_error] * n_axes)
    recs = sy.measure(truth.model, _experiment(nominal, seed, n_pos), noise_std=noise, repeats=2, seed=seed)
    return nominal, truth, recs, diagnose(nominal, recs, **kw)


def _eff(name, **p):
    return sy.TruthEffect(name, p.pop("axis", 0), p)


@pytest.fixture(scope="module")
def ripple_case():
    return _run([_eff("force_constant_ripple", amplitude=0.03, pitch=0.027, phase=0.7)], seed=11)


def test_null_case_finds_no_effect_and_recalibrates(tmp_path):
    nominal, truth, recs, d = _run([], seed=3, mass_error=0.03, damping_error=0.15)
    assert d.verdict == "no_effect_found" and d.effects == [] and d.unexplained == []
    rc = d.recalibration[0]
    assert rc["mass"]["relative"] == pytest.approx(0.03, abs=1e-4)
    assert rc["damping"]["relative"] == pytest.approx(0.15, abs=2e-3)
    assert abs(rc["mass"]["relative"] - 0.03) * 2.0 <= 3 * rc["mass"]["ci"] + 1e-12
    # an amplifier gain cannot be told from a common change of mass and damping: said, not guessed
    assert any(a["kind"] == "recalibration" and "amplifier_gain" in a["effects"] for a in d.aliased)


def test_ripple_is_found_with_its_pitch_and_the_gap_shrinks(ripple_case):
    nominal, truth, recs, d = ripple_case
    assert d.verdict == "explained"
    assert [e["name"] for e in d.effects] == ["force_constant_ripple"]
    p = d.effects[0]["parameters"]
    assert abs(p["pitch"] - 0.027) / 0.027 < 0.01
    assert abs(p["amplitude"] - 0.03) / 0.03 < 0.10
    assert d.effects[0]["ci"]["pitch"] > 0
    assert d.ladder.shrink >= 0.9
    assert d.unexplained_fraction < 0.05
    # the gap map says where it was: moving phases, above the noise floor
    ax = d.gap_map_nominal["axes"][0]
    assert ax["significant"] and ax["gap_rms"] > 5 * ax["noise_rms"]
    assert sum(v["share"] for k, v in ax["by_phase"].items() if k != "dwell") > 0.8


def test_pair_ripple_and_coulomb_is_found_exactly():
    nominal, truth, recs, d = _run([_eff("force_constant_ripple", amplitude=0.02, pitch=0.022, phase=-1.0),
                                    _eff("coulomb_friction", level=0.5, v_eps=0.004)], seed=5)
    assert sorted(e["name"] for e in d.effects) == ["coulomb_friction", "force_constant_ripple"]
    c = next(e for e in d.effects if e["name"] == "coulomb_friction")
    assert abs(c["parameters"]["level"] - 0.5) / 0.5 < 0.10
    r = next(e for e in d.effects if e["name"] == "force_constant_ripple")
    assert abs(r["parameters"]["pitch"] - 0.022) / 0.022 < 0.01
    assert d.ladder.shrink >= 0.9
    fr = [e["explained_fraction"] for e in d.effects]
    assert all(f > 0 for f in fr)


def test_time_delay_within_ten_percent():
    nominal, truth, recs, d = _run([_eff("time_delay", delay_samples=1.6)], seed=7)
    assert [e["name"] for e in d.effects] == ["time_delay"]
    assert abs(d.effects[0]["parameters"]["delay_samples"] - 1.6) / 1.6 < 0.10


def test_gain_error_is_reported_aliased_not_guessed():
    nominal, truth, recs, d = _run([_eff("amplifier_gain", relative_gain=0.05)], seed=8, mass_error=0.0,
                                   damping_error=0.0)
    assert d.effects == []
    assert any("amplifier_gain" in a["effects"] and a["experiment"] for a in d.aliased)
    # what the data fix: m/k and d/k, i.e. both scaled by 1/(1 + g)
    rc = d.recalibration[0]
    assert rc["mass"]["relative"] == pytest.approx(1 / 1.05 - 1, abs=1e-3)
    assert rc["damping"]["relative"] == pytest.approx(1 / 1.05 - 1, abs=5e-3)


def test_out_of_library_drag_is_unexplained_not_misnamed():
    nominal, truth, recs, d = _run([_eff("quadratic_drag", coefficient=25.0)], seed=9)
    assert d.verdict == "unexplained"
    assert d.effects == []
    u = d.unexplained[0]
    assert u["axis"] == 0 and u["F_statistic"] > 2 and u["where"]["phases"]


def _single_shot(effects, seed, lead_in):
    """Every condition measured once (no repeats), with ``lead_in`` seconds at rest first."""
    nominal = sy.test_machine(1)
    truth = sy.build_truth(nominal, effects, [0.02], [-0.1])
    P = sy.jittered_positions(4, 1, np.random.default_rng(seed))
    conds = sy.design(nominal, P, speeds=(0.2, 0.4), a_max=15.0, distance=0.012, n_samples=1400, lead_in=lead_in)
    return nominal, sy.measure(truth.model, conds, noise_std=2e-8, repeats=1, seed=seed)


def test_without_repeats_the_floor_comes_from_the_initial_dwells():
    # the reference: the repeat-noise floor of the same machine measured twice per condition
    nominal, recs = _single_shot([], 31, lead_in=0.04)
    truth = sy.build_truth(nominal, [], [0.02], [-0.1])
    P = sy.jittered_positions(4, 1, np.random.default_rng(31))
    conds = sy.design(nominal, P, speeds=(0.2, 0.4), a_max=15.0, distance=0.012, n_samples=1400, lead_in=0.04)
    rep = diagnose(nominal, sy.measure(truth.model, conds, noise_std=2e-8, repeats=2, seed=32))
    d = diagnose(nominal, recs)
    assert rep.noise[0].source == "repeats" and d.noise[0].source == "dwell"
    assert d.noise[0].sigma == pytest.approx(rep.noise[0].sigma, rel=0.15)
    assert d.verdict == "no_effect_found" and d.effects == [] and d.unexplained == []
    assert "initial dwell" in d.verdict_text and any("repeat every condition" in x for x in d.experiments)
    # an effect is still found and measured, with the gap tested against the dwell floor
    nominal, recs = _single_shot([_eff("force_constant_ripple", amplitude=0.03, pitch=0.027, phase=0.7)], 11,
                                 lead_in=0.04)
    d = diagnose(nominal, recs)
    assert [e["name"] for e in d.effects] == ["force_constant_ripple"] and d.verdict == "explained"
    assert abs(d.effects[0]["parameters"]["pitch"] - 0.027) / 0.027 < 0.01
    assert d.nominal_test[0].p_value is not None and d.nominal_test[0].p_value < 1e-6
    assert d.ladder.shrink >= 0.9
    # an out-of-library effect is not misnamed without repeats either
    nominal, recs = _single_shot([_eff("quadratic_drag", coefficient=30.0)], 7, lead_in=0.04)
    d = diagnose(nominal, recs)
    assert d.verdict == "unexplained" and d.effects == []


def test_without_repeats_or_dwell_no_remainder_is_called_significant():
    nominal, recs = _single_shot([_eff("force_constant_ripple", amplitude=0.03, pitch=0.027, phase=0.7)], 11,
                                 lead_in=0.0)
    d = diagnose(nominal, recs)
    assert d.noise[0].source == "residual"
    assert d.nominal_test[0].p_value is None and d.unexplained == []
    assert "model residual" in d.verdict_text and "no remainder can be called significant" in d.verdict_text


def test_cross_axis_coupling_on_two_axes():
    nominal = sy.test_machine(2)
    truth = sy.build_truth(nominal, [_eff("cross_axis_coupling", axis=0, source_axis=1, coefficient=0.06)],
                           [0.01, -0.01], [0.05, 0.05])
    rng = np.random.default_rng(21)
    P = sy.jittered_positions(3, 2, rng)
    conds = sy.design(nominal, P, speeds=(0.3,), a_max=15.0, distance=0.012, n_samples=1200)
    recs = sy.measure(truth.model, conds, noise_std=2e-8, repeats=2, seed=21)
    d = diagnose(nominal, recs)
    assert [(e["name"], e["axis"]) for e in d.effects] == [("cross_axis_coupling", 0)]
    assert abs(d.effects[0]["parameters"]["coefficient"] - 0.06) / 0.06 < 0.10
    assert d.verdict == "explained"          # axis 1: recalibration only, remainder at the noise floor


def test_report_files_and_the_model_with_effects(ripple_case, tmp_path):
    nominal, truth, recs, d = ripple_case
    rep = write_diagnosis(d, tmp_path)
    js = json.loads((tmp_path / "report.json").read_text())
    for key in ("effects", "aliased", "ladder", "unexplained_fraction", "verdict", "gap_map", "noise_floor",
                "recalibration", "model_file"):
        assert key in js
    e = js["effects"][0]
    assert set(("name", "axis", "parameters", "ci", "ci_joint", "correlation", "explained_fraction")) <= set(e)
    # one explained_fraction per effect (the other shares are details); the F statistic is named so
    assert "explained_fraction" not in e["details"]
    corr = np.array(e["correlation"]["matrix"])
    np.testing.assert_allclose(np.diag(corr), 1.0, atol=1e-3)
    np.testing.assert_allclose(corr, corr.T, atol=1e-3)
    # a joint interval over the effect's k parameters is wider than each alone
    assert all(e["ci_joint"][k] > e["ci"][k] for k in e["ci"] if e["ci"][k])
    assert "F_statistic" in js["tests"]["nominal"][0] and all(s["sse_unit"] for s in js["selection"])
    md = (tmp_path / "report.md").read_text()
    assert "F statistic" in md and "ratio to noise" not in md and "explained fraction" in md
    for fig in ("gap_map.png", "residual_spectrum.png", "ladder.png"):
        assert (tmp_path / fig).stat().st_size > 1000
    assert "Verdict" in (tmp_path / "report.md").read_text()
    # the saved model reproduces the measured trials to the noise floor ...
    model = MachineModel.load(tmp_path / js["model_file"])
    rec = recs[0]
    sim = model.trial(rec.r, rec.position)
    e_model = sim(rec.f).e
    sigma = d.noise[0].sigma
    assert np.sqrt(np.mean((rec.e - e_model) ** 2)) < 1.5 * sigma
    # ... and runs ILCBF (re-run in simulation on the found model)
    from gpff_opt.reference.basis import acceleration, velocity
    from gpff_opt.tuning import ILCBF, ILCBFProblem, learn

    from gpff_opt.reference.trajectory import Trajectory

    prob = ILCBFProblem.from_closed_loop(nominal.closed_loop(), velocity(0) + acceleration(0),
                                         Trajectory._from_arrays(TS, rec.r, *(np.zeros_like(rec.r),) * 4))
    hist = learn(model.trial(rec.r, rec.position, noise_std=1e-9, seed=0), ILCBF(prob), 3)
    assert hist.error_2norm[-1, 0] < hist.error_2norm[0, 0]


def test_cli_writes_the_report_and_names_bad_input(tmp_path, capsys):
    import argparse

    from gpff_opt.diagnosis import cli

    nominal = sy.test_machine(1)
    truth = sy.build_truth(nominal, [_eff("cogging", amplitude=0.3, pitch=0.018, phase=0.2)], [0.0], [0.0])
    recs = sy.measure(truth.model, _experiment(nominal, 4), noise_std=2e-8, repeats=2, seed=4)
    save_trials(tmp_path / "trials.npz", recs)
    save_trials(tmp_path / "trials.mat", recs)
    nominal.save(tmp_path / "nominal.json")
    from gpff_opt.diagnosis import TrialData

    a, b = TrialData(tmp_path / "trials.npz", nominal), TrialData(tmp_path / "trials.mat", nominal)
    assert a.n_conditions == b.n_conditions == len(recs) // 2
    np.testing.assert_array_equal(a.batches[0].e, b.batches[0].e)
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    cli.add_parser(sub)
    args = parser.parse_args(["diagnose", "--model", str(tmp_path / "nominal.json"), "--trials",
                              str(tmp_path / "trials.npz"), "--out", str(tmp_path / "out"), "--quiet", "--no-figures"])
    assert cli.run(args) == 0
    js = json.loads((tmp_path / "out" / "report.json").read_text())
    assert [e["name"] for e in js["effects"]] == ["cogging"]
    bad = [r.with_(Ts=1e-4) for r in recs]
    save_trials(tmp_path / "bad.npz", bad)
    args = parser.parse_args(["diagnose", "--model", str(tmp_path / "nominal.json"), "--trials",
                              str(tmp_path / "bad.npz"), "--out", str(tmp_path / "out2"), "--quiet"])
    assert cli.run(args) == 2
    assert "Ts" in capsys.readouterr().err


def test_wire_bonder_section_iv_c_automatic():
    """The paper's Section IV-C: 'sim' = the wire bonder without ripple, 'real' = with it."""
    wb = pytest.importorskip("problems.wire_bonder")
    from gpff_opt.reference.differences import finite_difference

    cfg = wb.WireBonderConfig()
    sim = MachineModel.from_simulator(wb.build_machine(cfg, ripple=False), "wire-bonder")
    real = wb.build_machine(cfg, ripple=True, seed=1)
    rng = np.random.default_rng(0)
    n_pos = 8
    base = np.linspace(-27e-3, 23e-3, n_pos)
    P = np.column_stack([base + rng.uniform(-1.5e-3, 1.5e-3, n_pos), rng.permutation(np.linspace(-25e-3, 22e-3, n_pos))])
    recs = []
    ref = wb.reference(cfg)
    r = ref.r - ref.r[0]
    f = np.zeros_like(r)
    for i, ax in enumerate(sim.axes):
        f[:, i] = (ax.mass * finite_difference(r[:, i], 2, cfg.Ts) + ax.damping * finite_difference(r[:, i], 1, cfg.Ts))
    for p in P:
        s = real.at(p, r)
        recs += [s(f).with_(repeat=k, meta={}) for k in range(2)]
    d = diagnose(sim, recs)
    ripple = [e for e in d.effects if e["name"] == "force_constant_ripple"]
    assert len(ripple) == 1 and ripple[0]["axis"] == 0
    assert abs(ripple[0]["parameters"]["pitch"] - cfg.magnet_pitch) / cfg.magnet_pitch < 0.02
    assert d.ladder.rungs[-1].shrink_per_axis[0] >= 0.9      # the withheld gap of axis 0


def test_demo_data_set_is_reproducible_and_runs_from_the_cli(tmp_path, capsys):
    """The shipped demo (package data) regenerates bit-identically from its seeded script, and
    ``gpff diagnose --demo`` names the demo's hidden effects."""
    import argparse

    from gpff_opt.diagnosis import cli
    from gpff_opt.diagnosis.demo import demo_files
    from gpff_opt.diagnosis.demo.generate import build
    from gpff_opt.io import load_trials

    model_file, trials_file = demo_files()
    assert trials_file.stat().st_size < 300_000
    truth = build(tmp_path / "regen")
    shipped, regen = load_trials(trials_file), load_trials(tmp_path / "regen" / "trials.npz")
    assert len(shipped) == len(regen)
    for a, b in zip(shipped, regen):
        np.testing.assert_array_equal(a.e, b.e)
        np.testing.assert_array_equal(a.r, b.r)
    assert json.loads(model_file.read_text()) == json.loads((tmp_path / "regen" / "model.json").read_text())
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    cli.add_parser(sub)
    args = parser.parse_args(["diagnose", "--demo", "--out", str(tmp_path / "out"), "--quiet", "--no-figures"])
    assert cli.run(args) == 0
    js = json.loads((tmp_path / "out" / "report.json").read_text())
    assert sorted(e["name"] for e in js["effects"]) == sorted(e["name"] for e in truth["effects"])
    # neither --demo nor --model/--trials: a named error
    args = parser.parse_args(["diagnose", "--out", str(tmp_path / "out3"), "--quiet"])
    assert cli.run(args) == 2
    assert "--model and --trials" in capsys.readouterr().err
