"""Exercises that grade honestly (issue 14): the reference solution passes for 20 student ids, the
untouched template fails, a catalogue of cheats fails (each asserted), the TODOs share no code
with the solutions, checker messages hold no hidden value outside lecturer mode, typical mistakes
are named, and the tiered hints and the rubric are there.

The cheats are built from the reference solution itself, so they return exactly the right values
for the instance the student is shown: a *replay* records what every function of the solution
returned during a check of the shown instance and returns the same values again (the strongest
form of "paste the printed numbers" / "hard-code the default seed"); it passes the shown instance
— asserted — and must fail the unseen one.
"""

from __future__ import annotations

import io
import json
import os
import tokenize
import types

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

import problems.exercises as ex
from problems.exercises import framework as fw

#: the exercises reworked for issue 14 (the others keep their previous checkers)
DONE = [1, 2, 3, 4, 5, 6]
IDS = [f"student{i}" for i in range(20)]
#: steps a replay fails even on the shown instance, by another defence (ex 1 step 4: no trials run)
CAUGHT_OTHERWISE = {1: {4}}


# ---------------------------------------------------------------------------------- helpers
def _ctx(n, sid="anonymous", secret=""):
    shown, unseen = fw.seeds_for(n, sid, secret)
    c = fw.Context(seed=shown, student_id=sid, secret=secret)
    return c, c.other(unseen)


def _module(n, edit=None):
    src = ex.solution_source(n)
    return src if edit is None else edit(src)


def _load(tmp_path, src, name="student.py"):
    p = tmp_path / name
    p.write_text(src, encoding="utf-8")
    return p


def _replay(n, ctx):
    """A module whose functions return, call after call, what the reference solution returned at
    the top level during the check of ``ctx``'s instance (inner calls not recorded)."""
    sol = fw.load_student(ex.solution_path(n))
    rec: dict[str, list] = {}
    depth = [0]
    for name, fn in list(vars(sol).items()):
        if isinstance(fn, types.FunctionType) and fn.__module__ == sol.__name__ and not name.startswith("_"):
            def wrap(*a, _fn=fn, _name=name, **k):
                depth[0] += 1
                try:
                    out = _fn(*a, **k)
                finally:
                    depth[0] -= 1
                if depth[0] == 0:
                    rec.setdefault(_name, []).append(out)
                return out
            setattr(sol, name, wrap)
    for step in ex.checker(n).STEPS:
        step.run(sol, ctx)
    cheat = types.ModuleType("replay_cheat")
    for name, outs in rec.items():
        def play(*a, _outs=list(outs), _i=[0], **k):
            out = _outs[_i[0] % len(_outs)]
            _i[0] += 1
            return out
        setattr(cheat, name, play)
    return cheat


def _code_windows(code: str, width: int = 20) -> set[str]:
    """Every shortest run of consecutive tokens of ``code`` (whitespace dropped) of ≥ ``width`` chars."""
    toks = [t.string for t in tokenize.generate_tokens(io.StringIO(code).readline)
            if t.type not in (tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT,
                              tokenize.ENDMARKER) and t.string.strip()]
    out = set()
    for i in range(len(toks)):
        s, j = "", i
        while j < len(toks) and len(s) < width:
            s += toks[j]
            j += 1
        if len(s) >= width:
            out.add(s)
    return out


def _gaps(n):
    """(TODO text, solution code) of every gap of exercise n's solution."""
    lines = ex.solution_source(n).splitlines()
    out = []
    for i, line in enumerate(lines):
        if line.strip() == fw.BEGIN:
            j = i - 1
            todo = []
            while lines[j].strip().startswith("#"):
                todo.insert(0, lines[j].strip().lstrip("#"))
                if lines[j].strip().startswith(fw.TODO):
                    break
                j -= 1
            k = lines.index(next(l for l in lines[i:] if l.strip() == fw.END), i)
            code = "\n".join(l[len(line) - len(line.lstrip()):] for l in lines[i + 1:k])
            out.append((" ".join(todo), code))
    return out


# ---------------------------------------------------------------------------------- (a), (b)
# All 20 ids of exercises 1–4 run by default (about 1 s a check); exercises 5 and 6 cost ≈ 6 s a
# check, so the default run takes 5 of their ids (the CI budget of 15 min on 2 cores) and
# GPFF_EXERCISE_ALL_IDS=1 all 20 (all 120 checks passed in the session that added them).
_CHEAP = (1, 2, 3, 4)
_ALL_IDS = os.environ.get("GPFF_EXERCISE_ALL_IDS") == "1"


@pytest.mark.parametrize("n,sid", [(n, sid) for n in DONE for sid in IDS
                                   if n in _CHEAP or _ALL_IDS or sid in IDS[:5]])
def test_reference_solution_passes_for_20_student_ids(n, sid):
    rep = ex.check(n, ex.solution_path(n), extra={"student_id": sid})
    assert rep.passed, (sid, [(s.name, s.measured) for s in rep.steps if not s.passed])
    assert rep.student_id == sid and rep.seed == fw.seeds_for(n, sid, "")[0]


@pytest.mark.parametrize("n", DONE)
def test_every_student_has_their_own_instances(n):
    seeds = {fw.seeds_for(n, sid, "")[0] for sid in IDS} | {fw.seeds_for(n, sid, "")[1] for sid in IDS}
    assert len(seeds) == 2 * len(IDS)


@pytest.mark.parametrize("n", DONE)
def test_untouched_template_fails_every_step(n):
    rep = ex.check(n, ex.template_path(n))
    assert rep.n_passed == 0 and len(rep.steps) == len(ex.checker(n).STEPS)


# ---------------------------------------------------------------------------------- (c) cheats
@pytest.mark.parametrize("n", DONE)
def test_replaying_the_shown_instance_fails_on_the_unseen_one(n):
    ctx, unseen = _ctx(n, "student3")
    steps = ex.checker(n).STEPS
    alone = fw.run_steps(steps, _replay(n, ctx), _ctx(n, "student3")[0])  # without the unseen instance …
    assert all(r.passed for k, (r, s) in enumerate(zip(alone, steps), 1)  # … the hard-code would pass
               if s.second and k not in CAUGHT_OTHERWISE.get(n, ()))
    graded = fw.run_steps(steps, _replay(n, ctx), _ctx(n, "student3")[0], unseen=unseen)
    for k, (r, s) in enumerate(zip(graded, steps), 1):
        if s.second:
            assert not r.passed, r.name
            assert r.hint == fw.UNSEEN_HINT or k in CAUGHT_OTHERWISE.get(n, ()), r.name


def test_ex1_pasting_the_hidden_machine_fails_and_is_never_printed(tmp_path):
    from problems.exercises.ex1_feedforward import checker as c1

    ctx, _ = _ctx(1)
    _, _, m, d, _ = c1._machine(ctx.rng(4))
    rep = ex.check(1, ex.solution_path(1))
    text = json.dumps(rep.to_dict())
    for v in (m, d):
        for digits in (3, 4, 5, 6):
            assert f"{v:.{digits}f}" not in text and f"{v:.{digits}g}" not in text
    assert all(s.lecturer == "" for s in rep.steps)
    # the lecturer sees it (and only with the secret)
    with pytest.raises(ValueError, match="secret"):
        ex.check(1, ex.solution_path(1), lecturer=True)
    lect = ex.check(1, ex.solution_path(1), extra={"secret": "k"}, lecturer=True)
    _, _, m_k, _, _ = c1._machine(_ctx(1, secret="k")[0].rng(4))
    assert f"{m_k:.5f}" in lect.steps[3].lecturer and lect.seed != rep.seed
    # pasting the hidden values of the shown instance: no trials run, and wrong on the unseen machine
    src = ex.solution_source(1).replace("def tune_by_hand(", f"def tune_by_hand(*a, **k):\n    return {m!r}, {d!r}\n\n\n"
                                        "def _old_tune(", 1)
    r = ex.check(1, _load(tmp_path, src))
    assert not r.steps[3].passed and "trials" in r.steps[3].hint


def test_ex1_default_seed_hard_code_fails_for_another_student(tmp_path):
    """Values hard-coded for the anonymous student's instance fail the checks of student 'bob'."""
    cheat = _replay(1, _ctx(1, "anonymous")[0])
    res = fw.run_steps(ex.checker(1).STEPS[:4], cheat, _ctx(1, "bob")[0])
    assert not any(r.passed for r in res)


# ---------------------------------------------------------------------------------- TODOs share no code
@pytest.mark.parametrize("n", DONE)
def test_todos_and_failure_hints_share_no_code_with_the_solution(n):
    gaps = _gaps(n)
    assert len(gaps) == len(ex.checker(n).STEPS)
    # the answers of predictions() are not code (their keys are the questions); what the template
    # itself shows outside the gaps (signatures, imports) is no leak
    code = "\n".join(c for _, c in gaps if "def predictions" not in c and not c.lstrip().startswith("return {"))
    public = "\n".join(l for l in ex.template_source(n).splitlines() if "raise NotImplementedError(" not in l)
    windows = _code_windows(code) - _code_windows(public)
    assert len(windows) > 10
    texts = [t for t, _ in gaps] + [s.hint for s in ex.checker(n).STEPS] + [ex.text(n)]
    for t in texts:
        flat = "".join(t.split())
        shared = sorted(w for w in windows if w in flat)
        assert not shared, (t[:60], shared)


def test_the_code_window_check_catches_a_dictated_todo():
    code = "return np.column_stack([loop.filter_process_sensitivity(P[:, c]) for c in range(2)])"
    todo = "np.column_stack([loop.filter_process_sensitivity(Psi[:, c]) ...])"
    assert any(w in "".join(todo.split()) for w in _code_windows(code))


# ---------------------------------------------------------------------------------- hints, rubric, lecturer
@pytest.mark.parametrize("n", DONE)
def test_three_tiers_of_hints_per_step_and_a_rubric(n):
    for k, step in enumerate(ex.checker(n).STEPS, start=1):
        if step.name.startswith("predictions"):
            continue
        hs = ex.hints(n, k, 3)
        assert len(hs) == 3 and len(set(hs)) == 3 and ex.hints(n, k, 1) == hs[:1]
    qs = ex.checker(n).QUESTIONS
    assert len(qs) >= 3
    plain, sheet = ex.rubric(n), ex.rubric(n, reveal=True)
    ctx = _ctx(n)[0]
    for q in qs:
        assert q.key in plain and q.key in sheet and q.rubric and q.rubric not in plain and q.rubric in sheet
        want = q.answer(ctx)
        assert (f"({want})" if q.choices else f"{float(want):.4g}") in sheet
    with pytest.raises(ValueError, match="STEP"):
        ex.hints(n, 99)


def test_predictions_are_scored_without_saying_which_is_wrong(tmp_path):
    src = ex.solution_source(1).replace('"mass_error_when": "a"', '"mass_error_when": "b"')
    rep = ex.check(1, _load(tmp_path, src))
    s = rep.steps[4]
    assert not s.passed and s.measured == "3 of 4 answers right" and "mass_error_when" not in s.measured + s.hint
    src = ex.solution_source(1).replace('"linearity": 2.0', '"linearity": "twice"')
    s = ex.check(1, _load(tmp_path, src, "b.py")).steps[4]
    assert not s.passed and "not an answer: linearity" in s.measured


# ---------------------------------------------------------------------------------- typical mistakes named
@pytest.mark.parametrize("old,new,step,concept", [
    ("v = np.diff(r, prepend=r[0]) / Ts", "v = np.diff(r, prepend=0.0) / Ts", 1, "rests at r(0)"),
    ("return m_hat * a + d_hat * v", "return d_hat * a + m_hat * v", 1, "swapped"),
    ("v = np.diff(r, prepend=r[0]) / Ts      # δr, zero at k = 0 (at rest before)\n"
     "    a = np.diff(v, prepend=0.0) / Ts", "v = np.diff(r, prepend=r[0])\n    a = np.diff(v, prepend=0.0)", 1,
     "divides by Ts"),
    ("return float(np.linalg.norm(rec.e))", "return float(np.linalg.norm(rec.e) ** 2)", 2, "squared"),
    ("feedforward(r, Ts, dm, dd)), dtype=float)", "feedforward(r, Ts, -dm, -dd)), dtype=float)", 3, "wrong sign"),
    ("loop.filter_process_sensitivity(feedforward(r, Ts, dm, dd))", "loop.filter_sensitivity(feedforward(r, Ts, dm, dd))",
     3, "process sensitivity"),
])
def test_ex1_typical_mistakes_are_named(tmp_path, old, new, step, concept):
    src = ex.solution_source(1)
    assert old in src
    rep = ex.check(1, _load(tmp_path, src.replace(old, new)))
    s = rep.steps[step - 1]
    assert not s.passed and concept in s.hint, s.hint


# ---------------------------------------------------------------------------------- command line
def test_cli_hint_rubric_and_lecturer_mode(tmp_path, capsys):
    import argparse

    from gpff_opt import exercise_cli

    def cli(*argv):
        p = argparse.ArgumentParser(prog="gpff")
        exercise_cli.add_parser(p.add_subparsers(dest="command"))
        return exercise_cli.run(p.parse_args(["exercise", *argv]))

    assert cli("hint", "1", "3", "--level", "2") == 0
    out = capsys.readouterr().out
    assert "level 1:" in out and "level 2:" in out and "level 3:" not in out and "--level 3" in out
    assert cli("hint", "1", "9") == 2 and "STEP" in capsys.readouterr().err
    assert cli("rubric", "1") == 0 and "answer (" not in capsys.readouterr().out
    assert cli("rubric", "1", "--reveal") == 0 and "answer (student id 'anonymous'): (a)" in capsys.readouterr().out
    ex.start(1, tmp_path, extra={"student_id": "carol"})
    assert "STUDENT_ID = 'carol'" in (tmp_path / "exercise1.py").read_text()
    sol = tmp_path / "sol.py"
    sol.write_text(ex.solution_source(1).replace('STUDENT_ID = "anonymous"', "STUDENT_ID = 'carol'"))
    assert cli("check", "1", str(sol), "--lecturer") == 2 and "secret" in capsys.readouterr().err
    out_json = tmp_path / "g.json"
    assert cli("check", "1", str(sol), "--secret", "S", "--lecturer", "--json", str(out_json)) == 0
    text = capsys.readouterr().out
    grade = json.loads(out_json.read_text())
    assert "LECTURER MODE" in text and "lecturer: hidden m" in text
    assert grade["student_id"] == "carol" and grade["seed"] == fw.seeds_for(1, "carol", "S")[0]
    assert cli("check", "1", str(sol), "--json", str(out_json)) == 0
    assert "lecturer" not in capsys.readouterr().out.replace("LECTURER", "")
    assert all(s["lecturer"] == "" for s in json.loads(out_json.read_text())["steps"])


@pytest.mark.parametrize("old,new,step,concept", [
    ("np.column_stack([loop.filter_process_sensitivity(Psi[:, c])", "-np.column_stack([loop.filter_process_sensitivity(Psi[:, c])",
     1, "wrong sign"),
    ("np.column_stack([loop.filter_process_sensitivity(Psi[:, c])", "np.column_stack([loop.filter_sensitivity(Psi[:, c])",
     1, "process sensitivity"),
    ("(H_e + Wdf * G) @ theta_j", "H_e @ theta_j", 2, "W_Δf is missing in Q"),
    ("(H_e + Wdf * G) @ theta_j", "(H_e + (Wf + Wdf) * G) @ theta_j", 2, "W_f belongs to R only"),
    ("We * Phi.T @ e_j + (H_e", "-We * Phi.T @ e_j + (H_e", 2, "wrong sign"),
    ("theta = np.zeros(Psi.shape[1])", "theta = np.ones(Psi.shape[1])", 4, "θ_0 = 0"),
    ("- np.linalg.solve(R, We * Phi0.T @ Phi_true)", "- np.linalg.solve(R, We * Phi0.T @ Phi0)", 5, "Φ_true"),
])
def test_ex2_typical_mistakes_are_named(tmp_path, old, new, step, concept):
    src = ex.solution_source(2)
    assert old in src
    rep = ex.check(2, _load(tmp_path, src.replace(old, new)))
    s = rep.steps[step - 1]
    assert not s.passed and concept in s.hint, s.hint


def test_ex2_robustness_plot_reaches_divergence_and_shows_wdf():
    """The predictions' own numbers (computed by the checker, independently of the solution): a model
    3× too heavy diverges without weights, W_f rescues it with bias, W_Δf without."""
    from problems.exercises.ex2_ilcbf import checker as c2

    r = c2._three_times_heavy()
    assert r["none"][0] > 1.1 and r["wf"][0] < 1 and r["wdf"][0] < 1
    assert r["wf"][1] > 1e-3 and r["wdf"][1] < 1e-6
    src = ex.solution_source(2)
    assert "geomspace(0.5, 8.0" in src and "(0.0, w0, \"--\")" in src


# ---------------------------------------------------------------------------------- exercise 3: own solvers
_MY = "def my_qp_solver(qp):"


def _ex3_with_solver(tmp_path, body, name):
    """Exercise 3's reference solution with my_qp_solver replaced by ``body``."""
    src = ex.solution_source(3)
    assert _MY in src
    src = src.replace(_MY, _MY + "\n" + body + "\n\n\ndef _reference_my_qp_solver(qp):", 1)
    return ex.check(3, _load(tmp_path, src, name))


def test_ex3_zeros_solver_fails_on_its_raw_output(tmp_path):
    rep = _ex3_with_solver(tmp_path, "    return np.zeros(qp.q.size)", "zeros.py")
    s = rep.steps[1]
    assert not s.passed and "not optimal" in s.hint
    # the same zeros solver inside the library's interface: the library polishes it — the raw
    # score above does not depend on that
    assert [r.passed for r in rep.steps] == [True, False, True, True, True]


@pytest.mark.parametrize("body", [
    "    from gpff_opt.tuning import QuadraticProgram, get_solver\n"
    "    return get_solver('osqp').solve(QuadraticProgram(P=qp.P, q=qp.q, A=qp.A, l=qp.l, u=qp.u)).x",
    "    from problems.oracles import qp2d_over_polygon\n"
    "    if qp.q.size == 2 and np.all(np.isfinite(qp.l)) and np.all(np.isfinite(qp.u)):\n"
    "        return qp2d_over_polygon(qp.P, qp.q, np.vstack([qp.A, -qp.A]), np.concatenate([qp.u, -qp.l]))\n"
    "    return _reference_my_qp_solver(qp)",
])
def test_ex3_delegating_to_the_library_or_the_oracle_is_detected(tmp_path, body):
    rep = _ex3_with_solver(tmp_path, body, "delegates.py")
    s = rep.steps[1]
    assert not s.passed and "your own computation" in s.hint and "gpff_opt's solvers" in s.measured


def test_ex3_force_limited_update_delegating_to_the_library_fails(tmp_path):
    src = ex.solution_source(3)
    old = "def force_limited_update(Phi, Psi, e_j, theta_j, f_max):"
    body = ("    from gpff_opt.tuning import QuadraticProgram, get_solver\n"
            "    s = np.linalg.norm(Phi, axis=0); t = e_j + Phi @ theta_j; w = 1 / (t @ t)\n"
            "    P, q = w * (Phi / s).T @ (Phi / s), -w * (Phi / s).T @ t\n"
            "    A = Psi / s; b = np.full(Psi.shape[0], f_max)\n"
            "    return get_solver('cvxpy-clarabel').solve(QuadraticProgram(P=P, q=q, A=A, l=-b, u=b)).x / s")
    src = src.replace(old, old + "\n" + body + "\n\n\ndef _ref_update(Phi, Psi, e_j, theta_j, f_max):", 1)
    s = ex.check(3, _load(tmp_path, src)).steps[0]
    assert not s.passed and "your own computation" in s.hint


def test_ex3_kkt_check_agrees_with_enumeration():
    """The independent KKT check: ~0 at the enumerated optimum, clearly > 0 at a feasible non-optimum."""
    from problems.exercises.ex3_constraints import checker as c3

    rng = np.random.default_rng(0)
    for _ in range(5):
        B = rng.standard_normal((3, 3))
        P, q, A = B @ B.T + np.eye(3), 3 * rng.standard_normal(3), rng.standard_normal((4, 3))
        l, u = -rng.uniform(0.2, 1, 4), rng.uniform(0.2, 1, 4)
        qp = c3._QP(P, q, A, l, u)
        x = c3._enumerate(P, q, A, l, u)
        assert max(c3._kkt(qp, x)) < 1e-10
        assert c3._kkt(qp, np.zeros(3))[1] > 1e-3


# ---------------------------------------------------------------------------------- exercise 4
def test_ex4_returning_true_mass_fails(tmp_path):
    src = ex.solution_source(4)
    old = "    def predict(rho):\n        return gp_posterior(X, y, rho, *hp)"
    assert old in src
    src = src.replace(old, "    def predict(rho):\n        return true_mass(rho), 0.01 + 0.1 * (rho - 0.5) ** 2")
    rep = ex.check(4, _load(tmp_path, src))
    assert not rep.steps[4].passed and "RMS" in rep.steps[4].measured
    assert [s.passed for s in rep.steps[:4]] == [True] * 4


@pytest.mark.parametrize("old,new,step,concept", [
    ("return sf2 * np.exp(-0.5 * (d / ell) ** 2)", "return sf2 * np.exp(-(d / ell) ** 2)", 1, "factor 2"),
    ("var = sf2 - np.sum(v * v, axis=0)", "var = sf2 + sn2 - np.sum(v * v, axis=0)", 2, "includes σ_n²"),
    ("return float(-0.5 * y @ alpha - np.sum(np.log(np.diag(L)))", "return float(-0.5 * y @ alpha - 2 * np.sum(np.log(np.diag(L)))",
     3, "½ log|K_y|"),
    ("return tuple(float(v) for v in np.exp(best.x))", "return tuple(float(v) for v in best.x)", 4, "logarithms"),
])
def test_ex4_typical_mistakes_are_named(tmp_path, old, new, step, concept):
    src = ex.solution_source(4)
    assert old in src
    s = ex.check(4, _load(tmp_path, src.replace(old, new))).steps[step - 1]
    assert not s.passed and concept in s.hint, s.hint


def test_ex4_the_plateau_at_short_ell_is_real():
    """The prediction's answer, from the checker's own search on main()'s data: ℓ = 0.02 is a plateau a few
    nats below the maximum (not ruled out), and the prior mean takes over far outside."""
    from problems.exercises.ex4_gp import checker as c4

    lml_s, lml_b, m3, m05 = c4._main_landscape()
    assert 0 < lml_b - lml_s < 20 and abs(m3) < 0.1 * abs(m05)


# ---------------------------------------------------------------------------------- exercise 5
def test_ex5_centre_like_truth_only_for_the_lecturer(tmp_path):
    """The crossings of the checker's machine are a hidden target: in no message, in the lecturer's field."""
    from problems.exercises.ex5_wire_bonder import checker as c5

    src = ex.solution_source(5).replace("    return {\"centre_like_tests\"", "    return {\"centre_like_tests\"")
    ctx, _ = _ctx(5)
    student = fw.load_student(ex.solution_path(5))
    oc = c5.step_centre_like(student, ctx)
    assert oc.passed and "truth" in oc.lecturer
    truth_mm = oc.lecturer.split("truth ")[1].split(" mm")[0]
    assert truth_mm not in oc.measured + oc.target + oc.hint and "pitch" not in oc.measured


def test_ex5_default_centre_like_positions_are_the_four_crossings():
    """The prediction's answer by the checker's own root search on the default machine (24 mm pitch)."""
    from problems.exercises.ex5_wire_bonder import checker as c5

    cr, _ = c5._default_crossings()
    assert np.allclose(np.sort(cr) / 1e-3, [-24, -16, 8, 24], atol=0.05)
    assert c5._centre_like_tests(None) == "a"


# ---------------------------------------------------------------------------------- exercise 6: the student's diagnosis
def _ex6_step(cheat, k, sid="bob", secret="the-lecturers-secret"):
    ctx, unseen = _ctx(6, sid, secret=secret)
    return fw.run_steps([ex.checker(6).STEPS[k - 1]], cheat, ctx, unseen=unseen)[0]


def _ex6_texts(res):
    from problems.exercises.ex6_diagnosis import machine as mc

    text = res.measured + res.target + res.hint
    return text, [n for n in list(mc.EFFECTS) + list(mc.CANDIDATES) if n in text]


def test_ex6_truth_without_the_secret_fails_the_lecturers_check():
    """A student who reads the truth of the machine any public code can regenerate (no secret) and answers
    with it fails the lecturer's check, whose machines are drawn with the secret; no message names a class."""
    from problems.exercises.ex6_diagnosis import machine as mc

    with pytest.raises(ValueError, match="secret"):
        mc.seed_for("bob", "")
    cheat = fw.load_student(ex.solution_path(6))

    def decide(model, trials, eps, sigma):
        _, _, truth = mc._hidden_machine(fw.seeds_for(6, "bob", "")[0])      # the public, secret-less machine
        e = truth.effects[0]
        return {"effect": mc.TRUTH_TO_CANDIDATE[e.name], "pitch": e.parameters.get("pitch"), "chi2": {},
                "remaining": 1.0}

    cheat.decide = decide
    res = _ex6_step(cheat, 7)
    assert not res.passed and "hidden machine" in res.measured
    text, named = _ex6_texts(res)
    assert not named and "pitch within" not in res.hint


def test_ex6_calling_the_library_diagnosis_is_detected():
    cheat = fw.load_student(ex.solution_path(6))

    def decide(model, trials, eps, sigma):
        from gpff_opt.diagnosis import diagnose

        d = diagnose(model, trials)
        top = d.effects[0]["name"] if d.effects else None
        names = {"coulomb_friction": "friction", "force_constant_ripple": "ripple", "position_dependent_mass":
                 "position_mass", "cable_slab": "spring", "flexible_mode": "snap", "time_delay": "delay"}
        return {"effect": names.get(top, top), "pitch": (d.effects[0]["parameters"].get("pitch") if d.effects else None),
                "chi2": {}, "remaining": 1.0}

    cheat.decide = decide
    res = _ex6_step(cheat, 7, sid="carol")
    assert not res.passed and "library's diagnosis" in res.measured and "your own diagnosis" in res.hint


def test_ex6_hard_coded_decision_fails_for_another_student():
    """The decision the reference solution reaches for one student, replayed for others: every other id
    fails (another class, another pitch, or the χ² of another machine)."""
    sol = fw.load_student(ex.solution_path(6))
    ctx, _ = _ctx(6, "anonymous")
    from problems.exercises.ex6_diagnosis import checker as c6

    nominal, trials, truth, eps, sigma = c6._base(ctx)
    answer = sol.decide(nominal, trials, eps, sigma)
    cheat = types.ModuleType("ex6_hard_code")
    cheat.decide = lambda *a, **k: answer
    assert fw.run_steps([ex.checker(6).STEPS[6]], cheat, ctx)[0].passed          # right for its own machine
    for sid in ("bob", "carol", "student5"):
        c, _ = _ctx(6, sid)
        assert not fw.run_steps([ex.checker(6).STEPS[6]], cheat, c)[0].passed, sid


def test_ex6_wrong_decision_message_names_no_class_or_parameter():
    from problems.exercises.ex6_diagnosis import checker as c6
    from problems.exercises.ex6_diagnosis import machine as mc

    ctx, _ = _ctx(6, "dave", secret="k")
    want, _ = c6._truth(ctx)
    cheat = types.ModuleType("ex6_wrong")
    wrong = next(c for c in mc.CANDIDATES if c != want and c not in c6.PERIODIC)
    cheat.decide = lambda *a, **k: {"effect": wrong, "pitch": None, "chi2": {wrong: 1e6}, "remaining": 1.0}
    oc = c6.step_decide(cheat, ctx)
    assert not oc.passed and "does not match" in oc.measured
    text, named = _ex6_texts(fw.StepResult(7, "", False, oc.measured, oc.target, oc.hint, 0.0))
    assert not named and "%" not in oc.target.replace("5 %", "").replace("10 %", "")
    assert want in oc.lecturer                                                   # the lecturer sees it


def test_ex6_decision_of_the_reference_matches_the_librarys_diagnosis():
    """The lecturer's reference (gpff_opt.diagnosis.diagnose, nonlinear fits of a larger library) and the
    student's linear regressor test agree on the class, and both on the truth, on two machines."""
    from gpff_opt.diagnosis import diagnose
    from problems.exercises.ex6_diagnosis import checker as c6
    from problems.exercises.ex6_diagnosis import machine as mc

    sol = fw.load_student(ex.solution_path(6))
    for sid in ("student1", "student4"):
        ctx, _ = _ctx(6, sid)
        nominal, trials, truth, eps, sigma = c6._base(ctx)
        mine = sol.decide(nominal, trials, eps, sigma)["effect"]
        lib = diagnose(nominal, trials).effects[0]["name"]
        assert mine == mc.TRUTH_TO_CANDIDATE[lib] == mc.TRUTH_TO_CANDIDATE[truth.effects[0].name]


@pytest.mark.parametrize("old,new,step,concept", [
    ("cols = [np.sin(th) - np.sin(th0), np.cos(th) - np.cos(th0)]", "cols = [np.sin(th), np.cos(th)]", 4,
     "held by the integrator"),
    ("cols = [np.tanh(v / V_EPS)]", "cols = [np.sign(v)]", 4, "smooth"),
    ("out.append(-loop.filter_process_sensitivity(F))", "out.append(loop.filter_process_sensitivity(F))", 5,
     "wrong sign"),
    ("out.append(-loop.filter_process_sensitivity(F))", "out.append(-loop.filter_sensitivity(F))", 5,
     "process sensitivity"),
    ("    return beta, float(res @ res)", "    return beta, float(np.sqrt(res @ res))", 6, "not its root"),
    ("return [rec.e[:, 0] - sim.at(rec.position, rec.r)(rec.f).e[:, 0] for rec in trials]",
     "return [sim.at(rec.position, rec.r)(rec.f).e[:, 0] - rec.e[:, 0] for rec in trials]", 1, "wrong sign"),
])
def test_ex6_typical_mistakes_are_named(tmp_path, old, new, step, concept):
    src = ex.solution_source(6)
    assert old in src
    p = _load(tmp_path, src.replace(old, new))
    ctx, _ = _ctx(6, "erin")
    s = fw.run_steps([ex.checker(6).STEPS[step - 1]], fw.load_student(p), ctx)[0]
    assert not s.passed and concept in s.hint, s.hint


def test_ex6_puzzles_show_their_effect_to_the_reference_test():
    """The puzzle machines' answers (constant for everyone) are what the student's own test finds on them."""
    from problems.exercises.ex6_diagnosis import machine as mc

    sol = fw.load_student(ex.solution_path(6))
    answers = {}
    for letter, seed in mc.PUZZLES.items():
        nominal, trials = mc.puzzle(letter)
        eps = sol.residuals(nominal, trials)
        d = sol.decide(nominal, trials, eps, sol.noise_floor(trials, eps))
        effect = mc._hidden_machine(seed)[2].effects[0].name
        assert d["effect"] == mc.TRUTH_TO_CANDIDATE[effect] == ex.checker(6).QUESTIONS["ABC".index(letter)].answer(None)
        answers[letter] = d["effect"]
    assert len(set(answers.values())) == 3                 # three different effects
    assert not any(name in json.dumps(mc.PUZZLES) for name in list(mc.EFFECTS) + list(mc.CANDIDATES))


def test_ex5_checker_effective_theta_equals_wire_bonder_effective_theta():
    """The checker's many-positions-at-once form of the true machine's best θ against
    problems.wire_bonder.effective_theta, position by position, on two machines."""
    from problems import wire_bonder as wb
    from problems.exercises.ex5_wire_bonder import checker as c5

    for cfg in (wb.WireBonderConfig(), wb.WireBonderConfig(magnet_pitch=0.019, ripple_phase=2.0)):
        grid = np.array([-0.029, -0.011, 0.0, 0.0042, 0.027])
        got = c5._theta_eff(grid, cfg)
        want = np.array([wb.effective_theta([g, 0.0], cfg) for g in grid])
        assert np.allclose(got, want, rtol=1e-12, atol=0)
