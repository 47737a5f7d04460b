"""Targeted test of the diagnosis (gpff_opt/diagnosis/targeted.py): size and power against scipy's
distributions, and small flexible modes of the independent family that the omnibus gap test
does not see (issue #10: 600190, 600196 were "no_effect_found" before)."""

from functools import lru_cache

import numpy as np
import pytest
from scipy import stats

from gpff_opt.diagnosis import synthetic as sy
from gpff_opt.diagnosis.data import as_trial_data
from gpff_opt.diagnosis.residual import estimate_noise, residuals, run_model
from gpff_opt.diagnosis.selection import _whiten_flat
from gpff_opt.diagnosis.targeted import flip_basis, targeted_test


@lru_cache(maxsize=None)
def _noise_only(seed: int):
    """Condition means of trials measured on the nominal model itself (residual = sensor noise
    through the loop), their whitened residual, σ_w² and the flat time of every row."""
    rng = np.random.default_rng(seed)
    nom = sy.test_machine(1)
    conds = sy.design(nom, sy.jittered_positions(4, 1, rng))
    recs = sy.measure(nom, conds, noise_std=2e-8, repeats=2, seed=rng)
    full = as_trial_data(recs, nom)
    noise = estimate_noise(full, nom)
    data = full.condition_means()
    eps = _whiten_flat(residuals(data, run_model(nom, data)), noise[0], 0, data)
    t = data.flat_sample * data.Ts
    return data, noise[0], eps, t


class _Cand:
    def __init__(self, grid):
        self._grid = grid

    def grid(self):
        return self._grid


def _columns(data, t):
    w = np.sqrt(data.flat_weight)
    return lambda eta: (w * np.sin(2 * np.pi * eta["f"] * t + 0.3))[:, None]


def test_single_column_statistic_is_chi2_and_p_follows_scipy():
    # one grid point, (nearly) white whitened noise: T ~ χ²₁ (Kolmogorov–Smirnov against scipy),
    # the randomization p value is uniform and ranks the cases as the χ²₁ tail probability does
    # (it is conditional on the 16 trials' contributions, so not equal to it case by case)
    ps, Ts = [], []
    for seed in range(60):
        data, nz, eps, t = _noise_only(seed)
        basis = flip_basis(data, eps, nz, 0, n_resamples=4000, seed=seed)
        r = targeted_test(_Cand([{"f": 37.0}]), _columns(data, t), np.zeros((eps.size, 0)), eps, nz.sigma_w2, basis)
        Ts.append(r.statistic)
        ps.append(r.p_value)
    assert stats.kstest(Ts, stats.chi2(1).cdf).pvalue > 1e-3
    assert stats.kstest(ps, "uniform").pvalue > 1e-3
    assert stats.spearmanr(ps, stats.chi2.sf(Ts, 1)).statistic > 0.9


def test_scan_maximum_keeps_its_size():
    # a scan over 29 frequencies: the largest statistic is far above χ²₁ under the null, but the
    # randomization p value (the maximum is taken in every resample) stays uniform
    grid = [{"f": f} for f in np.arange(20.0, 301.0, 10.0)]
    ps, Ts = [], []
    for seed in range(60):
        data, nz, eps, t = _noise_only(seed)
        basis = flip_basis(data, eps, nz, 0, n_resamples=2000, seed=seed)
        r = targeted_test(_Cand(grid), _columns(data, t), np.zeros((eps.size, 0)), eps, nz.sigma_w2, basis)
        ps.append(r.p_value)
        Ts.append(r.statistic)
    assert stats.kstest(ps, "uniform").pvalue > 1e-3
    # the naive χ²₁ p value of the maximum would reject far more often than its level
    naive = np.mean(stats.chi2.sf(Ts, 1) < 0.05)
    assert naive > 0.3
    assert np.mean(np.asarray(ps) < 0.05) <= stats.binom.ppf(0.999, len(ps), 0.05) / len(ps)


def test_power_for_a_known_small_signature():
    # a column added with noncentrality λ = β²‖z‖²/σ_w² = 40 (an F ratio of 1.01 over the 32,000
    # samples, invisible to the omnibus test) is found at p < 1e-3 with the scan over 29 points
    grid = [{"f": f} for f in np.arange(20.0, 301.0, 10.0)]
    for seed in range(200, 205):
        data, nz, eps, t = _noise_only(seed)
        z = _columns(data, t)({"f": 130.0})[:, 0]
        eps1 = eps + np.sqrt(40.0 * nz.sigma_w2 / (z @ z)) * z
        basis = flip_basis(data, eps1, nz, 0, n_resamples=4000, seed=seed)
        r = targeted_test(_Cand(grid), _columns(data, t), np.zeros((eps.size, 0)), eps1, nz.sigma_w2, basis)
        assert r.p_value < 1e-3
        assert r.eta["f"] == 130.0


@pytest.mark.parametrize("seed, f_true", [(600190, 361.27), (600193, 450.2)])
def test_small_flexible_mode_of_the_independent_family_is_named(diagnosed_independent_case, seed, f_true):
    # the whole gap test is at the noise floor (p = 0.79 and 0.07 after the recalibration); the
    # mode's matched filter sees it (δSSE ≈ 124 and 215 σ_w²): named, alone, with its modal mass
    # and frequency within 5 % (its compliance is what the data resolve)
    machine, d = diagnosed_independent_case(seed)
    assert [e["name"] for e in d.to_dict()["effects"]] == ["flexible_mode"]
    p = d.to_dict()["effects"][0]["parameters"]
    m2 = machine.effects["flexible_mode"]["m2"]
    assert abs(p["freq_hz"] - f_true) / f_true < 0.05
    assert abs(p["m2"] - m2) / m2 < 0.05


def test_flexible_mode_beside_a_large_coulomb_friction_is_named(diagnosed_own_case):
    # own-family pair 100233: after Coulomb friction the remainder is 0.02 % of the gap (a
    # "trace", which stopped the selection before), yet the mode's matched filter sees it at
    # δSSE ≈ 5,900 σ_w² and it explains the whole trace: both effects named, the mode's frequency within 5 % and
    # its modal mass within 10 % (found 0.215 kg for 0.203 kg)
    truth, d = diagnosed_own_case(100233)
    named = sorted(e["name"] for e in d.to_dict()["effects"])
    assert named == ["coulomb_friction", "flexible_mode"]
    true_mode = next(e for e in truth.to_dict()["effects"] if e["name"] == "flexible_mode")["parameters"]
    found = next(e for e in d.to_dict()["effects"] if e["name"] == "flexible_mode")["parameters"]
    assert abs(found["freq_hz"] - true_mode["freq_hz"]) / true_mode["freq_hz"] < 0.05
    assert abs(found["m2"] - true_mode["m2"]) / true_mode["m2"] < 0.10


def test_targeted_pass_at_the_noise_floor_only_before_a_first_effect(monkeypatch):
    """After an accepted effect, a noise-floor stop is final (the targeted pass would cost one
    more scan of the library in every explained diagnosis); with ``targeted_after_effects`` the
    pass runs there too.  The ripple found, the verdict is the same either way."""
    import gpff_opt.diagnosis.selection as sel
    from gpff_opt.diagnosis import diagnose, synthetic as sy

    rng = np.random.default_rng(7)
    nom = sy.test_machine(1, Ts=sy.TS, bandwidths_hz=(100.0,))
    conds = sy.design(nom, sy.jittered_positions(5, 1, rng), n_samples=2000)
    truth = sy.build_truth(nom, [sy.TruthEffect("force_constant_ripple", 0,
                                                {"amplitude": 0.03, "pitch": 0.025, "phase": 0.3})], [0.03], [-0.1])
    recs = sy.measure(truth.model, conds, noise_std=2e-8, repeats=2, seed=7)
    calls = []
    real_pass = sel._targeted_pass

    def counting(eligible, state, *a, **k):
        calls.append(any(c.status == "accepted" for c in state.on_axis(a[3])))
        return real_pass(eligible, state, *a, **k)

    monkeypatch.setattr(sel, "_targeted_pass", counting)
    d = diagnose(nom, recs)
    assert [e["name"] for e in d.effects] == ["force_constant_ripple"]
    assert d.steps[-1].reason.startswith("the remaining gap is at the repeat-noise floor")
    assert not any(calls)                     # never run with the ripple already accepted

    real_fs = sel.forward_select
    import gpff_opt.diagnosis.engine as eng
    monkeypatch.setattr(eng, "forward_select", lambda *a, **k: real_fs(*a, **{**k, "targeted_after_effects": True}))
    calls.clear()
    d2 = diagnose(nom, recs)
    assert [e["name"] for e in d2.effects] == ["force_constant_ripple"]
    assert any(calls)                         # now run after the ripple, at the noise floor


def test_trace_rivals_are_other_kinds_within_half_of_the_best():
    from types import SimpleNamespace

    import gpff_opt.diagnosis.selection as sel

    def r(name, dsse):
        return SimpleNamespace(cand=SimpleNamespace(name=name, key=f"{name}[0]"), dsse=dsse)

    rip, cog, cab = r("force_constant_ripple", 2054.0), r("cogging", 2067.0), r("cable_slab", 2081.0)
    # 600125's trace (after its Coulomb friction): three kinds remove about the same
    assert [x.cand.name for x in sel._trace_rivals([rip, cog, cab])] == ["cable_slab", "cogging",
                                                                          "force_constant_ripple"]
    # one that stands alone (a second kind below half of it) is not rivalled
    mode = r("flexible_mode", 5900.0)
    assert sel._trace_rivals([mode, r("cogging", 0.49 * 5900.0)]) == []
    assert [x.cand.name for x in sel._trace_rivals([mode, r("cogging", 0.51 * 5900.0)])] == ["flexible_mode",
                                                                                             "cogging"]
    assert sel._trace_rivals([mode]) == []


def test_a_trace_every_kind_takes_up_alike_is_not_named(diagnosed_independent_case):
    # 600125: sharp Coulomb friction alone (PI-lead, 1.28-sample delay).  After it the remainder
    # is a trace (2e-6 of the gap) of the friction's discretisation; a ripple, a cogging force and
    # a cable slab each pass their targeted tests and remove 2,054–2,081 σ_w² of it.  Named before:
    # the ripple (amplitude 1e-4, explained share 0); now the trace is left unattributed
    mach, d = diagnosed_independent_case(600125)
    assert [e["name"] for e in d.effects] == ["coulomb_friction"]
    p = d.effects[0]["parameters"]
    true = mach.effects["coulomb_friction"]
    assert p["level"] == pytest.approx(true["level"], rel=0.05)
    assert p["v_eps"] == pytest.approx(true["v_eps"], rel=0.05)
    last = d.steps[-1].reason
    assert "explained about equally by" in last
    for kind in ("cable_slab", "cogging", "force_constant_ripple"):
        assert kind in last
