"""Fixtures shared by several test modules."""

import pytest


@pytest.fixture(scope="module")
def one_blas_thread():
    """Many small GP fits: one BLAS thread (two threads oversubscribe a loaded 2-core machine)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        yield
