"""The wire-bonder case study (--quick): the paper's Fig. 9 relations and Section IV-C."""

from __future__ import annotations

import json

import numpy as np
import pytest

from problems import wire_bonder as wb


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("wb")
    return wb.run(out, seed=0, quick=True, progress=False), out


def test_y1_gp_matches_local_and_beats_centre(quick_report):
    rep, _ = quick_report
    interp = [t for t in rep["test_positions"] if t["interpolation"]]
    assert len(interp) >= 3
    for t in interp:
        e = t["error_2norm"]
        assert e["gp"][0] <= 1.10 * e["local"][0], t["position_mm"]
    # where the force constant differs most from the centre's, centre is at least 2× GP
    offsets = np.array([wb.ripple_offset(t["position"]) for t in interp])
    far = np.flatnonzero(offsets >= 0.5 * offsets.max())
    assert far.size >= 2
    for i in far:
        e = interp[i]["error_2norm"]
        assert e["center"][0] >= 2.0 * e["gp"][0], interp[i]["position_mm"]


def test_one_magnet_pitch_from_the_centre_centre_equals_gp(quick_report):
    """Section IV-C: a test position one magnet pitch from the centre sees the centre's ripple."""
    rep, _ = quick_report
    cfg = wb.WireBonderConfig()
    near = [t for t in rep["test_positions"]
            if t["interpolation"] and wb.ripple_offset(t["position"]) < 0.15 * cfg.ripple_amplitude]
    assert near
    for t in near:
        e = t["error_2norm"]
        assert e["center"][0] == pytest.approx(e["gp"][0], rel=0.15)
        # and these positions are not training columns: ρ1 is off the 6 mm grid
        assert np.min(np.abs(np.asarray(rep["training_positions"])[:, 0] - t["position"][0])) > 1e-4


def test_y2_methods_agree(quick_report):
    rep, _ = quick_report
    for t in rep["test_positions"]:
        v = [t["error_2norm"][k][1] for k in ("center", "gp", "local")]
        assert max(v) <= 1.15 * min(v), t["position_mm"]


def test_learned_mass_follows_the_ripple(quick_report):
    """θ2 learned locally tracks the machine's m1/k over the move (a force least-squares fit that
    shares nothing with ILCBF), within 0.5 %, and the spread over positions is the ripple's."""
    rep, _ = quick_report
    learned, ref = [], []
    for t in rep["test_positions"]:
        eff = wb.effective_theta(t["position"])
        assert t["theta"]["local"][1] == pytest.approx(eff[1], rel=0.005), t["position_mm"]
        learned.append(t["theta"]["local"][1])
        ref.append(eff[1])
    assert np.ptp(learned) == pytest.approx(np.ptp(ref), rel=0.1)


def test_locally_periodic_kernel_recovers_the_magnet_pitch(quick_report):
    rep, _ = quick_report
    # and extrapolates θ2 beyond the training range better than the squared exponential
    ext = rep["checks"]["theta2_extrapolation_rms"]
    assert ext["locally_periodic"] < ext["squared_exponential"]
    assert rep["pitch_rel_error"] < 0.02
    assert rep["pitch_recovered"] == pytest.approx(wb.WireBonderConfig().magnet_pitch, rel=0.02)


def test_report_has_documented_keys_and_figures(quick_report):
    rep, out = quick_report
    on_disk = json.loads((out / "report.json").read_text())
    for key in ("test_positions", "magnet_pitch", "training_positions", "hyperparameters", "timings"):
        assert key in on_disk
    t = on_disk["test_positions"][0]
    assert set(t) >= {"position", "interpolation", "error_2norm"}
    assert set(t["error_2norm"]) >= {"center", "gp", "local"}
    assert all(len(v) == 2 for v in t["error_2norm"].values())
    for part in ("simulation", "ilcbf_updates", "gp_fit_squared_exponential"):
        assert on_disk["timings"][part] > 0
    for f in on_disk["figures"]:
        assert (out / f).exists()
    assert (out / "report.md").exists()


def test_same_seed_same_numbers(quick_report, tmp_path):
    rep, _ = quick_report
    again = wb.run(tmp_path, seed=0, quick=True, progress=False)
    for a, b in zip(rep["test_positions"], again["test_positions"]):
        assert a["error_2norm"] == b["error_2norm"]


# ------------------------------------------------------------------ configuration, hull, pitch start, design
def test_interpolation_is_decided_by_the_training_hull():
    """A test position 0.5 mm beyond the last training column extrapolates; ±23.5 mm interpolate."""
    study = wb.default_study()
    assert study.interpolation.tolist() == [True, True, True, True, True, False, False]
    import problems

    cfg = problems.parse_params(wb.Config, ["test_positions=((-0.0245, 0.01), (0.0, 0.0), (0.024, 0.0201))"])
    assert wb.default_study(cfg=cfg).interpolation.tolist() == [False, True, False]
    # the rule is the bounding box here (a rectangular grid): compare with it
    T = np.asarray(cfg.test_positions)
    box = (np.abs(T[:, 0]) <= 0.024) & (np.abs(T[:, 1]) <= 0.02)
    assert wb.default_study(cfg=cfg).interpolation.tolist() == box.tolist()


@pytest.mark.parametrize("pitch", [0.016, 0.020, 0.030])
def test_pitch_start_from_the_data_not_a_constant(pitch):
    """Lomb–Scargle of θ2 over ρ1 on the training grid finds the configured magnet pitch."""
    import problems

    cfg = problems.parse_params(wb.Config, [f"magnet_pitch={pitch}"])
    P = wb.default_study(cfg=cfg).training
    th2 = np.array([wb.effective_theta(p, cfg)[1] for p in P])
    p0, how = wb.pitch_start(P, th2)
    assert "Lomb" in how
    assert p0 == pytest.approx(pitch, rel=0.08)


def test_param_parsing_types_and_named_errors():
    import problems
    from gpff_opt.errors import InputError, InputTypeError

    cfg = problems.parse_params(wb.Config, ["magnet_pitch=0.02", "ripple_phase=1", "cogging2=0",
                                            "training_rho1=(-0.01, 0, 0.01)", "n_trials=16"])
    assert cfg.magnet_pitch == 0.02 and isinstance(cfg.ripple_phase, float) and cfg.cogging2 == 0.0
    assert cfg.training_rho1 == (-0.01, 0.0, 0.01) and cfg.n_trials == 16
    assert wb.Config().magnet_pitch == 0.024  # the defaults are untouched
    with pytest.raises(InputError, match="valid keys:.*magnet_pitch"):
        problems.parse_params(wb.Config, ["pitch=0.02"])
    with pytest.raises(InputTypeError, match="magnet_pitch.*number"):
        problems.parse_params(wb.Config, ["magnet_pitch=twenty"])
    with pytest.raises(InputTypeError, match="n_trials.*integer"):
        problems.parse_params(wb.Config, ["n_trials=2.5"])
    with pytest.raises(InputTypeError, match="test_positions.*tuple of tuples"):
        problems.parse_params(wb.Config, ["test_positions=(0.1, 0.2)"])
    with pytest.raises(InputError, match="KEY=VALUE"):
        problems.parse_params(wb.Config, ["magnet_pitch"])
    # every catalogue problem has a typed configuration
    for e in problems.CATALOGUE:
        mod = problems.load(e.name)
        assert problems.configure(mod, []) == mod.Config()


def test_cli_param_and_design_errors(capsys):
    from gpff_opt.cli import main

    assert main(["run", "wire-bonder", "--quiet", "--param", "pitch=0.02"]) == 2
    err = capsys.readouterr().err
    assert "unknown key" in err and "magnet_pitch (float)" in err
    assert main(["run", "example1", "--quiet", "--design", "mi"]) == 2
    assert "--design" in capsys.readouterr().err


def test_sequential_design_run(tmp_path):
    """--design feedforward --budget 9: start at the box's corners and centre, then 4 chosen
    candidates, each recorded with its criterion value; interpolation by the chosen hull."""
    rep = wb.run(tmp_path, seed=0, quick=True, progress=False, design="feedforward", budget=9)
    P = np.asarray(rep["training_positions"])
    cand = wb.design_candidates()
    assert P.shape == (9, 2)
    assert len(np.unique(P, axis=0)) == 9
    for p in P:
        assert np.min(np.max(np.abs(cand - p), axis=1)) < 1e-12
    np.testing.assert_allclose(P[:5], wb.design_start(cand))
    d = rep["design"]
    assert d["criterion"] == "feedforward" and d["stop_reason"] == "budget reached: 9 positions"
    chosen = [c for c in d["choices"] if c["criterion"] != "start"]
    assert len(chosen) == 4 and all(c["value"] > 0 and c["reason"] for c in chosen)
    assert [t["interpolation"] for t in rep["test_positions"]] == [True, True, True, True, False]
