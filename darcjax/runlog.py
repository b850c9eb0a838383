"""What a run writes as it goes: metrics.csv (one row per seed per log interval) and TensorBoard events."""

from __future__ import annotations

import csv
import math
from pathlib import Path

LEADING = ("env_steps", "seed", "wall_s", "env_steps_per_s")


class RunLog:
    """Appends rows to ``metrics.csv`` and scalars to TensorBoard under ``tb/``."""

    def __init__(self, run_dir: str | Path, tensorboard: bool = True, purge_step: int | None = None) -> None:
        """``purge_step``: a resumed run's first replayed env step; TensorBoard drops the earlier attempt's
        events from it on, as :meth:`truncate` drops its rows."""
        self.path = Path(run_dir) / "metrics.csv"
        self._fields: list[str] | None = None
        if self.path.exists():
            with self.path.open() as f:
                self._fields = next(csv.reader(f), None)
        self._tb = None
        if tensorboard:
            from tensorboardX import SummaryWriter

            self._tb = SummaryWriter(str(Path(run_dir) / "tb"), purge_step=purge_step)

    def write(self, rows: list[dict]) -> None:
        if not rows:
            return
        if self._fields is None:
            keys = list(rows[0])
            self._fields = [k for k in LEADING if k in keys] + [k for k in keys if k not in LEADING]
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
        """Drop rows logged after ``env_steps`` (a resume replays them)."""
        if not self.path.exists():
            return
        with self.path.open() as f:
            rows = list(csv.reader(f))
        if not rows:
            return
        head, body = rows[0], rows[1:]
        i = head.index("env_steps")
        keep = [r for r in body if int(float(r[i])) <= env_steps]
        with self.path.open("w", newline="") as f:
            csv.writer(f).writerows([head, *keep])

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()


def read_metrics(run_dir: str | Path) -> list[dict[str, float]]:
    """metrics.csv as a list of dicts of floats (an empty field reads as NaN)."""
    with (Path(run_dir) / "metrics.csv").open() as f:
        return [
            {k: float(v) if v not in ("", None) else math.nan for k, v in r.items()}
            for r in csv.DictReader(f)
        ]
