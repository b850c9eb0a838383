"""Aggregates over the seeds of runs: mean and spread curves, and time to a threshold (pure NumPy).

Input rows are ``metrics.csv`` rows as :func:`darcjax.runlog.read_metrics` returns them (dicts of floats), one
row per seed per chunk, with at least ``env_steps``, ``seed`` and ``wall_s`` (seconds of training since the
first chunk began; compilation is excluded, evaluation included). A value that is NaN, None, an empty
string or absent counts as missing: evaluation columns (``eval_*``) are NaN between evaluations, and
``episode_return`` is NaN in a chunk where no episode ended.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

SPREADS = ("minmax", "std")


def value(row: Mapping[str, Any], key: str) -> float:
    """``row[key]`` as a float; NaN when missing, None, empty or not a number."""
    v = row.get(key)
    if v is None or v == "":
        return math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def seed_of(row: Mapping[str, Any]) -> int:
    """The row's ``seed``; a row without one (a one-seed run of an older layout) counts as seed 0."""
    s = value(row, "seed")
    return 0 if math.isnan(s) else int(s)


def rows_by_seed(rows: Sequence[Mapping[str, Any]]) -> dict[int, list[Mapping[str, Any]]]:
    """The rows of each seed (:func:`seed_of`), in increasing seed order, each seed's rows in input order."""
    groups: dict[int, list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault(seed_of(r), []).append(r)
    return dict(sorted(groups.items()))


def seed_curves(
    rows: Sequence[Mapping[str, Any]], key: str, spread: str = "minmax"
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Mean and spread of ``key`` over seeds at each env step.

    Rows are grouped by ``env_steps``; at each step the mean is over the seeds whose value is present, and
    steps with no value at all are left out. ``spread`` ``"minmax"``: (lo, hi) = the smallest and largest
    seed value; ``"std"``: mean -/+ the population standard deviation over the present seeds.

    Returns ``(env_steps, mean, lo, hi)``, each of shape (S,) for the S steps kept, in increasing env steps
    (env_steps as float64 steps, the rest in the unit of ``key``).
    """
    if spread not in SPREADS:
        raise ValueError(f"spread must be one of {SPREADS}, got {spread!r}")
    groups: dict[float, list[float]] = {}
    for r in rows:
        v = value(r, key)
        if not math.isnan(v):
            groups.setdefault(value(r, "env_steps"), []).append(v)
    steps = np.array(sorted(groups), np.float64)
    mean, lo, hi = (np.empty(steps.size) for _ in range(3))
    for i, s in enumerate(steps):
        v = np.asarray(groups[s], np.float64)
        mean[i] = v.mean()
        if spread == "minmax":
            lo[i], hi[i] = v.min(), v.max()
        else:
            sd = v.std()
            lo[i], hi[i] = mean[i] - sd, mean[i] + sd
    return steps, mean, lo, hi


def wall_at(rows: Sequence[Mapping[str, Any]], env_steps: float) -> float | None:
    """Training wall seconds when the run reached ``env_steps``: the largest ``wall_s`` of the rows logged at
    that step (the seeds of one program share it); None if no row has it."""
    walls = [
        value(r, "wall_s")
        for r in rows
        if value(r, "env_steps") == env_steps and not math.isnan(value(r, "wall_s"))
    ]
    return max(walls) if walls else None


def time_to_threshold(
    rows: Sequence[Mapping[str, Any]], key: str = "eval_success_rate", threshold: float = 0.9
) -> dict[str, Any]:
    """The first point where the seed mean of ``key`` reaches ``threshold`` (``>=``).

    Returns ``{"env_steps": int | None, "wall_s": float | None, "value": float | None, "threshold",
    "final": float | None, "best": float | None}``: env steps, training wall seconds (see :func:`wall_at`)
    and the seed mean at that point (all None when never reached), and the seed mean at the last and at the
    best logged point (None without any value of ``key``).
    """
    steps, mean, _, _ = seed_curves(rows, key)
    out: dict[str, Any] = {
        "env_steps": None,
        "wall_s": None,
        "value": None,
        "threshold": float(threshold),
        "final": float(mean[-1]) if mean.size else None,
        "best": float(mean.max()) if mean.size else None,
    }
    hit = np.flatnonzero(mean >= threshold)
    if hit.size:
        i = int(hit[0])
        out.update(env_steps=int(steps[i]), wall_s=wall_at(rows, steps[i]), value=float(mean[i]))
    return out


def per_seed_summary(rows: Sequence[Mapping[str, Any]], key: str, last: int = 3) -> dict[str, Any]:
    """Each seed's own end of ``key``, and its spread over seeds.

    Returns ``{"per_seed_final": [...], "final_std": float | None, "last": last, "per_seed_last_mean": [...],
    "last_mean": float | None, "last_std": float | None}``: per seed (increasing seed order) its last logged
    value and the mean of its last ``last`` logged values; the means over seeds and their sample standard
    deviations (ddof 1; None with fewer than two seeds). A seed without any value gives NaN and is left out
    of the means.
    """
    if last < 1:
        raise ValueError(f"last must be at least 1, got {last}")
    finals, lasts = [], []
    for seed_rows in rows_by_seed(rows).values():
        points = sorted((value(r, "env_steps"), value(r, key)) for r in seed_rows)
        vals = [v for _, v in points if not math.isnan(v)]
        finals.append(vals[-1] if vals else math.nan)
        lasts.append(float(np.mean(vals[-last:])) if vals else math.nan)

    def spread(xs: list[float]) -> tuple[float | None, float | None]:
        x = np.asarray([v for v in xs if not math.isnan(v)], np.float64)
        return (float(x.mean()) if x.size else None, float(x.std(ddof=1)) if x.size > 1 else None)

    _, final_std = spread(finals)
    last_mean, last_std = spread(lasts)
    return {
        "per_seed_final": finals,
        "final_std": final_std,
        "last": last,
        "per_seed_last_mean": lasts,
        "last_mean": last_mean,
        "last_std": last_std,
    }


def threshold_table(
    runs: Mapping[str, Sequence[Mapping[str, Any]]], key: str = "eval_success_rate", threshold: float = 0.9
) -> list[dict[str, Any]]:
    """:func:`time_to_threshold` of each labelled run (label -> its rows), as a list of dicts with the label
    under ``"run"``, in the order of ``runs``."""
    return [{"run": label, **time_to_threshold(rows, key, threshold)} for label, rows in runs.items()]


def format_threshold_table(table: Sequence[Mapping[str, Any]], key: str = "eval_success_rate") -> str:
    """A Markdown table of :func:`threshold_table` rows; a threshold never reached reads ``not reached``."""

    def num(v: float | None, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    thr = table[0]["threshold"] if table else math.nan
    lines = [
        f"| run | env steps to mean {key} >= {thr:g} | wall s | final | best |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    for t in table:
        reached = t["env_steps"] is not None
        steps = f"{t['env_steps']:,}" if reached else "not reached"
        wall = num(t["wall_s"], ".1f") if reached else "not reached"
        lines.append(
            f"| {t['run']} | {steps} | {wall} | {num(t['final'], '.3f')} | {num(t['best'], '.3f')} |"
        )
    return "\n".join(lines)


__all__ = [
    "SPREADS",
    "format_threshold_table",
    "per_seed_summary",
    "rows_by_seed",
    "seed_curves",
    "threshold_table",
    "time_to_threshold",
    "wall_at",
]
