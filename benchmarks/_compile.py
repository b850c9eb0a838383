"""Ahead-of-time compilation of many benchmark cells at once.

XLA compiles with the GIL released, so a thread pool compiles independent cells side by side; on a GPU
machine with many cores this turns minutes of sequential compiles into one. Timing stays sequential.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any


def compile_all(thunks: Sequence[Callable[[], Any]], workers: int) -> list[Any]:
    """Call every zero-argument ``thunk`` (each lowers and compiles one cell); results in order."""
    if workers <= 1:
        return [t() for t in thunks]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(lambda t: t(), thunks))
