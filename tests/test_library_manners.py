"""Library manners: running a problem or writing a diagnosis changes no global state
(matplotlib backend, pyplot's open figures, environment variables, the root logger)."""

import logging
import os

import matplotlib
import pytest

import problems

# threadpoolctl (a dependency) sets KMP_DUPLICATE_LIB_OK when first imported; import it here so
# the comparison below sees only what gpff_opt itself would change.
import threadpoolctl  # noqa: F401,E402


@pytest.fixture
def svg_backend():
    """A backend other than the one the library might force (Agg), restored afterwards."""
    before = matplotlib.get_backend()
    matplotlib.use("svg", force=True)
    yield "svg"
    matplotlib.use(before, force=True)


@pytest.mark.parametrize("name", ["mass-damper", "example1"])
def test_running_a_problem_in_process_leaves_global_state_alone(name, svg_backend, tmp_path):
    import matplotlib.pyplot as plt

    env = dict(os.environ)
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    report = problems.load(name).run(tmp_path / name, seed=0, quick=True, progress=False)
    assert matplotlib.get_backend().lower() == svg_backend
    assert plt.get_fignums() == []                      # figures were not registered with pyplot
    assert dict(os.environ) == env
    assert root.handlers == handlers and root.level == level
    assert any(p.suffix == ".png" for p in (tmp_path / name).iterdir())   # the figures were still saved
    assert isinstance(report, dict)


def test_new_figure_is_outside_pyplot_and_saves(svg_backend, tmp_path):
    import matplotlib.pyplot as plt

    from gpff_opt.report import new_figure, save_figure

    fig = new_figure(figsize=(3, 2))
    fig.subplots().plot([0, 1], [1, 0])
    assert save_figure(fig, tmp_path, "line") == "line.png"
    assert (tmp_path / "line.png").stat().st_size > 0
    assert plt.get_fignums() == [] and matplotlib.get_backend().lower() == svg_backend


def test_progress_goes_through_logging_not_print(caplog, capfd):
    """``progress=True`` logs one INFO line per trial on the ``gpff_opt`` hierarchy and prints
    nothing; the caller decides where it goes."""
    from gpff_opt import ILCBF, ClosedLoop, ILCBFProblem, LinearTrial, acceleration, back_and_forth, learn
    from gpff_opt import mass_damper, pid_lowpass, velocity

    Ts = 1e-4
    ref = back_and_forth(5e-3, v_max=0.5, a_max=50, j_max=5e4, s_max=5e7, Ts=Ts, dwell=0.02)
    C = pid_lowpass(100.0, mass=2.0, Ts=Ts)
    machine = LinearTrial(ClosedLoop(mass_damper(2.0, 10.0, Ts), C), ref.r)
    problem = ILCBFProblem.from_closed_loop(ClosedLoop(mass_damper(2.4, 7.0, Ts), C),
                                            velocity(0) + acceleration(0), ref, force_limit=None)
    with caplog.at_level(logging.INFO, logger="gpff_opt"):
        learn(machine, ILCBF(problem), n_trials=3, progress=True)
    lines = [r for r in caplog.records if r.name == "gpff_opt.tuning.learning"]
    assert len(lines) == 3 and all(r.levelno == logging.INFO for r in lines)
    assert "trial   3/3" in lines[-1].getMessage()
    out, err = capfd.readouterr()
    assert out == "" and err == ""
