"""A planar ray caster for the lidar: the beams of :func:`darcjax.env.lidar.scan` in two dimensions.

The lidar plane is horizontal and every surface a beam can meet is vertical: wall and obstacle boxes rotated
about z, vertical capsules (discs in the plane) and vertical planes (the named arenas' enclosing walls). A
horizontal ray's distance to each is a 2-D problem, solved here in pure JAX with the same face, quadratic and
half-space tests ``mjx.ray`` makes in 3-D (a box's x and y faces, a capsule's round side, a plane's front
face), in each geom's own frame as ``mjx.ray`` maps them. It needs no forward kinematics: static geoms take
their frames from the model's initial data, mocap geoms theirs from ``data.mocap_pos`` / ``mocap_quat``
directly (MJX's quaternion-to-matrix formula). The caster skips what ``mjx.ray`` cannot hit from inside the
lidar plane (box top and bottom faces, capsule caps) and what the env never builds (spheres other than the
robot's hull, which the beams ignore, meshes, height fields, cylinders).

A :class:`Scene` is built once from the model (:func:`scene_of`), and :func:`scan` casts B beams through it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from darcjax.env import lidar

VERTICAL_TOL = 1e-6
"""Largest |z component| of a geom's local x / y axis (or of a plane's normal) the planar caster accepts."""


@struct.dataclass
class Scene:
    """What the beams can hit, in the lidar plane. S static boxes, D static discs, P planes, Mb mocap box
    geoms, Md mocap disc geoms. Frames are the 2 x 2 upper-left block of each geom's rotation matrix
    (world from local: R00, R10, R01, R11)."""

    boxes: jax.Array
    """(S, 8) x, y (m), R00, R10, R01, R11, half extents hx, hy (m)."""
    discs: jax.Array
    """(D, 7) x, y (m), R00, R10, R01, R11, radius (m)."""
    planes: jax.Array
    """(P, 6) a point x, y, z (m) and the unit normal nx, ny, nz (the side a beam can hit from)."""
    box_mocap: jax.Array
    """(Mb,) int32 mocap index of each movable box."""
    box_half: jax.Array
    """(Mb, 2) half extents hx, hy (m) of each movable box."""
    disc_mocap: jax.Array
    """(Md,) int32 mocap index of each movable disc."""
    disc_radius: jax.Array
    """(Md,) radius (m) of each movable disc."""


def scene_of(mj_model: mujoco.MjModel, mj_data: mujoco.MjData, exclude_body: int) -> Scene:
    """The :class:`Scene` of ``mj_model`` (``mj_data`` after ``mj_forward``, for the static geoms' frames),
    leaving out the geoms of body ``exclude_body`` (the robot). Geoms on the world body are static, geoms on
    mocap bodies move with ``mocap_pos`` / ``mocap_quat`` (they must sit at their body's origin in x, y and
    share its frame). Raises ValueError for a geom the caster cannot treat exactly as ``mjx.ray`` does."""
    m = mj_model
    boxes, discs, planes, box_mocap, box_half, disc_mocap, disc_radius = [], [], [], [], [], [], []
    for g in range(m.ngeom):
        body = int(m.geom_bodyid[g])
        if body == exclude_body:
            continue
        gtype = int(m.geom_type[g])
        mat = mj_data.geom_xmat[g].reshape(3, 3)
        pos = mj_data.geom_xpos[g]
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom {g}"
        if gtype == mujoco.mjtGeom.mjGEOM_PLANE:
            if body != 0 or abs(mat[2, 2]) > VERTICAL_TOL or np.any(m.geom_size[g, :2] > 0):
                raise ValueError(
                    f"{name}: the planar caster takes only infinite vertical planes of the world"
                )
            planes.append([*pos, *mat[:, 2]])
            continue
        if gtype not in (mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CAPSULE):
            raise ValueError(f"{name}: geom type {gtype} is not a box, capsule or plane")
        if abs(mat[2, 0]) > VERTICAL_TOL or abs(mat[2, 1]) > VERTICAL_TOL:
            raise ValueError(f"{name}: the planar caster takes only geoms rotated about z")
        size = m.geom_size[g]
        box = gtype == mujoco.mjtGeom.mjGEOM_BOX
        if body == 0:
            if box:
                boxes.append([pos[0], pos[1], mat[0, 0], mat[1, 0], mat[0, 1], mat[1, 1], size[0], size[1]])
            else:
                discs.append([pos[0], pos[1], mat[0, 0], mat[1, 0], mat[0, 1], mat[1, 1], size[0]])
            continue
        mocap = int(m.body_mocapid[body])
        if mocap < 0 or np.any(m.geom_pos[g, :2] != 0) or np.any(m.geom_quat[g] != (1, 0, 0, 0)):
            raise ValueError(f"{name}: a moving geom must sit at its mocap body's origin, in its frame")
        if box:
            box_mocap.append(mocap)
            box_half.append(size[:2])
        else:
            disc_mocap.append(mocap)
            disc_radius.append(size[0])

    def f32(rows: list, width: int) -> jax.Array:
        return jnp.asarray(np.array(rows, np.float32).reshape(-1, width))

    return Scene(
        boxes=f32(boxes, 8),
        discs=f32(discs, 7),
        planes=f32(planes, 6),
        box_mocap=jnp.asarray(np.array(box_mocap, np.int32)),
        box_half=f32(box_half, 2),
        disc_mocap=jnp.asarray(np.array(disc_mocap, np.int32)),
        disc_radius=jnp.asarray(np.array(disc_radius, np.float32)),
    )


def _safe_div(num: jax.Array, den: jax.Array) -> jax.Array:
    # MJX's: a zero denominator becomes mjMINVAL, so a ray parallel to a face meets it at a huge distance.
    return num / (den + mujoco.mjMINVAL * (den == 0))


def _box_hits(
    px: jax.Array, py: jax.Array, vx: jax.Array, vy: jax.Array, hx: jax.Array, hy: jax.Array
) -> jax.Array:
    """Distance along each ray to a box's x and y faces (inf: no hit; from inside, the exit). Local frame:
    the ray starts at (px, py) (shape (G,)) with direction (vx, vy) (shape (B, G)); half extents (G,).
    Broadcasts to (B, G).

    The slab form of ``mjx.ray``'s face test: the ray is inside the box between the largest entry and the
    smallest exit over the two axes; faces count as inside (a beam through a corner hits it, as there)."""
    ix = 1.0 / (vx + mujoco.mjMINVAL * (vx == 0))  # MJX's safe division: parallel means a huge distance
    iy = 1.0 / (vy + mujoco.mjMINVAL * (vy == 0))
    ax, bx = (-hx - px) * ix, (hx - px) * ix
    ay, by = (-hy - py) * iy, (hy - py) * iy
    enter = jnp.maximum(jnp.minimum(ax, bx), jnp.minimum(ay, by))
    leave = jnp.minimum(jnp.maximum(ax, bx), jnp.maximum(ay, by))
    t = jnp.where(enter >= 0, enter, leave)
    return jnp.where((leave >= enter) & (leave >= 0), t, jnp.inf)


def _disc_hits(px: jax.Array, py: jax.Array, vx: jax.Array, vy: jax.Array, r: jax.Array) -> jax.Array:
    """Distance along each ray to a circle of radius r (G,) about the local origin (inf: no hit); the ray
    starts at (px, py) (G,) with direction (vx, vy) (B, G). The nearer root, else the farther (from inside)."""
    a = vx * vx + vy * vy
    b = vx * px + vy * py
    c = px * px + py * py - r * r
    det = b * b - a * c
    root = jnp.sqrt(jnp.maximum(det, 0))
    miss = det < mujoco.mjMINVAL
    x0 = _safe_div(-b - root, a)
    x1 = _safe_div(-b + root, a)
    x0 = jnp.where(miss | (x0 < 0), jnp.inf, x0)
    x1 = jnp.where(miss | (x1 < 0), jnp.inf, x1)
    return jnp.where(jnp.isinf(x0), x1, x0)


def _local(
    dx: jax.Array, dy: jax.Array, r00: jax.Array, r10: jax.Array, r01: jax.Array, r11: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """(R^T d) in a geom's frame: the x and y of world vectors (dx, dy) with R's 2 x 2 block. Broadcasts."""
    return r00 * dx + r10 * dy, r01 * dx + r11 * dy


def _mocap_frames(quat: jax.Array) -> tuple[jax.Array, ...]:
    """R00, R10, R01, R11 (M,) of unit-normalised quaternions (M, 4) (w, x, y, z), as MJX's quat_to_mat."""
    n = jnp.linalg.norm(quat, axis=-1, keepdims=True)
    q = quat / (n + 1e-6 * (n == 0.0))
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return (
        w * w + x * x - y * y - z * z,
        2 * (x * y + w * z),
        2 * (x * y - w * z),
        w * w - x * x + y * y - z * z,
    )


def scan(
    scene: Scene,
    mocap_pos: jax.Array,
    mocap_quat: jax.Array,
    pose: jax.Array,
    angles: jax.Array,
    height: float,
    min_range: float,
    max_range: float,
) -> jax.Array:
    """Noise-free ranges (B,) m of beams from ``pose`` (x, y, yaw) at z = ``height`` along ``pose[2] +
    angles`` (B,) rad (:func:`darcjax.env.lidar.directions`): :func:`cast`."""
    vecs = lidar.directions(pose[2], angles)
    return cast(scene, mocap_pos, mocap_quat, pose[:2], height, vecs, min_range, max_range)


def cast(
    scene: Scene,
    mocap_pos: jax.Array,
    mocap_quat: jax.Array,
    xy: jax.Array,
    height: float,
    vecs: jax.Array,
    min_range: float,
    max_range: float,
) -> jax.Array:
    """Ranges (B,) m of horizontal beams from (``xy`` (2,), ``height``) m along ``vecs`` (B, 3) (z ignored)
    through ``scene``, the movable geoms at ``mocap_pos`` (nmocap, 3) / ``mocap_quat`` (nmocap, 4); a beam
    that hits nothing reads ``max_range``; clipped to [min_range, max_range]. What
    :func:`darcjax.env.lidar.cast` reads on the scene's model, to float rounding."""
    vx, vy = vecs[:, 0, None], vecs[:, 1, None]  # (B, 1)
    best = jnp.full(vecs.shape[:1], jnp.inf, jnp.float32)
    ox, oy = xy[0], xy[1]

    def boxes(*geom: jax.Array) -> jax.Array:  # x, y, R00, R10, R01, R11, hx, hy, each (G,)
        x, y, r00, r10, r01, r11, hx, hy = geom
        px, py = _local(ox - x, oy - y, r00, r10, r01, r11)
        lx, ly = _local(vx, vy, r00, r10, r01, r11)
        return jnp.min(_box_hits(px, py, lx, ly, hx, hy), axis=1)

    def discs(*geom: jax.Array) -> jax.Array:  # x, y, R00, R10, R01, R11, radius, each (G,)
        x, y, r00, r10, r01, r11, radius = geom
        px, py = _local(ox - x, oy - y, r00, r10, r01, r11)
        lx, ly = _local(vx, vy, r00, r10, r01, r11)
        return jnp.min(_disc_hits(px, py, lx, ly, radius), axis=1)

    if scene.boxes.shape[0]:
        best = jnp.minimum(best, boxes(*scene.boxes.T))
    if scene.discs.shape[0]:
        best = jnp.minimum(best, discs(*scene.discs.T))
    if scene.planes.shape[0]:
        p = scene.planes
        # A plane's local z is its normal: distance -z / v_z, hit only from the front (v_z < 0).
        pz = p[:, 3] * (ox - p[:, 0]) + p[:, 4] * (oy - p[:, 1]) + p[:, 5] * (height - p[:, 2])
        vz = p[:, 3] * vx + p[:, 4] * vy
        t = -_safe_div(pz, vz)
        hit = (vz <= -mujoco.mjMINVAL) & (t >= 0)
        best = jnp.minimum(best, jnp.min(jnp.where(hit, t, jnp.inf), axis=1))
    if scene.box_mocap.shape[0]:
        i = scene.box_mocap
        frame = _mocap_frames(mocap_quat[i])
        h = scene.box_half
        best = jnp.minimum(best, boxes(mocap_pos[i, 0], mocap_pos[i, 1], *frame, h[:, 0], h[:, 1]))
    if scene.disc_mocap.shape[0]:
        i = scene.disc_mocap
        frame = _mocap_frames(mocap_quat[i])
        best = jnp.minimum(best, discs(mocap_pos[i, 0], mocap_pos[i, 1], *frame, scene.disc_radius))
    dist = jnp.where(jnp.isinf(best), max_range, best)
    return jnp.clip(dist, min_range, max_range)


__all__ = ["Scene", "cast", "scan", "scene_of"]
