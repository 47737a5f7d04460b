"""Fixtures shared by several test modules."""

import pytest


@pytest.fixture(scope="module")
def one_blas_thread():
    """Many small GP fits: one BLAS thread (two threads oversubscribe a loaded 2-core machine)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        yield


@pytest.fixture
def diagnosed_independent_case(tmp_path):
    """``run(seed) -> (machine, diagnosis)``: a case of the independent benchmark family's full plan
    (``benchmarks/independent_family.py``, no library code), written to a model and a trials file
    in ``tmp_path`` and diagnosed from those files, as a user runs it."""
    import sys
    from pathlib import Path

    bench = str(Path(__file__).resolve().parents[1] / "benchmarks")
    if bench not in sys.path:
        sys.path.insert(0, bench)
    import independent_family as fam

    from gpff_opt.diagnosis import diagnose

    def run(seed: int):
        spec = next(c for c in fam.plan(False, 1) if c["seed"] == seed)
        c = fam.make_case({**spec, "signatures": False})
        paths = fam.write_case(c, tmp_path)
        return c["machine"], diagnose(paths["model"], paths["trials"])

    return run
