"""Shared test settings."""

import importlib
import os

import pytest

# CI installs every optional dependency (the `test` extra and Debian's chromium): there a
# missing one is a failure, not a quiet skip of the file-format or report tests.
if os.environ.get("CI") == "true":
    for _name in ("pyNastran", "pyuff", "h5py", "matplotlib"):
        importlib.import_module(_name)


def pytest_report_header(config):
    """Which instruction set the kernels of this test process run with."""
    from ptcoupling import _native
    return f"ptcoupling kernels: {_native.simd_level()} (PTCOUPLING_SIMD={os.environ.get('PTCOUPLING_SIMD')!r})"


@pytest.fixture(scope="module", autouse=True)
def _one_blas_thread():
    """Small dense problems in the tests: a multithreaded BLAS on busy shared cores is far slower
    than one thread for them. threadpoolctl is optional; without it nothing changes."""
    try:
        import threadpoolctl
    except ImportError:      # pragma: no cover
        yield
        return
    with threadpoolctl.threadpool_limits(1):
        yield
