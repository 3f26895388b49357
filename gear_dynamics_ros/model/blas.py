"""One BLAS thread for the command-line tools and the node, unless the user chose otherwise.

The model's matrices are small (18(N+3) = 126 DOF for the paper's example): a BLAS thread
pool brings nothing to their products and eigen-solutions, and on a 2-core rig PC its
spinning threads compete with the main thread (and with the node's DDS threads). Measured
on the 2-core CI machine (docs/performance.md): the whole analysis of the paper example
takes 30-60 % longer, and varies far more, with OpenBLAS's default of one thread per
core; the eigen-solution alone goes from 2 ms to 30-100 ms right after a sweep.

The library itself changes nothing: :func:`prefer_single_thread` is called by the
programs' ``main()`` only. A user who sets OPENBLAS_NUM_THREADS, OMP_NUM_THREADS or
MKL_NUM_THREADS keeps that setting. A program that calls it before numpy is imported (the
CLI) gets the limit through those variables, which the BLAS reads when it loads; after,
threadpoolctl (the scikit-learn project's library for this) changes it at run time, and
without threadpoolctl nothing changes.
"""

from __future__ import annotations

import contextlib
import os
import sys
from functools import lru_cache

THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")

#: True once this process's BLAS is known to run one thread for good (see one_blas_thread)
_single_thread = False


def prefer_single_thread() -> str:
    """Limit BLAS to one thread unless an environment variable says otherwise; returns what was done.

    Before numpy is imported the limit is the environment variables, which the BLAS reads when
    it loads (and which the process's children inherit); after, threadpoolctl sets it at run
    time (its import and library scan are ~15 ms of a command's start: docs/performance.md)."""
    global _single_thread
    chosen = [v for v in THREAD_VARIABLES if os.environ.get(v)]
    if chosen:
        _single_thread = all(os.environ.get(v, "1") == "1" for v in chosen)
        return f"BLAS threads as set by {chosen[0]}={os.environ[chosen[0]]}"
    if "numpy" not in sys.modules:
        os.environ.update(dict.fromkeys(THREAD_VARIABLES, "1"))
        _single_thread = True
        return "BLAS threads: 1"
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return "BLAS threads: library default (threadpoolctl is not installed)"
    threadpool_limits(limits=1, user_api="blas")
    _single_thread = True
    return "BLAS threads: 1"


@lru_cache(maxsize=1)
def _blas_controller():
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # (a dependency; without it the BLAS threads stay as they are)
        return None
    return ThreadpoolController()


def one_blas_thread():
    """BLAS on one thread for the eigen-solution: OpenBLAS's inverse rounds differently with
    two threads than with one (4e-16), which turns the vectors of a repeated frequency into
    another basis of their space and the forces by 3e-12; the node runs one BLAS thread, a
    test or a notebook the library default, and their results must be the same. 30 µs, or
    nothing where prefer_single_thread() already made the whole process one thread."""
    if _single_thread:
        return contextlib.nullcontext()
    controller = _blas_controller()
    return controller.limit(limits=1, user_api="blas") if controller is not None else contextlib.nullcontext()
