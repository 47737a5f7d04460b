"""The CLI part of the bad-input catalogue: every error is one line on stderr naming the option
or file, exit status 2, no traceback (``--debug`` shows it)."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest

from gpff_opt.cli import main


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A valid diagnosis model and trial file (for the diagnose cases), plus broken variants."""
    from gpff_opt.diagnosis import synthetic as sy
    from gpff_opt.io import save_trials
    from gpff_opt.plant.trial import TrialRecord

    d = tmp_path_factory.mktemp("cli")
    sy.test_machine(1).save(d / "nominal.json")
    rng = np.random.default_rng(0)
    save_trials(d / "trials.npz", [TrialRecord(position=[0.0], Ts=2e-4, r=rng.standard_normal((9, 1)),
                                               f=rng.standard_normal((9, 1)), e=rng.standard_normal((9, 1)))])
    good = (d / "trials.npz").read_bytes()
    (d / "corrupt.npz").write_bytes(good[: len(good) // 2])
    (d / "crc.npz").write_bytes(good[:200] + bytes([good[200] ^ 0xFF]) + good[201:])
    (d / "bad_model.json").write_text('{"format": "gpff-model-1", "axes": 3}')
    (d / "a_file").write_text("x")
    return d


CLI_CASES = [
    ("seed negative", "run --seed -1", r"--seed"),
    ("seed text", "run --seed abc", r"--seed"),
    ("seed fraction", "run --seed 1.5", r"--seed"),
    ("seed missing value", "run --seed", r"--seed"),
    ("out existing file", "run mass-damper --out {d}/a_file", r"--out.*a_file.*existing file"),
    ("out below a file", "run mass-damper --out {d}/a_file/sub", r"--out.*a_file/sub.*below"),
    ("unknown problem", "run no-such-problem --out {d}/o1", r"problem.*no-such-problem"),
    ("unknown command", "frobnicate", r"COMMAND.*frobnicate"),
    ("unknown option", "run --frobnicate", r"--frobnicate"),
    ("solver missing value", "run --solver", r"--solver"),
    ("diagnose corrupted npz", "diagnose --model {d}/nominal.json --trials {d}/corrupt.npz --out {d}/o2 --quiet",
     r"corrupt\.npz"),
    ("diagnose bad CRC npz", "diagnose --model {d}/nominal.json --trials {d}/crc.npz --out {d}/o3 --quiet",
     r"crc\.npz"),
    ("diagnose malformed model", "diagnose --model {d}/bad_model.json --trials {d}/trials.npz --out {d}/o4 --quiet",
     r"bad_model\.json|axes"),
    ("diagnose missing model", "diagnose --model {d}/none.json --trials {d}/trials.npz --out {d}/o6 --quiet",
     r"none\.json"),
    ("diagnose missing trials", "diagnose --model {d}/nominal.json --trials {d}/none.npz --out {d}/o7 --quiet",
     r"none\.npz"),
    ("diagnose out is a file", "diagnose --model {d}/nominal.json --trials {d}/trials.npz --out {d}/a_file --quiet",
     r"--out.*a_file"),
    ("diagnose alpha text", "diagnose --model {d}/nominal.json --trials {d}/trials.npz --alpha x", r"--alpha"),
    ("diagnose folds text", "diagnose --model {d}/nominal.json --trials {d}/trials.npz --folds 2.5", r"--folds"),
    ("diagnose without model", "diagnose --trials {d}/trials.npz", r"--model"),
    ("run unknown fitter", "run mass-damper --fitter no-such-fitter --out {d}/run_f", r"--fitter.*no-such-fitter.*casadi-ipopt"),
    ("run unknown solver", "run mass-damper --solver no-such-solver --out {d}/run_s", r"--solver.*no-such-solver.*closed-form"),
]


@pytest.mark.parametrize("name,cmd,pattern", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_cli_error_is_one_line_exit_2(files, capsys, name, cmd, pattern):
    argv = cmd.format(d=files).split()
    with pytest.raises(SystemExit) if _argparse_error(name) else _nothing() as info:
        rc = main(argv)
    if info is not None:
        rc = info.value.code
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert re.search(pattern, lines[0]), lines[0]


def _argparse_error(name: str) -> bool:
    return name in {"seed negative", "seed text", "seed fraction", "seed missing value", "unknown command",
                    "unknown option", "solver missing value", "diagnose alpha text", "diagnose folds text"}


class _nothing:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


def test_debug_shows_the_traceback(files):
    cmd = [sys.executable, "-m", "gpff_opt.cli", "run", "mass-damper", "--out", str(files / "a_file"), "--debug"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode != 0 and "Traceback" in res.stderr and "a_file" in res.stderr


def test_debug_shows_the_traceback_of_gpff_diagnose(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip archive")
    base = [sys.executable, "-m", "gpff_opt.cli", "diagnose", "--model", "mass-damper", "--trials", str(bad),
            "--out", str(tmp_path / "out")]
    plain = subprocess.run(base, capture_output=True, text=True, timeout=300)
    assert plain.returncode == 2 and "Traceback" not in plain.stderr and "bad.npz" in plain.stderr
    debug = subprocess.run(base + ["--debug"], capture_output=True, text=True, timeout=300)
    assert debug.returncode != 0 and "Traceback" in debug.stderr and "FileFormatError" in debug.stderr
