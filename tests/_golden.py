"""Fixed-key rollouts recorded once from the environment, to check later changes keep episodes bit for bit:

- ``golden_corridor_3m.npz``: corridor_3m (static obstacles), recorded before the domain randomisation
  fields existed; test_env_randomisation compares today's episodes with it.
- ``golden_mocap.npz``: the layout mix (47 mocap slots) and corridor_3m with its obstacles jittered (mocap
  bodies), recorded before obstacle geom poses came from the start bank instead of per-step kinematics;
  test_env_planar compares today's ``env.lidar_backend: mjx`` episodes with it.

    python tests/_golden.py   # rewrite the files (only when episodes are meant to change)
"""

from pathlib import Path

import jax
import numpy as np

from darcjax.env import make

FILE = Path(__file__).parent / "data" / "golden_corridor_3m.npz"
MOCAP_FILE = Path(__file__).parent / "data" / "golden_mocap.npz"
ENV = {"start_variants": 8, "goal_candidates": 16, "max_steps": 25}
MOCAP = {
    "mix": ("mix", {"mix_layouts": 16, "goal_candidates": 16, "max_steps": 25}),
    "jitter": ("corridor_3m", {**ENV, "obstacle_jitter": 0.1}),
}
"""name -> (arena, env fields) of the mocap recordings."""
NUM_ENVS, STEPS = 4, 60
NAMES = ("obs", "final_obs", "reward", "terminated", "truncated", "qpos", "prev_command")


def rollout(arena: str = "corridor_3m", env_fields: dict | None = None, **overrides: object) -> dict:
    """obs, final_obs, reward, terminated, truncated, qpos, prev_command of every step (STEPS, NUM_ENVS, ...)
    under uniform random actions of key 1, from resets of key 0; env defaults (lidar noise on) plus
    ``env_fields`` (default :data:`ENV`) and ``overrides``."""
    env = make(arena, **{**(ENV if env_fields is None else env_fields), **overrides})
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

    return dict(zip(NAMES, (np.asarray(x) for x in run(jax.random.key(1))), strict=True))


def mocap_rollouts(**overrides: object) -> dict[str, np.ndarray]:
    """Every :data:`MOCAP` recording, keys ``<name>/<field>``."""
    out = {}
    for name, (arena, fields) in MOCAP.items():
        out.update({f"{name}/{k}": v for k, v in rollout(arena, fields, **overrides).items()})
    return out


if __name__ == "__main__":
    FILE.parent.mkdir(exist_ok=True)
    np.savez_compressed(FILE, **rollout())
    np.savez_compressed(MOCAP_FILE, **mocap_rollouts())
    print(f"wrote {FILE} and {MOCAP_FILE}")
