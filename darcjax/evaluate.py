"""``python -m darcjax.evaluate``: the paper's protocol (random tasks, greedy acting rule, no noise) on any arena.

    python -m darcjax.evaluate --run runs/NAME [--arena NAME | --suite heldout] [--episodes 1000]
                               [--json PATH] [--checkpoint best|last|STEP] [--plot PATH]
                               [--perturb NAME=VALUE ...]

Prints when the episodes start (seconds since the command's start: what a warm compilation cache
shortens), then a table (one row per seed, and their pooled figures) and writes JSON with success_rate,
collision_rate, timeout_rate, mean_path_length_m, spl, episodes, checkpoint (what was loaded: a run
without a best checkpoint falls back to its last one, and says so), perturb and run (the folder; what
``python -m darcjax.tabulate`` labels it by). ``--plot`` draws a sample of
trajectories, each over the layout its episode ran in.

The evaluation env has no range noise, obstacle jitter or randomisation, whatever the run trained with.
``--perturb`` (repeatable; values read as YAML) scores the policy under one on purpose:
``lidar_noise=0.03`` (m), ``beam_dropout=0.1``, ``latency=1`` (steps), ``wheel_speed_scale=0.8`` or
``[0.7, 1.0]``, ``acceleration_scale=0.5``, ``robot=burger`` (another robot's profile: its speeds, wheel
track and hull).

``--suite heldout`` evaluates on every held-out set (``corridor_3m_test``, ``corridor_2m_test``, ``heldout``,
``maze``; :data:`darcjax.env.families.HELDOUT_SUITE`), ``--episodes`` episodes each (on ``heldout`` one on each
of its layouts, in order), and prints one table, one row per set pooled over the seeds; the JSON holds each
set's figures under ``sets`` (with its ``per_seed`` figures).
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import jax
import numpy as np
import yaml

from darcjax import cli, compile_cache, memory, program_cache, xla_flags
from darcjax.config import ARENAS, Config, ConfigError
from darcjax.env.families import HELDOUT_SUITE
from darcjax.evaluation import (
    PERTURBATIONS,
    Outcomes,
    evaluate_agent,
    make_evaluator,
    over_seeds,
    summarize,
    summarize_per_seed,
)
from darcjax.programs import Recent
from darcjax.run_folder import (  # noqa: F401 - load_agent and source_name importable from here as before
    load_agent,
    load_checkpoint,
    source_name,
)

SUITES = {"heldout": tuple(HELDOUT_SUITE)}
"""Named groups of arenas ``--suite`` evaluates on."""
EVALUATORS = Recent(size=3)
"""The last three evaluations' env and jitted program in this process (by config, seeds and perturbation):
evaluating more checkpoints of one run, or runs of one config, compiles once."""


def evaluate_run(
    run_dir: str | Path,
    arena: str | None = None,
    episodes: int = 1000,
    which: str = "best",
    log: Callable[[str], None] = print,
    perturb: Mapping[str, Any] | None = None,
) -> tuple[dict, Outcomes, Config]:
    """Evaluate a run's agent on ``episodes`` random tasks per seed of ``arena`` (default: its eval arena),
    in the evaluation env with ``perturb`` (names of :data:`darcjax.trainer.PERTURBATIONS`) on top.

    Returns the summary (:func:`darcjax.evaluation.summarize` plus ``arena``, ``env_steps``, ``checkpoint``
    (what was loaded: ``best``, ``last`` or a step; ``last`` when ``best`` was asked for and the run has
    none), ``checkpoint_requested``, ``perturb`` and ``per_seed``), the outcomes with a leading seed axis, and
    the config evaluated."""
    summary, out, cfg, _ = _evaluate(run_dir, arena, episodes, which, log, perturb)
    return summary, out, cfg


def _evaluate(
    run_dir: str | Path,
    arena: str | None,
    episodes: int,
    which: str,
    log: Callable[[str], None],
    perturb: Mapping[str, Any] | None = None,
    progress: bool = False,
    started: Callable[[], None] | None = None,
) -> tuple[dict, Outcomes, Config, Any]:
    """:func:`evaluate_run`, and the env the episodes ran in (to draw them over their own layouts).
    ``progress``: a bar on stderr over the rounds of ``train.eval_envs`` episodes, when there are several.
    ``started``: called once, when the first round of episodes has been compiled and dispatched.
    ConfigError (before any episode runs) when the episodes' outcomes cannot fit in memory."""
    loaded = load_checkpoint(run_dir, which, log)
    return _evaluate_loaded(loaded, arena, episodes, which, perturb, progress, started)


def _evaluate_loaded(
    loaded: tuple[Config, int, Any, int, str],
    arena: str | None,
    episodes: int,
    which: str,
    perturb: Mapping[str, Any] | None = None,
    progress: bool = False,
    started: Callable[[], None] | None = None,
) -> tuple[dict, Outcomes, Config, Any]:
    """Evaluate a checkpoint already loaded (:func:`load_checkpoint`'s tuple) on ``arena``, with ``perturb``
    on the evaluation env; see :func:`_evaluate`."""
    cfg, seeds, agent_state, step, source = loaded
    arena = arena or cfg.train.eval_arena or cfg.env.arena
    envs = min(episodes, max(cfg.train.eval_envs, 1))
    cfg = cfg.replace(train={"eval_arena": arena, "eval_envs": envs, "eval_episodes": episodes})
    # As JSON text: a perturbation's value may be a list (wheel_speed_scale=[0.7, 1.0]), which is unhashable.
    perturb_text = json.dumps(dict(perturb or {}), sort_keys=True)
    key = Recent.key(cfg, seeds, extra=(perturb_text,))
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(12345), i))(np.arange(seeds))
    # A program in EVALUATORS passed the check when built: its key holds the episodes and envs.
    if (built := EVALUATORS.get(key)) is None:
        ev = make_evaluator(cfg, perturb)

        traced = over_seeds(ev.evaluate)

        def fits(out_info: Any = None) -> None:  # out_info: a round's output shapes, if already known
            need = memory.evaluation_need(ev.eval_env, traced, agent_state, keys, envs, episodes, out_info)
            memory.check(need, "lower --episodes (or evaluate in several commands)")

        fn = _evaluation_program(cfg, seeds, perturb_text, traced, agent_state, keys, fits)
        if fn is traced:  # compiled at its first call: checked on a trace of it, before that call
            fits()
        built = EVALUATORS.put(key, (ev, fn))
    ev, fn = built
    rounds = -(-episodes // envs)
    bar = None
    if progress and rounds > 1:
        from tqdm.auto import tqdm

        bar = tqdm(total=rounds * envs, unit="episode", unit_scale=True, dynamic_ncols=True, leave=False)

    pending = [started] if started is not None else []

    def fn_with_progress(agent: Any, round_keys: jax.Array, first: Any) -> Any:
        out = fn(agent, round_keys, first)  # returns once compiled and dispatched, before the episodes end
        if pending:
            if bar is not None:
                bar.clear()
            pending.pop()()
        if bar is not None:
            bar.update(envs)
        return out

    try:
        out = evaluate_agent(ev, fn_with_progress, agent_state, keys, episodes)
    finally:
        if bar is not None:
            bar.close()
    summary = summarize(out)
    summary.update(
        arena=arena,
        env_steps=step,
        checkpoint=source,
        checkpoint_requested=which,
        perturb=dict(perturb or {}),
        per_seed=summarize_per_seed(out),
    )
    return summary, out, cfg, ev.eval_env


def _evaluation_program(
    cfg: Config,
    seeds: int,
    perturb_text: str,
    fn: Any,
    agent_state: Any,
    keys: jax.Array,
    fits: Callable[[Any], None],
) -> Any:
    """``fn`` (the jitted seed-vmapped evaluation) as an executable read from the program cache
    (:mod:`darcjax.program_cache`) when it is on and the host has one device, so a repeated command traces
    nothing; else ``fn`` itself (traced and compiled at its first call). ``perturb_text``: the perturbation
    as sorted JSON, part of the program's key. ``fits(out_info)`` raises when the episodes cannot fit in
    memory; with the cache it runs on the lowered program's output shapes, before the compile."""
    cache = program_cache.ready() if jax.device_count() == 1 else None
    if cache is None:
        return fn
    kept, shared = cache
    # Without train.seed: the evaluation's keys are fixed, so runs that differ only in their seed share it.
    parts = {"config": program_cache.config_part(cfg), "seeds": seeds, "perturb": perturb_text}
    return program_cache.compile_program(
        kept,
        "evaluation",
        fn,
        (agent_state, keys, np.int32(0)),
        parts,
        shared,
        check=fits,
    )


def evaluate_suite(
    run_dir: str | Path,
    suite: str = "heldout",
    episodes: int = 1000,
    which: str = "best",
    log: Callable[[str], None] = print,
    perturb: Mapping[str, Any] | None = None,
    progress: bool = False,
    started: Callable[[], None] | None = None,
) -> dict:
    """A run's agent on every arena of ``suite`` (:data:`SUITES`), ``episodes`` episodes each, every set's
    evaluation env with ``perturb`` on top: ``{"suite", "perturb",
    "env_steps", "checkpoint", "checkpoint_requested", "episodes", "sets": {arena: summary}}`` with each
    set's :func:`darcjax.evaluation.summarize` figures and ``per_seed``. ``started`` as for
    :func:`_evaluate`, for the first set."""
    loaded = load_checkpoint(run_dir, which, log)
    sets = {}
    for i, arena in enumerate(SUITES[suite]):
        summary, _, _, _ = _evaluate_loaded(
            loaded, arena, episodes, which, perturb, progress, started if i == 0 else None
        )
        sets[arena] = summary
    _, _, _, step, source = loaded
    return {
        "suite": suite,
        "env_steps": step,
        "checkpoint": source,
        "checkpoint_requested": which,
        "episodes": episodes,
        "perturb": dict(perturb or {}),
        "sets": sets,
    }


def format_table(summary: dict) -> str:
    cols = ("success_rate", "collision_rate", "timeout_rate", "mean_path_length_m", "spl", "episodes")
    lines = [f"{'seed':>6} " + " ".join(f"{c:>18}" for c in cols)]
    for i, s in enumerate(summary.get("per_seed", [])):
        lines.append(f"{i:>6} " + " ".join(f"{s[c]:>18.4g}" for c in cols))
    lines.append(f"{'all':>6} " + " ".join(f"{summary[c]:>18.4g}" for c in cols))
    return "\n".join(lines)


def parse_perturb(items: list[str]) -> dict[str, Any]:
    """``NAME=VALUE`` strings -> {NAME: VALUE read as YAML}; ValueError on one without ``=``."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, raw = item.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"--perturb {item!r} must look like NAME=VALUE")
        try:
            out[name.strip()] = yaml.safe_load(raw)
        except yaml.YAMLError:
            out[name.strip()] = raw
    return out


SUITE_COLUMNS = ("success_rate", "collision_rate", "timeout_rate", "spl", "mean_path_length_m", "episodes")


def format_suite_table(result: dict) -> str:
    """One row per set of :func:`evaluate_suite`'s result: success, collision and timeout rates, SPL, the
    mean path length of successful episodes (m) and the episode count, pooled over seeds."""
    width = max(len(a) for a in result["sets"])
    lines = [f"{'set':<{width}} " + " ".join(f"{c:>18}" for c in SUITE_COLUMNS)]
    for arena, s in result["sets"].items():
        lines.append(f"{arena:<{width}} " + " ".join(f"{s[c]:>18.4g}" for c in SUITE_COLUMNS))
    return "\n".join(lines)


def _report(title: str, result: dict, table: str, json_path: str | None) -> None:
    """Print ``title`` with the checkpoint evaluated and any perturbation, then ``table``; write ``result``
    as JSON to ``json_path`` if given."""
    perturbed = ", ".join(f"{k}={v}" for k, v in result["perturb"].items())
    print(
        f"{title}, checkpoint {result['checkpoint']} at {result['env_steps']} env steps"
        + (f", perturbed: {perturbed}" if perturbed else "")
    )
    print(table)
    if json_path:
        cli.write_output(json_path, json.dumps(result, indent=1))


def main(argv: list[str] | None = None) -> int:
    try:
        return _main(argv)
    except jax.errors.JaxRuntimeError as e:
        if (why := cli.out_of_memory(e)) is None:
            raise
        print(f"python -m darcjax.evaluate: error: {why}", file=sys.stderr)
        return 1


def _main(argv: list[str] | None) -> int:
    p = cli.Parser(prog="python -m darcjax.evaluate", description=__doc__.split("\n\n")[0])
    p.add_argument("--run", required=True, help="run folder written by python -m darcjax.train")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--arena", choices=ARENAS, help="arena to evaluate on (default: the run's eval arena)")
    where.add_argument("--suite", choices=tuple(SUITES), help="evaluate on every arena of this suite")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--checkpoint", default="best", help="best (default), last, or an env-step number")
    p.add_argument("--json", help="write the results here")
    p.add_argument("--plot", help="draw a sample of trajectories into this image file")
    compile_cache.add_option(p)
    p.add_argument(
        "--perturb",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help=f"evaluate under a perturbation, repeatable; NAME one of {', '.join(PERTURBATIONS)}",
    )
    t0 = time.perf_counter()
    a = p.parse_args(argv)
    compile_cache.configure(a)
    xla_flags.apply()

    def started() -> None:
        # What a warm cache shortens: restore, trace, compile or cache read (the imports come before t0).
        print(
            f"episodes started {time.perf_counter() - t0:.1f} s after the command's start (imports not counted)"
        )

    run_dir = Path(a.run)
    if not (run_dir / "config.yaml").is_file():
        p.error(f"--run {run_dir}: not a run folder (no config.yaml)")
    if a.episodes < 1:
        p.error(f"--episodes must be at least 1 (got {a.episodes})")
    if a.checkpoint not in ("best", "last") and not a.checkpoint.isdigit():
        p.error(f"--checkpoint must be best, last or an env-step number (got {a.checkpoint!r})")
    # checked before the episodes run
    if a.json and (why := cli.output_file_problem(a.json)) is not None:
        p.error(f"--json {why}")
    if a.plot and (why := cli.plot_file_problem(a.plot)) is not None:
        p.error(f"--plot {why}")
    try:
        perturb = parse_perturb(a.perturb)
    except ValueError as e:
        p.error(str(e))
    if a.suite:
        if a.plot:
            p.error("--plot draws one arena's episodes: use it with --arena, not --suite")
        try:
            result = evaluate_suite(
                run_dir, a.suite, a.episodes, a.checkpoint, print, perturb, progress=True, started=started
            )
        except (ConfigError, FileNotFoundError, ValueError) as e:
            p.error(str(e))
        result["run"] = str(run_dir.resolve())  # for python -m darcjax.tabulate
        _report(f"suite {a.suite}: {a.episodes} episodes per set", result, format_suite_table(result), a.json)
        return 0
    try:
        summary, out, _, eval_env = _evaluate(
            run_dir, a.arena, a.episodes, a.checkpoint, print, perturb, progress=True, started=started
        )
    except (ConfigError, FileNotFoundError, ValueError) as e:
        p.error(str(e))
    summary["run"] = str(run_dir.resolve())
    _report(f"{summary['arena']}: {summary['episodes']} episodes", summary, format_table(summary), a.json)
    if a.plot:
        from darcjax.plotting import plot_trajectories

        Path(a.plot).parent.mkdir(parents=True, exist_ok=True)
        # The env the episodes ran in (no noise or jitter but the perturbations); each trace over its own
        # bank variant.
        plot_trajectories(eval_env, jax.tree.map(lambda x: np.asarray(x)[0], out), a.plot)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
