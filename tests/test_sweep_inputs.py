"""gpff sweep: bad input is one named error before any run starts (no cluster needed)."""

from __future__ import annotations

import socket
import sys
import threading
import time

import pytest

from gpff_opt.cli import main
from gpff_opt.errors import ExtraNotInstalledError, InputError, InputTypeError, SchedulerError
from gpff_opt.sweep import as_mapper, build_spec, open_scheduler, parse_scheduler, parse_seeds
from gpff_opt.sweep.spec import split_values

import problems


def spec_of(*args, **kwargs):
    return build_spec(*args, catalogue=problems, **kwargs)


def _cli(capsys, *argv):
    code = main(list(argv))
    err = capsys.readouterr().err.strip().splitlines()
    return code, err


def test_unknown_parameter_key_lists_the_valid_keys(capsys, tmp_path):
    with pytest.raises(InputError, match=r"--param noise: unknown key of Config; valid keys: .*noise_std \(float\)"):
        spec_of("example1", ["noise=0.1,0.2"], "0:2")
    code, err = _cli(capsys, "sweep", "example1", "--param", "noise=0.1", "--seeds", "0:2", "--out", str(tmp_path / "o"))
    assert code == 2 and len(err) == 1 and err[0].startswith("gpff: error: --param noise: unknown key")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("param, expected", [
    ("noise_std=0.002,abc", r"--param noise_std=abc: expected a number"),
    ("n_trials=20,20.5", r"--param n_trials=20.5: expected an integer"),
    ("training_positions=(0.1,0.5),x", r"--param training_positions=x: expected a tuple"),
])
def test_value_of_the_wrong_type_is_named(param, expected):
    with pytest.raises(InputTypeError, match=expected):
        spec_of("example1", [param], "0:1")


@pytest.mark.parametrize("param, expected", [
    ("noise_std", r"expected KEY=V1,V2"),
    ("noise_std=0.1,,0.2", r"empty value"),
    ("noise_std=0.1,0.1", r"listed twice"),
])
def test_malformed_param_lists(param, expected):
    with pytest.raises(InputError, match=expected):
        spec_of("example1", [param], "0:1")


def test_key_given_twice():
    with pytest.raises(InputError, match="given twice"):
        spec_of("example1", ["noise_std=0.1", "noise_std=0.2"], "0:1")


def test_values_split_outside_brackets_only():
    assert split_values("(0.1,0.2),(0.3, 0.4),5") == ["(0.1,0.2)", "(0.3, 0.4)", "5"]
    assert split_values("((0,1),(2,3)),'a,b'") == ["((0,1),(2,3))", "'a,b'"]


@pytest.mark.parametrize("text", ["5:5", "7:3"])
def test_empty_seed_range(text, capsys):
    with pytest.raises(InputError, match=r"--seeds .*: empty range; expected A:B with B > A"):
        parse_seeds(text)
    code, err = _cli(capsys, "sweep", "example1", "--seeds", text)
    assert code == 2 and len(err) == 1 and "empty range" in err[0]


@pytest.mark.parametrize("text", ["a:b", "-1:3", "0:2:4", ""])
def test_malformed_seeds(text):
    with pytest.raises(InputError, match="expected A:B with non-negative integers"):
        parse_seeds(text)


def test_seed_ranges_are_half_open():
    assert parse_seeds("3:6") == (3, 4, 5) and parse_seeds("4") == (4,)
    spec = spec_of("example1", ["noise_std=0.1,0.2"], "0:3")
    tasks = spec.tasks()
    assert [(t["params"]["noise_std"], t["seed"]) for t in tasks] == [
        ("0.1", 0), ("0.1", 1), ("0.1", 2), ("0.2", 0), ("0.2", 1), ("0.2", 2)]


def test_design_on_a_problem_without_one():
    with pytest.raises(InputError, match="--design: problem module (gpff_opt.)?problems.example1 has fixed training positions"):
        spec_of("example1", [], "0:1", design="mi")


@pytest.mark.parametrize("text, expected", [("local:0", "local:N with N ≥ 1"), ("local", "local:N with N ≥ 1"),
                                            ("local:two", "local:N with N ≥ 1"), ("my-laptop", "expected local:N"),
                                            ("", "expected local:N")])
def test_bad_scheduler_spec(text, expected):
    with pytest.raises(InputError, match=expected):
        parse_scheduler(text)


def test_unreachable_scheduler_is_a_named_error_within_10s(capsys, tmp_path):
    pytest.importorskip("distributed")
    with socket.socket() as s:          # a free port with nobody listening
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.perf_counter()
    code, err = _cli(capsys, "sweep", "example1", "--seeds", "0:2", "--scheduler", f"tcp://127.0.0.1:{port}",
                     "--out", str(tmp_path / "o"))
    dt = time.perf_counter() - t0
    assert code == 2 and len(err) == 2      # the start line, then one error line
    assert err[-1].startswith(f"gpff: error: --scheduler 'tcp://127.0.0.1:{port}': no Dask scheduler answered "
                              "within 5 s")
    assert dt < 10.0
    assert not (tmp_path / "o").exists()   # nothing written


def test_a_service_that_is_no_dask_scheduler():
    pytest.importorskip("distributed")
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    port = srv.getsockname()[1]

    def answer():  # an HTTP-ish reply to whatever connects
        for _ in range(4):
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            with conn:
                conn.sendall(b"HTTP/1.0 400 Bad Request\r\nContent-Length: 0\r\n\r\n" * 8)

    threading.Thread(target=answer, daemon=True).start()
    t0 = time.perf_counter()
    try:
        with pytest.raises(SchedulerError, match=rf"--scheduler 'tcp://127.0.0.1:{port}'"):
            with open_scheduler(f"tcp://127.0.0.1:{port}", timeout=3):
                pass
    finally:
        srv.close()
    assert time.perf_counter() - t0 < 10.0


def test_without_dask_the_error_names_the_extra(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)   # `import distributed` raises ImportError
    with pytest.raises(ExtraNotInstalledError, match=r'needs the optional dask extra: pip install "gpff_opt\[dask\]"'):
        with open_scheduler("local:2"):
            pass
    code, err = _cli(capsys, "sweep", "example1", "--seeds", "0:2", "--scheduler", "local:2")
    assert code == 2 and len(err) == 1
    assert err[0].startswith('gpff: error: --scheduler: running on Dask needs the optional dask extra: '
                             'pip install "gpff_opt[dask]"')
    # without --scheduler nothing needs dask
    assert as_mapper(None)(abs, [-1, 2]) == [1, 2]


def test_build_spec_needs_a_catalogue():
    with pytest.raises(InputTypeError, match="catalogue: expected the problem catalogue module"):
        build_spec("example1", [], "0:1", catalogue=object())


def test_as_mapper_refuses_other_objects():
    with pytest.raises(InputTypeError, match="map_fn: expected None, a map-like callable, an executor"):
        as_mapper(42)


def test_timeout_must_be_positive(capsys):
    code, err = _cli(capsys, "sweep", "example1", "--seeds", "0:1", "--scheduler", "tcp://127.0.0.1:1",
                     "--timeout", "0")
    assert code == 2 and err[-1] == "gpff: error: --timeout: expected a positive number of seconds, got 0.0"
