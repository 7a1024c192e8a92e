"""Fixtures shared by every test: one BLAS thread, Python's Ctrl-C handler, and configs composed
from the shipped YAML.

Tiers: ``make test-fast`` runs ``pytest -m "not slow"`` (every edit, about 30 s on an idle
2-core machine); ``make test`` runs everything. Mark a test ``@pytest.mark.slow`` when it, or
a fixture only it and other slow tests use, costs more than about a second
(``pytest --durations=40`` lists them).
"""

from __future__ import annotations

import signal

import pytest
from threadpoolctl import threadpool_limits

from tests._compose import compose as _compose


@pytest.fixture(autouse=True)
def one_blas_thread():
    """BLAS capped at one thread in every test, as each run of a sweep is.

    On the shared 2-core machine several BLAS threads per test oversubscribe the cores and make
    the suite slower, not faster. Entered per test so that a BLAS library loaded by an import
    inside a test (scipy brings its own) is capped too.
    """
    with threadpool_limits(limits=1):
        yield


@pytest.fixture(autouse=True)
def python_ctrl_c_handler():
    """Python's own SIGINT handler in every test, as in a terminal. A shell without job control
    starts a background job (``nohup make test &``) with SIGINT ignored, which Python keeps; the
    tests of Ctrl-C inside a run then failed there alone (the product leaves an ignored SIGINT
    ignored, as a launcher's choice)."""
    old = signal.getsignal(signal.SIGINT)
    if old is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    if old is signal.SIG_IGN:
        signal.signal(signal.SIGINT, old)


@pytest.fixture()
def compose():
    """``compose(*overrides) -> RunConfig`` of the shipped Hydra configs (see tests/_compose.py)."""
    return _compose
