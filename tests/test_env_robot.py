"""Action mapping, wheel envelope and acceleration limits against hand-computed numbers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from darcjax.config import EnvConfig
from darcjax.env import robot as rb

WAFFLE, BURGER = rb.PROFILES["waffle"], rb.PROFILES["burger"]


def test_profiles_match_platform_numbers():
    assert (WAFFLE.max_linear_velocity, WAFFLE.max_angular_velocity) == (0.26, 1.82)
    assert (BURGER.max_linear_velocity, BURGER.max_angular_velocity) == (0.22, 2.84)
    assert (WAFFLE.wheel_separation, BURGER.wheel_separation) == (0.287, 0.160)
    assert WAFFLE.wheel_radius == BURGER.wheel_radius == 0.033
    assert (WAFFLE.radius, BURGER.radius) == (0.15, 0.10)
    # r * wheel_speed_max = v_max
    assert WAFFLE.wheel_radius * WAFFLE.max_wheel_speed == pytest.approx(0.26)


def test_action_mapping_forward_only():
    cmd = rb.action_to_command(jnp.array([-1.0, 0.0]), 0.26, 1.82)
    np.testing.assert_allclose(cmd, [0.0, 0.0], atol=1e-7)
    np.testing.assert_allclose(
        rb.action_to_command(jnp.array([1.0, -1.0]), 0.26, 1.82), [0.26, -1.82], rtol=1e-6
    )
    np.testing.assert_allclose(
        rb.action_to_command(jnp.array([0.0, 0.5]), 0.26, 1.82), [0.13, 0.91], rtol=1e-6
    )
    # out-of-range actions are clipped, not extrapolated
    np.testing.assert_allclose(
        rb.action_to_command(jnp.array([3.0, -7.0]), 0.26, 1.82), [0.26, -1.82], rtol=1e-6
    )
    # fixed linear velocity ignores the first action
    np.testing.assert_allclose(
        rb.action_to_command(jnp.array([-1.0, 0.0]), 0.26, 1.82, 0.2), [0.2, 0.0], rtol=1e-6
    )


@pytest.mark.parametrize(
    ("prof", "cmd", "expected"),
    [
        # waffle, full forward + full left: demand 0.26 + 1.82 * 0.1435 = 0.52117; scale 0.26 / 0.52117
        (WAFFLE, (0.26, 1.82), (0.12970816, 0.90795709)),
        # waffle, spin in place: 1.82 * 0.1435 = 0.26117 > 0.26; w = 0.26 / 0.1435 = 1.8118467
        (WAFFLE, (0.0, 1.82), (0.0, 1.8118467)),
        # waffle inside: 0.13 + 0.364 * 0.1435 = 0.182234 < 0.26, unchanged
        (WAFFLE, (0.13, 0.364), (0.13, 0.364)),
        # burger, full forward + full right: 0.22 + 2.84 * 0.08 = 0.4472; scale 0.22 / 0.4472 = 0.49194991
        (BURGER, (0.22, -2.84), (0.10822898, -1.39713775)),
        # burger spin: w = 0.22 / 0.08 = 2.75
        (BURGER, (0.0, 2.84), (0.0, 2.75)),
    ],
)
def test_wheel_envelope_hand_numbers(prof, cmd, expected):
    out = np.asarray(rb.wheel_envelope(jnp.array(cmd, jnp.float32), prof))
    np.testing.assert_allclose(out, expected, rtol=1e-5, atol=1e-7)
    # the wheels really are within their limit, and curvature is kept
    wl, wr = np.asarray(rb.wheel_speeds(jnp.asarray(out), prof))
    assert max(abs(wl), abs(wr)) <= prof.max_wheel_speed * (1 + 1e-5)
    if cmd[0]:
        assert out[1] / out[0] == pytest.approx(cmd[1] / cmd[0], rel=1e-5)


def test_acceleration_limits_hand_numbers():
    # dv <= 2.5 * 0.1 = 0.25 m/s, dw <= 3.2 * 0.1 = 0.32 rad/s per step
    out = rb.acceleration_limit(jnp.array([0.26, 1.0]), jnp.array([0.0, 0.0]), 2.5, 3.2, 0.1)
    np.testing.assert_allclose(out, [0.25, 0.32], rtol=1e-6)
    out = rb.acceleration_limit(jnp.array([0.0, -1.0]), jnp.array([0.26, 1.0]), 2.5, 3.2, 0.1)
    np.testing.assert_allclose(out, [0.01, 0.68], rtol=1e-5)
    out = rb.acceleration_limit(jnp.array([0.1, 0.1]), jnp.array([0.12, 0.0]), 2.5, 3.2, 0.1)
    np.testing.assert_allclose(out, [0.1, 0.1], rtol=1e-6)


def test_full_chain_waffle_and_burger():
    env = EnvConfig()
    # waffle from rest, full forward + full left: envelope (0.1297, 0.9080) then accel (0.1297, 0.32)
    out = rb.command(jnp.array([1.0, 1.0]), jnp.zeros(2), WAFFLE, env)
    np.testing.assert_allclose(out, [0.12970816, 0.32], rtol=1e-5)
    # burger moving at (0.22, 0) asked to spin right: envelope (0, -2.75), accel (0.22 - 0.25 -> 0, -0.32)
    out = rb.command(jnp.array([-1.0, -1.0]), jnp.array([0.22, 0.0]), BURGER, env)
    np.testing.assert_allclose(out, [0.0, -0.32], atol=1e-6)
    # the angular range override: w_max = 0.6
    narrow = EnvConfig(max_angular_velocity=0.6, angular_acceleration=100.0)
    out = rb.command(jnp.array([0.0, 1.0]), jnp.array([0.13, 0.0]), WAFFLE, narrow)
    np.testing.assert_allclose(out, [0.13, 0.6], rtol=1e-5)
    # fixed linear velocity
    fixed = EnvConfig(fixed_linear_velocity=0.2)
    out = rb.command(jnp.array([-1.0, 0.0]), jnp.array([0.2, 0.0]), WAFFLE, fixed)
    np.testing.assert_allclose(out, [0.2, 0.0], rtol=1e-6)


def test_the_executed_command_is_fitted_into_the_envelope_within_the_acceleration_limit():
    # waffle turning at (0.13, 0.9) (demand 0.13 + 0.9 * 0.1435 = 0.259 <= 0.26), then full forward, straight:
    # the acceleration limit gives (0.26, 0.9 - 0.32 = 0.58), demand 0.34323 > 0.26; v gives way to
    # 0.26 - 0.58 * 0.1435 = 0.17677 and the turn is kept.
    out = np.asarray(rb.command(jnp.array([1.0, 0.0]), jnp.array([0.13, 0.9]), WAFFLE, EnvConfig()))
    np.testing.assert_allclose(out, [0.26 - 0.58 * 0.1435, 0.58], rtol=1e-5)
    # v cannot give way enough (linear step 0.02): from (0.24, 0.1) full forward and left, the envelope
    # target (0.1297, 0.9080) is limited to (0.22, 0.42), demand 0.28027; v stops at its bound 0.22, then
    # w gives way to (0.26 - 0.22) / 0.1435 = 0.27875.
    slow = EnvConfig(linear_acceleration=0.2)
    out = np.asarray(rb.command(jnp.array([1.0, 1.0]), jnp.array([0.24, 0.1]), WAFFLE, slow))
    np.testing.assert_allclose(out, [0.22, 0.04 / 0.1435], rtol=1e-5)


def test_the_command_chain_keeps_both_limits_from_any_feasible_previous_command():
    rng = np.random.default_rng(5)
    for prof, cfg in ((WAFFLE, EnvConfig()), (BURGER, EnvConfig(linear_acceleration=0.3))):
        actions = jnp.asarray(rng.uniform(-1, 1, (4096, 2)), jnp.float32)
        prev = rb.command(
            jnp.asarray(rng.uniform(-1, 1, (4096, 2)), jnp.float32), jnp.zeros((4096, 2)), prof, cfg
        )
        for _ in range(3):  # a few steps of random commands from feasible states
            out = rb.command(actions, prev, prof, cfg)
            wheels = np.abs(np.asarray(rb.wheel_speeds(out, prof)))
            assert wheels.max() <= prof.max_wheel_speed * (1 + 1e-5)
            step = np.array([cfg.linear_acceleration, cfg.angular_acceleration]) * cfg.control_dt
            assert (np.abs(np.asarray(out - prev)) <= step * (1 + 1e-5) + 1e-7).all()
            prev, actions = out, jnp.asarray(rng.uniform(-1, 1, (4096, 2)), jnp.float32)


def test_command_chain_takes_a_batch_like_a_vmap():
    prof = WAFFLE
    cfg = EnvConfig()
    rng = np.random.default_rng(3)
    actions = jnp.asarray(rng.uniform(-1.2, 1.2, (64, 2)), jnp.float32)
    prev = jnp.asarray(rng.uniform(-0.2, 0.2, (64, 2)), jnp.float32)
    batched = rb.command(actions, prev, prof, cfg)
    rowwise = jax.vmap(lambda a, p: rb.command(a, p, prof, cfg))(actions, prev)
    assert batched.shape == (64, 2)
    np.testing.assert_allclose(batched, rowwise, atol=1e-7)
    wheels = rb.wheel_speeds(batched, prof)
    np.testing.assert_allclose(wheels, jax.vmap(lambda c: rb.wheel_speeds(c, prof))(batched), atol=1e-6)
    fixed = rb.action_to_command(actions, 0.26, 1.0, fixed_v=0.15)
    np.testing.assert_allclose(fixed[:, 0], 0.15)
