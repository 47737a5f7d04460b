"""The teaching exercises: every reference solution passes its checker, every untouched template
fails every step with the TODO's own instruction, plausible mistakes fail with numbers, notebooks
execute top to bottom (a script runner: code cells in order, one namespace, no Jupyter kernel),
and ``gpff exercise`` lists, starts, checks (in a time-limited subprocess) and reveals solutions."""

from __future__ import annotations

import argparse
import ast
import json
import re
import subprocess
import sys

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

import problems.exercises as ex
from gpff_opt import exercise_cli
from problems.exercises import framework as fw
from problems.exercises.build import main as build_main

NUMBERS = [e.number for e in ex.EXERCISES]


def _cli(argv):
    p = argparse.ArgumentParser(prog="gpff")
    sub = p.add_subparsers(dest="command")
    exercise_cli.add_parser(sub)
    return exercise_cli.run(p.parse_args(["exercise", *argv]))


# ---------------------------------------------------------------------------------- the course
def test_the_course_is_numbered_and_complete():
    assert NUMBERS == list(range(1, len(NUMBERS) + 1))
    for n in NUMBERS:
        text = ex.text(n)
        assert text.startswith(f"# Exercise {n} — ")
        for section in ("## Why it matters", "## What to do", "## Check"):
            assert section in text, (n, section)
        assert re.search(r"eq(s)?\. \(\d+\)|Example 1|Section", text), n
        chk = ex.checker(n)
        assert chk.STEPS and not hasattr(chk, "DEFAULT_SEED")    # seeds come from the student id


def test_templates_are_generated_from_the_solutions():
    assert build_main(["--check"]) == 0
    for n in NUMBERS:
        tpl, sol = ex.template_source(n), ex.solution_source(n)
        assert fw.BEGIN not in tpl and fw.END not in tpl
        n_gaps = sol.count(fw.BEGIN)
        assert n_gaps == len(ex.checker(n).STEPS)                 # one gap per checked step
        assert tpl.count("raise NotImplementedError(") == n_gaps
        assert tpl.count(fw.TODO) == n_gaps


def test_make_template_replaces_blocks_and_rejects_bad_markers():
    src = ("def f(x):\n    # TODO(student): double x\n    #                and return it\n"
           "    ### BEGIN SOLUTION\n    return 2 * x\n    ### END SOLUTION\n")
    out = fw.make_template(src)
    assert "return 2 * x" not in out
    assert "    raise NotImplementedError('double x and return it')" in out
    ns = {}
    exec(out, ns)
    with pytest.raises(NotImplementedError, match="double x and return it"):
        ns["f"](1)
    with pytest.raises(ValueError, match="TODO"):
        fw.make_template("def f():\n    ### BEGIN SOLUTION\n    pass\n    ### END SOLUTION\n")
    with pytest.raises(ValueError, match="without"):
        fw.make_template("def f():\n    # TODO(student): x\n    ### BEGIN SOLUTION\n    pass\n")
    with pytest.raises(ValueError, match="without"):
        fw.make_template("x = 1\n### END SOLUTION\n")


# ---------------------------------------------------------------------------------- solutions and templates
@pytest.mark.parametrize("n", NUMBERS)
def test_reference_solution_passes_its_checker(n):
    rep = ex.check(n, ex.solution_path(n))
    failed = [f"{s.name}: {s.measured} (target {s.target})" for s in rep.steps if not s.passed]
    assert rep.passed, failed
    assert len(rep.steps) == len(ex.checker(n).STEPS)
    for s in rep.steps:
        assert s.measured and s.target


@pytest.mark.parametrize("n", NUMBERS)
def test_untouched_template_fails_every_step_with_its_instruction(n):
    rep = ex.check(n, ex.template_path(n))
    assert not rep.passed
    todos = [node.exc.args[0].value for node in ast.walk(ast.parse(ex.template_source(n)))
             if isinstance(node, ast.Raise) and getattr(node.exc, "args", None)]
    prefix = "not implemented yet — "
    for s in rep.steps:
        assert not s.passed, s.name
        assert s.measured.startswith(prefix), s.measured
        assert s.measured[len(prefix):] in todos               # the TODO's own text: what to do
        assert len(s.hint) > 20 and s.target                    # and a hint and a target
    assert "not yet complete" in rep.format()


@pytest.mark.parametrize("n", NUMBERS)
def test_solution_notebook_executes_top_to_bottom(n, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("GPFF_EXERCISE_FIGURES", str(tmp_path / "figures"))
    nb = json.loads(json.dumps(ex.notebook(n, "solution")))     # exactly what is written to disk
    assert nb["nbformat"] == 4 and nb["nbformat_minor"] >= 5
    ids = [c["id"] for c in nb["cells"]]
    assert len(set(ids)) == len(ids) and all(re.fullmatch(r"[A-Za-z0-9_-]{1,64}", i) for i in ids)
    kinds = [c["cell_type"] for c in nb["cells"]]
    assert kinds[0] == "markdown" and "code" in kinds
    assert all(c["outputs"] == [] and c["execution_count"] is None for c in nb["cells"] if c["cell_type"] == "code")
    assert "".join(nb["cells"][0]["source"]).startswith(f"# Exercise {n}")
    ns = fw.execute_notebook(nb)                                # the last cell runs main()
    assert callable(ns["main"])
    figs = sorted(p.name for p in (tmp_path / "figures").glob("*.png"))
    assert len(figs) >= 2, figs


def test_template_notebook_fails_and_solution_notebook_passes(tmp_path):
    tpl = tmp_path / "exercise1.ipynb"
    tpl.write_text(json.dumps(ex.notebook(1, "template")), encoding="utf-8")
    rep = ex.check(1, tpl)
    assert rep.n_passed == 0 and len(rep.steps) == len(ex.checker(1).STEPS)
    nb = ex.notebook(1, "solution")
    nb["cells"].insert(1, {"cell_type": "code", "id": "magic", "metadata": {}, "outputs": [],
                           "execution_count": None, "source": ["%matplotlib inline\n", "!echo hi"]})
    sol = tmp_path / "exercise1_solution.ipynb"
    sol.write_text(json.dumps(nb), encoding="utf-8")
    assert ex.check(1, sol).passed                              # magics are commented out, main() not run


# ---------------------------------------------------------------------------------- plausible mistakes fail with numbers
def _variant(tmp_path, n, old, new, step, name="variant.py"):
    """Step ``step`` (1-based) of exercise n's checker on the reference solution with one mistake."""
    src = ex.solution_source(n)
    assert old in src
    p = tmp_path / name
    p.write_text(src.replace(old, new), encoding="utf-8")
    chk = ex.checker(n)
    seed = fw.seeds_for(n, "anonymous")[0]
    return fw.run_steps([chk.STEPS[step - 1]], fw.load_student(p), fw.Context(seed=seed, path=str(p)))[0]


def test_wrong_rest_convention_fails_exercise1_with_numbers(tmp_path):
    # np.diff with prepend=0 assumes r(−1) = 0, not r(0): wrong for a reference that does not start at 0
    s = _variant(tmp_path, 1, "v = np.diff(r, prepend=r[0]) / Ts", "v = np.diff(r, prepend=0.0) / Ts", 1)
    assert not s.passed
    val = float(re.search(r"= ([0-9.e+-]+)", s.measured).group(1))
    assert val > 1e-3                                           # measured number far above the target
    assert "rests at r(0)" in s.hint                             # the concept, not the code


def test_update_without_wdf_in_q_fails_exercise2(tmp_path):
    s = _variant(tmp_path, 2, "(H_e + Wdf * G) @ theta_j", "H_e @ theta_j", 2)
    assert not s.passed and "We only: " in s.measured           # right without W_Δf, wrong with it
    only = float(re.search(r"We only: ([0-9.e+-]+)", s.measured).group(1))
    full = float(re.search(r"We, Wf, Wdf: ([0-9.e+-]+)", s.measured).group(1))
    assert only < 1e-10 < 1e-3 < full


def test_unscaled_qp_or_ignored_limit_fails_exercise3(tmp_path):
    s = _variant(tmp_path, 3, "[cp.abs((Psi / s) @ x) <= f_max]", "[]", 1)
    assert not s.passed and "violated" in s.hint
    s = _variant(tmp_path, 3, "fl, fu = np.isfinite(lo), np.isfinite(hi)",
                 "fl, fu = np.zeros(lo.size, bool), np.zeros(hi.size, bool)", 2, "v2.py")
    assert not s.passed and "enumeration" in s.target           # a solver that ignores the constraints


def test_std_with_noise_and_bad_hyperparameters_fail_exercise4(tmp_path):
    s = _variant(tmp_path, 4, "var = sf2 - np.sum(v * v, axis=0)", "var = sf2 + sn2 - np.sum(v * v, axis=0)", 2)
    assert not s.passed and "latent" in s.hint
    # "forgot to optimise": the initial guess of the hyperparameters returned as is
    s = _variant(tmp_path, 4, "return tuple(float(v) for v in np.exp(best.x))", "return (1.0, 1.0, 1e-2)", 4, "v2.py")
    assert not s.passed and "several starts" in s.hint


def test_one_position_per_pitch_fails_exercise5(tmp_path):
    s = _variant(tmp_path, 5, "n = int(np.ceil((hi - lo) / (pitch / 4) - 1e-9)) + 1",
                 "n = int(np.ceil((hi - lo) / pitch - 1e-9)) + 1", 1)
    assert not s.passed and "pitch/4" in s.measured


def test_exceptions_wrong_shapes_and_missing_functions_are_reported(tmp_path):
    src = ex.template_source(1)
    bad = src.replace("def feedforward(r, Ts, m_hat, d_hat):",
                      "def feedforward(r, Ts, m_hat, d_hat):\n    return 1 / 0\n\n\ndef _old(r, Ts, m_hat, d_hat):")
    bad = bad.replace("def error_2norm(trial, Ts, m_hat, d_hat):",
                      "def error_2norm(trial, Ts, m_hat, d_hat):\n    return None\n\n\ndef _old2(trial, Ts, m_hat, d_hat):")
    bad = bad.replace("def error_from_mismatch(", "def renamed_error_from_mismatch(")
    p = tmp_path / "bad.py"
    p.write_text(bad, encoding="utf-8")
    rep = ex.check(1, p)
    s1, s2, s3 = rep.steps[:3]
    line = next(i for i, l in enumerate(bad.splitlines(), 1) if l.strip() == "return 1 / 0")
    assert "raised ZeroDivisionError" in s1.measured and f"line {line} in feedforward()" in s1.measured
    assert s2.measured.startswith("raised TypeError") or "wrong output" in s2.measured
    assert "defines no function 'error_from_mismatch'" in s3.measured


def test_a_file_that_does_not_run_is_one_failed_step(tmp_path):
    p = tmp_path / "broken.py"
    p.write_text("import numpy as np\n\ndef f(:\n    pass\n", encoding="utf-8")
    rep = ex.check(2, p)
    assert len(rep.steps) == 1 and not rep.passed
    assert rep.steps[0].name == "load the file" and "SyntaxError" in rep.steps[0].measured
    p.write_text("import sys\nsys.exit(3)\n", encoding="utf-8")
    rep = ex.check(2, p)
    assert rep.steps[0].name == "load the file" and "SystemExit" in rep.steps[0].measured
    other = tmp_path / "broken.txt"
    other.write_text("")
    with pytest.raises(ValueError, match=".py script or a .ipynb"):
        fw.student_source(other)


def test_percent_cells_and_notebook_code():
    src = '"""Doc."""\n\n# %%\nimport os\n\n# %% [markdown]\n# ## Title\n#\n# text\n\n# %%\nx = 1\n'
    cells = fw.percent_cells(src)
    assert cells == [("code", "import os"), ("markdown", "## Title\n\ntext"), ("code", "x = 1")]
    nb = fw.make_notebook(src, "# Text")
    assert [c["cell_type"] for c in nb["cells"]] == ["markdown", "code", "markdown", "code"]
    assert fw.notebook_code(nb) == "import os\n\nx = 1\n"
    with pytest.raises(RuntimeError, match="notebook cell 1 failed: NameError"):
        fw.execute_notebook(fw.make_notebook("# %%\nundefined_name\n"))


# ---------------------------------------------------------------------------------- the command line
def test_cli_list_show_start_solution(tmp_path, capsys):
    assert _cli(["list"]) == 0
    out = capsys.readouterr().out
    for e in ex.EXERCISES:
        assert f"{e.number}  {e.title}" in out
    assert _cli(["show", "3"]) == 0
    assert capsys.readouterr().out.startswith("# Exercise 3 — Constraints and solvers")
    assert _cli(["start", "4", str(tmp_path / "course")]) == 0
    files = sorted(p.name for p in (tmp_path / "course").iterdir())
    assert files == ["exercise4.ipynb", "exercise4.md", "exercise4.py"]
    assert (tmp_path / "course" / "exercise4.py").read_text() == ex.template_source(4)
    json.loads((tmp_path / "course" / "exercise4.ipynb").read_text())
    capsys.readouterr()
    assert _cli(["start", "4", str(tmp_path / "course")]) == 2              # refuses to overwrite
    assert "--force" in capsys.readouterr().err
    assert _cli(["start", "4", str(tmp_path / "course"), "--force"]) == 0
    assert _cli(["solution", "4"]) == 2                                      # not without --reveal
    assert "--reveal" in capsys.readouterr().err
    assert _cli(["solution", "4", "--reveal"]) == 0
    assert capsys.readouterr().out == ex.solution_source(4)
    assert _cli(["solution", "4", "--reveal", "--out", str(tmp_path / "sol")]) == 0
    assert (tmp_path / "sol" / "exercise4_solution.py").read_text() == ex.solution_source(4)
    assert _cli(["show", "99"]) == 2 and "no exercise" in capsys.readouterr().err
    assert _cli(["check", "1", str(tmp_path / "missing.py")]) == 2


def test_cli_check_grades_in_a_subprocess(tmp_path, capsys):
    ex.start(1, tmp_path)
    out_json = tmp_path / "grade.json"
    assert _cli(["check", "1", str(tmp_path / "exercise1.py"), "--json", str(out_json)]) == 1
    text = capsys.readouterr().out
    n1 = len(ex.checker(1).STEPS)
    assert "[FAIL]" in text and "hint:" in text and f"0 of {n1} steps passed" in text
    grade = json.loads(out_json.read_text())
    assert grade["passed"] is False and grade["n_passed"] == 0 and len(grade["steps"]) == n1
    sol = tmp_path / "solution1.py"
    sol.write_text(ex.solution_source(1), encoding="utf-8")
    assert _cli(["check", "1", str(sol), "--seed", "77"]) == 0                # another seed: still passes
    assert f"{n1} of {n1} steps passed" in capsys.readouterr().out


def test_subprocess_check_reports_a_timeout_and_an_early_exit(tmp_path):
    slow = tmp_path / "slow.py"
    slow.write_text(ex.solution_source(1).replace("def tune_by_hand(", "import time\ntime.sleep(60)\n\n\ndef tune_by_hand("),
                    encoding="utf-8")
    rep = ex.check_in_subprocess(1, slow, timeout=2.0)
    assert not rep.passed and rep.steps[-1].name == "finish within the time limit"
    assert "time limit of 2 s" in rep.steps[-1].measured
    quits = tmp_path / "quits.py"
    quits.write_text(ex.solution_source(1).replace("    m_hat, d_hat = 0.5 * sum(m_range), 0.0",
                                                   "    import os; os._exit(0)"), encoding="utf-8")
    rep = ex.check_in_subprocess(1, quits, timeout=60.0)
    assert [s.passed for s in rep.steps[:3]] == [True, True, True]   # reported before the process ended
    assert rep.steps[-1].name == "the check ran to the end" and not rep.passed


def test_console_entry_point_runs_on_its_own():
    res = subprocess.run([sys.executable, "-m", "gpff_opt.exercise_cli", "list"], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0 and "Feedforward by hand" in res.stdout


# ---------------------------------------------------------------------------------- exercise 6: hidden machines
def test_exercise6_start_writes_the_students_own_machine(tmp_path):
    from gpff_opt.io import load_trials
    from problems.exercises.ex6_diagnosis import machine as mc

    files = ex.start(6, tmp_path, extra={"student_id": "alice", "secret": "s3cret"})
    names = sorted(p.name for p in files)
    assert names == ["exercise6.ipynb", "exercise6.md", "exercise6.py", "measured6.npz", "nominal6.json"]
    src = (tmp_path / "exercise6.py").read_text()
    assert "STUDENT_ID = 'alice'" in src and 'STUDENT_ID = "anonymous"' not in src
    # with the secret the data are the machine the lecturer's check grades (its shown instance) …
    seed = mc.seed_for("alice", "s3cret")
    assert seed == fw.seeds_for(6, "alice", "s3cret")[0]
    nominal, trials, truth = mc._hidden_machine(seed)
    loaded = load_trials(tmp_path / "measured6.npz").records
    assert len(loaded) == len(trials) == 24
    assert all(np.array_equal(a.e, b.e) and np.array_equal(a.f, b.f) for a, b in zip(loaded, trials))
    # … without it, the practice machine of the id (the practice check's shown instance), not the graded one
    with pytest.raises(ValueError, match="secret"):
        mc.seed_for("alice", "")
    ex.start(6, tmp_path / "p1", extra={"student_id": "alice"})
    e1 = load_trials(tmp_path / "p1" / "measured6.npz").records[0].e
    _, practice = mc.measured_machine(fw.seeds_for(6, "alice", "")[0])
    assert np.array_equal(e1, practice[0].e) and not np.array_equal(e1, loaded[0].e)
    # the public names give data only
    assert not hasattr(mc, "hidden_machine") and "_hidden_machine" not in mc.__all__
    assert len(mc.measured_machine(seed)) == 2
    # the truth is printed nowhere by the checker (the untouched template: every step fails)
    te = truth.effects[0]
    rep = ex.check(6, tmp_path / "exercise6.py", extra={"secret": "s3cret"})
    assert rep.n_passed == 0 and len(rep.steps) == len(ex.checker(6).STEPS)
    values = [f"{v:.4g}" for v in te.parameters.values()]
    for s in rep.steps:
        text = s.measured + s.target + s.hint + s.lecturer
        assert te.name not in text and not any(v in text for v in values)
        assert mc.EFFECTS[te.name][0] not in text                     # nor its key parameter's name


def test_exercise6_noise_floor_without_the_repeat_correction_fails(tmp_path):
    src = ex.solution_source(6).replace("* np.sqrt(k / (k - 1))", "")
    p = tmp_path / "ex6.py"
    p.write_text(src, encoding="utf-8")
    res = fw.run_steps(ex.checker(6).STEPS[:3], fw.load_student(p), fw.Context(seed=1, path=str(p)))
    assert res[0].passed and not res[1].passed and "√(k/(k−1))" in res[1].hint
    rel = float(re.search(r"relative difference to the checker.s ([0-9.e+-]+)", res[1].measured).group(1))
    assert abs(rel - (1 - 1 / np.sqrt(2))) < 5e-3                # the missing factor √2 (printed to 2 digits)


def test_cli_exercise6_passes_the_student_id_and_secret_to_the_checker(tmp_path, capsys):
    d = tmp_path / "c6"
    assert _cli(["start", "6", str(d), "--student-id", "zed", "--secret", "s3"]) == 0
    assert (d / "measured6.npz").is_file() and (d / "nominal6.json").is_file()
    # a student who did every step but the decision itself
    old = "    # repeats share reference, start and feedforward: fit their mean (same β, 12 trials not 24)\n"
    src = ex.solution_source(6)
    assert old in src
    (d / "partial.py").write_text(src.replace(old, old + "    raise NotImplementedError('not yet')\n"), encoding="utf-8")
    out = tmp_path / "g.json"
    assert _cli(["check", "6", str(d / "partial.py"), "--student-id", "zed", "--secret", "s3", "--json", str(out)]) == 1
    grade = json.loads(out.read_text())
    assert [s["passed"] for s in grade["steps"]] == [True] * 6 + [False, True, True]
    assert "student id 'zed'" in grade["steps"][0]["measured"]
    assert "s3" not in capsys.readouterr().out
