"""BLAS thread control of the GP (issue #12): one thread by default inside fits, predictions and
likelihood evaluations, the caller's thread counts restored afterwards, ``n_threads`` and
``blas_threads`` change it. The reference is threadpoolctl's own report of the BLAS pools."""

from __future__ import annotations

import numpy as np
import pytest

threadpoolctl = pytest.importorskip("threadpoolctl")
from threadpoolctl import threadpool_info, threadpool_limits  # noqa: E402

from gpff_opt.gp import GaussianProcess, blas_threads  # noqa: E402
from gpff_opt.gp.fitters.base import Fitter  # noqa: E402
from gpff_opt.gp.fitters.scipy_lbfgsb import ScipyLbfgsbFitter  # noqa: E402
import gpff_opt.gp.regressor as regressor_module  # noqa: E402


def blas_counts() -> dict[str, int]:
    """BLAS library → its current thread count (as threadpoolctl reads it from the library)."""
    return {d["filepath"]: d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"}


def all_at(counts: dict[str, int], n: int) -> bool:
    """Every library at ``n`` threads, or at the most it can run (a library built for fewer
    threads, loaded by another test, stays below ``n``)."""
    return bool(counts) and all(v == min(n, MAX_THREADS.get(k, n)) for k, v in counts.items())


#: libraries that cannot run 2 threads (filled by the fixture: other tests may load more BLAS)
MAX_THREADS: dict[str, int] = {}


class RecordingFitter(Fitter):
    """scipy L-BFGS-B that records the BLAS thread counts seen while it runs."""

    name = "recording"

    def __init__(self):
        self.seen: list[dict[str, int]] = []
        self._inner = ScipyLbfgsbFitter()

    def solve(self, problem, x0):
        self.seen.append(blas_counts())
        return self._inner.solve(problem, x0)


X = np.linspace(0.0, 1.0, 12)
Y = np.sin(4.0 * X)


@pytest.fixture
def caller_two_threads():
    """The caller runs BLAS with 2 threads (distinguishable from the library's 1)."""
    with threadpool_limits(2, user_api="blas"):
        before = blas_counts()
        MAX_THREADS.update({k: v for k, v in before.items() if v < 2})
        assert all_at(before, 2)
        yield before


def test_fit_runs_with_one_blas_thread_and_restores_the_callers_setting(caller_two_threads):
    f = RecordingFitter()
    GaussianProcess(fitter=f, n_restarts=2).fit(X, Y)
    assert f.seen and all(all_at(counts, 1) for counts in f.seen)
    assert blas_counts() == caller_two_threads  # restored


def test_restored_also_when_the_fit_raises(caller_two_threads):
    class Boom(Fitter):
        name = "boom"

        def prepare(self, problem):
            raise KeyboardInterrupt  # propagates through the multistart

        def solve(self, problem, x0):  # pragma: no cover
            raise AssertionError

    with pytest.raises(KeyboardInterrupt):
        GaussianProcess(fitter=Boom()).fit(X, Y)
    assert blas_counts() == caller_two_threads


def test_n_threads_argument_and_blas_threads_context(caller_two_threads):
    f = RecordingFitter()
    with threadpool_limits(1, user_api="blas"):
        GaussianProcess(fitter=f, n_restarts=0, n_threads=2).fit(X, Y)
        assert all_at(f.seen[-1], 2)
        with blas_threads(2):
            GaussianProcess(fitter=f, n_restarts=0).fit(X, Y)  # default inside the block: 2
            assert all_at(f.seen[-1], 2)
            assert all_at(blas_counts(), 2)  # the block itself limits too
        assert all_at(blas_counts(), 1)
    with blas_threads(None):  # leave BLAS alone: the caller's 2 threads apply
        GaussianProcess(fitter=f, n_restarts=0).fit(X, Y)
        assert all_at(f.seen[-1], 2)
    with blas_threads(None):
        GaussianProcess(fitter=f, n_restarts=0, n_threads=1).fit(X, Y)  # the argument wins
        assert all_at(f.seen[-1], 1)
    assert blas_counts() == caller_two_threads


def test_predict_and_lml_run_limited(caller_two_threads, monkeypatch):
    gp = GaussianProcess(fitter="scipy-lbfgsb", n_restarts=0).fit(X, Y)
    seen = []
    real = regressor_module.sla.solve_triangular

    def spy(*a, **k):
        seen.append(blas_counts())
        return real(*a, **k)

    monkeypatch.setattr(regressor_module.sla, "solve_triangular", spy)
    m, s = gp.predict(np.linspace(0, 1, 7), return_std=True)
    assert seen and all_at(seen[-1], 1)
    assert blas_counts() == caller_two_threads
    # the LML evaluation: record inside the likelihood's Cholesky call
    problem = gp.lml_problem_
    real_factor = problem._factor

    def factor_spy(x):
        seen.append(blas_counts())
        return real_factor(x)

    monkeypatch.setattr(problem, "_factor", factor_spy)
    problem._cache_key = None
    gp.log_marginal_likelihood(gp.theta_ + 0.01)
    assert all_at(seen[-1], 1)
    assert blas_counts() == caller_two_threads


def test_casadis_own_openblas_is_limited_too(caller_two_threads):
    """IPOPT's MUMPS calls the OpenBLAS bundled with casadi (unknown to threadpoolctl by file
    name): inside a CasADi fit it runs one thread too — read from the library itself (ctypes)."""
    import ctypes
    import glob
    import importlib.util
    import os

    pytest.importorskip("casadi")
    from gpff_opt.gp.fitters.casadi_ipopt import CasadiIpoptFitter

    folder = list(importlib.util.find_spec("casadi").submodule_search_locations)[0]
    paths = sorted(glob.glob(os.path.join(folder, "libcasadi-tp-openblas.so*")))
    if not paths:
        pytest.skip("this casadi build bundles no OpenBLAS")
    lib = ctypes.CDLL(next((p for p in paths if p.endswith(".so.0")), paths[0]))
    seen = []

    class Rec(CasadiIpoptFitter):
        def solve(self, problem, x0):
            seen.append(lib.openblas_get_num_threads())
            return super().solve(problem, x0)

    with threadpool_limits(2, user_api="blas"):  # now includes casadi's OpenBLAS
        assert lib.openblas_get_num_threads() == 2
        GaussianProcess(fitter=Rec(), n_restarts=2).fit(np.linspace(0, 1, 30), np.sin(np.linspace(0, 1, 30)))
        assert seen == [1, 1, 1]
        assert lib.openblas_get_num_threads() == 2  # restored
