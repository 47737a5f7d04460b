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
