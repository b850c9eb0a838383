"""``python -m darcjax.compare``: runs side by side, over their seeds (the paper's ablation tables).

    python -m darcjax.compare runs/darc runs/darc_pee runs/peemef_darc --threshold 0.9 \
        --plot ablation.png --json ablation.json

Reads each run folder's ``metrics.csv`` (every seed of a ``--seeds N`` run) and prints, per run: the seeds,
the env steps and training wall seconds at which the seed-mean of ``--key`` (default greedy evaluation
success) first reaches ``--threshold``, each seed's own first env steps and wall seconds there, the
seed-mean at the end and at its best, and how the seeds spread at the end: the standard deviation over
seeds of their final values, the mean and standard deviation over seeds of each seed's mean over its last
``--last`` evaluations, and each seed's best value and the range (max - min) of its last ``--last``.
``--plot`` draws the seed-mean curves with their min-max band, against env steps and against training wall
seconds. Training wall seconds exclude compilation and include evaluation.

``--ci LEVEL`` (0.95, say) adds a percentile bootstrap interval over seeds to the env steps and wall
seconds to the threshold and to the final seed mean; ``--baseline LABEL`` adds each run's ratio of env steps
and wall seconds to the threshold against that run's (the time saved is 1 - ratio), with its interval when
``--ci`` is given (the two runs' seeds resampled independently). ``--resamples`` (default 4000) draws;
``--ci-seed`` fixes them. With the 3-5 seeds of a run these intervals are rough.

    python -m darcjax.compare runs/darc runs/peemef_darc --threshold 0.9 --ci 0.95 --baseline darc

Runs given one label in ``--labels`` are pooled as one arm's seeds, for seeds trained as separate programs
(``--set train.seed=S`` picks the first); their seed numbers must differ and they must log ``--key`` at
the same env steps (finished runs of one config). A pooled arm's wall seconds at a step are its slowest
program's.

    python -m darcjax.compare runs/darc_s0 runs/darc_s2 runs/pee --labels darc darc pee
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from darcjax import analysis, cli
from darcjax.runlog import MetricsError, read_metrics


def per_seed_crossings(rows: Sequence[Mapping[str, Any]], key: str, threshold: float) -> list[dict[str, Any]]:
    """Each seed's :func:`darcjax.analysis.time_to_threshold`, in increasing seed order: its first env steps
    with ``key >= threshold`` and its training wall seconds there (evaluations included; None: never)."""
    return [
        analysis.time_to_threshold(seed_rows, key, threshold)
        for seed_rows in analysis.rows_by_seed(rows).values()
    ]


def compare(
    runs: Mapping[str, Sequence[Mapping[str, Any]]],
    key: str = "eval_success_rate",
    threshold: float = 0.9,
    last: int = 3,
    ci: float | None = None,
    baseline: str | None = None,
    resamples: int = 4000,
    ci_seed: int = 0,
) -> list[dict[str, Any]]:
    """One dict per labelled run: :func:`darcjax.analysis.time_to_threshold` of the seed mean, plus
    ``seeds``, ``per_seed_env_steps`` and ``per_seed_wall_s`` (:func:`per_seed_crossings`),
    ``seeds_reached`` (how many of them reach the threshold) and :func:`darcjax.analysis.per_seed_summary`
    over the last ``last`` evaluations; with ``ci`` (a level), ``bootstrap``
    (:func:`darcjax.analysis.bootstrap_seeds`); with ``baseline`` (a label of ``runs``), ``vs_baseline``
    (:func:`darcjax.analysis.bootstrap_ratio`, at level ``ci`` or 0.95)."""
    if baseline is not None and baseline not in runs:
        raise ValueError(f"baseline {baseline!r} is not one of the runs ({', '.join(runs)})")
    boot = {"key": key, "threshold": threshold, "resamples": resamples, "seed": ci_seed}
    out = []
    for row in analysis.threshold_table(runs, key, threshold):
        rows = runs[row["run"]]
        crossings = per_seed_crossings(rows, key, threshold)
        steps = [t["env_steps"] for t in crossings]
        entry = {
            **row,
            "seeds": len(steps),
            "per_seed_env_steps": steps,
            "per_seed_wall_s": [t["wall_s"] for t in crossings],
            "seeds_reached": sum(s is not None for s in steps),
            **analysis.per_seed_summary(rows, key, last),
        }
        if ci is not None:
            entry["bootstrap"] = analysis.bootstrap_seeds(rows, level=ci, **boot)
        if baseline is not None:
            entry["vs_baseline"] = {
                "baseline": baseline,
                **analysis.bootstrap_ratio(rows, runs[baseline], level=ci or 0.95, **boot),
            }
        out.append(entry)
    return out


def format_intervals(table: Sequence[Mapping[str, Any]]) -> str:
    """Markdown: the bootstrap intervals and baseline ratios of :func:`compare` rows (those it has). An
    interval end that never reaches the threshold reads ``not reached`` (a ratio's: ``inf``)."""

    def num(v: float | None, fmt: str, none: str = "-") -> str:
        return none if v is None else format(v, fmt)

    def ci(pair: Sequence[float | None], fmt: str, none: str) -> str:
        return f"[{num(pair[0], fmt, none)}, {num(pair[1], fmt, none)}]"

    def saved(point: float | None, pair: Sequence[float | None]) -> str:
        # 1 - ratio: the interval's ends swap, an infinite ratio is no saving at all
        lo = "-inf" if pair[1] is None else f"{1 - pair[1]:.0%}"
        hi = "-" if pair[0] is None else f"{1 - pair[0]:.0%}"
        return f"{'-' if point is None else f'{1 - point:.0%}'} [{lo}, {hi}]"

    first = table[0] if table else {}
    head, rule = "| run |", "| --- |"
    if "bootstrap" in first:
        lvl = f"{first['bootstrap']['level']:.0%}"
        head += f" env steps to threshold, {lvl} CI | wall s, {lvl} CI | final, {lvl} CI | draws reaching |"
        rule += " ---: | ---: | ---: | ---: |"
    if "vs_baseline" in first:
        base = first["vs_baseline"]["baseline"]
        head += f" env steps / {base}'s (CI) | wall s / {base}'s (CI) | wall time saved (CI) |"
        rule += " ---: | ---: | ---: |"
    lines = [head, rule]
    for t in table:
        cells = [t["run"]]
        if "bootstrap" in t:
            b = t["bootstrap"]
            cells += [
                ci(b["env_steps_ci"], ",.0f", "not reached"),
                ci(b["wall_s_ci"], ".1f", "not reached"),
                ci(b["final_ci"], ".3f", "-"),
                f"{b['reached_share']:.0%}",
            ]
        if "vs_baseline" in t:
            v = t["vs_baseline"]
            cells += [
                f"{num(v['env_steps_ratio'], '.2f')} {ci(v['env_steps_ratio_ci'], '.2f', 'inf')}",
                f"{num(v['wall_s_ratio'], '.2f')} {ci(v['wall_s_ratio_ci'], '.2f', 'inf')}",
                saved(v["wall_s_ratio"], v["wall_s_ratio_ci"]),
            ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def format_table(table: Sequence[Mapping[str, Any]], key: str) -> str:
    """Markdown: the threshold table with the seeds' spread and each seed's env steps to the threshold
    appended (``-``: never reached)."""

    def num(v: float | None) -> str:
        return "-" if v is None else f"{v:.3f}"

    lines = analysis.format_threshold_table(table, key).splitlines()
    last = table[0]["last"] if table else 3
    lines[0] += (
        f" final std | last-{last} mean (std) | seeds | reached | each seed's env steps |"
        f" each seed's wall s | each seed's best | each seed's last-{last} range |"
    )
    lines[1] += " ---: | ---: | ---: | ---: | --- | --- | --- | --- |"

    def each(xs: Sequence[Any], fmt: str) -> str:
        return ", ".join("-" if x is None or x != x else format(x, fmt) for x in xs)  # x != x: NaN

    for i, t in enumerate(table):
        lines[2 + i] += (
            f" {num(t['final_std'])} | {num(t['last_mean'])} ({num(t['last_std'])}) | {t['seeds']} |"
            f" {t['seeds_reached']} | {each(t['per_seed_env_steps'], ',')} |"
            f" {each(t['per_seed_wall_s'], '.1f')} | {each(t['per_seed_best'], '.3f')} |"
            f" {each(t['per_seed_last_range'], '.3f')} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(
        prog="python -m darcjax.compare",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("runs", nargs="+", help="run folders (each with a metrics.csv)")
    p.add_argument("--labels", nargs="+", help="one label per run (default: the folder names)")
    p.add_argument("--key", default="eval_success_rate", help="metrics.csv column (default: %(default)s)")
    p.add_argument("--threshold", type=float, default=0.9)
    p.add_argument(
        "--last", type=int, default=3, help="evaluations per seed averaged at the end (default: %(default)s)"
    )
    p.add_argument("--ci", type=float, help="add bootstrap intervals over seeds at this level (0.95, say)")
    p.add_argument("--baseline", help="a run's label: add every run's time-to-threshold ratio against it")
    p.add_argument("--resamples", type=int, default=4000, help="bootstrap draws (default: %(default)s)")
    p.add_argument(
        "--ci-seed", type=int, default=0, help="seed of the bootstrap draws (default: %(default)s)"
    )
    p.add_argument(
        "--plot", help="write the seed-mean curves (against env steps and wall seconds) to this image file"
    )
    p.add_argument("--json", help="write the table as JSON to this file")
    args = p.parse_args(argv)
    if args.last < 1:
        p.error(f"--last must be at least 1 (got {args.last})")
    if args.ci is not None and not 0.0 < args.ci < 1.0:
        p.error(f"--ci must be a level between 0 and 1, 0.95 say (got {args.ci})")
    if args.resamples < 1:
        p.error(f"--resamples must be at least 1 (got {args.resamples})")
    if not math.isfinite(args.threshold):
        p.error(f"--threshold must be a finite number (got {args.threshold})")
    if args.json and (why := cli.output_file_problem(args.json)) is not None:
        p.error(f"--json {why}")
    if args.plot and (why := cli.plot_file_problem(args.plot)) is not None:
        p.error(f"--plot {why}")
    labels = args.labels or [Path(r).name for r in args.runs]
    if len(labels) != len(args.runs):
        p.error(f"{len(labels)} labels for {len(args.runs)} runs")
    if not args.labels and len(set(labels)) != len(labels):
        p.error(f"two runs share a label ({', '.join(labels)}); give --labels")
    if args.baseline is not None and args.baseline not in labels:
        p.error(f"--baseline {args.baseline!r} is not one of the labels ({', '.join(dict.fromkeys(labels))})")
    runs: dict[str, list] = {}
    seeds_of: dict[str, dict[int, str]] = {}
    logged_at: dict[str, tuple[str, list[float]]] = {}
    for label, folder in zip(labels, args.runs, strict=True):
        csv = Path(folder) / "metrics.csv"
        if not csv.is_file():
            p.error(f"{folder}: no metrics.csv (not a darcjax run folder?)")
        try:
            rows = read_metrics(folder)
        except MetricsError as e:
            p.error(str(e))
        if not rows:
            p.error(f"{csv} has no rows yet (a header alone)")
        if args.key not in rows[0]:
            p.error(f"{folder}: metrics.csv has no column {args.key!r}")
        owners = seeds_of.setdefault(label, {})
        for seed in sorted({analysis.seed_of(r) for r in rows}):
            if seed in owners:
                p.error(
                    f"{owners[seed]} and {folder} (label {label!r}) both hold seed {seed}; pooled runs need "
                    "different seeds (train.seed)"
                )
            owners[seed] = folder
        # The seed mean at a step averages the seeds logged there: pooled runs must log at the same steps.
        steps = sorted({r["env_steps"] for r in rows if not math.isnan(analysis.value(r, args.key))})
        first, first_steps = logged_at.setdefault(label, (folder, steps))
        if steps != first_steps:
            p.error(
                f"{first} and {folder} (label {label!r}) log {args.key} at different env steps "
                f"({len(first_steps)} points to {first_steps[-1] if first_steps else '-'}, {len(steps)} to "
                f"{steps[-1] if steps else '-'}); pool finished runs of one config"
            )
        runs.setdefault(label, []).extend(rows)
    table = compare(
        runs, args.key, args.threshold, args.last, args.ci, args.baseline, args.resamples, args.ci_seed
    )
    print(format_table(table, args.key))
    if args.ci is not None or args.baseline is not None:
        print()
        print(format_intervals(table))
    if args.json:
        cli.write_output(args.json, json.dumps(table, indent=1))
    if args.plot:
        from darcjax.plotting import plot_comparison

        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        plot_comparison(runs, key=args.key, threshold=args.threshold, path=args.plot)
    return 0


if __name__ == "__main__":
    sys.exit(main())
