"""numpy's BLAS on one thread while a registration runs (scanqc.registration.kernels.blas), and put back after."""

from __future__ import annotations

import sys
import threading

import numpy as np
import pytest

from scanqc.registration.kernels import blas as _blas
from scanqc.registration.kernels.blas import blas_threads, one_thread, single_blas

OPENBLAS = np.show_config(mode="dicts")["Build Dependencies"]["blas"]["name"].endswith("openblas")


def test_numpys_openblas_is_found_where_it_is_the_wheels():
    if sys.platform.startswith("linux") and OPENBLAS:
        assert blas_threads() is not None
    else:
        pytest.skip("numpy's BLAS is not OpenBLAS on Linux here: the block runs as it is")


@pytest.fixture
def two_threads():
    if blas_threads() is None:
        pytest.skip("no OpenBLAS to set")
    before = blas_threads()
    _blas._openblas()[1](2)
    yield
    _blas._openblas()[1](before)


def test_one_thread_inside_and_the_count_back_after_even_on_error(two_threads):
    with one_thread():
        assert blas_threads() == 1
        with one_thread():
            assert blas_threads() == 1
        assert blas_threads() == 1  # the inner block does not put it back early
    assert blas_threads() == 2
    with pytest.raises(RuntimeError):
        with one_thread():
            raise RuntimeError("boom")
    assert blas_threads() == 2


def test_concurrent_blocks_share_it_until_the_last_ends(two_threads):
    inside, leave = threading.Event(), threading.Event()

    def worker():
        with one_thread():
            inside.set()
            leave.wait(30)

    t = threading.Thread(target=worker)
    t.start()
    assert inside.wait(30)
    with one_thread():
        assert blas_threads() == 1
    assert blas_threads() == 1  # the other block still runs
    leave.set()
    t.join(30)
    assert blas_threads() == 2


def test_a_registration_runs_on_one_blas_thread_and_leaves_the_count_as_it_was(two_threads):
    from scanqc.registration import align

    seen = []

    @single_blas
    def probe():
        seen.append(blas_threads())

    probe()
    rng = np.random.default_rng(0)
    P = rng.uniform(-1, 1, (2000, 3)) * [1.0, 0.6, 0.3]
    align(P, P + [0.01, 0.0, 0.0], seed=0, on_progress=lambda *a: seen.append(blas_threads()))
    assert seen and set(seen) == {1}
    assert blas_threads() == 2
