"""Process pools for independent runs, one BLAS/OpenMP thread per worker.

Two workers on two cores that each start a multi-threaded BLAS oversubscribe the machine
and every iteration slows down (docs/decisions/study.md). Each worker therefore limits its native
thread pools to one thread (``threadpoolctl``) before solving.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor

THREADS_PER_WORKER = 1
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def worker_init(threads: int = THREADS_PER_WORKER) -> None:
    """Limit this process's native thread pools (call first in a worker)."""
    for var in _THREAD_VARS:
        os.environ[var] = str(threads)
    from threadpoolctl import threadpool_limits

    threadpool_limits(threads)


def pool(workers: int | None = None) -> ProcessPoolExecutor:
    """A process pool of ``workers`` (default: one per core), each limited to one native thread."""
    return ProcessPoolExecutor(workers or os.cpu_count() or 1, initializer=worker_init)


def thread_settings() -> dict[str, str]:
    """The thread-related environment and the native pools' sizes, for run records."""
    from threadpoolctl import threadpool_info

    out = {var: os.environ.get(var, "") for var in _THREAD_VARS}
    for info in threadpool_info():
        out[f"{info.get('internal_api')}_threads"] = str(info.get("num_threads"))
    return out
