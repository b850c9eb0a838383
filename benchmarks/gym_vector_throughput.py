"""Env steps/s of darcjax.env.adapters.gymnasium.NavVectorEnv against the native vmapped step, one process.

    python benchmarks/gym_vector_throughput.py --arena corridor_3m --num-envs 1024 --steps 50

Native: the jitted ``jax.vmap(env.step)`` called from Python once per step (the state stays on the device).
Vector env: ``NavVectorEnv.step`` with NumPy actions (transfer in, the step, obs/reward/flags/info back to
NumPy). Same actions for both. Prints one JSON line per measurement.
"""

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from darcjax.env import make
from darcjax.env.adapters.gymnasium import NavVectorEnv


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--arena", default="corridor_3m")
    p.add_argument("--num-envs", type=int, default=1024)
    p.add_argument("--steps", type=int, default=50)
    a = p.parse_args()
    nav = make(a.arena)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (a.steps, a.num_envs, 2)).astype(np.float32)

    step = jax.jit(jax.vmap(nav.step))
    state = jax.jit(lambda k: nav.reset_batch(k, a.num_envs))(jax.random.PRNGKey(0))
    state = jax.block_until_ready(step(state, jnp.asarray(actions[0])))  # compile
    acts = [jnp.asarray(x) for x in actions]
    t0 = time.perf_counter()
    for x in acts:
        state = step(state, x)
    jax.block_until_ready(state)
    native = a.steps * a.num_envs / (time.perf_counter() - t0)

    venv = NavVectorEnv(a.num_envs, nav_env=nav)
    venv.reset(seed=0)
    venv.step(actions[0])  # compile
    t0 = time.perf_counter()
    for x in actions:
        venv.step(x)
    vector = a.steps * a.num_envs / (time.perf_counter() - t0)
    row = {"arena": a.arena, "num_envs": a.num_envs, "steps": a.steps, "backend": jax.default_backend()}
    print(
        json.dumps(
            {**row, "native_steps_per_s": native, "vector_env_steps_per_s": vector, "ratio": vector / native}
        )
    )


if __name__ == "__main__":
    main()
