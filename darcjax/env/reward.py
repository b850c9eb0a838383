"""Reward r = r_g + r_w + r_c + r_o + r_v (algorithm.md section 2, signs restored).

One function per term; every constant comes from :class:`darcjax.config.RewardConfig` (``rc``) or the
env's goal radius / collision distance. Inputs are scalars (jax arrays or floats) in metres, m/s, rad/s.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from darcjax.config import RewardConfig

TERMS = ("goal", "turn", "clearance", "oscillation", "speed")


def goal_term(d_prev: jax.Array, d_next: jax.Array, goal_radius: float, rc: RewardConfig) -> jax.Array:
    """r_g: ``goal_reward`` if the new distance to the goal is below ``goal_radius``, else
    ``progress_gain * (d_prev - d_next)`` (positive when the robot got closer)."""
    progress = rc.progress_gain * (d_prev - d_next)
    return jnp.where(d_next < goal_radius, rc.goal_reward, progress).astype(jnp.float32)


def turn_term(w: jax.Array, rc: RewardConfig) -> jax.Array:
    """r_w from the turn rate |w| (rad/s): straight (< turn_straight_below), mild, or sharp
    (>= turn_sharp_from)."""
    aw = jnp.abs(w)
    return jnp.where(
        aw < rc.turn_straight_below,
        rc.turn_straight_penalty,
        jnp.where(aw < rc.turn_sharp_from, rc.turn_mild_penalty, rc.turn_sharp_penalty),
    ).astype(jnp.float32)


def clearance_term(d_min: jax.Array, collision_distance: float, rc: RewardConfig) -> jax.Array:
    """r_c: ``collision_penalty`` if d_min < d_n; ``-clearance_gain * (2 d_n - d_min)`` for
    d_n <= d_min < 2 d_n (most negative at d_n, zero at 2 d_n); else 0."""
    dn = collision_distance
    band = -rc.clearance_gain * (2.0 * dn - d_min)
    return jnp.where(d_min < dn, rc.collision_penalty, jnp.where(d_min < 2.0 * dn, band, 0.0)).astype(
        jnp.float32
    )


def oscillation_term(w: jax.Array, w_prev: jax.Array, rc: RewardConfig) -> jax.Array:
    """r_o: ``-oscillation_gain * |dw|`` if |dw| > oscillation_threshold, dw = w - w_prev (rad/s)."""
    dw = jnp.abs(w - w_prev)
    return jnp.where(dw > rc.oscillation_threshold, -rc.oscillation_gain * dw, 0.0).astype(jnp.float32)


def speed_term(v: jax.Array, rc: RewardConfig) -> jax.Array:
    """r_v: ``speed_gain * v`` if v > speed_threshold; ``slow_penalty`` if v < speed_threshold; 0 at it."""
    return jnp.where(
        v > rc.speed_threshold, rc.speed_gain * v, jnp.where(v < rc.speed_threshold, rc.slow_penalty, 0.0)
    ).astype(jnp.float32)


def terms(
    d_prev: jax.Array,
    d_next: jax.Array,
    d_min: jax.Array,
    command: jax.Array,
    prev_command: jax.Array,
    goal_radius: float,
    collision_distance: float,
    rc: RewardConfig,
) -> dict[str, jax.Array]:
    """All five terms as a dict keyed by :data:`TERMS`; ``command`` = (v, w) applied this step."""
    return {
        "goal": goal_term(d_prev, d_next, goal_radius, rc),
        "turn": turn_term(command[1], rc),
        "clearance": clearance_term(d_min, collision_distance, rc),
        "oscillation": oscillation_term(command[1], prev_command[1], rc),
        "speed": speed_term(command[0], rc),
    }


def total(parts: dict[str, jax.Array]) -> jax.Array:
    """r = sum of the terms."""
    return sum(parts[k] for k in TERMS)
