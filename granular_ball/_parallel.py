"""Threads for the kernels that release the GIL (``nogil=True``): the work is cut into parts in
Python and each part runs in its own thread. Serial kernels compile in a fraction of the time
of ``parallel=True`` ones, and small inputs skip the threads altogether."""

from concurrent.futures import ThreadPoolExecutor

import numba


def run_parts(workers, task):
    """``[task(0), ..., task(workers - 1)]``, in ``workers`` threads (1: in this thread)."""
    if workers <= 1:
        return [task(0)]
    with ThreadPoolExecutor(workers) as pool:
        return list(pool.map(task, range(workers)))


def run_rows(n, task, min_rows=4096):
    """``task(start, stop)`` over contiguous row ranges covering ``range(n)``, one per thread
    (numba's thread count), with at least ``min_rows`` rows per thread."""
    workers = max(1, min(numba.get_num_threads(), n // min_rows))
    bounds = [n * w // workers for w in range(workers + 1)]
    run_parts(workers, lambda w: task(bounds[w], bounds[w + 1]))
