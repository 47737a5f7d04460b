"""Fixtures shared by several test modules."""

import pytest


@pytest.fixture(scope="module")
def one_blas_thread():
    """Many small GP fits: one BLAS thread (two threads oversubscribe a loaded 2-core machine)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        yield


def _write_independent_case(seed: int, folder):
    """(case, paths): the case ``seed`` of the independent benchmark family's full plan
    (``benchmarks/independent_family.py``, no library code), written to a model and a trials file
    in ``folder``."""
    import sys
    from pathlib import Path

    bench = str(Path(__file__).resolve().parents[1] / "benchmarks")
    if bench not in sys.path:
        sys.path.insert(0, bench)
    import independent_family as fam

    spec = next(c for c in fam.plan(False, 1) if c["seed"] == seed)
    case = fam.make_case({**spec, "signatures": False})
    return case, fam.write_case(case, folder)


@pytest.fixture
def diagnosed_independent_case(tmp_path):
    """``run(seed) -> (machine, diagnosis)``: a case of the independent benchmark family's full plan
    (``benchmarks/independent_family.py``, no library code), written to a model and a trials file
    in ``tmp_path`` and diagnosed from those files, as a user runs it."""
    from gpff_opt.diagnosis import diagnose

    def run(seed: int):
        c, paths = _write_independent_case(seed, tmp_path)
        return c["machine"], diagnose(paths["model"], paths["trials"])

    return run


@pytest.fixture
def diagnosed_own_case():
    """``run(seed) -> (truth, diagnosis)``: a case of the library's own benchmark family
    (``benchmarks/diagnosis.py`` plan, seed 1), measured on its true machine and diagnosed."""
    import sys
    from pathlib import Path

    from gpff_opt.diagnosis import diagnose

    bench = str(Path(__file__).resolve().parents[1] / "benchmarks")
    if bench not in sys.path:
        sys.path.insert(0, bench)
    import diagnosis as bd

    def run(seed: int):
        case = next(c for c in bd.plan(False, 1) if c["seed"] == seed)
        nom, truth, recs, _ = bd._measure(case)
        return truth, diagnose(nom, recs)

    return run


@pytest.fixture
def recalibrated_independent_case(tmp_path):
    """``run(seed) -> SimpleNamespace(case, data, noise, state, run)``: a case of the independent
    family's full plan written to files in ``tmp_path`` and read back as a user's, its noise floor,
    its condition means and the selection's starting point — the nominal model with mass and
    damping recalibrated by Gauss–Newton — for tests of one selection step."""
    from types import SimpleNamespace

    import numpy as np

    from gpff_opt.diagnosis import selection as sel
    from gpff_opt.diagnosis.data import as_trial_data
    from gpff_opt.diagnosis.effects import Recalibration
    from gpff_opt.diagnosis.model import load_model
    from gpff_opt.diagnosis.residual import estimate_noise

    def run(seed: int):
        c, paths = _write_independent_case(seed, tmp_path)
        nominal = load_model(paths["model"])
        full = as_trial_data(paths["trials"], nominal)
        noise = estimate_noise(full, nominal)
        data = full.condition_means()
        st = sel.ModelState(nominal, [sel.Component(Recalibration(0, nominal.axes[0].damping), np.zeros(2),
                                                    "recalibration")])
        st, model_run, _ = sel.gauss_newton(st, data, noise)
        return SimpleNamespace(case=c, data=data, noise=noise, state=st, run=model_run)

    return run
