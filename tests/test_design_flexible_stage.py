"""The flexible-stage problem: its local-ILCBF limit and expected error norms against independent
computations (the trial loop, Monte Carlo over noise, the quasi-static snap model), and its report."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gpff_opt.plant.closed_loop import ClosedLoop, LinearTrial
from gpff_opt.tuning import ILCBF, ILCBFProblem, ILCBFWeights, learn
from problems import flexible_stage as fs

CFG = fs.Config()
POS = np.array([[0.0, 0.0], [0.12, -0.09], [-0.15, -0.15]])


@pytest.fixture(scope="module")
def local():
    return fs.LocalLimit(POS, CFG)


def test_ilcbf_trials_converge_to_the_closed_form_limit(local):
    """The closed-form limit θ∞ = (Φ̂ᵀΦ)⁻¹Φ̂ᵀSr is where the ILCBF trial loop (noisy trials,
    eq. (12)) ends up: same θ to the trial scatter."""
    ref = fs.reference(CFG)
    prob = ILCBFProblem.from_closed_loop(fs.nominal_loop(CFG), fs.basis(), ref,
                                         weights=ILCBFWeights(We=1.0, Wf=0.0, Wdf=0.0))
    for k, p in enumerate(POS):
        tr = LinearTrial(ClosedLoop(fs.plant(p, CFG), fs.controller(CFG)), ref.r, position=p,
                         noise_std=CFG.noise_std, seed=k)
        h = learn(tr, ILCBF(prob, theta0=[1.1 * CFG.mass, 0.0]), CFG.n_trials)
        th = h.theta_of_trials(*CFG.gp_trials)
        np.testing.assert_allclose(th.mean(axis=0), local.theta[k], rtol=2e-3)
        # and the measured error 2-norm of the last trials is the expected one of θ∞
        assert h.error_2norm[-3:, 0].mean() == pytest.approx(local.error_2norm(local.theta)[k], rel=0.05)


def test_expected_error_norm_matches_monte_carlo(local):
    """E‖e‖² = ‖Sr − Φθ‖² + σ² Σ_k Σ_{i≤k} s_i², checked by averaging noisy trials."""
    ref = fs.reference(CFG)
    p = POS[1]
    theta = local.theta[1] * np.array([1.0, 0.9])  # a 10 % snap error
    psi = fs.basis().evaluate(ref)
    cfg = fs.Config(noise_std=2e-6)  # noise large enough to matter in the norm
    loc = fs.LocalLimit(POS[1:2], cfg)
    tr = LinearTrial(ClosedLoop(fs.plant(p, cfg), fs.controller(cfg)), ref.r, position=p, noise_std=cfg.noise_std,
                     seed=0)
    f = psi.force(theta)
    sq = np.mean([np.sum(tr(f).e[:, 0] ** 2) for _ in range(400)])
    assert np.sqrt(sq) == pytest.approx(loc.error_2norm(theta)[0], rel=0.01)


def test_theta_snap_follows_the_quasi_static_mode_model(local):
    """Below the mode, G⁻¹ ≈ m δ² − (mγ/ω²) δ⁴: θ_snap ≈ −mγ(ρ)/ω² (the limit adds the loop's
    weighting; 25 % covers the next term of the expansion at the reference's frequencies),
    θ_acc ≈ m; θ_snap varies with ρ as γ does."""
    w = 2 * np.pi * CFG.mode_hz
    quasi = -CFG.mass * fs.gamma(POS, CFG) / w**2
    np.testing.assert_allclose(local.theta[:, 1], quasi, rtol=0.25)
    np.testing.assert_allclose(local.theta[:, 0], CFG.mass, rtol=1e-3)
    order = np.argsort(fs.gamma(POS, CFG))
    assert np.all(np.diff(-local.theta[order, 1]) > 0)


def test_quick_run_report(tmp_path):
    cfg = fs.Config(grid=7, n_random=3, budget=6)
    rep = fs.run(tmp_path, quick=True, progress=False, cfg=cfg)
    on_disk = json.loads((tmp_path / "report.json").read_text())
    designs = [c["design"] for c in on_disk["cases"]]
    assert designs == ["mi", "variance", "feedforward", "mi (9)", "grid 3x3", "random"]
    cand = fs.grid_positions(cfg)
    for c in on_disk["cases"]:
        assert c["max_gp_over_local"] >= c["median_gp_over_local"] > 0
        # every design is also scored on the whole test grid; inside its hull the worst case is no worse
        assert c["all_max_gp_over_local"] >= c["max_gp_over_local"]
        if c["design"] in ("mi", "variance", "feedforward", "mi (9)"):
            P = np.asarray(c["positions"])
            n = 9 if c["design"] == "mi (9)" else 6
            assert len(P) == n and len(np.unique(P, axis=0)) == n
            assert all(np.min(np.max(np.abs(cand - p), axis=1)) < 1e-12 for p in P)
    assert len(on_disk["design_mi"]["choices"]) == 6
    mi = next(c for c in on_disk["cases"] if c["design"] == "mi")
    rnd = next(c for c in on_disk["cases"] if c["design"] == "random")
    # the checks compare designs on the same (whole) test grid
    assert on_disk["checks"]["mi_beats_median_random"] == (mi["all_max_gp_over_local"] < rnd["all_max_gp_over_local"])
    for f in on_disk["figures"]:
        assert (tmp_path / f).exists()
