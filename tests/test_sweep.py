"""gpff sweep and the executor seams on a real dask.distributed LocalCluster of 2 worker processes.

References: the serial run of the same tasks (field for field, θ bit for bit), the catalogue
problem's own ``run`` called directly with a hand-built configuration (no sweep code), the
quantiles of two values written out by hand, the builtin ``map`` for ``learn_at_positions``, and
the diagnosis benchmark's serial case loop.
"""

from __future__ import annotations

import csv
import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[1]
# before the cluster starts: spawned workers inherit sys.path (the benchmark module is imported there)
if str(ROOT / "benchmarks") not in sys.path:
    sys.path.insert(0, str(ROOT / "benchmarks"))

import problems  # noqa: E402
from gpff_opt.sweep import build_spec, open_scheduler, run_sweep  # noqa: E402


def spec_of(*args, **kwargs):
    return build_spec(*args, catalogue=problems, **kwargs)


VOLATILE = ("seconds", "worker")  # wall time and placement differ between equal runs


#: os.environ of this process just before the cluster fixture started its workers
ENV_BEFORE_CLUSTER: dict = {}


@pytest.fixture(scope="module")
def client():
    ENV_BEFORE_CLUSTER.update(os.environ)
    with open_scheduler("local:2") as c:
        yield c


def _worker_environ(name):
    return os.environ.get(name)


def test_local_cluster_keeps_the_callers_environment_and_starts_workers_without_malloc_trim(client):
    # Dask's nanny writes its pre-spawn variables into the starting process' environment; the
    # reference is the environment as it was before the fixture started the cluster
    volatile = {"PYTEST_CURRENT_TEST"}            # pytest's own (setup → call)
    assert ({k: v for k, v in os.environ.items() if k not in volatile}
            == {k: v for k, v in ENV_BEFORE_CLUSTER.items() if k not in volatile})
    trim = client.run(_worker_environ, "MALLOC_TRIM_THRESHOLD_")
    blas = client.run(_worker_environ, "OPENBLAS_NUM_THREADS")
    assert len(trim) == 2 and set(trim.values()) == {None}
    assert set(blas.values()) == {"1"}            # Dask's one-BLAS-thread default is kept


@pytest.fixture(scope="module")
def sweep_pair(tmp_path_factory, client):
    """The same 2 × 2 × 2 sweep of example1, serially and on local:2."""
    spec = spec_of("example1", ["noise_std=0.002,0.004", "training_positions=(0.05,0.35,0.65,0.95),(0.1,0.5,0.9)"],
                      "0:2", quick=True)
    a, b = tmp_path_factory.mktemp("serial"), tmp_path_factory.mktemp("local2")
    return spec, a, run_sweep(spec, a), b, run_sweep(spec, b, scheduler=client)


def _strip(rec: dict) -> dict:
    return {k: v for k, v in rec.items() if k not in VOLATILE}


def _csv(path: Path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_local2_equals_serial_field_for_field(sweep_pair):
    spec, a, serial, b, dist = sweep_pair
    assert serial["counts"] == dist["counts"] == {"ok": 8, "error": 0, "not_run": 0}
    assert len(serial["records"]) == len(dist["records"]) == 8
    for ra, rb in zip(serial["records"], dist["records"]):
        assert _strip(ra) == _strip(rb)            # metrics, checks, θ (JSON floats: exact), files, …
    assert dist["n_workers"] == 2 and serial["n_workers"] == 1
    assert len({r["worker"] for r in dist["records"]}) == 2  # the tasks really ran in two processes
    assert all(r["blas_threads"] == 1 for r in serial["records"] + dist["records"])  # workers limit BLAS
    assert dist["wall_seconds"] > 0 and serial["wall_seconds"] > 0
    # the tables, timings aside
    ca, cb = _csv(a / "sweep.csv"), _csv(b / "sweep.csv")
    assert [{k: v for k, v in r.items() if k not in VOLATILE} for r in ca] == \
           [{k: v for k, v in r.items() if k not in VOLATILE} for r in cb]
    # every run's own report, except its timings (and the digest over them)
    for r in serial["records"]:
        ja = json.loads((a / "runs" / r["task"] / "report.json").read_text())
        jb = json.loads((b / "runs" / r["task"] / "report.json").read_text())
        assert {k: v for k, v in ja.items() if k not in ("seconds", "sha256")} == \
               {k: v for k, v in jb.items() if k not in ("seconds", "sha256")}


def test_sweep_theta_is_the_problem_run_itself(sweep_pair, tmp_path):
    # reference: problems.example1.run with a Config built by hand (no sweep, no --param parsing)
    import problems.example1 as ex1

    spec, a, serial, b, dist = sweep_pair
    rec = dist["records"][7]   # noise_std=0.004, training_positions=(0.1,0.5,0.9), seed 1
    assert rec["params"] == {"noise_std": "0.004", "training_positions": "(0.1,0.5,0.9)"} and rec["seed"] == 1
    ref = ex1.run(tmp_path, seed=1, quick=True, progress=False,
                  cfg=ex1.Config(noise_std=0.004, training_positions=(0.1, 0.5, 0.9)))
    assert np.array_equal(np.asarray(rec["theta"]), ref["training_theta"])   # bit for bit
    assert rec["metrics"]["rms_error_inside_relative"] == ref["rms_error_inside_relative"]
    assert rec["checks"]["rms_within_2pct"] == (ref["rms_error_inside_relative"] <= 0.02)


def test_summary_quantiles_and_shares(sweep_pair):
    spec, a, serial, b, dist = sweep_pair
    rows = _csv(b / "sweep.csv")
    assert len(rows) == 8 and {r["status"] for r in rows} == {"ok"}
    for cell in dist["summary"]:
        mine = [r for r in rows if r["noise_std"] == cell["params"]["noise_std"]
                and r["training_positions"] == cell["params"]["training_positions"]]
        assert len(mine) == 2 == cell["n_ok"]
        lo, hi = sorted(float(r["rms_error_inside_relative"]) for r in mine)
        st = cell["metrics"]["rms_error_inside_relative"]
        # two values, linear interpolation: median halfway, 10 % / 90 % a tenth from either end
        assert st["median"] == pytest.approx(0.5 * (lo + hi), rel=1e-15)
        assert st["p10"] == pytest.approx(lo + 0.1 * (hi - lo), rel=1e-14)
        assert st["p90"] == pytest.approx(lo + 0.9 * (hi - lo), rel=1e-14)
        assert cell["checks"]["rms_within_2pct"] == sum(r["rms_within_2pct"] == "true" for r in mine) / 2
    md = (b / "report.md").read_text()
    assert "2 worker(s)" in md and "| noise_std=0.002, training_positions=(0.1,0.5,0.9) | 2 |" in md
    for f in ("sweep_rms_error_inside_relative.png", "sweep_band_coverage_inside.png"):
        assert (b / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f in md


def test_failing_task_is_recorded_and_the_rest_complete(client, tmp_path):
    # n_trials=19 parses (an int) but example1 refuses it inside its run: the task raises on the worker
    spec = spec_of("example1", ["n_trials=19,20"], "0:2", quick=True)
    doc = run_sweep(spec, tmp_path, scheduler=client)
    status = {(r["params"]["n_trials"], r["seed"]): r["status"] for r in doc["records"]}
    assert status == {("19", 0): "error", ("19", 1): "error", ("20", 0): "ok", ("20", 1): "ok"}
    bad = [r for r in doc["records"] if r["status"] == "error"]
    assert all(r["error"].startswith("InputError: n_trials: 19 is below 20") for r in bad)
    assert all("Traceback" in r["traceback"] for r in bad)
    assert doc["status"] == "complete" and doc["counts"] == {"ok": 2, "error": 2, "not_run": 0}
    rows = _csv(tmp_path / "sweep.csv")
    assert [r["status"] for r in rows] == ["error", "error", "ok", "ok"]
    assert rows[0]["error"].startswith("InputError") and rows[2]["rms_error_inside_relative"] != ""
    assert "## Failed runs" in (tmp_path / "report.md").read_text()


def test_connect_by_address(client, tmp_path):
    # the address path of --scheduler, against the fixture's running scheduler
    address = client.scheduler.address
    spec = spec_of("example1", ["n_trials=19"], "0:2", quick=True)
    doc = run_sweep(spec, tmp_path, scheduler=address)
    assert doc["scheduler"] == address and doc["n_workers"] == 2 and doc["counts"]["error"] == 2
    assert client.status == "running"   # connecting and disconnecting leaves the cluster running


@pytest.mark.parametrize("distributed", [False, True])
def test_interrupt_leaves_a_partial_readable_table(client, tmp_path, distributed):
    spec = spec_of("example1", ["n_trials=19"], "0:4", quick=True)   # four quick (failing) tasks

    def stop(rec, k, n):
        raise KeyboardInterrupt   # Ctrl-C after the first finished task

    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, tmp_path, scheduler=client if distributed else None, on_record=stop)
    rows = _csv(tmp_path / "sweep.csv")
    assert len(rows) == 4 and sum(r["status"] == "error" for r in rows) == 1
    assert sum(r["status"] == "not run" for r in rows) == 3
    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert doc["status"] == "interrupted" and doc["counts"]["not_run"] == 3
    assert "interrupted" in (tmp_path / "report.md").read_text()


def test_learn_at_positions_on_the_cluster_equals_serial(client):
    from concurrent.futures import ThreadPoolExecutor

    from gpff_opt.framework import learn_at_positions
    from gpff_opt.plant.closed_loop import ClosedLoop, LinearTrial
    from gpff_opt.plant.controllers import pid_lowpass
    from gpff_opt.plant.lti import mass
    from gpff_opt.reference.basis import Basis, acceleration
    from gpff_opt.reference.trajectory import back_and_forth
    from gpff_opt.tuning import ILCBFProblem

    ref = back_and_forth(0.1, v_max=1.0, a_max=10.0, j_max=1e3, s_max=1e5, Ts=1e-3, dwell=0.1)
    C = pid_lowpass(10.0, 1.0, 1e-3)
    problem = ILCBFProblem.from_closed_loop(ClosedLoop(mass(1.0, 1e-3), C), Basis([acceleration(0)]), ref)

    def trial_at(pos):  # position-pure: each position has its own noise generator
        m = 1.0 + 0.5 * float(pos[0])
        return LinearTrial(ClosedLoop(mass(m, 1e-3), C), ref.r, position=pos, noise_std=1e-4,
                           seed=int(round(1000 * float(pos[0]))))

    P = [0.1, 0.4, 0.7, 0.9]
    serial = learn_at_positions(trial_at, problem, P, n_trials=5)
    for executor in (client, ThreadPoolExecutor(2)):
        other = learn_at_positions(trial_at, problem, P, n_trials=5, map_fn=executor)
        assert np.array_equal(other.positions, serial.positions)
        for h1, h2 in zip(serial.histories, other.histories):
            assert np.array_equal(h1.theta, h2.theta) and np.array_equal(h1.error_2norm, h2.error_2norm)
    m_hat = serial.theta((5, 5))[:, 0, 0]
    assert np.all(np.abs(m_hat - (1.0 + 0.5 * np.asarray(P))) < 0.05)  # ILCBF learned each position's mass


def test_diagnosis_benchmark_verdicts_on_local2_equal_serial(client):
    # a subset of the quick run's 13 cases (cases 0, 3, 8: a null machine, force-constant ripple,
    # amplifier gain) — the whole quick run takes minutes on this machine
    import diagnosis as bench

    cases = [bench.plan(True, 1)[i] for i in (0, 3, 8)]
    serial = bench.run_cases(cases)
    dist = bench.run_cases(cases, scheduler=client)
    keys = ("kind", "seed", "verdict", "named", "found", "top", "exact", "true_names")
    assert [{k: r[k] for k in keys} for r in serial] == [{k: r[k] for k in keys} for r in dist]
    assert serial[0]["verdict"] == "no_effect_found" and "force_constant_ripple" in serial[1]["found"]
