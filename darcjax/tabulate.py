"""``python -m darcjax.tabulate``: evaluations side by side, one row per run and arena (the paper's Table 1).

    python -m darcjax.tabulate runs/peemef_darc/c3.json runs/peemef_darc/heldout.json runs/ppo/c3.json \
        [--labels peemef_darc peemef_darc ppo] [--paper] [--json table.json]

Reads files written by ``python -m darcjax.evaluate --json`` (one arena, or ``--suite``: every set) and
prints a Markdown table: per run (its ``--labels`` label, else the name of the run folder the file records,
else the file's stem) and arena, the seeds, the episodes per seed, success (mean over seeds, with the sample
standard deviation of the seeds' rates where there are several, as ``darcjax.compare`` gives spread),
collision, timeout, the mean path length of successful episodes (m) and SPL. A run's files are merged; a
second figure for the same run and arena is refused. ``--paper`` adds the paper's
average path length for a run whose label is one of the paper's algorithms (``peemef_darc``, ``ppo``,
``da_ddpg``, ...; ``darcjax/data/paper_table1.yaml``) on an arena it lists, ``-`` elsewhere.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from darcjax import cli

PAPER_TABLE = Path(__file__).parent / "data" / "paper_table1.yaml"
FIGURES = ("success_rate", "collision_rate", "timeout_rate", "mean_path_length_m", "spl")


def read_evaluation(path: str | Path) -> tuple[str | None, dict[str, dict]]:
    """(the run folder it names, or None; ``{arena: summary}``) of one evaluate JSON file. ValueError for a
    file that is not one."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not a readable JSON file ({e})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: not written by python -m darcjax.evaluate --json")
    sets = data.get("sets") if "sets" in data else {data.get("arena"): data}
    if (
        not isinstance(sets, dict)
        or not sets
        or any(
            not isinstance(a, str) or not isinstance(s, dict) or not set(FIGURES) <= set(s)
            for a, s in sets.items()
        )
    ):
        raise ValueError(
            f"{path}: not written by python -m darcjax.evaluate --json (no {FIGURES[0]} per arena)"
        )
    return data.get("run"), sets


def load_paper(path: str | Path = PAPER_TABLE) -> dict[str, dict[str, float]]:
    """The paper's path lengths: ``{algorithm: {arena: metres}}``."""
    return yaml.safe_load(Path(path).read_text())["path_length_m"]


def _seed_std(summary: Mapping[str, Any], key: str) -> float | None:
    per = [s[key] for s in summary.get("per_seed", []) if isinstance(s.get(key), int | float)]
    per = [v for v in per if math.isfinite(v)]
    return float(np.std(per, ddof=1)) if len(per) > 1 else None


def tabulate(
    evaluations: Mapping[str, Mapping[str, Mapping[str, Any]]],
    paper: Mapping[str, Mapping[str, float]] | None = None,
) -> list[dict[str, Any]]:
    """One dict per label and arena of ``evaluations`` (``{label: {arena: summary}}``), in its order:
    ``run``, ``arena``, ``seeds``, ``episodes``, the :data:`FIGURES`, ``success_std`` (the sample standard
    deviation over seeds; None for one seed) and, with ``paper``, ``paper_path_m`` (None where the paper
    lists none)."""
    out = []
    for label, sets in evaluations.items():
        for arena, s in sets.items():
            per_seed = s.get("per_seed", [])
            row = {
                "run": label,
                "arena": arena,
                "seeds": max(len(per_seed), 1),
                "episodes": per_seed[0]["episodes"] if per_seed else s.get("episodes"),
                **{k: s[k] for k in FIGURES},
                "success_std": _seed_std(s, "success_rate"),
            }
            if paper is not None:
                row["paper_path_m"] = paper.get(label, {}).get(arena)
            out.append(row)
    return out


def format_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """Markdown of :func:`tabulate`'s rows (a ``paper`` column where they have one)."""

    def num(v: float | None, fmt: str) -> str:
        return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)

    paper = bool(rows) and "paper_path_m" in rows[0]
    head = "| run | arena | seeds | episodes/seed | success | collision | timeout | path (m) | SPL |"
    rule = "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
    if paper:
        head += " paper path (m) |"
        rule += " ---: |"
    lines = [head, rule]
    for r in rows:
        success = num(r["success_rate"], ".3f")
        if r["success_std"] is not None:
            success += f" ± {r['success_std']:.3f}"
        cells = [
            r["run"],
            r["arena"],
            str(r["seeds"]),
            num(r["episodes"], ",d"),
            success,
            num(r["collision_rate"], ".3f"),
            num(r["timeout_rate"], ".3f"),
            num(r["mean_path_length_m"], ".2f"),
            num(r["spl"], ".3f"),
        ]
        if paper:
            cells.append(num(r["paper_path_m"], ".2f"))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(
        prog="python -m darcjax.tabulate",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("files", nargs="+", help="JSON files written by python -m darcjax.evaluate --json")
    p.add_argument("--labels", nargs="+", help="one label per file (default: each file's run folder name)")
    p.add_argument("--paper", action="store_true", help="add the paper's Table 1 path lengths")
    p.add_argument("--json", help="write the rows here")
    a = p.parse_args(argv)
    if a.labels and len(a.labels) != len(a.files):
        p.error(f"--labels gives {len(a.labels)} labels for {len(a.files)} files")
    if a.json and (why := cli.output_file_problem(a.json)) is not None:
        p.error(f"--json {why}")
    merged: dict[str, dict[str, dict]] = {}
    for i, f in enumerate(a.files):
        try:
            run, sets = read_evaluation(f)
        except ValueError as e:
            p.error(str(e))
        label = a.labels[i] if a.labels else Path(run).name if run else Path(f).stem
        into = merged.setdefault(label, {})
        for arena, s in sets.items():
            if arena in into:
                p.error(f"{label!r} has two evaluations on {arena!r} ({f}): label the files apart")
            into[arena] = s
    rows = tabulate(merged, load_paper() if a.paper else None)
    print(format_markdown(rows))
    if a.json:
        cli.write_output(a.json, json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
