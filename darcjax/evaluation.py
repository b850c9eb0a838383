"""Greedy evaluation: one episode in each of a batch of environments, no noise, the acting rule alone.

The pure part (:func:`make_rollout`) runs inside jit; :func:`summarize` turns its per-episode outcomes into the
paper's protocol figures on the host.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct


@struct.dataclass
class Outcomes:
    """Per-episode results of one rollout, each of shape (num_envs,) (or (seeds, num_envs))."""

    success: jax.Array
    collision: jax.Array
    timeout: jax.Array
    episode_return: jax.Array
    length: jax.Array
    """Steps."""
    path_length: jax.Array
    """Metres driven."""
    shortest_path: jax.Array
    """Metres, on the occupancy grid from start to goal."""
    trajectory: jax.Array
    """(max_steps + 1, num_traces, 2) robot positions in metres of the first few environments; NaN after the end."""
    goal: jax.Array
    """(num_traces, 2) their goals in metres."""
    variant: jax.Array | None = None
    """(num_traces,) int32 start-bank variant each traced episode ran in (``env.variants[i]`` is its layout;
    under the ``random`` arena, or with obstacle jitter, variants differ in their obstacles). None: unknown."""


def make_rollout(
    env: Any, agent: Any, num_envs: int, num_traces: int = 8, sweep: bool = False
) -> Callable[..., Outcomes]:
    """Return ``rollout(agent_state, key, first=0) -> Outcomes`` running every environment until its first
    episode ends.

    ``env`` must be built with evaluation settings (no lidar noise). The loop stops as soon as all episodes have
    ended, or after ``env.max_steps`` steps (every episode ends by then through truncation). Each episode
    starts from a random bank variant, or with ``sweep`` environment i from variant ``first + i`` (modulo the
    bank size; ``first`` an int32 scalar, so rounds of ``num_envs`` episodes go through the bank in order:
    one episode on each layout of a procedural bank).
    """
    max_steps = env.config.max_steps
    num_traces = min(num_traces, num_envs)
    step = jax.vmap(env.step)
    reset = jax.vmap(env.reset)
    reset_to = jax.vmap(env.reset_to)

    def rollout(agent_state: Any, key: jax.Array, first: jax.Array | int = 0) -> Outcomes:
        key, reset_key = jax.random.split(key)
        keys = jax.random.split(reset_key, num_envs)
        state = reset_to(keys, first + jnp.arange(num_envs)) if sweep else reset(keys)
        traj = jnp.full((max_steps + 1, num_traces, 2), jnp.nan).at[0].set(_position(state)[:num_traces])
        record = empty_record(num_envs)
        goal = state.goal[:num_traces]
        variant = state.variant[:num_traces]  # the first episode's layout: traces stop at its end

        def cond(carry: tuple) -> jax.Array:
            t, _, _, rec, _ = carry
            return (t < max_steps) & ~jnp.all(rec["done"])

        def body(carry: tuple) -> tuple:
            t, state, key, rec, traj = carry
            key, act_key = jax.random.split(key)
            action = agent.act(agent_state, state.obs, act_key, False)
            state = step(state, action)
            rec, _ = update_record(rec, state.metrics)
            # After an episode ends, the environment has reset: its position belongs to the next episode.
            pos = jnp.where(rec["done"][:num_traces, None], jnp.nan, _position(state)[:num_traces])
            traj = traj.at[t + 1].set(pos)
            return t + 1, state, key, rec, traj

        _, _, _, rec, traj = jax.lax.while_loop(cond, body, (jnp.int32(0), state, key, record, traj))
        rec.pop("done")
        return Outcomes(**rec, trajectory=traj, goal=goal, variant=variant)

    return rollout


def empty_record(num_envs: int) -> dict[str, jax.Array]:
    """Per-env outcome slots (num_envs,) for rollouts that keep each env's first finished episode."""
    zeros_f, zeros_b = jnp.zeros(num_envs), jnp.zeros(num_envs, bool)
    return {
        "done": zeros_b,
        "success": zeros_b,
        "collision": zeros_b,
        "timeout": zeros_b,
        "episode_return": zeros_f,
        "length": jnp.zeros(num_envs, jnp.int32),
        "path_length": zeros_f,
        "shortest_path": zeros_f,
    }


def update_record(rec: dict[str, jax.Array], m: Any) -> tuple[dict[str, jax.Array], jax.Array]:
    """Fill the slots of envs whose first episode ended this step from their ``EpisodeMetrics`` ``m``;
    returns the record and that mask (num_envs,)."""
    new = m.finished & ~rec["done"]
    pick = lambda x, old: jnp.where(new, x, old)  # noqa: E731
    out = {
        "done": rec["done"] | m.finished,
        "success": pick(m.success, rec["success"]),
        "collision": pick(m.collision, rec["collision"]),
        "timeout": pick(m.timeout, rec["timeout"]),
        "episode_return": pick(m.episode_return, rec["episode_return"]),
        "length": pick(m.episode_length, rec["length"]),
        "path_length": pick(m.episode_path_length, rec["path_length"]),
        "shortest_path": pick(m.episode_shortest_path, rec["shortest_path"]),
    }
    return out, new


def _position(state: Any) -> jax.Array:
    """(num_envs, 2) robot positions in metres: the planar base's x and y joints."""
    return state.data.qpos[..., :2]


def summarize(outcomes: Outcomes) -> dict[str, float]:
    """The paper's protocol over all episodes in ``outcomes`` (any leading axes are pooled).

    Returns success_rate, collision_rate, timeout_rate, mean_path_length_m (successful episodes; NaN if none),
    spl (success weighted by shortest / max(shortest, driven)), mean_return, episodes.

    The shortest path is the 8-connected grid path (inflated by ``env.goal_clearance``), which exceeds the
    true shortest path by up to 8.2% (a straight line 22.5 degrees off a grid axis), so driven paths that
    much longer than the true optimum still score 1: compare SPL between runs, not with other papers' values.
    """
    success = np.asarray(outcomes.success, bool).ravel()
    path = np.asarray(outcomes.path_length, np.float64).ravel()
    shortest = np.asarray(outcomes.shortest_path, np.float64).ravel()
    n = success.size
    spl = np.where(success, shortest / np.maximum(np.maximum(shortest, path), 1e-9), 0.0)
    return {
        "success_rate": float(success.mean()),
        "collision_rate": float(np.asarray(outcomes.collision, bool).mean()),
        "timeout_rate": float(np.asarray(outcomes.timeout, bool).mean()),
        "mean_path_length_m": float(path[success].mean()) if success.any() else float("nan"),
        "spl": float(spl.mean()),
        "mean_return": float(np.asarray(outcomes.episode_return, np.float64).mean()),
        "episodes": int(n),
    }


def summarize_per_seed(outcomes: Outcomes) -> list[dict[str, float]]:
    """:func:`summarize` for each seed of outcomes with a leading seed axis."""
    seeds = np.asarray(outcomes.success).shape[0]
    return [summarize(jax.tree.map(lambda x, i=i: np.asarray(x)[i], outcomes)) for i in range(seeds)]
