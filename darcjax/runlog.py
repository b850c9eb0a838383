"""What a run writes as it goes: metrics.csv (one row per seed per log interval) and TensorBoard events.

A metrics.csv is a header naming the columns (``env_steps`` among them) and one row of numbers (empty for a
missing value) per seed per chunk. A run killed while appending rows may leave its last line cut short;
:meth:`RunLog.truncate` (a resume) drops such a line, :func:`read_metrics` refuses it
(:class:`MetricsError`, naming the file and line), as it refuses anything else that is not such a table.
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path
from typing import Any

LEADING = ("env_steps", "seed", "wall_s", "env_steps_per_s")


class MetricsError(ValueError):
    """A metrics.csv that is not darcjax's table (empty, garbled, cut short); the message names file and line."""


def _read_table(path: Path, partial_last: bool) -> tuple[list[str] | None, list[list[str]]]:
    """(header, rows) of ``path``; header None for an empty file. ``partial_last``: a last line with too
    few fields (a write cut short) is dropped instead of refused."""
    try:
        with path.open(newline="") as f:
            lines = list(csv.reader(f))
    except (UnicodeDecodeError, csv.Error) as e:
        raise MetricsError(f"{path} is not a darcjax metrics table ({type(e).__name__}: {e})") from None
    if not lines:
        return None, []
    head, body = lines[0], lines[1:]
    if "env_steps" not in head or len(set(head)) != len(head) or not all(head):
        raise MetricsError(
            f"{path}: line 1 is not a metrics.csv header (no env_steps column, or a column twice)"
        )
    if partial_last and body and len(body[-1]) < len(head):
        body = body[:-1]
    for n, row in enumerate(body, start=2):
        if len(row) != len(head):
            raise MetricsError(
                f"{path}: line {n} has {len(row)} of the header's {len(head)} fields (cut short or garbled)"
            )
        for k, v in zip(head, row, strict=True):
            if v != "":
                try:
                    float(v)
                except ValueError:
                    raise MetricsError(f"{path}: line {n}, column {k}: {v[:40]!r} is not a number") from None
    return head, body


def check_metrics(run_dir: str | Path) -> None:
    """Refuse (:class:`MetricsError`) a run folder's metrics.csv that a resume could not continue: anything
    but darcjax's table, a last line cut short allowed. A missing or empty file is fine."""
    path = Path(run_dir) / "metrics.csv"
    if path.exists():
        _read_table(path, partial_last=True)


def summary_writer(log_dir: str, purge_step: int | None = None) -> Any:
    """A ``tensorboardX.SummaryWriter`` for ``log_dir``, imported without torch where torch is not loaded yet.

    tensorboardX's writer module imports torch when it can, only to name ``torch.Tensor`` in type hints;
    with the export extra installed that costs about 2 s at every run's start (2.7 s against 0.6 s for the
    import on a 2-core CPU). Scalars, all a run writes, do not touch torch, and a later ``import torch``
    works as usual."""
    block = "torch" not in sys.modules
    if block:
        sys.modules["torch"] = None  # makes `import torch` raise ImportError, which tensorboardX allows for
    try:
        from tensorboardX import SummaryWriter
    finally:
        if block and sys.modules.get("torch", 0) is None:
            del sys.modules["torch"]
    return SummaryWriter(log_dir, purge_step=purge_step)


class RunLog:
    """Appends rows to ``metrics.csv`` and scalars to TensorBoard under ``tb/``."""

    def __init__(self, run_dir: str | Path, tensorboard: bool = True, purge_step: int | None = None) -> None:
        """``purge_step``: a resumed run's first replayed env step; TensorBoard drops the earlier attempt's
        events from it on, as :meth:`truncate` drops its rows."""
        self.path = Path(run_dir) / "metrics.csv"
        self._fields: list[str] | None = None
        if self.path.exists():
            self._fields = _read_table(self.path, partial_last=True)[0]
        self._tb = None
        if tensorboard:
            self._tb = summary_writer(str(Path(run_dir) / "tb"), purge_step=purge_step)

    def write(self, rows: list[dict]) -> None:
        if not rows:
            return
        if self._fields is None:
            keys = list(rows[0])
            self._fields = [k for k in LEADING if k in keys] + [k for k in keys if k not in LEADING]
        if not self.path.exists() or self.path.stat().st_size == 0:
            # A new log, or one deleted (or emptied) while the run went on: rows need their header.
            with self.path.open("w", newline="") as f:
                csv.writer(f).writerow(self._fields)
        with self.path.open("a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self._fields, extrasaction="ignore")
            w.writerows(rows)
        if self._tb is not None:
            for row in rows:
                step = int(row["env_steps"])
                tag = f"seed{int(row['seed'])}/" if "seed" in row else ""
                for k, v in row.items():
                    if k in ("env_steps", "seed") or not isinstance(v, int | float) or math.isnan(v):
                        continue
                    self._tb.add_scalar(tag + k, v, step)
            self._tb.flush()

    def truncate(self, env_steps: int) -> None:
        """Drop rows logged after ``env_steps`` (a resume replays them), and a last line cut short."""
        if not self.path.exists():
            return
        head, body = _read_table(self.path, partial_last=True)
        if head is None:
            return
        i = head.index("env_steps")
        keep = [r for r in body if r[i] != "" and int(float(r[i])) <= env_steps]
        with self.path.open("w", newline="") as f:
            csv.writer(f).writerows([head, *keep])

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()


def read_metrics(run_dir: str | Path) -> list[dict[str, float]]:
    """metrics.csv as a list of dicts of floats (an empty field reads as NaN). :class:`MetricsError` for an
    empty file or one that is not darcjax's table (a line cut short, a value that is not a number)."""
    path = Path(run_dir) / "metrics.csv"
    head, body = _read_table(path, partial_last=False)
    if head is None:
        raise MetricsError(f"{path} is empty (no header)")
    return [{k: float(v) if v != "" else math.nan for k, v in zip(head, r, strict=True)} for r in body]
