"""Aggregates over the seeds of runs: mean and spread curves, time to a threshold, and bootstrap intervals of
both over seeds (pure NumPy).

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
    "last_mean": float | None, "last_std": float | None, "per_seed_last_range": [...], "per_seed_best":
    [...]}``: per seed (increasing seed order) its last logged value, the mean of its last ``last`` logged
    values, their range (max - min: how far a seed still moves at the end) and its best logged value; the
    means over seeds and their sample standard deviations (ddof 1; None with fewer than two seeds). A seed
    without any value gives NaN and is left out of the means.
    """
    if last < 1:
        raise ValueError(f"last must be at least 1, got {last}")
    finals, lasts, ranges, bests = [], [], [], []
    for seed_rows in rows_by_seed(rows).values():
        points = sorted((value(r, "env_steps"), value(r, key)) for r in seed_rows)
        vals = [v for _, v in points if not math.isnan(v)]
        finals.append(vals[-1] if vals else math.nan)
        lasts.append(float(np.mean(vals[-last:])) if vals else math.nan)
        ranges.append(float(max(vals[-last:]) - min(vals[-last:])) if vals else math.nan)
        bests.append(float(max(vals)) if vals else math.nan)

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
        "per_seed_last_range": ranges,
        "per_seed_best": bests,
    }


def seed_matrix(rows: Sequence[Mapping[str, Any]], key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(env_steps (S,), values (n, S), wall_s (n, S))``: ``key`` and ``wall_s`` of each of the n seeds
    (increasing seed order) at each of the S env steps where any seed has a value of ``key``; NaN where a
    seed has none."""
    by_seed = rows_by_seed(rows)
    steps = sorted({value(r, "env_steps") for r in rows if not math.isnan(value(r, key))})
    col = {s: i for i, s in enumerate(steps)}
    vals = np.full((len(by_seed), len(steps)), np.nan)
    walls = np.full_like(vals, np.nan)
    for i, seed_rows in enumerate(by_seed.values()):
        for r in seed_rows:
            v, j = value(r, key), col.get(value(r, "env_steps"))
            if j is not None and not math.isnan(v):
                vals[i, j], walls[i, j] = v, value(r, "wall_s")
    return np.asarray(steps, np.float64), vals, walls


def _resampled(
    rows: Sequence[Mapping[str, Any]], key: str, threshold: float, resamples: int, rng: np.random.Generator
) -> dict[str, np.ndarray]:
    """Per bootstrap resample of the seeds (n drawn with replacement from the n): the env steps and wall
    seconds at which the resample's seed mean first reaches ``threshold`` (inf: never) and its seed mean at
    the last step. Each (resamples,)."""
    steps, vals, walls = seed_matrix(rows, key)
    n = vals.shape[0]
    if not steps.size:  # no value of ``key`` at all: no draw reaches the threshold or has a final value
        return {
            "env_steps": np.full(resamples, np.inf),
            "wall_s": np.full(resamples, np.inf),
            "final": np.full(resamples, np.nan),
        }
    out = {k: np.empty(resamples) for k in ("env_steps", "wall_s", "final")}
    block = max(1, 2_000_000 // max(1, n * steps.size))  # bounds the (block, n, S) temporaries
    for start in range(0, resamples, block):
        idx = rng.integers(0, n, (min(block, resamples - start), n))
        v, w = vals[idx], walls[idx]  # (b, n, S)
        present = ~np.isnan(v)
        count = present.sum(axis=1)
        has = count > 0  # (b, S): some drawn seed has a value there
        mean = np.where(has, np.where(present, v, 0.0).sum(axis=1) / np.maximum(count, 1), np.nan)
        hit = mean >= threshold  # NaN compares False
        first = hit.argmax(axis=1)
        reached = hit.any(axis=1)
        rows_at = np.arange(idx.shape[0])
        wall_first = np.where(present, w, -np.inf)[rows_at, :, first].max(axis=1)
        last = steps.size - 1 - has[:, ::-1].argmax(axis=1)
        sl = slice(start, start + idx.shape[0])
        out["env_steps"][sl] = np.where(reached, steps[first], np.inf)
        out["wall_s"][sl] = np.where(reached, wall_first, np.inf)
        out["final"][sl] = mean[rows_at, last]
    return out


def _interval(draws: np.ndarray, level: float) -> list[float | None]:
    """The percentile interval of ``draws`` at ``level`` (values of the draws themselves, so an infinite
    draw gives an infinite end, read None: not reached); NaN draws left out."""
    d = draws[~np.isnan(draws)]
    if not d.size:
        return [None, None]
    a = (1.0 - level) / 2.0
    ends = np.quantile(d, [a, 1.0 - a], method="inverted_cdf")
    return [None if not math.isfinite(e) else float(e) for e in ends]


def bootstrap_seeds(
    rows: Sequence[Mapping[str, Any]],
    key: str = "eval_success_rate",
    threshold: float = 0.9,
    resamples: int = 4000,
    level: float = 0.95,
    seed: int = 0,
) -> dict[str, Any]:
    """Percentile bootstrap over seeds of :func:`time_to_threshold`'s env steps, wall seconds and final seed
    mean: the seeds are drawn with replacement ``resamples`` times and each draw's seed-mean curve read as
    the whole run's is. Returns ``{"level", "resamples", "env_steps_ci": [lo, hi], "wall_s_ci": [lo, hi],
    "final_ci": [lo, hi], "reached_share"}``; an end is None where the draws there never reach the threshold;
    ``reached_share`` is the share of draws that reach it. With the 3-5 seeds of a run the interval is a rough
    one (it can only take the values that subsets of those seeds give)."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    d = _resampled(rows, key, threshold, resamples, np.random.default_rng(seed))
    return {
        "level": level,
        "resamples": resamples,
        "env_steps_ci": _interval(d["env_steps"], level),
        "wall_s_ci": _interval(d["wall_s"], level),
        "final_ci": _interval(d["final"], level),
        "reached_share": float(np.isfinite(d["env_steps"]).mean()),
    }


def _ratio(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a / b for times to a threshold (inf: never): a never and b reached is inf, a reached and b never is
    0, both never is NaN (no ratio)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r = a / b
    r = np.where(np.isinf(a) & np.isfinite(b), np.inf, r)
    r = np.where(np.isfinite(a) & np.isinf(b), 0.0, r)
    return np.where(np.isinf(a) & np.isinf(b), np.nan, r)


def bootstrap_ratio(
    rows: Sequence[Mapping[str, Any]],
    baseline: Sequence[Mapping[str, Any]],
    key: str = "eval_success_rate",
    threshold: float = 0.9,
    resamples: int = 4000,
    level: float = 0.95,
    seed: int = 0,
) -> dict[str, Any]:
    """How much sooner (ratio < 1) or later ``rows`` reach ``threshold`` than ``baseline``: the ratio of
    their seed means' env steps and wall seconds there, and its percentile bootstrap interval, the two
    runs' seeds resampled independently (their seeds are not paired). Returns ``{"env_steps_ratio",
    "wall_s_ratio", "env_steps_ratio_ci", "wall_s_ratio_ci", "level", "resamples", "undefined_share"}``; a
    ratio is None where either run never reaches the threshold, an interval end None where it is infinite
    (the run not reaching it while the baseline does); ``undefined_share``: the draws where neither
    reaches it, left out. The time saved is 1 - ratio."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    rng = np.random.default_rng(seed)
    a = _resampled(rows, key, threshold, resamples, rng)
    b = _resampled(baseline, key, threshold, resamples, rng)
    ta, tb = time_to_threshold(rows, key, threshold), time_to_threshold(baseline, key, threshold)
    out: dict[str, Any] = {"level": level, "resamples": resamples}
    for k in ("env_steps", "wall_s"):
        both = ta[k] is not None and tb[k] is not None and tb[k] > 0
        out[f"{k}_ratio"] = float(ta[k] / tb[k]) if both else None
        r = _ratio(a[k], b[k])
        out[f"{k}_ratio_ci"] = _interval(r, level)
        if k == "env_steps":
            out["undefined_share"] = float(np.isnan(r).mean())
    return out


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
    "bootstrap_ratio",
    "bootstrap_seeds",
    "format_threshold_table",
    "per_seed_summary",
    "rows_by_seed",
    "seed_curves",
    "seed_matrix",
    "threshold_table",
    "time_to_threshold",
    "wall_at",
]
