"""Child-process entry of ``gpff exercise check``: ``python -m problems.exercises.runner N FILE --out JSON``.

Runs the checker of exercise N on FILE and rewrites the JSON report after every step, so a parent
that stops the process at its time limit still has the steps finished so far. Exit code 0 when
every step passed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m problems.exercises.runner")
    ap.add_argument("number", type=int)
    ap.add_argument("file")
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--lecturer", action="store_true")
    ap.add_argument("--extra", default=None,
                    help="JSON object of exercise-specific inputs (default: $GPFF_EXERCISE_EXTRA)")
    args = ap.parse_args(argv)
    os.environ.setdefault("MPLBACKEND", "Agg")
    # the student's folder first on the path: their own helper modules import as in their script
    sys.path.insert(0, str(Path(args.file).resolve().parent))

    from . import CheckReport, check, get

    ex = get(args.number)
    out = Path(args.out)
    partial = CheckReport(ex.number, ex.title, args.file, -1 if args.seed is None else int(args.seed))

    def write(rep: CheckReport) -> None:
        tmp = out.with_suffix(".tmp")
        tmp.write_text(json.dumps(rep.to_dict(), indent=1), encoding="utf-8")
        tmp.replace(out)

    def on_result(res) -> None:
        write(partial)            # check() appended res to the partial report already

    raw = args.extra or os.environ.get("GPFF_EXERCISE_EXTRA")
    extra = json.loads(raw) if raw else None
    rep = check(ex.number, args.file, seed=args.seed, extra=extra, on_result=on_result, lecturer=args.lecturer,
                report=partial)
    write(rep)
    return 0 if rep.passed else 1


if __name__ == "__main__":
    sys.exit(main())
