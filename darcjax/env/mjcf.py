"""MJCF text for one arena and one robot.

- The four enclosing walls are inward-facing infinite planes (sphere-plane contacts and plane rays are
  the cheapest MJX has; a point inside the rectangle is as far from a plane as from the wall box);
  interior static walls are boxes on the world body; movable obstacles (jittered corridors, the
  ``random`` arena's slots) are mocap bodies, so each environment moves them through
  ``data.mocap_pos`` / ``mocap_quat`` without touching the model. Obstacles that never move (an arena
  without jitter) are world-body geoms instead: every body costs kinematics, com and inertia work in
  each MJX step (``corridor_3m``'s 8 mocap bodies made its physics alone 1.3-1.7 times slower on a CPU).
  Discs are vertical capsules: mjx.ray skips cylinders.
- The robot is a sphere hull on a planar base (slide x, slide y, hinge yaw), zero gravity, no floor.
  Three velocity actuators track world-frame (vx, vy, w) targets. With the Euler integrator and
  ``kv = M / h`` (M the joint's mass or inertia, h the physics timestep) one physics step reaches the
  target exactly when nothing pushes back (a dead-beat servo; ``kv h / M = 1`` is inside Euler's stability
  limit of 2), so the base follows the commanded unicycle closely.
- Contacts: only robot-vs-obstacle pairs exist (robot contype 1 / conaffinity 0, obstacles 0 / 1),
  frictionless (condim 1) to keep the constraint solver small; ``contacts=False`` removes them.
- At least one ``<material>``: mjx.ray reads ``mat_rgba`` and fails on a model without materials.
"""

from __future__ import annotations

import math

from darcjax.env.layouts import Box, Obstacle
from darcjax.env.robot import RobotProfile

ROBOT_BODY = "robot"
OBSTACLE_GROUP = 1
ROBOT_GROUP = 2


def _quat_z(yaw: float) -> str:
    return f"{math.cos(yaw / 2):.9g} 0 0 {math.sin(yaw / 2):.9g}"


def _geom(ob: Obstacle, height: float, placed: bool = False) -> str:
    """The obstacle's geom: at its body's origin, or (``placed``) at the obstacle's own pose."""
    pose = (
        f'pos="{ob.x:.9g} {ob.y:.9g} {height}" quat="{_quat_z(ob.yaw)}"' if placed else f'pos="0 0 {height}"'
    )
    if isinstance(ob, Box):
        return (
            f'<geom type="box" {pose} size="{ob.hx:.9g} {ob.hy:.9g} {height}" '
            f'material="obstacle" group="{OBSTACLE_GROUP}"/>'
        )
    # Vertical capsule: the cylindrical part spans z in [0, 2 height], the lidar plane is inside it.
    return (
        f'<geom type="capsule" {pose} size="{ob.radius:.9g} {height}" '
        f'material="obstacle" group="{OBSTACLE_GROUP}"/>'
    )


def _boundary_planes(bounds: tuple[float, float, float, float]) -> str:
    x0, x1, y0, y1 = bounds
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    planes = ((x0, cy, "1 0 0"), (x1, cy, "-1 0 0"), (cx, y0, "0 1 0"), (cx, y1, "0 -1 0"))
    return "\n    ".join(
        f'<geom name="bound{i}" type="plane" pos="{x:.9g} {y:.9g} 0" zaxis="{n}" size="0 0 1" '
        f'material="obstacle" group="{OBSTACLE_GROUP}"/>'
        for i, (x, y, n) in enumerate(planes)
    )


def build(
    bounds: tuple[float, float, float, float],
    static: tuple[Box, ...],
    movable: tuple[Obstacle, ...],
    robot: RobotProfile,
    timestep: float,
    contacts: bool,
    height: float = 0.5,
    fixed: tuple[Obstacle, ...] = (),
    planes: bool = True,
) -> str:
    """MJCF for the enclosing ``bounds`` (xmin, xmax, ymin, ymax) as planes, interior ``static`` boxes
    (world body), ``movable`` obstacles (one mocap body each, at their current pose), ``fixed`` obstacles
    (world-body geoms at their pose), and the robot at the origin. ``timestep`` is the physics step in
    seconds. ``planes`` False leaves the enclosing planes out (the procedural banks enclose each layout with
    wall slots of their own)."""
    walls = "\n    ".join(
        f'<geom name="wall{i}" type="box" pos="{b.x:.9g} {b.y:.9g} {height}" '
        f'size="{b.hx:.9g} {b.hy:.9g} {height}" quat="{_quat_z(b.yaw)}" material="obstacle" '
        f'group="{OBSTACLE_GROUP}"/>'
        for i, b in enumerate(static)
    )
    mocap = "\n    ".join(
        f'<body name="obstacle{i}" mocap="true" pos="{ob.x:.9g} {ob.y:.9g} 0" quat="{_quat_z(ob.yaw)}">'
        f"{_geom(ob, height)}</body>"
        for i, ob in enumerate(movable)
    )
    placed = "\n    ".join(_geom(ob, height, placed=True) for ob in fixed)
    r, m, inertia = robot.radius, robot.mass, robot.yaw_inertia
    robot_contype = 1 if contacts else 0
    return f"""<mujoco model="darcjax_{robot.name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep:.9g}" gravity="0 0 0" integrator="Euler" cone="pyramidal"
          iterations="2" ls_iterations="4">
    <flag eulerdamp="disable"/>
  </option>
  <asset>
    <material name="obstacle" rgba="0.55 0.55 0.6 1"/>
    <material name="robot" rgba="0.2 0.4 0.8 1"/>
  </asset>
  <default>
    <geom contype="0" conaffinity="1" condim="1" solref="{max(4 * timestep, 0.02):.9g} 1"/>
  </default>
  <worldbody>
    {_boundary_planes(bounds) if planes else ""}
    {walls}
    {placed}
    {mocap}
    <body name="{ROBOT_BODY}" pos="0 0 {r:.9g}">
      <inertial pos="0 0 0" mass="{m:.9g}" diaginertia="{inertia:.9g} {inertia:.9g} {inertia:.9g}"/>
      <joint name="x" type="slide" axis="1 0 0" damping="0"/>
      <joint name="y" type="slide" axis="0 1 0" damping="0"/>
      <joint name="yaw" type="hinge" axis="0 0 1" damping="0"/>
      <geom name="hull" type="sphere" size="{r:.9g}" mass="0" material="robot" group="{ROBOT_GROUP}"
            contype="{robot_contype}" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator>
    <velocity name="vx" joint="x" kv="{m / timestep:.9g}"/>
    <velocity name="vy" joint="y" kv="{m / timestep:.9g}"/>
    <velocity name="w" joint="yaw" kv="{inertia / timestep:.9g}"/>
  </actuator>
</mujoco>
"""
