"""Quality of the demonstration expert (darcjax.planner): success and path length on N tasks per arena.

    python benchmarks/planner_quality.py --arena corridor_3m corridor_2m maze random --episodes 1000

One JSON line per arena: arena, episodes, success_rate, collision_rate, timeout_rate, mean_path_length_m
(successful episodes), mean_shortest_path_m (the grid shortest path to the goal disc of the same episodes),
path_ratio (their ratio), max_steps, wall_s, device, versions. The env is the training setting of
``--config`` (default: the shipped corridor_3m.yaml, angular range 0.6 rad/s) with its arena replaced, and
the expert is that config's ``planner`` section (``--set planner.field=value`` to try another); tasks are
the env's own start/goal bank draws. ``--max-steps`` overrides env.max_steps (the maze's longest grid
paths, ~40 m, need more than 1000 steps at 0.26 m/s).
"""

from __future__ import annotations

import argparse
import json
import math
import time

import jax
import mujoco
import numpy as np

import darcjax
from darcjax import cli
from darcjax import config as cfglib
from darcjax import env as envlib
from darcjax.planner import make_planner, make_planner_rollout


def bench(
    cfg: cfglib.Config, arena: str, episodes: int, num_envs: int, seed: int, max_steps: int | None
) -> dict:
    overrides = {} if max_steps is None else {"max_steps": max_steps}
    env = envlib.make(arena, cfg.env, cfg.reward, **overrides)
    planner = make_planner(env, cfg.planner)
    rollout = jax.jit(make_planner_rollout(env, planner, num_envs))
    rounds = math.ceil(episodes / num_envs)
    t0 = time.perf_counter()
    outs = []
    for r in range(rounds):
        keys = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(seed), r), num_envs)
        outs.append(jax.device_get(rollout(keys)[0]))
    wall = time.perf_counter() - t0
    cat = {
        k: np.concatenate([getattr(o, k) for o in outs])[:episodes]
        for k in ("success", "collision", "timeout", "path_length", "shortest_path", "length")
    }
    ok = cat["success"].astype(bool)
    path = float(cat["path_length"][ok].mean()) if ok.any() else float("nan")
    short = float(cat["shortest_path"][ok].mean()) if ok.any() else float("nan")
    return {
        "arena": arena,
        "episodes": int(ok.size),
        "success_rate": float(ok.mean()),
        "collision_rate": float(cat["collision"].mean()),
        "timeout_rate": float(cat["timeout"].mean()),
        "mean_path_length_m": path,
        "mean_shortest_path_m": short,
        "path_ratio": path / short if ok.any() else float("nan"),
        "mean_steps": float(cat["length"][ok].mean()) if ok.any() else float("nan"),
        "max_steps": env.config.max_steps,
        "max_angular_velocity": env.config.max_angular_velocity,
        "num_envs": num_envs,
        "wall_s": wall,
        "device": str(jax.devices()[0].device_kind),
        "platform": jax.default_backend(),
        "versions": {"darcjax": darcjax.__version__, "jax": jax.__version__, "mujoco": mujoco.__version__},
        "planner": cfg.planner.to_dict(),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--arena",
        nargs="+",
        default=["corridor_3m", "corridor_2m", "maze", "random"],
        help="arenas (space- or comma-separated)",
    )
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--num-envs", type=int, default=500, help="environments per episode-synchronous round")
    p.add_argument("--config", default=str(cfglib.builtin_config_path("corridor_3m")))
    cli.add_overrides(p)
    p.add_argument("--max-steps", type=int, default=None, help="override env.max_steps")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    cfg = cfglib.load(a.config, a.set)
    arenas = [x for item in a.arena for x in item.split(",") if x]
    for arena in arenas:
        print(
            json.dumps(bench(cfg, arena, a.episodes, min(a.num_envs, a.episodes), a.seed, a.max_steps)),
            flush=True,
        )


if __name__ == "__main__":
    main()
