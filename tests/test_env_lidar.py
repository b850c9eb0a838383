"""Lidar beams against hand geometry (noise off), beam angles, noise, and the exact clearance."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from mujoco import mjx

from darcjax.env import lidar, make


@pytest.fixture(scope="module")
def open_env():
    return make("open", lidar_noise=0.0, start_variants=2, goal_candidates=4)


@pytest.fixture(scope="module")
def corridor3():
    return make("corridor_3m", lidar_noise=0.0, lidar_beams=3, start_variants=2, goal_candidates=4)


def _room_ranges(x, y, yaw, angles, half=10.0, lo=0.12, hi=3.5):
    """Hand ray casting inside the axis-aligned square room |x|, |y| <= half."""
    out = []
    for a in angles:
        c, s = math.cos(yaw + a), math.sin(yaw + a)
        t = math.inf
        if c > 1e-12:
            t = min(t, (half - x) / c)
        if c < -1e-12:
            t = min(t, (-half - x) / c)
        if s > 1e-12:
            t = min(t, (half - y) / s)
        if s < -1e-12:
            t = min(t, (-half - y) / s)
        out.append(min(max(t, lo), hi))
    return np.array(out)


def _scan(env, pose, data=None):
    data = env.data0 if data is None else data
    data = mjx.kinematics(env.model, data.replace(qpos=jnp.asarray(pose, jnp.float32)))
    return np.asarray(jax.jit(env.scan)(data, jnp.asarray(pose, jnp.float32)))


def test_beam_angles():
    a = lidar.beam_angles(24, math.pi)
    assert a.shape == (24,)
    np.testing.assert_allclose(a[[0, 23]], [-math.pi / 2, math.pi / 2], rtol=1e-6)
    np.testing.assert_allclose(np.diff(a), math.pi / 23, rtol=1e-5)
    np.testing.assert_allclose(lidar.beam_angles(3, math.pi), [-math.pi / 2, 0, math.pi / 2], atol=1e-7)


@pytest.mark.parametrize("pose", [(8.5, -9.0, 0.0), (-9.2, 9.5, 2.0), (0.0, 0.0, 0.7), (9.0, 9.0, -2.5)])
def test_beams_read_wall_distances(open_env, pose):
    got = _scan(open_env, pose)
    want = _room_ranges(*pose, open_env.beam_angles)
    np.testing.assert_allclose(got, want, atol=1e-4)


def test_beams_toward_a_known_wall(open_env):
    # 1.0 m from the wall y = -10 facing it: the middle beams straddle the normal at +-pi/46
    got = _scan(open_env, (0.0, -9.0, -math.pi / 2))
    assert got[11] == pytest.approx(1.0 / math.cos(math.pi / 46), abs=1e-4)
    assert got[12] == pytest.approx(1.0 / math.cos(math.pi / 46), abs=1e-4)
    # the side beams run parallel to that wall and see nothing within range
    assert got[0] == pytest.approx(3.5) and got[23] == pytest.approx(3.5)


def test_beams_hit_disc_and_rotated_box(corridor3):
    # Disc(2.5, 0.55, r=0.25) ahead; walls at y = +-1.5 to the sides
    got = _scan(corridor3, (1.0, 0.55, 0.0))
    # right beam to y = -1.5: 2.05; ahead to the disc: 2.5 - 0.25 - 1.0 = 1.25; left to y = 1.5: 0.95
    np.testing.assert_allclose(got, [2.05, 1.25, 0.95], atol=1e-4)
    # Box(4.6, -0.75, 0.3, 0.3, yaw 0.4) below, looking straight down its centre line
    got = _scan(corridor3, (4.6, 0.5, -math.pi / 2))
    t = min(0.3 / abs(math.sin(0.4)), 0.3 / abs(math.cos(0.4)))
    assert got[1] == pytest.approx(0.5 - (-0.75 + t), abs=1e-4)


def test_beams_ignore_the_robot_and_clip_to_min_range(open_env):
    # the ray origin is inside the robot's own hull sphere: without bodyexclude every beam would read ~0.15
    got = _scan(open_env, (9.95, 0.0, 0.0))
    mid = got[11:13]
    np.testing.assert_allclose(mid, 0.12, atol=1e-6)  # 0.05 m to the wall, clipped up to 0.12
    assert got[0] > 3.0


def test_noise_statistics_and_clipping():
    r = jnp.full((20000,), 2.0)
    noisy = np.asarray(lidar.add_noise(r, jax.random.key(0), 0.01, 0.12, 3.5))
    assert noisy.std() == pytest.approx(0.01, rel=0.05) and noisy.mean() == pytest.approx(2.0, abs=1e-3)
    edge = np.asarray(lidar.add_noise(jnp.full((1000,), 3.5), jax.random.key(1), 0.1, 0.12, 3.5))
    assert edge.max() <= 3.5 and edge.min() < 3.5
    np.testing.assert_array_equal(lidar.add_noise(r, jax.random.key(0), 0.0, 0.12, 3.5), r)


def test_clearance_exact(corridor3):
    env = corridor3
    obstacles = env.bank.obstacles[0]
    c = jax.jit(env.clearance)
    # beside the disc: 0.95 to the wall y = 1.5 beats 1.25 to the disc
    assert float(c(jnp.array([1.0, 0.55]), obstacles)) == pytest.approx(0.95, abs=1e-5)
    # below the disc centre: 0.55 - 0.25
    assert float(c(jnp.array([2.5, 0.0]), obstacles)) == pytest.approx(0.30, abs=1e-5)
    # 0.1 m out from the rotated box's corner along its diagonal
    yaw = 0.4
    rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    corner = np.array([4.6, -0.75]) + rot @ np.array([0.3, 0.3])
    p = corner + 0.1 * rot @ np.array([1.0, 1.0]) / math.sqrt(2)
    assert float(c(jnp.asarray(p, jnp.float32), obstacles)) == pytest.approx(0.1, abs=1e-5)
    # inside the disc: negative
    assert float(c(jnp.array([2.5, 0.55]), obstacles)) == pytest.approx(-0.25, abs=1e-5)
