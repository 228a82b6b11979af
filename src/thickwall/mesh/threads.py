"""Compiled kernels over independent items, run on several cores at once.

The closest-point descent (:func:`thickwall.mesh.kernels.bvh_closest`) and the scaled
Jacobians (:mod:`thickwall.wall.quality`) treat each query or cell on its own: the item's
arithmetic is the same code in the same order whatever else is in the call. So a call cut
into slices gives bit for bit the values of one call, and the slices can run at once on
threads: the kernels are compiled with ``nogil=True`` (numba lets go of the interpreter's
lock while they run). No numba threading layer is involved, so nothing here depends on
which one the machine has, and results never depend on the number of threads.

The threads are a pool kept for the process, as many as :func:`thread_count` says: the
cores this process may run on, or fewer where ``NUMBA_NUM_THREADS`` or ``OMP_NUM_THREADS``
asks (``thickwall batch`` sets them to its cores per case). A call is cut only where each
slice has at least ``minimum`` items, so that handing work to a thread costs less than the
work.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor, wait

__all__ = ["thread_count", "slices", "run_sliced"]

_pool: ThreadPoolExecutor | None = None
_pool_pid = 0
_pool_size = 0
_pool_lock = threading.Lock()


def thread_count() -> int:
    """Threads for the compiled kernels: the usable cores, at most ``NUMBA_NUM_THREADS`` or
    ``OMP_NUM_THREADS`` where one is set to a positive integer (the first that is)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        cores = os.cpu_count() or 1
    for name in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS"):
        value = os.environ.get(name, "").strip()
        if value.isdigit() and int(value) > 0:
            return max(1, min(cores, int(value)))
    return max(1, cores)


def slices(n: int, minimum: int, threads: int | None = None) -> list[slice]:
    """``range(n)`` cut into at most ``threads`` consecutive slices of nearly equal length, each
    at least ``minimum`` long (one slice, the whole range, where ``n < 2 * minimum``)."""
    threads = thread_count() if threads is None else threads
    parts = max(1, min(threads, n // max(minimum, 1)))
    edges = [n * k // parts for k in range(parts + 1)]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]


def _executor(threads: int) -> ThreadPoolExecutor:
    """The process's pool, with at least ``threads`` threads: a new one in a process forked from
    the one that made it (whose threads did not come along: work handed to it would never run)."""
    global _pool, _pool_pid, _pool_size
    with _pool_lock:
        if _pool is None or _pool_pid != os.getpid() or _pool_size < threads:
            _pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="thickwall-kernel")
            _pool_pid, _pool_size = os.getpid(), threads
        return _pool


def run_sliced(work, n: int, minimum: int, threads: int | None = None) -> list:
    """``[work(s) for s in slices(n, minimum, threads)]``, the slices run at once on threads.

    ``work(slice)`` must only read shared inputs and write its own slice of any output; an
    exception in one slice is raised here once every slice has ended.
    """
    parts = slices(n, minimum, threads)
    if len(parts) == 1:
        return [work(parts[0])]
    pool = _executor(len(parts) - 1)
    futures = [pool.submit(work, s) for s in parts[1:]]
    try:
        first = work(parts[0])      # this thread does a share itself rather than wait idle
    finally:
        wait(futures)
    return [first] + [f.result() for f in futures]
