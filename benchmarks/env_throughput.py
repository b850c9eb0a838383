"""Environment throughput: env steps/s of the vmapped ``NavEnv.step`` and of the lidar beams alone.

    python benchmarks/env_throughput.py --arena corridor_3m --num-envs 1,64,1024,4096 --steps 100
    python benchmarks/env_throughput.py --arena mix --num-envs 256 --steps 100   # the layout mix

One JSON line per batch size. Steps run as a jitted ``lax.scan`` of the vmapped step (random actions drawn
inside the scan), compiled ahead of time and run once untimed before the best of three timed runs; results
are blocked on. ``beams_only`` casts the env's B beams from every env's current pose, vmapped over envs, in
a scan of the same length; ``physics_only`` runs the env's physics (``NavEnv.physics``: ``env.substeps``
base updates per control period, by ``env.base_dynamics``) on random (v, w) commands, so the full step's
cost splits into physics, beams and the rest.
``--set FIELD=VALUE`` (repeatable, values read as YAML) sets any other env field, e.g. the domain
randomisation: ``--set beam_dropout=0.05 --set control_latency=1 --set wheel_speed_scale=[0.8,1.2]``, or the
planar beams: ``--set lidar_backend=planar``.
``--compile-workers N`` compiles every batch size's three programs first, N at a time in threads, then times
them one after another (all batch sizes' states then stay in memory; see ``_compile.py``).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import yaml
from _compile import add_workers_option, timed_rows

from darcjax.env import make
from darcjax.env.navigation import NavEnv


def _timed(fn, *args, repeats: int = 3) -> float:
    jax.block_until_ready(fn(*args))  # warm up
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t)
    return best


def prepare(arena: str, num_envs: int, steps: int, overrides: dict) -> Callable[[], dict]:
    """Build and compile one batch size's three programs; returns the function that times them."""
    env = make(arena, num_envs=num_envs, **overrides)
    state = jax.jit(env.reset_batch, static_argnums=1)(jax.random.key(0), num_envs)
    vstep = jax.vmap(env.step)

    @jax.jit
    def rollout(state, key):
        def body(carry, k):
            s = carry
            a = jax.random.uniform(k, (num_envs, env.action_size), minval=-1.0, maxval=1.0)
            s = vstep(s, a)
            return s, s.reward.sum()

        return jax.lax.scan(body, state, jax.random.split(key, steps))

    vscan = jax.vmap(env.scan)

    @jax.jit
    def beams(data, pose):
        def body(p, _):
            r = vscan(data, p)
            # Feed the result back so the scan's iterations cannot be hoisted or merged.
            return p.at[:, 2].add(1e-3 * r[:, 0]), None

        return jax.lax.scan(body, pose, None, length=steps)[0]

    vphysics = jax.vmap(env.physics)

    @jax.jit
    def physics(data, key):
        def body(d, k):
            # forward speeds in [0, 0.2] m/s, turn rates in [-0.2, 0.2] rad/s, as the robot can be commanded
            cmd = jax.random.uniform(k, (num_envs, 2), minval=jnp.array([0.0, -0.2]), maxval=0.2)
            return vphysics(d, cmd), None

        return jax.lax.scan(body, data, jax.random.split(key, steps))[0]

    programs = [
        (rollout, (state, jax.random.key(1))),
        (beams, (state.data, state.data.qpos[:, :3])),
        (physics, (state.data, jax.random.key(2))),
    ]
    compiled = [(fn.lower(*a).compile(), a) for fn, a in programs]
    return lambda: measure(env, arena, num_envs, steps, compiled)


def measure(env: NavEnv, arena: str, num_envs: int, steps: int, compiled: list[tuple[Any, tuple]]) -> dict:
    """Time the compiled full step, beams and physics programs of one batch size; one JSON row."""
    t_env, t_beams, t_physics = (_timed(fn, *a) for fn, a in compiled)
    return {
        "arena": arena,
        "num_envs": num_envs,
        "steps": steps,
        "device": str(jax.devices()[0].device_kind),
        "platform": jax.default_backend(),
        "env_steps_per_s": num_envs * steps / t_env,
        "beams_only_steps_per_s": num_envs * steps / t_beams,
        "physics_only_steps_per_s": num_envs * steps / t_physics,
        "beams": env.config.lidar_beams,
        "lidar_backend": env.config.lidar_backend,
        "substeps": env.config.substeps,
        "contacts": env.config.contacts,
        "base_dynamics": env.config.base_dynamics,
        "obstacle_jitter": env.config.obstacle_jitter,
        "lidar_noise": env.config.lidar_noise,
        "beam_dropout": env.config.beam_dropout,
        "control_latency": env.config.control_latency,
        "wheel_speed_scale": list(env.config.wheel_speed_scale),
        "acceleration_scale": list(env.config.acceleration_scale),
        "mocap_bodies": env.mj_model.nmocap,
        "geoms": env.mj_model.ngeom,
        "bank_variants": env.num_variants,
        "jax": jax.__version__,
        "mujoco": mujoco.__version__,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--arena", default="corridor_3m")
    p.add_argument("--num-envs", default="1,64,1024,4096", help="comma-separated batch sizes")
    p.add_argument("--steps", type=int, default=100, help="env steps per timed rollout")
    p.add_argument(
        "--contacts",
        choices=("on", "off"),
        default=None,
        help="env.contacts (default: the config's auto rule)",
    )
    p.add_argument("--start-variants", type=int, default=None)
    p.add_argument("--mix-layouts", type=int, default=None, help="env.mix_layouts (bank size of --arena mix)")
    p.add_argument("--substeps", type=int, default=None, help="env.substeps (default: the config's)")
    p.add_argument(
        "--obstacle-jitter",
        type=float,
        default=None,
        help="env.obstacle_jitter in m (> 0 makes the obstacles mocap bodies that move per episode)",
    )
    p.add_argument(
        "--base-dynamics",
        choices=("mjx", "unicycle"),
        default=None,
        help="env.base_dynamics (default: the config's auto rule)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="another env field (value read as YAML), repeatable",
    )
    add_workers_option(p)
    args = p.parse_args()
    overrides: dict = {}
    for item in args.set:
        name, sep, raw = item.partition("=")
        if not sep:
            p.error(f"--set {item!r} must look like FIELD=VALUE")
        overrides[name.strip()] = yaml.safe_load(raw)
    if args.contacts:
        overrides["contacts"] = args.contacts == "on"
    if args.start_variants:
        overrides["start_variants"] = args.start_variants
    if args.mix_layouts:
        overrides["mix_layouts"] = args.mix_layouts
    if args.substeps:
        overrides["substeps"] = args.substeps
    if args.base_dynamics:
        overrides["base_dynamics"] = args.base_dynamics
    if args.obstacle_jitter is not None:
        overrides["obstacle_jitter"] = args.obstacle_jitter
    sizes = [int(x) for x in args.num_envs.split(",") if x]
    cells = [lambda n=n: prepare(args.arena, n, args.steps, overrides) for n in sizes]
    for row in timed_rows(cells, args.compile_workers):
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
