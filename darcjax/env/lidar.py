"""The 2-D lidar (``mjx.ray`` beams in the horizontal plane) and the robot's exact clearance.

Beam i of B points at ``-fov/2 + i * fov / (B - 1)`` rad from the heading (24 beams over pi: -pi/2 ..
+pi/2). Rays start at the robot's centre, ignore the robot's own body, and see walls and obstacles; a beam
that hits nothing reads the maximum range. Readings are clipped to [min_range, max_range] (the LDS-01 /
ROS convention of the paper's setup: out-of-range values become 0.12 or 3.5). :func:`add_noise` and
:func:`drop_beams` make them a real sensor's: Gaussian range noise, and beams that return nothing (read as the
maximum range, like the deploy runtime's reading of a ROS ``inf``).

:func:`clearance` is the exact distance from the robot's centre to the nearest wall or obstacle surface
(analytic signed distance to rotated boxes and discs), independent of where the beams point: the 24 beams
cover only the front half, so a robot reversing or turning into a wall must still collide.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from darcjax.env.layouts import box_sdf, disc_sdf


def beam_angles(beams: int, fov: float) -> np.ndarray:
    """(beams,) float32 beam angles in rad relative to the heading, evenly spread over ``fov``."""
    if beams == 1:
        return np.zeros(1, np.float32)
    return (-fov / 2 + np.arange(beams) * fov / (beams - 1)).astype(np.float32)


def scan(
    model: mjx.Model,
    data: mjx.Data,
    pose: jax.Array,
    angles: jax.Array,
    height: float,
    robot_body: int,
    min_range: float,
    max_range: float,
) -> jax.Array:
    """Noise-free ranges (B,) in metres from ``pose`` (x, y, yaw) at z = ``height``, clipped to
    [min_range, max_range]. Uses ``data.geom_xpos`` / ``geom_xmat``: obstacle poses as of the last forward
    kinematics (they do not move within an episode)."""
    pnt = jnp.stack([pose[0], pose[1], jnp.asarray(height, pose.dtype)])
    return cast(model, data, pnt, directions(pose[2], angles), robot_body, min_range, max_range)


def directions(yaw: jax.Array, angles: jax.Array) -> jax.Array:
    """(B, 3) unit beam directions in the horizontal plane: ``yaw + angles`` (B,) rad, z = 0."""
    a = yaw + angles
    return jnp.stack([jnp.cos(a), jnp.sin(a), jnp.zeros_like(a)], axis=-1)


def cast(
    model: mjx.Model,
    data: mjx.Data,
    pnt: jax.Array,
    vecs: jax.Array,
    robot_body: int,
    min_range: float,
    max_range: float,
) -> jax.Array:
    """``mjx.ray`` ranges (B,) m from ``pnt`` (3,) along ``vecs`` (B, 3), ignoring ``robot_body``; no hit
    reads ``max_range``; clipped to [min_range, max_range]."""
    dist, _ = jax.vmap(lambda v: mjx.ray(model, data, pnt, v, bodyexclude=robot_body))(vecs)
    dist = jnp.where(dist < 0, max_range, dist)  # -1: no hit
    return jnp.clip(dist, min_range, max_range)


def add_noise(
    ranges: jax.Array, key: jax.Array, sigma: float, min_range: float, max_range: float
) -> jax.Array:
    """Gaussian range noise of std ``sigma`` m, then clip to [min_range, max_range]. sigma = 0: unchanged."""
    if sigma == 0:
        return ranges
    noisy = ranges + sigma * jax.random.normal(key, ranges.shape, ranges.dtype)
    return jnp.clip(noisy, min_range, max_range)


def drop_beams(ranges: jax.Array, key: jax.Array, p: float, no_return: float) -> jax.Array:
    """``ranges`` (..., B) with each reading replaced, independently with probability ``p``, by ``no_return``
    (what a beam that returns nothing reads). p = 0: unchanged."""
    if p == 0:
        return ranges
    dropped = jax.random.bernoulli(key, p, ranges.shape)
    return jnp.where(dropped, jnp.asarray(no_return, ranges.dtype), ranges)


def clearance(
    xy: jax.Array,
    static_boxes: jax.Array,
    slot_poses: jax.Array,
    slot_half: jax.Array,
    slot_is_box: jax.Array,
) -> jax.Array:
    """Signed distance () m from ``xy`` (2,) to the nearest surface (negative inside an obstacle).

    static_boxes (K, 5): x, y, hx, hy, yaw of the walls; slot_poses (M, 3): x, y, yaw of the movable
    obstacles; slot_half (M, 2): half extents (boxes) or (radius, radius) (discs); slot_is_box (M,) bool.
    """
    px, py = xy[0], xy[1]
    d = jnp.inf
    if static_boxes.shape[0]:
        b = static_boxes
        d = jnp.min(box_sdf(jnp, px, py, b[:, 0], b[:, 1], b[:, 2], b[:, 3], b[:, 4]))
    if slot_poses.shape[0]:
        p, h = slot_poses, slot_half
        as_box = box_sdf(jnp, px, py, p[:, 0], p[:, 1], h[:, 0], h[:, 1], p[:, 2])
        as_disc = disc_sdf(jnp, px, py, p[:, 0], p[:, 1], h[:, 0])
        d = jnp.minimum(d, jnp.min(jnp.where(slot_is_box, as_box, as_disc)))
    return jnp.asarray(d, jnp.float32)


__all__ = ["add_noise", "beam_angles", "cast", "clearance", "directions", "drop_beams", "scan"]
