"""Teaching exercises: how long each takes on this machine, the way a student runs it.

For every exercise N the reference solution is written into a fresh folder (as a student's
completed template would be: ``gpff exercise start N DIR`` first, so exercise 6 gets the
student's data files), then, each in a new process,

1. ``python exerciseN.py``            — the student's run of ``main()`` (numbers and figures);
2. ``gpff exercise check N exerciseN.py`` — the grader's check (itself a subprocess).

Exercise 6 is timed for several student ids (each draws another hidden effect).  The issue asks
for "each exercise runs in under a minute on a 2-core laptop"; the wall-clock times below are
what the student waits, including Python start-up, imports and CasADi compilation.  Each row also
reports the CPU time of the process tree (user + system, ``resource.getrusage`` of the children):
on a shared machine the wall time grows with the load, the CPU time hardly does, so the CPU time
is the number to compare with the times the exercise texts state.

    python benchmarks/exercises.py [--quick] [--only N ...] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import problems.exercises as ex  # noqa: E402


def _cpu_children() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _run(cmd: list[str], cwd: Path) -> tuple[float, float, int, str]:
    """(wall s, CPU s of the process and its children, return code, the output's tail)."""
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    c0, t0 = _cpu_children(), time.perf_counter()
    p = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    return time.perf_counter() - t0, _cpu_children() - c0, p.returncode, (p.stdout + p.stderr)[-2000:]


def time_exercise(n: int, student_id: str | None = None) -> dict:
    """Time the student's run and the check of exercise ``n`` with its reference solution."""
    with tempfile.TemporaryDirectory(prefix=f"gpff-ex{n}-") as tmp:
        d = Path(tmp)
        extra = {"student_id": student_id} if student_id else {}
        files = ex.start(n, d, extra=extra)
        script = files[0]
        src = ex.solution_source(n)
        if student_id:      # the id the start command wrote into the template
            src = src.replace('STUDENT_ID = "anonymous"', f"STUDENT_ID = {student_id!r}", 1)
        script.write_text(src, encoding="utf-8")
        t_run, c_run, rc_run, out_run = _run([sys.executable, script.name], d)
        cmd = [sys.executable, "-m", "gpff_opt.cli", "exercise", "check", str(n), script.name]
        if student_id:
            cmd += ["--student-id", student_id]
        t_check, c_check, rc_check, out_check = _run(cmd, d)
    return {"exercise": n, "student_id": student_id, "run_seconds": t_run, "run_cpu_seconds": c_run,
            "run_ok": rc_run == 0, "check_seconds": t_check, "check_cpu_seconds": c_check,
            "check_passed": rc_check == 0,
            "total_seconds": t_run + t_check,
            "log": None if (rc_run == 0 and rc_check == 0) else (out_run + "\n" + out_check)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="exercise 6 for one student id only")
    ap.add_argument("--json", type=Path, default=None, help="write the results to this file")
    ap.add_argument("--only", type=int, nargs="+", default=None, metavar="N", help="time only these exercises")
    args = ap.parse_args(argv)
    ids6 = ["anonymous"] if args.quick else ["anonymous", "student3", "student7", "student45", "student89"]
    plan = [(n, None) for n in range(1, 6)] + [(6, s) for s in ids6]
    if args.only:
        plan = [(n, s) for n, s in plan if n in args.only]
    rows = []
    for n, sid in plan:
        r = time_exercise(n, sid)
        rows.append(r)
        print(f"exercise {n}{'' if sid is None else ' (' + sid + ')'}: run {r['run_seconds']:.1f} s "
              f"(CPU {r['run_cpu_seconds']:.1f} s, {'ok' if r['run_ok'] else 'FAILED'}), check "
              f"{r['check_seconds']:.1f} s (CPU {r['check_cpu_seconds']:.1f} s, "
              f"{'passed' if r['check_passed'] else 'FAILED'})", file=sys.stderr, flush=True)
    summary = {"max_total_seconds": max(r["total_seconds"] for r in rows),
               "max_check_cpu_seconds": max(r["check_cpu_seconds"] for r in rows),
               "max_run_cpu_seconds": max(r["run_cpu_seconds"] for r in rows),
               "all_passed": all(r["run_ok"] and r["check_passed"] for r in rows),
               "under_a_minute": all(r["run_seconds"] < 60 and r["check_seconds"] < 60 for r in rows),
               "cpu_under_10_s": all(r["run_cpu_seconds"] < 10 and r["check_cpu_seconds"] < 10 for r in rows)}
    out = {"summary": summary, "rows": rows,
           "machine": {"python": platform.python_version(), "platform": platform.platform(), "cpus": os.cpu_count()}}
    print(json.dumps(summary, indent=1))
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    return 0 if summary["all_passed"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
