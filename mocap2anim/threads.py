"""How many threads the native libraries under the trackers may use.

Tracking a frame is a chain of small calls, a few milliseconds in all. NumPy's and SciPy's OpenBLAS
start a pool of threads at their first call large enough and leave them spinning (``sched_yield``)
between calls: on the demo's facial markers that was a third of the process's CPU time, taken from
the decoding thread and from other workers, and gave nothing back. OpenCV's own pool helps one
process on a large frame, but where several worker processes share the cores, each should keep to
its share.
"""

from __future__ import annotations

import contextlib
import os

__all__ = ["one_blas_thread", "share_cores"]


def one_blas_thread() -> contextlib.AbstractContextManager:
    """BLAS (NumPy's and SciPy's) on the calling thread only, from now on; leaving the returned context
    (``with one_blas_thread():``) gives the threads back. Nothing when ``threadpoolctl`` is not installed."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def share_cores(workers: int) -> None:
    """For a worker process, one of ``workers`` on this machine: OpenCV gets its share of the cores
    (at least one thread) and BLAS one thread, for the rest of the process."""
    import cv2

    cv2.setNumThreads(max(1, (os.cpu_count() or 1) // max(1, workers)))
    one_blas_thread()
