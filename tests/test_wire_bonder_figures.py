"""The wire-bonder study's figures, report.md and messages (issue #12): what they show is checked
against the report's own numbers and against references that share no code with the plotting."""

from __future__ import annotations

import logging
import re

import numpy as np
import pytest

from problems import wire_bonder as wb


class _Collect(logging.Handler):
    def __init__(self):
        super().__init__(logging.INFO)
        self.records = []

    def emit(self, record):
        self.records.append(record)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("wbfig")
    lib = logging.getLogger("gpff_opt")
    h, level = _Collect(), lib.level
    lib.addHandler(h)
    lib.setLevel(logging.INFO)
    try:
        rep = wb.run(out, seed=0, quick=True, progress=True)
    finally:
        lib.removeHandler(h)
        lib.setLevel(level)
    return rep, out, [r.getMessage() for r in h.records]


def _texts(fig) -> list[str]:
    """Every piece of text in a figure: titles, labels, tick labels, legend entries."""
    from matplotlib.text import Text

    return [t.get_text() for t in fig.findobj(Text) if t.get_text()]


def test_fig5_shows_every_trial_and_each_theta_over_its_own_final_value(study):
    rep, _, _ = study
    fig = rep["figure_objects"]["fig5_convergence"]
    ax_e, ax_t = fig.axes[:2]
    n = rep["n_trials"]
    for line in ax_e.get_lines():
        assert list(line.get_xdata()) == list(range(1, n + 1))
        assert line.get_ydata()[0] == 1.0           # normalised by trial 1
    th_lines = [ln for ln in ax_t.get_lines() if ln.get_label().startswith("θ")]
    assert {ln.get_label().split(" /")[0] for ln in th_lines} == {"θ2", "θ4"}
    for ln in th_lines:
        k = ln.get_label().split(" /")[0]
        assert ln.get_label().startswith(f"{k} / {k}(")   # θ4 is divided by θ4, not by θ2
        assert len(ln.get_ydata()) == n and ln.get_ydata()[-1] == 1.0
        assert abs(ln.get_ydata()[0] - 1) < 0.01          # converged values, not θ4/θ2 ≈ 3
    assert any(f"all {n} trials" in t for t in _texts(fig))


def test_fig7_8_one_curve_per_row_that_differs_band_legend_true_theta_and_visible_markers(study):
    rep, _, _ = study
    fig = rep["figure_objects"]["fig7_8_theta_over_position"]
    hyper = rep["hyperparameters"]["squared_exponential"]
    cfg = wb.WireBonderConfig()
    for ax, p, other in ((fig.axes[0], 1, 1), (fig.axes[1], 3, 0)):
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert "GP ±2σ" in labels
        means = [ln for ln in ax.get_lines() if ln.get_label().startswith("GP mean")]
        at_upper = f"length_scale[{other}]" in hyper[p]["at_bound"] and hyper[p][f"length_scale[{other}]"] > 0.5
        if at_upper:   # the second row is the same curve: drawn once, said in the legend
            assert len(means) == 1
            assert any("the same curve" in t and "upper bound" in t for t in labels)
        # the true θ: the force least-squares fit over the move, evaluated here by hand at a few points
        (truth,) = [ln for ln in ax.get_lines() if ln.get_label().startswith("true θ")]
        x = np.asarray(truth.get_xdata()) * 1e-3
        for i in (0, len(x) // 3, len(x) - 1):
            pos = np.array([x[i], 0.0]) if p == 1 else np.array([0.0, x[i]])
            ref = _theta_by_hand(pos, cfg)
            assert truth.get_ydata()[i] == pytest.approx(ref[p], rel=1e-9)
        marks = [ln for ln in ax.get_lines() if ln.get_label().startswith("ILCBF θ")]
        assert marks and all(ln.get_markersize() >= 5 for ln in marks)
        n_obs = sum(len(ln.get_xdata()) for ln in marks)
        assert n_obs == len(rep["training_positions"]) * (rep["gp_trials"][1] - rep["gp_trials"][0] + 1)


def _theta_by_hand(pos, cfg):
    """θ of the ideal force fitted over the move with plain numpy: velocity and acceleration by the
    paper's backward differences δ = (1 − q⁻¹)/Ts of the setpoint (not the package's basis code)."""
    r = wb.reference(cfg).r
    Ts = cfg.Ts
    v = np.diff(r, axis=0, prepend=r[:1]) / Ts
    a = np.diff(v, axis=0, prepend=v[:1]) / Ts
    k = 1 + cfg.ripple_amplitude * np.sin(2 * np.pi * (pos[0] + r[:, 0]) / cfg.magnet_pitch + cfg.ripple_phase)
    m2 = cfg.m2 * (1 + cfg.mass2_variation * ((pos[1] + r[:, 1]) / (cfg.range_mm * 1e-3)) ** 2)
    f1 = (cfg.m1 * a[:, 0] + cfg.d1 * v[:, 0]) / k
    th1 = np.linalg.lstsq(np.column_stack([v[:, 0], a[:, 0]]), f1, rcond=None)[0]
    f2 = m2 * a[:, 1] + cfg.d2 * v[:, 1] + cfg.coulomb2 * np.tanh(v[:, 1] / cfg.v_eps)
    th2 = np.linalg.lstsq(np.column_stack([v[:, 1], a[:, 1], np.tanh(v[:, 1] / cfg.v_eps)]), f2, rcond=None)[0]
    return np.array([th1[0], th1[1], th2[0], th2[1], th2[2]])


def test_fig9_says_centre_and_gives_coordinates(study):
    rep, _, _ = study
    fig = rep["figure_objects"]["fig9_error_norms"]
    texts = _texts(fig)
    assert not any("center" in t.lower() for t in texts)
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert legend == ["centre", "GP", "local ILCBF"]
    ticks = [t.get_text() for t in fig.axes[1].get_xticklabels()]
    for tick, t in zip(ticks, rep["test_positions"]):
        nums = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", tick)]
        assert nums == pytest.approx([1e3 * t["position"][0], 1e3 * t["position"][1]], abs=1e-9)
        assert tick.endswith("*") == (not t["interpolation"])
    # bar heights are the report's error 2-norms
    heights = sorted(b.get_height() for b in fig.axes[0].patches)
    ref = sorted(t["error_2norm"][m][0] for t in rep["test_positions"] for m in ("center", "gp", "local"))
    assert heights == pytest.approx(ref, rel=1e-12)


def test_fig10_has_centre_gp_and_local(study):
    rep, _, _ = study
    fig = rep["figure_objects"]["fig10_time_domain"]
    lines = fig.axes[0].get_lines()
    assert [ln.get_label() for ln in lines] == ["centre", "GP", "local ILCBF"]
    # each curve's 2-norm (nm → m) is that of one evaluation trial: within the spread of the n_eval mean
    t2 = rep["test_positions"][1]["error_2norm"]
    for ln, m in zip(lines, ("center", "gp", "local")):
        norm = np.linalg.norm(np.asarray(ln.get_ydata()) * 1e-9)
        assert norm == pytest.approx(t2[m][0], rel=0.05)


def test_report_md_gives_exact_coordinates_and_the_bounds(study):
    rep, out, _ = study
    md = (out / "report.md").read_text(encoding="utf-8")
    rows = [ln for ln in md.splitlines() if re.match(r"\| \d+ \| \(", ln)]
    assert len(rows) == len(rep["test_positions"])
    for row, t in zip(rows, rep["test_positions"]):
        a, b = re.match(r"\| \d+ \| \(([^,]+), ([^)]+)\)", row).groups()
        assert [float(a), float(b)] == pytest.approx([1e3 * v for v in t["position"]], abs=1e-9)
    assert "(-23.5, 10)" in md  # was "(-24, 10)"
    for model, entries in rep["hyperparameters"].items():
        for k, h in enumerate(entries or []):
            for name in h["at_bound"]:
                assert re.search(rf"GP of θ{k + 1} \([^)]*\): .*{re.escape(name)} = .* bound", md), (model, k, name)


def test_format_mm_is_exact_to_a_micrometre():
    for v, text in ((-0.0245, "-24.5"), (0.01, "10"), (0.0, "0"), (-0.0, "0"), (0.0235, "23.5"), (0.001234, "1.234")):
        assert wb.format_mm(v) == text


def test_messages_use_metres_and_one_total(study):
    rep, _, messages = study
    assert messages, "progress=True logs"
    assert not any(re.search(r"\bmm\b", m) for m in messages), [m for m in messages if " mm" in m]
    pos = [m for m in messages if "test position" in m]
    assert len(pos) == len(rep["test_positions"])
    for m, t in zip(pos, rep["test_positions"]):
        nums = [float(v) for v in re.search(r"ρ = \(([^)]*)\) m", m).group(1).split(",")]
        assert nums == pytest.approx(t["position"], abs=1e-12)
    assert not any(re.search(r"\bmm\b", s) for s in rep["summary"])
    (tline,) = [s for s in rep["summary"] if s.startswith("time:")]
    assert tline.startswith(f"time: {rep['timings']['total']:.1f} s in total")
    parts = sum(rep["timings"][k] for k in ("training_ilcbf", "gp_fit_squared_exponential", "gp_fit_locally_periodic",
                                            "figures"))
    assert parts <= rep["timings"]["total"]  # the total covers the figures too
    for line in rep["hyperparameters_at_bound"]:
        assert any(line in m for m in messages)  # said in the log, not only in JSON
