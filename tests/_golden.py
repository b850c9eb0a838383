"""A fixed-key rollout on corridor_3m, recorded once from the environment before the domain randomisation
fields existed (tests/data/golden_corridor_3m.npz); test_env_randomisation compares today's episodes with it.

    python tests/_golden.py   # rewrite the file (only when episodes are meant to change)
"""

from pathlib import Path

import jax
import numpy as np

from darcjax.env import make

FILE = Path(__file__).parent / "data" / "golden_corridor_3m.npz"
ENV = {"start_variants": 8, "goal_candidates": 16, "max_steps": 25}
NUM_ENVS, STEPS = 4, 60


def rollout(**overrides: object) -> dict[str, np.ndarray]:
    """obs, final_obs, reward, terminated, truncated, qpos, prev_command of every step (STEPS, NUM_ENVS, ...)
    under uniform random actions of key 1, from resets of key 0; env defaults (lidar noise on) plus
    ``overrides``."""
    env = make("corridor_3m", **{**ENV, **overrides})
    step = jax.vmap(env.step)

    @jax.jit
    def run(key):
        state = env.reset_batch(jax.random.key(0), NUM_ENVS)

        def body(s, k):
            a = jax.random.uniform(k, (NUM_ENVS, 2), minval=-1.0, maxval=1.0)
            s = step(s, a)
            rec = (s.obs, s.final_obs, s.reward, s.terminated, s.truncated, s.data.qpos, s.prev_command)
            return s, rec

        return jax.lax.scan(body, state, jax.random.split(key, STEPS))[1]

    names = ("obs", "final_obs", "reward", "terminated", "truncated", "qpos", "prev_command")
    return dict(zip(names, (np.asarray(x) for x in run(jax.random.key(1))), strict=True))


if __name__ == "__main__":
    FILE.parent.mkdir(exist_ok=True)
    np.savez_compressed(FILE, **rollout())
    print(f"wrote {FILE}")
