"""Benchmark cells compiled one at a time, or all at once ahead of timing.

XLA compiles with the GIL released, so a thread pool compiles independent cells side by side; on a GPU
machine with many cores this turns minutes of sequential compiles into one. Timing stays sequential. The
price: every cell's inputs stay in device memory until all are timed, and GPU autotuning runs under the
contention of the other compiles (compare rates against a ``--compile-workers 1`` run where that matters).
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor

Cell = Callable[[], Callable[[], dict]]
"""Builds and compiles one cell; the function it returns times the cell and gives its JSON row."""


def add_workers_option(parser: argparse.ArgumentParser) -> None:
    """``--compile-workers N`` (default 1: each cell compiled just before it is timed)."""
    parser.add_argument(
        "--compile-workers",
        type=int,
        default=1,
        help=f"threads compiling all cells before any is timed (1: compile each just before timing it; "
        f"this machine has {os.cpu_count()} cores)",
    )


def timed_rows(cells: Sequence[Cell], workers: int) -> Iterator[dict]:
    """The JSON row of each cell, in order. ``workers`` 1: build, compile and time one cell after the other,
    one cell's buffers in memory at a time; more: compile all first, ``workers`` at a time, then time them."""
    if workers <= 1:
        for cell in cells:
            yield cell()()
        return
    with ThreadPoolExecutor(max_workers=workers) as pool:
        timers = list(pool.map(lambda cell: cell(), cells))
    for timer in timers:
        yield timer()
