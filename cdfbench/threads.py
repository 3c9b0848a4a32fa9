"""One BLAS thread per process, set before numpy loads (decision F11).

The benchmark's parallelism is its own: pool workers, Dask workers and numba's threads, one
per core. OpenBLAS would start as many threads again inside each of them, and on a busy
core its thread hand-off costs far more than the tiny solves it speeds up (a 2 x 2 Riccati
solve: 16 ms instead of 0.4 ms). This module imports nothing heavy, so the command line and
the test suite can call it first; workers inherit the environment.
"""

from __future__ import annotations

import os

BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread() -> None:
    """Set each BLAS thread count to 1 unless the user has set it: a count the user chose
    is kept. Takes effect only if numpy is not loaded yet."""
    for name in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
