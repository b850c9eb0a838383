"""TurtleBot3 profiles and the action -> wheel command chain.

The chain, applied every control step (all in float32, jit/vmap-safe):

1. ``action_to_command``: policy output in [-1, 1]^2 -> (v, w); v in [0, v_max] m/s (forward only), w in
   [-w_max, w_max] rad/s, or a fixed v when ``env.fixed_linear_velocity`` is set.
2. ``wheel_envelope``: a differential drive with wheel speeds bounded by ``v_max / r`` can only reach
   ``|v| + |w| L / 2 <= v_max``; commands outside are scaled down by one factor, which keeps the curvature
   ``w / v`` (the path the policy asked for) and slows down along it.
3. ``acceleration_limit``: each of v and w moves at most ``a * control_dt`` from the previous command.
4. ``fit_envelope``: clipping v and w separately can leave the envelope (speeding up while a turn unwinds);
   the wheels' bound is hard, so the command is brought back into it without leaving the acceleration limit:
   first |v| gives way, then |w| (the turn is kept over the speed). The previous command satisfies both
   limits, so such a command always exists.

``command`` takes an optional per-episode ``scale`` (2,) = (wheel-speed factor, acceleration factor) of a robot
that differs from its nominal profile (``env.wheel_speed_scale``, ``env.acceleration_scale``): steps 2-4
multiply the envelope's ``max_wheel_speed`` and both accelerations by them; step 1 keeps the nominal range,
as the exported policy's mapping does. Without it the chain is the nominal one, computed as before.

Numbers are platform.md's (ROBOTIS e-manual); the hull radius is Nav2's ``robot_radius``.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from darcjax.config import EnvConfig


@dataclass(frozen=True)
class RobotProfile:
    """Physical constants of one TurtleBot3 model (SI units)."""

    name: str
    max_linear_velocity: float
    """m/s; also ``wheel_radius * max wheel speed``."""
    max_angular_velocity: float
    """rad/s, the firmware limit."""
    wheel_radius: float
    wheel_separation: float
    """L, metres between the wheels."""
    radius: float
    """Hull radius in metres (the physics sphere)."""
    mass: float
    """kg."""

    @property
    def max_wheel_speed(self) -> float:
        """rad/s of each wheel: ``v_max / r``."""
        return self.max_linear_velocity / self.wheel_radius

    @property
    def yaw_inertia(self) -> float:
        """kg m^2 about the vertical axis (solid sphere of the hull radius)."""
        return 0.4 * self.mass * self.radius**2


PROFILES: dict[str, RobotProfile] = {
    "burger": RobotProfile("burger", 0.22, 2.84, 0.033, 0.160, 0.10, 1.0),
    "waffle": RobotProfile("waffle", 0.26, 1.82, 0.033, 0.287, 0.15, 1.8),
}


def profile(name: str) -> RobotProfile:
    """The profile called ``name`` ('burger' or 'waffle')."""
    if name not in PROFILES:
        raise ValueError(f"unknown robot {name!r}; allowed: {', '.join(PROFILES)}")
    return PROFILES[name]


def angular_range(robot: RobotProfile, env: EnvConfig) -> float:
    """w_max of the action mapping in rad/s: ``env.max_angular_velocity`` or the robot's own limit."""
    return robot.max_angular_velocity if env.max_angular_velocity is None else env.max_angular_velocity


def action_to_command(
    action: jax.Array, v_max: float, w_max: float, fixed_v: float | None = None
) -> jax.Array:
    """Map a raw action (..., 2) in [-1, 1] (clipped first) to (v m/s in [0, v_max], w rad/s in
    [-w_max, w_max]) (..., 2)."""
    a = jnp.clip(jnp.asarray(action, jnp.float32), -1.0, 1.0)
    v = 0.5 * (a[..., 0] + 1.0) * v_max if fixed_v is None else jnp.full_like(a[..., 0], fixed_v)
    return jnp.stack([v, a[..., 1] * w_max], axis=-1).astype(jnp.float32)


def _speed_limit(robot: RobotProfile, speed_scale: jax.Array | float | None) -> jax.Array | float:
    """``r * max_wheel_speed`` in m/s, times ``speed_scale`` (None: the nominal value)."""
    limit = robot.wheel_radius * robot.max_wheel_speed
    return limit if speed_scale is None else limit * jnp.asarray(speed_scale, jnp.float32)


def wheel_envelope(
    command: jax.Array, robot: RobotProfile, speed_scale: jax.Array | float | None = None
) -> jax.Array:
    """Scale (v, w) (..., 2) into ``|v| + |w| L/2 <= r * max_wheel_speed * speed_scale``, keeping the
    curvature w / v. ``speed_scale`` () or (...,): the wheels' factor (None: nominal)."""
    limit = _speed_limit(robot, speed_scale)
    demand = jnp.abs(command[..., 0]) + jnp.abs(command[..., 1]) * (0.5 * robot.wheel_separation)
    scale = jnp.minimum(1.0, limit / jnp.maximum(demand, 1e-9))
    return command * scale[..., None]


def _accel_step(
    linear_accel: float, angular_accel: float, dt: float, accel_scale: jax.Array | float | None = None
) -> jax.Array:
    """(..., 2) the most v (m/s) and w (rad/s) may change in one control period of ``dt`` s, the accelerations
    times ``accel_scale`` () or (...,) (None: nominal)."""
    step = jnp.array([linear_accel * dt, angular_accel * dt], jnp.float32)
    return step if accel_scale is None else step * jnp.asarray(accel_scale, jnp.float32)[..., None]


def acceleration_limit(
    command: jax.Array,
    previous: jax.Array,
    linear_accel: float,
    angular_accel: float,
    dt: float,
    accel_scale: jax.Array | float | None = None,
) -> jax.Array:
    """Clip (v, w) (..., 2) to within (linear_accel, angular_accel) * accel_scale * dt of ``previous``
    (..., 2)."""
    step = _accel_step(linear_accel, angular_accel, dt, accel_scale)
    return jnp.clip(command, previous - step, previous + step)


def fit_envelope(
    command: jax.Array,
    previous: jax.Array,
    robot: RobotProfile,
    linear_accel: float,
    angular_accel: float,
    dt: float,
    speed_scale: jax.Array | float | None = None,
    accel_scale: jax.Array | float | None = None,
) -> jax.Array:
    """(v, w) (..., 2) inside the acceleration box around ``previous`` (..., 2) moved into the wheel envelope
    without leaving that box: |v| shrinks toward the box's value nearest zero until ``|v| + |w| L/2`` fits,
    then, if it still does not, |w| does. Unchanged where the command already fits. ``speed_scale`` and
    ``accel_scale`` () or (...,): factors of the envelope and of the box (None: nominal)."""
    limit = _speed_limit(robot, speed_scale)
    half = 0.5 * robot.wheel_separation
    step = _accel_step(linear_accel, angular_accel, dt, accel_scale)
    nearest0 = jnp.abs(jnp.clip(0.0, previous - step, previous + step))  # smallest |x| the box allows
    v, w = command[..., 0], command[..., 1]
    v = jnp.sign(v) * jnp.maximum(jnp.minimum(jnp.abs(v), limit - half * jnp.abs(w)), nearest0[..., 0])
    w = jnp.sign(w) * jnp.maximum(jnp.minimum(jnp.abs(w), (limit - jnp.abs(v)) / half), nearest0[..., 1])
    return jnp.stack([v, w], axis=-1)


def command(
    action: jax.Array,
    previous: jax.Array,
    robot: RobotProfile,
    env: EnvConfig,
    scale: jax.Array | None = None,
) -> jax.Array:
    """The whole chain: action (..., 2) in [-1, 1] and the previous command (..., 2) -> the command (v, w)
    (..., 2). ``scale`` (..., 2): this episode's (wheel-speed factor, acceleration factor); None: the
    nominal robot (the chain then computes exactly what it did before the factors existed)."""
    target = action_to_command(
        action, robot.max_linear_velocity, angular_range(robot, env), env.fixed_linear_velocity
    )
    speed, accel_s = (None, None) if scale is None else (scale[..., 0], scale[..., 1])
    target = wheel_envelope(target, robot, speed)
    accel = (env.linear_acceleration, env.angular_acceleration, env.control_dt)
    limited = acceleration_limit(target, previous, *accel, accel_s)
    return fit_envelope(limited, previous, robot, *accel, speed, accel_s)


def wheel_speeds(command: jax.Array, robot: RobotProfile) -> jax.Array:
    """(w_left, w_right) (..., 2) rad/s of the wheels for (v, w) (..., 2): inverse of v = r (wR + wL)/2,
    w = r (wR - wL)/L."""
    half = 0.5 * robot.wheel_separation * command[..., 1]
    return jnp.stack([command[..., 0] - half, command[..., 0] + half], axis=-1) / robot.wheel_radius


__all__ = [
    "PROFILES",
    "RobotProfile",
    "acceleration_limit",
    "action_to_command",
    "angular_range",
    "command",
    "fit_envelope",
    "profile",
    "wheel_envelope",
    "wheel_speeds",
]
