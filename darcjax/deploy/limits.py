"""The simulator's command limits after the action mapping, as a stateful helper for a real control loop.

darcjax.env.robot applies, every control step: the wheel envelope (|v| + |w| L / 2 <= r * max wheel speed;
outside it v and w shrink by one factor, keeping the curvature), then the acceleration limit (each of v and w
moves at most a * control_dt from the previous command), then back into the envelope without leaving the
acceleration limit (|v| gives way first, then |w|). The policy was trained on commands that went through all
three, so a deployment that wants the simulator's dynamics passes each mapped command through
:class:`CommandLimiter`, once per control period of ``limits.control_dt`` s.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from darcjax.deploy.spec import LimitsSpec


def wheel_envelope(command: ArrayLike, limits: LimitsSpec) -> np.ndarray:
    """(v, w) (2,) scaled into the wheel-speed envelope; float32 like the simulator."""
    c = np.asarray(command, np.float32)
    limit = np.float32(limits.wheel_radius * limits.max_wheel_speed)
    demand = np.abs(c[0]) + np.abs(c[1]) * np.float32(0.5 * limits.wheel_separation)
    scale = np.minimum(np.float32(1.0), limit / np.maximum(demand, np.float32(1e-9)))
    return (c * scale).astype(np.float32)


def _accel_step(limits: LimitsSpec) -> np.ndarray:
    """(2,) float32: the most v (m/s) and w (rad/s) may change in one control period."""
    return np.array(
        [limits.linear_acceleration * limits.control_dt, limits.angular_acceleration * limits.control_dt],
        np.float32,
    )


def acceleration_limit(command: ArrayLike, previous: ArrayLike, limits: LimitsSpec) -> np.ndarray:
    """(v, w) (2,) clipped to within the acceleration limits times control_dt of ``previous`` (2,)."""
    step = _accel_step(limits)
    prev = np.asarray(previous, np.float32)
    return np.clip(np.asarray(command, np.float32), prev - step, prev + step).astype(np.float32)


def fit_envelope(command: ArrayLike, previous: ArrayLike, limits: LimitsSpec) -> np.ndarray:
    """(v, w) (2,) inside the acceleration box around ``previous`` moved into the wheel envelope without
    leaving the box: |v| gives way first, then |w| (``darcjax.env.robot.fit_envelope``); float32."""
    c, prev = np.asarray(command, np.float32), np.asarray(previous, np.float32)
    limit = np.float32(limits.wheel_radius * limits.max_wheel_speed)
    half = np.float32(0.5 * limits.wheel_separation)
    step = _accel_step(limits)
    nearest0 = np.abs(np.clip(np.float32(0.0), prev - step, prev + step))
    v = np.sign(c[0]) * np.maximum(np.minimum(np.abs(c[0]), limit - half * np.abs(c[1])), nearest0[0])
    w = np.sign(c[1]) * np.maximum(np.minimum(np.abs(c[1]), (limit - np.abs(v)) / half), nearest0[1])
    return np.array([v, w], np.float32)


def _command(x: ArrayLike, name: str) -> np.ndarray:
    """(2,) float32 of ``x``; ValueError naming ``name`` unless it is two numbers."""
    try:
        c = np.asarray(x, np.float32).ravel()
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be two numbers (v m/s, w rad/s), got {x!r}") from None
    if c.size != 2:
        raise ValueError(f"{name} must be two numbers (v m/s, w rad/s), got {c.size}")
    return c


class CommandLimiter:
    """Applies the wheel envelope and the acceleration limit like the simulator, remembering the last command.

    ``limiter(command)`` takes the mapped (v m/s, w rad/s) and returns the limited one, which becomes the
    previous command of the next call. Start (and :meth:`reset` at each new goal) from rest, as the simulator
    starts each episode from (0, 0).

    A command with a NaN or infinite component is taken as a request to stop: the output brakes toward
    (0, 0) within the acceleration limit, so it is always finite, and the next finite command is limited
    from there as usual. ``non_finite`` counts such commands (a caller may report them).
    """

    def __init__(self, limits: LimitsSpec, previous: ArrayLike = (0.0, 0.0)) -> None:
        self.limits = limits
        self.non_finite = 0
        self.reset(previous)

    def reset(self, previous: ArrayLike = (0.0, 0.0)) -> None:
        """Start again from ``previous`` (2,) (v m/s, w rad/s), default rest; ValueError unless finite."""
        prev = _command(previous, "previous")
        if not np.all(np.isfinite(prev)):
            raise ValueError(f"previous must be finite, got {prev.tolist()}")
        self.previous = prev.copy()

    def __call__(self, command: ArrayLike) -> np.ndarray:
        """(2,) float32 (v m/s, w rad/s) to send; always finite."""
        c = _command(command, "command")
        if not np.all(np.isfinite(c)):
            self.non_finite += 1
            c = np.zeros(2, np.float32)
        # The simulator's chain (darcjax.env.robot.command): envelope, acceleration limit, fit to the envelope.
        limited = acceleration_limit(wheel_envelope(c, self.limits), self.previous, self.limits)
        out = fit_envelope(limited, self.previous, self.limits)
        self.previous = out
        return out.copy()


__all__ = ["CommandLimiter", "acceleration_limit", "fit_envelope", "wheel_envelope"]
