"""Threads for the kernels that release the GIL (``nogil=True``): the work is cut into parts in
Python and each part runs in its own thread. Serial kernels compile in a fraction of the time
of ``parallel=True`` ones, and small inputs skip the threads altogether."""

from concurrent.futures import ThreadPoolExecutor

import numba


def thread_count():
    """Threads for the kernels: numba's configured count (``NUMBA_NUM_THREADS``, by default the
    CPU count). Not ``numba.get_num_threads()``: that launches numba's threading layer, whose
    OpenMP backend sets the process's OpenMP thread count to it, and so torch's too where
    torch's libgomp is loaded (a GBRL fine-tuning with one torch thread would run its updates
    on all cores, much slower on busy ones). These kernels run in Python threads and never need
    that layer."""
    return numba.config.NUMBA_NUM_THREADS


def run_parts(workers, task):
    """``[task(0), ..., task(workers - 1)]``, in ``workers`` threads (1: in this thread)."""
    if workers <= 1:
        return [task(0)]
    with ThreadPoolExecutor(workers) as pool:
        return list(pool.map(task, range(workers)))


def run_rows(n, task, min_rows=4096):
    """``task(start, stop)`` over contiguous row ranges covering ``range(n)``, one per thread
    (``thread_count``), with at least ``min_rows`` rows per thread."""
    workers = max(1, min(thread_count(), n // min_rows))
    bounds = [n * w // workers for w in range(workers + 1)]
    run_parts(workers, lambda w: task(bounds[w], bounds[w + 1]))
