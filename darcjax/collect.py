"""``python -m darcjax.collect``: record expert demonstrations for a config's training setting.

    python -m darcjax.collect --config configs/NAME.yaml --transitions 2000 --out demos/NAME.npz
                              [--set section.field=value ...] [--successful-only] [--max-episode-steps N]
                              [--arenas a,b] [--seed S] [--num-envs B] [--force]

The expert (darcjax.planner, tuned by the config's ``planner`` section) drives the config's env (its
observations, noise, rewards, termination) and the learner's transitions are written with metadata (see
darcjax.demonstrations). Prints the planner's success rate per arena and the distribution of the kept
rewards. Exit status: 0 done, 2 bad input (nothing written),
1 not enough transitions (e.g. --successful-only with a planner that never succeeds).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from darcjax import cli, compile_cache, xla_flags
from darcjax import config as cfglib
from darcjax.config import Config, ConfigError

PROG = "python -m darcjax.collect"


def parse_args(argv: list[str] | None) -> tuple[argparse.Namespace, Config, list[str]]:
    """Validate the whole command line before anything heavy runs; exits 2 with one line on bad input."""
    p = cli.Parser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--config",
        required=True,
        help="YAML config whose env/reward the demonstrations match; its planner section tunes the expert",
    )
    cli.add_overrides(p, help="override a config field (planner.* tunes the expert)")
    p.add_argument("--transitions", type=int, required=True, help="transitions to record (total)")
    p.add_argument("--out", required=True, help="output .npz file")
    p.add_argument("--successful-only", action="store_true", help="keep only episodes that reached the goal")
    p.add_argument("--max-episode-steps", type=int, default=None, help="episode step limit (env.max_steps)")
    p.add_argument("--arenas", default=None, help="comma-separated arenas to mix (default: the config's)")
    p.add_argument("--seed", type=int, default=None, help="collection seed (default: train.seed)")
    p.add_argument(
        "--num-envs", type=int, default=None, help="environments per round (default: env.num_envs)"
    )
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    compile_cache.add_option(p)
    a = p.parse_args(argv)
    compile_cache.configure(a)
    xla_flags.apply()
    try:
        cfg = cfglib.load(a.config, a.set)
    except ConfigError as e:
        p.error(str(e))
    if a.transitions < 1:
        p.error(f"--transitions must be at least 1 (got {a.transitions})")
    if a.max_episode_steps is not None and a.max_episode_steps < 1:
        p.error(f"--max-episode-steps must be at least 1 (got {a.max_episode_steps})")
    if a.num_envs is not None and a.num_envs < 1:
        p.error(f"--num-envs must be at least 1 (got {a.num_envs})")
    arenas = [x.strip() for x in a.arenas.split(",")] if a.arenas is not None else [cfg.env.arena]
    bad = [x for x in arenas if x not in cfglib.ARENAS]
    if not arenas or bad or "" in arenas:
        p.error(
            f"--arenas {a.arenas!r}: unknown arena {bad[0] if bad else '(empty)'!r}; allowed: {', '.join(cfglib.ARENAS)}"
        )
    if len(set(arenas)) != len(arenas):
        p.error(f"--arenas {a.arenas!r}: an arena is listed twice")
    held = [x for x in arenas if x in cfglib.EVALUATION_ONLY]
    if held:
        p.error(
            f"--arenas {a.arenas!r}: {held[0]} is a held-out set (evaluation only); demonstrations are "
            "training experience"
        )
    out = Path(a.out)
    if out.suffix != ".npz":
        p.error(f"--out {out}: must end in .npz")
    if out.exists() and not a.force:
        p.error(f"--out {out} already exists; pass --force to overwrite it")
    if out.exists() and not out.is_file():
        p.error(f"--out {out} is not a file")
    if (why := cli.output_file_problem(out)) is not None:
        p.error(f"--out {why}")
    return a, cfg, arenas


def main(argv: list[str] | None = None) -> int:
    a, cfg, arenas = parse_args(argv)
    import jax

    from darcjax import __version__
    from darcjax import demonstrations as demos_lib

    print(
        f"darcjax {__version__} | jax {jax.__version__} on {jax.devices()[0].platform} | config {a.config} | "
        f"arenas {','.join(arenas)} | {a.transitions} transitions"
        + (" (successful episodes only)" if a.successful_only else "")
    )
    t0 = time.perf_counter()
    try:
        demos = demos_lib.collect(
            cfg,
            a.transitions,
            seed=a.seed,
            arenas=arenas,
            successful_only=a.successful_only,
            max_episode_steps=a.max_episode_steps,
            num_envs=a.num_envs,
        )
    except RuntimeError as e:
        print(f"{PROG}: {e}", file=sys.stderr)
        return 1
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    demos_lib.save(out, demos)
    stats = demos.metadata["collection"]
    episodes = sum(s["episodes"] for s in stats)
    success = sum(s["success_rate"] * s["episodes"] for s in stats) / max(episodes, 1)
    print(f"planner success rate {success:.3f} over {episodes} episodes")
    summary = demos.metadata["reward_summary"]
    print("kept rewards: " + json.dumps(summary))
    print(
        f"wrote {len(demos)} transitions to {out} ({out.stat().st_size / 1e6:.2f} MB) in {time.perf_counter() - t0:.1f} s"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
