"""Shared test settings."""

import pytest


@pytest.fixture(scope="module", autouse=True)
def _one_blas_thread():
    """Small dense problems in the tests: a multithreaded BLAS on busy shared cores was measured
    10-100x slower than one thread. threadpoolctl is optional; without it nothing changes."""
    try:
        import threadpoolctl
    except ImportError:      # pragma: no cover
        yield
        return
    with threadpoolctl.threadpool_limits(1):
        yield
