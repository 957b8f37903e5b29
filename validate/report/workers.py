"""The worker pool that writes a run folder: each scene's EXRs, PNGs and FLIP map
(``validate.report.results``) and its viewer data (``validate.report.page``) in threads.

The work is EXR / PNG encoding, deflate and FLIP: native code that releases the GIL for most of
it, so threads overlap it without copying the images into other processes. Every item writes
its own files, and the results come back in the items' order, so the folder is the same whatever
the number of workers (``tests/test_report.py`` compares them byte for byte).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["WRITE_WORKERS", "in_pool"]

# More threads than cores buy nothing; 1 writes in the calling thread.
WRITE_WORKERS = min(4, os.cpu_count() or 1)


def in_pool(work: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
    """``[work(x) for x in items]``, in ``WRITE_WORKERS`` threads, results in order; the first
    exception is raised once the items already started have finished."""
    if WRITE_WORKERS <= 1 or len(items) <= 1:
        return [work(x) for x in items]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=WRITE_WORKERS, thread_name_prefix="run-folder") as pool:
        return list(pool.map(work, items))
