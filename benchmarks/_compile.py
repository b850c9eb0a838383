"""Ahead-of-time compilation of many benchmark cells at once.

XLA compiles with the GIL released, so a thread pool compiles independent cells side by side; on a GPU
machine with many cores this turns minutes of sequential compiles into one. Timing stays sequential. The
price: every cell's inputs stay in device memory until all are timed, and GPU autotuning runs under the
contention of the other compiles (compare rates against a ``--compile-workers 1`` run where that matters).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

T = TypeVar("T")


def compile_all(thunks: Sequence[Callable[[], T]], workers: int) -> list[T]:
    """Call every zero-argument ``thunk`` (each lowers and compiles one cell); results in order."""
    if workers <= 1:
        return [t() for t in thunks]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(lambda t: t(), thunks))
