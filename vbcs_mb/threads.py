"""One thread for every numerical library, so every path gives the same numbers.

A multithreaded LAPACK eigen-solve splits its sums by thread count: the modes of a
continuous bridge (``scipy.linalg.eigh`` of a 178- to 500-DOF beam in
:class:`vbcs_mb.engines.handcoded.BridgeBasis`) came out 1e-12 to 5e-11 different with
1 and with 2 OpenBLAS threads, and so did every number of the run (Case 2 continuous:
DAF 1.0211265773912335 against 1.0211265776682383). Sweep pool processes ran with one
thread, ``vbcs run``, ``--workers 0`` and Dask with all cores. :func:`pin` sets one
thread everywhere: through the environment for libraries not loaded yet (OpenBLAS,
OpenMP and MKL read it when they load) and through threadpoolctl for those already
loaded (numpy's and scipy's OpenBLAS). Nothing here is faster with more threads: the
matrices are small and the stepping is compiled single-threaded code.

Module-level imports are light: pool processes call :func:`pin` before numpy loads.
"""

from __future__ import annotations

import os
import sys

ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS",
       "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")


_early = []  # non-empty once pin() ran before numpy or scipy was loaded


def pin() -> None:
    """One BLAS / LAPACK / OpenMP thread, for the libraries loaded now and later. Idempotent.

    Pinned before numpy loads (the CLI's first act), the libraries read one thread from the
    environment as they load, and a later call has nothing to do (threadpoolctl, ~10 ms of a
    run's start, is then not imported)."""
    loaded = "numpy" in sys.modules or "scipy" in sys.modules
    for var in ENV:
        os.environ[var] = "1"
    if not loaded:
        _early.append(True)
    elif not _early:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=1)


def threads() -> dict:
    """{library file: threads} of the BLAS / OpenMP libraries loaded now (for tests and reports)."""
    from threadpoolctl import threadpool_info

    return {os.path.basename(i["filepath"]): i["num_threads"] for i in threadpool_info()}
