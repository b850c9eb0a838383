"""A real ``sensor_msgs/LaserScan`` (any number of rays, inf and nan included) -> the simulator's observation.

The simulator casts one ray per beam angle and clips the distance to [min_range, max_range]; a ray that hits
nothing reads max_range. Here each beam takes the scan ray nearest in angle (angles wrapped, so the LDS-01's
0..2pi scan serves beams at negative angles), and the reading becomes what the simulator would have given:

- ``+inf`` (ROS REP 117: no return) and finite readings above the scan's ``range_max`` -> max_range;
- ``nan`` (an invalid reading) -> max_range, treated as no return; the simulator never produces it;
- exactly ``0.0`` -> max_range: the TurtleBot3's LDS-01 driver publishes 0 for a ray with no return (dark
  or glancing surfaces), the case ``env.beam_dropout`` trains for, which reads max_range too; an object
  that close (inside the robot's footprint) cannot be measured anyway. ``zero_is_no_return=False`` reads 0
  as too close instead, for a driver that means that;
- ``-inf`` (REP 117: too close to measure) and readings below the scan's ``range_min`` -> min_range, the
  simulator's lower clip (0.12 m);
- anything else is clipped to [min_range, max_range] like the simulator's readings.

Then the beams are divided by ``range_scale`` (= max_range) and the 4 extra values appended.

The scan's scalar fields, the goal and the current command must be finite numbers (and the scan's range
limits ordered): anything else raises ValueError naming the field, so that a malformed message stops the
caller instead of becoming an observation the policy was never trained on.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from darcjax.deploy.spec import ObservationSpec, beam_angles

DEFAULT_OBSERVATION = ObservationSpec(
    beams=24,
    fov=float(np.pi),
    beam_angles=tuple(float(a) for a in beam_angles(24, np.pi)),
    min_range=0.12,
    max_range=3.5,
    range_scale=3.5,
)
"""The default layout of darcjax.config.EnvConfig (24 beams over the front 180 degrees, 0.12-3.5 m)."""


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _finite(name: str, x: float) -> float:
    """``x`` as a float; ValueError naming ``name`` if it is not a finite number."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number (got {x!r})") from None
    if not np.isfinite(v):
        raise ValueError(f"{name} must be finite (got {v})")
    return v


def nearest_rays(n_rays: int, angle_min: float, angle_increment: float, angles: ArrayLike) -> np.ndarray:
    """(B,) int index of the scan ray nearest (wrapped angle) to each of ``angles`` (B,) rad.

    Raises ValueError for a non-finite ``angle_min`` or ``angle_increment``, a zero increment over several
    rays, or a beam more than one ``angle_increment`` away from every ray (a partial scan that does not
    cover the policy's field of view).
    """
    if n_rays < 1:
        raise ValueError("the scan has no rays")
    angle_min = _finite("angle_min", angle_min)
    angle_increment = _finite("angle_increment", angle_increment)
    if n_rays > 1 and angle_increment == 0.0:
        raise ValueError(f"angle_increment is 0 for a scan of {n_rays} rays")
    rays = angle_min + np.arange(n_rays, dtype=np.float64) * angle_increment
    diff = np.abs(_wrap(rays[None, :] - np.asarray(angles, np.float64)[:, None]))
    idx = np.argmin(diff, axis=1)
    gap = diff[np.arange(idx.size), idx]
    tol = abs(angle_increment) * (1.0 + 1e-6) if n_rays > 1 else 1e-6
    if np.any(gap > tol):
        worst = float(np.degrees(np.max(gap)))
        raise ValueError(
            f"scan (angle_min {angle_min:.4f}, increment {angle_increment:.5f} rad, {n_rays} rays) does not "
            f"cover the policy's beams: the worst beam is {worst:.2f} degrees from the nearest ray"
        )
    return idx


def beam_ranges(
    ranges: ArrayLike,
    angle_min: float,
    angle_increment: float,
    range_min: float,
    range_max: float,
    layout: ObservationSpec = DEFAULT_OBSERVATION,
    zero_is_no_return: bool = True,
) -> np.ndarray:
    """(B,) float32 m: the scan resampled to the policy's beams and cleaned as the module doc says.
    ValueError for malformed fields (see the module doc)."""
    range_min, range_max = _finite("range_min", range_min), _finite("range_max", range_max)
    if not 0.0 <= range_min < range_max:
        raise ValueError(
            f"range_min {range_min} and range_max {range_max} m must satisfy 0 <= range_min < range_max"
        )
    try:
        r = np.asarray(ranges, np.float64).ravel()
    except (TypeError, ValueError):
        raise ValueError("ranges must be a sequence of numbers") from None
    picked = r[nearest_rays(r.size, angle_min, angle_increment, layout.beam_angles)]
    with np.errstate(invalid="ignore"):
        too_close = (picked < range_min) | (picked == -np.inf)
        no_return = np.isnan(picked) | (picked > range_max)  # +inf is > range_max
        if zero_is_no_return:
            no_return |= picked == 0.0
    out = np.where(no_return, layout.max_range, np.where(too_close, layout.min_range, picked))
    return np.clip(out, layout.min_range, layout.max_range).astype(np.float32)


def goal_features(goal_xy_robot: ArrayLike) -> tuple[float, float]:
    """(distance m, heading error rad in [-pi, pi]) of a goal (2,) given in the robot frame (x forward, y
    left), as the simulator computes them from the world-frame goal and pose."""
    try:
        g = np.asarray(goal_xy_robot, np.float64).ravel()
    except (TypeError, ValueError):
        raise ValueError(f"goal_xy_robot must be two numbers (got {goal_xy_robot!r})") from None
    if g.size < 2 or not np.all(np.isfinite(g[:2])):
        raise ValueError(f"goal_xy_robot must be two finite numbers (got {g.tolist()})")
    x, y = float(g[0]), float(g[1])
    return float(np.hypot(x, y)), float(np.arctan2(y, x))


def scan_to_observation(
    ranges: ArrayLike,
    angle_min: float,
    angle_increment: float,
    range_min: float,
    range_max: float,
    goal_xy_robot: ArrayLike,
    v: float,
    w: float,
    layout: ObservationSpec = DEFAULT_OBSERVATION,
    zero_is_no_return: bool = True,
) -> np.ndarray:
    """The (beams + 4,) float32 observation of the simulator from a LaserScan's fields.

    ranges (R,) m as published (inf / nan allowed); angle_min, angle_increment rad (ray k at
    angle_min + k * angle_increment from the heading, counter-clockwise); range_min, range_max m of the
    sensor; goal_xy_robot (2,) m, the goal in the robot frame; v m/s, w rad/s the current command (the
    simulator observes the command it applied last step). ``layout``: the export's observation spec
    (``policy.spec.observation``; default: the standard 24-beam layout). ``zero_is_no_return``: a reading of
    exactly 0 is the LDS-01's "no return" (default) rather than "too close" (see the module doc).
    """
    beams = beam_ranges(ranges, angle_min, angle_increment, range_min, range_max, layout, zero_is_no_return)
    dist, heading = goal_features(goal_xy_robot)
    extra = np.array([dist, heading, _finite("v", v), _finite("w", w)], np.float32)
    return np.concatenate([beams / np.float32(layout.range_scale), extra]).astype(np.float32)


__all__ = ["DEFAULT_OBSERVATION", "beam_ranges", "goal_features", "nearest_rays", "scan_to_observation"]
