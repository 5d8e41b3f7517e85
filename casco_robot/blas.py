"""One BLAS thread per process.

NumPy's OpenBLAS starts one thread per core and hands each matrix product to them. This project's
products are small (a batch of 3x3 rotations times a handful of sphere centres) and its processes
already use the cores: two rollout threads in a planner, one planner per benchmark worker. There the
BLAS threads only wait on each other, and a product that takes microseconds alone waits a scheduler
slice for its helper thread: two benchmark workers on the two cores of this machine ran a roadmap's
collision checks 10x slower (docs/measurements.md#one-blas-thread-per-process). ``import casco_robot``
calls :func:`one_blas_thread`, so every process that plans (the command line, benchmark and roadmap
workers, Ray tasks, the examples, the tests) has it before its first product.
"""

from __future__ import annotations

import os

# Set by a user who wants their own BLAS thread count: left alone.
_USER_SET = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread() -> bool:
    """Limit the BLAS libraries loaded in this process to one thread (threadpoolctl), unless the
    environment sets a thread count; True when it did."""
    if any(os.environ.get(v) for v in _USER_SET):
        return False
    import numpy  # noqa: F401  (threadpoolctl limits the libraries loaded: numpy's OpenBLAS first)
    from threadpoolctl import threadpool_limits  # type: ignore[import-untyped]

    threadpool_limits(1, user_api="blas")
    return True
