"""Writes ``default_episodes.npz``: fixed-key rollouts and bank digests of the default-config environments,
the reference ``test_env_bank.py`` compares the current code against bit for bit.

The committed file was written by the code before the layout mix existed (commit 6611a3b); re-running this
script rewrites it from the current code, which is only right after an intended change of the default
episodes.

    python tests/data/make_default_episodes.py
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import jax
import numpy as np

from darcjax.env import make

CASES = {
    # name: (arena, env overrides); max_steps short so the rollout passes through auto-resets
    "corridor_3m": ("corridor_3m", {"max_steps": 30}),
    "corridor_3m_jitter": ("corridor_3m", {"max_steps": 30, "obstacle_jitter": 0.3, "start_variants": 32}),
    "random": ("random", {"max_steps": 30, "random_layouts": 64}),
    "open": ("open", {"max_steps": 30, "start_variants": 16}),
}
ENVS, STEPS = 8, 60
BANK_FIELDS = ("qpos", "obstacles", "mocap_pos", "mocap_quat", "scan", "goals", "goal_path")


def digest(a: np.ndarray) -> str:
    a = np.ascontiguousarray(a)
    return hashlib.sha256(str(a.dtype).encode() + str(a.shape).encode() + a.tobytes()).hexdigest()


def rollout(arena: str, overrides: dict) -> dict[str, np.ndarray]:
    """Bank digests and ``STEPS`` steps of ``ENVS`` environments under fixed-key random actions."""
    env = make(arena, **overrides)
    out = {f"bank_{k}": np.array(digest(np.asarray(getattr(env.bank, k)))) for k in BANK_FIELDS}
    step = jax.vmap(env.step)

    @jax.jit
    def run(key):
        k_reset, k_act = jax.random.split(key)
        state = env.reset_batch(k_reset, ENVS)

        def body(s, k):
            a = jax.random.uniform(k, (ENVS, 2), minval=-1.0, maxval=1.0)
            s = step(s, a)
            return s, (s.obs, s.final_obs, s.reward, s.terminated, s.truncated, s.variant, s.goal)

        return state, jax.lax.scan(body, state, jax.random.split(k_act, STEPS))[1]

    s0, (obs, final_obs, reward, term, trunc, variant, goal) = run(jax.random.PRNGKey(7))
    out.update(
        reset_obs=np.asarray(s0.obs),
        reset_variant=np.asarray(s0.variant),
        obs=np.asarray(obs),
        final_obs=np.asarray(final_obs),
        reward=np.asarray(reward),
        terminated=np.asarray(term),
        truncated=np.asarray(trunc),
        variant=np.asarray(variant),
        goal=np.asarray(goal),
    )
    return out


def main() -> None:
    arrays = {}
    for name, (arena, overrides) in CASES.items():
        for k, v in rollout(arena, overrides).items():
            arrays[f"{name}/{k}"] = v
    np.savez_compressed(Path(__file__).with_name("default_episodes.npz"), **arrays)


if __name__ == "__main__":
    main()
