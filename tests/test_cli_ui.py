"""gpff's user interface (issue #12): names in --help, output folders checked by a real write
before any work, one total time, tqdm bars only when asked for and only if installed."""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys

import pytest

from gpff_opt import cli
from gpff_opt.progress import bars_enabled, progress_bars, progress_iter, write_line


def _help(*args) -> str:
    res = subprocess.run([sys.executable, "-m", "gpff_opt.cli", *args, "--help"], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stderr
    return " ".join(res.stdout.split())  # argparse wraps lines


def test_light_name_lists_equal_the_registries():
    from gpff_opt.gp import available_fitters
    from gpff_opt.tuning import registered_solvers

    assert list(cli.SOLVER_NAMES) == list(registered_solvers())
    assert set(cli.FITTER_NAMES) == set(available_fitters())


@pytest.mark.parametrize("where", [(), ("run",)])
def test_help_lists_problems_solvers_and_fitters(where):
    import problems
    from gpff_opt.gp import available_fitters
    from gpff_opt.tuning import registered_solvers

    text = _help(*where)
    for name in [e.name for e in problems.CATALOGUE] + list(registered_solvers()) + list(available_fitters()):
        assert re.search(rf"(?<![\w-]){re.escape(name)}(?![\w-])", text), name


def test_building_the_parser_imports_no_registry():
    code = ("import sys; from gpff_opt.cli import build_parser; build_parser(); "
            "print([m for m in ('gpff_opt.tuning', 'gpff_opt.gp', 'numpy', 'matplotlib') if m in sys.modules])")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"


def _run(argv, capsys):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_out_that_is_an_existing_file_is_one_line_exit_2_before_work(tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("x")
    code, out, err = _run(["run", "mass-damper", "--quick", "--out", str(f)], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("gpff: error: --out:") and "existing file" in err


def test_out_that_cannot_be_created_is_one_line_exit_2_before_work(capsys):
    # /proc refuses new folders even to root (os.access says yes there: the real write decides)
    code, out, err = _run(["run", "mass-damper", "--quick", "--out", "/proc/gpff_cannot_be_here"], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("gpff: error: --out:"), err
    assert "running" not in err  # nothing started


def test_out_below_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    code, _, err = _run(["run", "mass-damper", "--out", str(f / "sub")], capsys)
    assert code == 2 and err.count("\n") == 1 and "--out" in err


def test_one_total_time(tmp_path, capsys):
    code, out, err = _run(["run", "example1", "--quick", "--out", str(tmp_path / "e1")], capsys)
    assert code == 0
    rep = json.loads((tmp_path / "e1" / "report.json").read_text())
    totals = re.findall(r"(\d+(?:\.\d+)?) s\b", out.splitlines()[0])
    assert totals == [f"{rep['seconds']['total']:.1f}"]
    assert not re.search(r"finished in|in total", err)     # progress lines carry no second total
    assert cli._total_seconds({"timings": {"total": 4.25}}, 9.0) == 4.25
    assert cli._total_seconds({"summary": []}, 9.0) == 9.0


def test_progress_iter_is_the_iterable_itself_unless_bars_are_on():
    items = [1, 2, 3]
    assert progress_iter(items) is items and not bars_enabled()


def test_progress_bars_draw_on_the_given_stream_and_end_with_the_scope():
    pytest.importorskip("tqdm")
    buf = io.StringIO()
    with progress_bars(file=buf) as on:
        assert on and bars_enabled()
        assert list(progress_iter(range(3), desc="positions", unit="position")) == [0, 1, 2]
        write_line("a log line", file=buf)
    assert not bars_enabled()
    text = buf.getvalue()
    assert "positions" in text and "/3 " in text and "a log line\n" in text  # a bar over 3 items


def test_without_tqdm_progress_bars_are_a_no_op(monkeypatch):
    monkeypatch.setitem(sys.modules, "tqdm", None)  # import tqdm → ImportError
    buf = io.StringIO()
    with progress_bars(file=buf) as on:
        assert on is False and not bars_enabled()
        items = [1, 2]
        assert progress_iter(items) is items
        write_line("plain", file=buf)
    assert buf.getvalue() == "plain\n"


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_cli_draws_bars_only_on_a_terminal_and_never_with_quiet(tmp_path, monkeypatch, capsys):
    pytest.importorskip("tqdm")
    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    assert cli.main(["run", "example1", "--quick", "--out", str(tmp_path / "a")]) == 0
    text = term.getvalue()
    assert "ILCBF" in text and "/4 " in text and "position/s" in text  # a bar over the 4 training positions
    assert "fitting the GP" in text                                     # the log lines are still there

    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    assert cli.main(["run", "example1", "--quick", "--quiet", "--out", str(tmp_path / "b")]) == 0
    assert term.getvalue() == ""

    monkeypatch.undo()
    assert cli.main(["run", "example1", "--quick", "--out", str(tmp_path / "c")]) == 0
    err = capsys.readouterr().err                                        # not a terminal: no bar
    assert "/4 " not in err and "it/s" not in err and "position/s" not in err and "fitting the GP" in err
