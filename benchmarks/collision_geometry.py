"""Where a policy's collisions come from: the bearing of the nearest surface from the robot's heading in the
step before each collision, against the beams' field of view.

    python benchmarks/collision_geometry.py [--export general] [--arena heldout] [--episodes 1000]
                                            [--seed 0] [--rows FILE]

Runs the export's weights greedily through darcjax.algo's acting rule in the export's env with its
evaluation settings (as ``benchmarks/sim_to_sim.py``'s JAX side does), one episode per environment; on a
procedural bank environment i plays layout i, as ``python -m darcjax.evaluate`` does. For each episode that
ends in a collision it takes the state one control step before it: the robot's pose, its clearance (exact
distance to the nearest surface, m), the bearing of that nearest surface (rad from the heading, from the
gradient of the clearance: the nearest point lies against it), the last command (v m/s, w rad/s), the action
that collided, the smallest beam reading and the goal's distance and heading; and how many steps of the
episode began within 0.5 m of a surface. Prints one JSON line: the episodes' outcome rates, and over the
collisions the share whose nearest surface lay inside the beams' field of view, a histogram of bearings
in 30-degree bins from -180, the share whose nearest surface lay within 45 degrees of the goal's direction,
and medians of the rest; on a procedural bank (``heldout``, ``validation``, ``mix``) the same per layout family under
``by_family``. ``--rows`` writes one JSON line per collision.
The bearing is of the pose before the last step: the robot moves at most ``v_max * control_dt`` (2.2 cm for
the waffle) in it.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from darcjax.deploy.shipped import resolve
from darcjax.evaluation import sweep_layout_names
from darcjax.export import jax_policy, sim_env

CLOSE = 0.5
"""Clearance (m) under which a step counts as spent close to a surface (``close_steps``)."""


def nearest_surface(env: Any, pose: jax.Array, obstacles: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(clearance m, bearing rad in (-pi, pi]) of the nearest wall or obstacle surface from ``pose`` (x, y,
    yaw), obstacles (M, 3) as in the env state. The bearing is from the heading, counter-clockwise positive:
    the clearance grows fastest away from the nearest point, so that point lies along minus its gradient."""
    clearance, g = jax.value_and_grad(env.clearance)(pose[:2], obstacles)
    bearing = jnp.arctan2(-g[1], -g[0]) - pose[2]
    return clearance, jnp.arctan2(jnp.sin(bearing), jnp.cos(bearing))


def rollout_last_steps(env: Any, agent: Any, state_params: Any, episodes: int, seed: int) -> dict:
    """Run ``episodes`` environments to their first episode's end; per environment (episodes,): outcome
    flags and, from the step before the end, pose (3,), clearance (m), nearest-surface bearing (rad), the
    command then executing (2,: the previous step's (v m/s, w rad/s)), the action that ended it (2,), the
    smallest beam range (m), the goal's distance (m) and heading (rad) as observed; and the steps of the
    episode begun within :data:`CLOSE` of a surface (``close_steps``)."""
    max_steps = env.config.max_steps
    beams = env.config.lidar_beams
    max_range = env.config.lidar_max_range
    step, reset_to, reset = jax.vmap(env.step), jax.vmap(env.reset_to), jax.vmap(env.reset)
    nearest = jax.vmap(lambda pose, obstacles: nearest_surface(env, pose, obstacles))

    def run(key: jax.Array) -> dict:
        keys = jax.random.split(jax.random.split(key)[1], episodes)  # make_rollout's reset keys
        state = reset_to(keys, jnp.arange(episodes)) if env.procedural else reset(keys)
        zeros = jnp.zeros(episodes)
        rec = {
            "done": jnp.zeros(episodes, bool),
            "success": jnp.zeros(episodes, bool),
            "collision": jnp.zeros(episodes, bool),
            "timeout": jnp.zeros(episodes, bool),
            "pose": jnp.zeros((episodes, 3)),
            "clearance": zeros,
            "bearing": zeros,
            "command": jnp.zeros((episodes, 2)),
            "action": jnp.zeros((episodes, 2)),
            "min_beam": zeros,
            "goal_distance": zeros,
            "goal_heading": zeros,
            "close_steps": jnp.zeros(episodes, jnp.int32),
        }

        def cond(carry: tuple) -> jax.Array:
            t, _, rec = carry
            return (t < max_steps) & ~jnp.all(rec["done"])

        def body(carry: tuple) -> tuple:
            t, state, rec = carry
            action = agent.act(state_params, state.obs, jax.random.PRNGKey(0), False)
            pose = state.data.qpos[:, :3]
            clearance, bearing = nearest(pose, state.obstacles)
            before = {
                "pose": pose,
                "clearance": clearance,
                "bearing": bearing,
                "command": state.prev_command,
                "action": action,
                "min_beam": jnp.min(state.obs[:, :beams], axis=1) * max_range,
                "goal_distance": state.obs[:, beams],
                "goal_heading": state.obs[:, beams + 1],
            }
            new = step(state, action)
            m = new.metrics
            first = m.finished & ~rec["done"]

            def pick(now: jax.Array, old: jax.Array) -> jax.Array:
                return jnp.where(first.reshape((-1,) + (1,) * (now.ndim - 1)), now, old)

            rec = {k: pick(v, rec[k]) for k, v in before.items()} | {
                "close_steps": rec["close_steps"] + ((clearance < CLOSE) & ~rec["done"]),
                "done": rec["done"] | m.finished,
                "success": pick(m.success, rec["success"]),
                "collision": pick(m.collision, rec["collision"]),
                "timeout": pick(m.timeout, rec["timeout"]),
            }
            return t + 1, new, rec

        _, _, rec = jax.lax.while_loop(cond, body, (jnp.int32(0), state, rec))
        return rec

    return {k: np.asarray(v) for k, v in jax.jit(run)(jax.random.PRNGKey(seed)).items()}


def summary(rec: dict, fov: float) -> dict:
    """Outcome rates of all episodes and the geometry of the collisions (see the module docstring)."""
    hit = rec["collision"]
    out: dict[str, Any] = {
        "episodes": int(hit.size),
        "success_rate": round(float(rec["success"].mean()), 4),
        "collision_rate": round(float(hit.mean()), 4),
        "timeout_rate": round(float(rec["timeout"].mean()), 4),
        "collisions": int(hit.sum()),
    }
    if not hit.any():
        return out
    b = rec["bearing"][hit]
    edges = np.linspace(-math.pi, math.pi, 13)
    counts, _ = np.histogram(b, bins=edges)
    out.update(
        fov_deg=round(math.degrees(fov), 1),
        inside_fov_share=round(float(np.mean(np.abs(b) <= fov / 2)), 4),
        bearing_hist_30deg_from_minus180=counts.tolist(),
        median_abs_bearing_deg=round(float(np.degrees(np.median(np.abs(b)))), 1),
        median_clearance_m=round(float(np.median(rec["clearance"][hit])), 4),
        median_min_beam_m=round(float(np.median(rec["min_beam"][hit])), 4),
        median_v=round(float(np.median(rec["command"][hit, 0])), 4),
        median_abs_w=round(float(np.median(np.abs(rec["command"][hit, 1]))), 4),
        action_w_saturated_share=round(float(np.mean(np.abs(rec["action"][hit, 1]) > 0.99)), 4),
        median_close_steps=float(np.median(rec["close_steps"][hit])),
        median_goal_distance_m=round(float(np.median(rec["goal_distance"][hit])), 3),
        median_abs_goal_heading_deg=round(float(np.degrees(np.median(np.abs(rec["goal_heading"][hit])))), 1),
        # the obstacle hit lay between the robot and its goal: within 45 degrees of the goal's direction
        toward_goal_share=round(
            float(np.mean(np.abs(np.angle(np.exp(1j * (b - rec["goal_heading"][hit])))) <= math.pi / 4)), 4
        ),
    )
    return out


def by_family(rec: dict, fov: float, family: np.ndarray) -> dict[str, dict]:
    """:func:`summary` of each family's episodes; ``family`` (episodes,) names episode i's layout family."""
    return {
        f: summary({k: v[family == f] for k, v in rec.items()}, fov) for f in dict.fromkeys(family.tolist())
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--export", default="general", help="export folder, or a shipped policy's name")
    p.add_argument("--arena", default="heldout", help="arena to run on (default: heldout)")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0, help="PRNG seed of the resets")
    p.add_argument("--rows", help="also write one JSON line per collision to this file")
    a = p.parse_args(argv)
    if a.episodes < 1:
        p.error("--episodes must be at least 1")
    folder = resolve(a.export)
    if not (folder / "policy.json").is_file():
        p.error(f"--export {a.export}: no policy.json there, and no shipped policy of that name")
    t0 = time.perf_counter()
    spec, agent, params = jax_policy(folder)
    env = sim_env(spec, a.arena)
    rec = rollout_last_steps(env, agent, params, a.episodes, a.seed)
    row = {"export": str(a.export), "arena": a.arena, "seed": a.seed, **summary(rec, env.config.lidar_fov)}
    family = None
    if env.procedural:  # environment i played layout i (the bank's order), as evaluate does
        family = np.array(sweep_layout_names(env, a.episodes))
        row["by_family"] = by_family(rec, env.config.lidar_fov, family)
    row["wall_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(row), flush=True)
    if a.rows:
        with open(a.rows, "w") as f:
            for i in np.flatnonzero(rec["collision"]):
                f.write(
                    json.dumps(
                        {
                            "episode": int(i),
                            **({} if family is None else {"family": str(family[i])}),
                            "pose": [round(float(x), 4) for x in rec["pose"][i]],
                            "clearance_m": round(float(rec["clearance"][i]), 4),
                            "bearing_deg": round(math.degrees(float(rec["bearing"][i])), 1),
                            "command": [round(float(x), 4) for x in rec["command"][i]],
                            "action": [round(float(x), 4) for x in rec["action"][i]],
                            "min_beam_m": round(float(rec["min_beam"][i]), 4),
                            "close_steps": int(rec["close_steps"][i]),
                            "goal_distance_m": round(float(rec["goal_distance"][i]), 3),
                            "goal_heading_deg": round(math.degrees(float(rec["goal_heading"][i])), 1),
                        }
                    )
                    + "\n"
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
