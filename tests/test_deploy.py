"""The torch-only runtime: import isolation, real scans -> the simulator's observation, command limits, the
ROS 2 example's logic."""

import importlib.util
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import torch
from mujoco import mjx

from darcjax import env as envlib
from darcjax.algo import make_agent
from darcjax.config import Config
from darcjax.deploy import (
    DEFAULT_OBSERVATION,
    ExportError,
    load_policy,
    scan_to_observation,
    shipped,
)
from darcjax.deploy.observation import nearest_rays
from darcjax.env import lidar
from darcjax.env import robot as robot_lib
from darcjax.export import export_agent

ROOT = Path(__file__).parent.parent
POSES = [
    (0.0, 0.0, 0.0),
    (3.5, -0.2, 0.7),
    (-5.5, 0.1, 2.9),
    (9.0, 0.5, -2.0),
    (1.0, 1.0, -1.2),
    (-9.5, -0.9, 1.6),
]
GOAL = np.array([8.0, -0.3], np.float32)
COMMAND = np.array([0.13, -0.4], np.float32)


def test_import_needs_no_jax_flax_mujoco():
    code = (
        "import sys, darcjax.deploy, darcjax.deploy.policy, darcjax.deploy.observation, darcjax.deploy.limits\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
        "('jax', 'jaxlib', 'flax', 'mujoco', 'optax', 'orbax', 'chex', 'darcjax.env'))\n"
        "bad += sorted(m for m in sys.modules if m.startswith('darcjax.') and not m.startswith('darcjax.deploy'))\n"
        "print(bad); sys.exit(1 if bad else 0)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.fixture(scope="module")
def env():
    return envlib.make("corridor_3m", lidar_noise=0.0, start_variants=2, goal_candidates=4)


def _data_at(env, pose):
    b = env.bank
    d = env.data0.replace(
        qpos=jnp.asarray(pose, jnp.float32), mocap_pos=b.mocap_pos[0], mocap_quat=b.mocap_quat[0]
    )
    return mjx.kinematics(env.model, d)


@pytest.fixture(scope="module")
def render(env):
    """render(pose, angles) -> ranges (len(angles),) m, the simulator's own rays (clipped to [0.12, 3.5])."""
    c = env.config
    fn = jax.jit(
        lambda pose, angles: lidar.scan(
            env.model,
            _data_at(env, pose),
            pose,
            angles,
            env.robot.radius,
            env.robot_body,
            0.12,
            c.lidar_max_range,
        )
    )
    return lambda pose, angles: np.asarray(
        fn(jnp.asarray(pose, jnp.float32), jnp.asarray(angles, jnp.float32))
    )


def _robot_goal(pose):
    dx, dy = GOAL - np.asarray(pose[:2])
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([c * dx + s * dy, -s * dx + c * dy])


def _env_obs(env, ranges, pose):
    return np.asarray(env.observe(jnp.asarray(ranges), jnp.asarray(pose, jnp.float32), GOAL, COMMAND))


def _as_driver(ranges):
    """What a ROS driver publishes for the simulator's readings: inf where nothing was hit (max range)."""
    return np.where(ranges >= 3.5, np.inf, ranges)


def test_default_layout_is_the_simulators(env):
    np.testing.assert_array_equal(np.array(DEFAULT_OBSERVATION.beam_angles, np.float32), env.beam_angles)
    assert (DEFAULT_OBSERVATION.min_range, DEFAULT_OBSERVATION.max_range) == (0.12, 3.5)


@pytest.mark.parametrize("pose", POSES)
def test_scan_whose_rays_hit_the_beams_gives_the_env_observation(env, render, pose):
    # 368 rays over 360 degrees, one every pi/184: beam i (-pi/2 + i pi/23) is exactly ray 92 + 8 i.
    n = 368
    angles = -np.pi + np.arange(n) * (2 * np.pi / n)
    raw = _as_driver(render(pose, angles))
    obs = scan_to_observation(raw, -np.pi, 2 * np.pi / n, 0.12, 3.5, _robot_goal(pose), *COMMAND)
    want = _env_obs(env, env.scan(_data_at(env, pose), jnp.asarray(pose, jnp.float32)), pose)
    assert obs.shape == (28,) and obs.dtype == np.float32
    np.testing.assert_allclose(obs, want, atol=2e-6, rtol=0)
    assert np.isinf(raw).any()  # the scan did exercise the no-return path


@pytest.mark.parametrize("pose", POSES)
def test_lds01_scan_gives_the_env_observation_at_the_nearest_rays(env, render, pose):
    # LDS-01: 360 rays, angle_min 0, one degree apart; beam angles at negative angles wrap to 180-360 deg.
    n, inc = 360, 2 * np.pi / 360
    rays = np.arange(n) * inc
    raw = _as_driver(render(pose, rays))
    obs = scan_to_observation(raw, 0.0, inc, 0.12, 3.5, _robot_goal(pose), *COMMAND)
    idx = nearest_rays(n, 0.0, inc, DEFAULT_OBSERVATION.beam_angles)
    assert idx[0] == 270 and idx[-1] == 90  # -90 and +90 degrees
    gap = np.abs((rays[idx] - env.beam_angles + np.pi) % (2 * np.pi) - np.pi)
    assert gap.max() <= inc / 2 + 1e-9
    want = _env_obs(env, render(pose, rays[idx]), pose)  # a 24-beam render at exactly the chosen rays
    np.testing.assert_allclose(obs, want, atol=2e-6, rtol=0)


def test_inf_nan_and_out_of_range_readings(env, render):
    pose = POSES[1]
    n = 368
    angles = -np.pi + np.arange(n) * (2 * np.pi / n)
    clean = render(pose, angles)
    beam_ray = 92 + 8 * np.arange(24)
    raw = clean.copy()
    cases = {  # beam -> (reading, expected simulator range in m)
        0: (np.inf, 3.5),  # no return
        1: (np.nan, 3.5),  # invalid: treated as no return
        2: (-np.inf, 0.12),  # too close (REP 117)
        3: (0.05, 0.12),  # below the sensor's range_min: the simulator's lower clip
        4: (7.0, 3.5),  # above the sensor's range_max: no return
        5: (0.115, 0.12),  # valid for this sensor (range_min 0.1) but below the simulator's clip
        6: (3.7, 3.5),  # valid for this sensor (range_max 4.0) but beyond the simulator's range
        7: (1.234, 1.234),
        8: (0.0, 3.5),  # the LDS-01 driver's "no return": read as the simulator's dropped beam
    }
    for beam, (reading, _) in cases.items():
        raw[beam_ray[beam]] = reading
    obs = scan_to_observation(raw, -np.pi, 2 * np.pi / n, 0.1, 4.0, _robot_goal(pose), *COMMAND)
    for beam, (_, want) in cases.items():
        assert obs[beam] == pytest.approx(want / 3.5, abs=1e-7), beam
    # The other beams are the simulator's own readings, and the simulator's readings are in the same range.
    rest = np.setdiff1d(np.arange(24), list(cases))
    want = _env_obs(env, env.scan(_data_at(env, pose), jnp.asarray(pose, jnp.float32)), pose)
    np.testing.assert_allclose(obs[rest], want[rest], atol=2e-6)
    assert np.all((obs[:24] >= 0.12 / 3.5 - 1e-7) & (obs[:24] <= 1.0))
    # A driver whose 0 means "too close": the lower clip, like -inf.
    too_close = scan_to_observation(
        raw, -np.pi, 2 * np.pi / n, 0.1, 4.0, _robot_goal(pose), *COMMAND, zero_is_no_return=False
    )
    assert too_close[8] == pytest.approx(0.12 / 3.5, abs=1e-7)
    np.testing.assert_array_equal(np.delete(too_close, 8), np.delete(obs, 8))


def test_goal_features_match_the_env(env):
    rng = np.random.default_rng(0)
    for _ in range(50):
        pose = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi)], np.float32)
        ranges = np.full(24, 2.0, np.float32)
        obs = scan_to_observation(ranges, -np.pi / 2, np.pi / 23, 0.12, 3.5, _robot_goal(pose), *COMMAND)
        np.testing.assert_allclose(obs[24:], _env_obs(env, ranges, pose)[24:], atol=2e-6)


def test_partial_scan_not_covering_the_beams_is_refused():
    with pytest.raises(ValueError, match="does not cover"):
        scan_to_observation(np.ones(90), -np.pi / 4, np.pi / 180, 0.12, 3.5, (1.0, 0.0), 0.0, 0.0)


@pytest.fixture(scope="module")
def export_dir(tmp_path_factory):
    cfg = Config().replace(agent={"actor_hidden": [16, 16], "critic_hidden": [16, 16]})
    state = make_agent(cfg.agent, 28, 2).init(jax.random.PRNGKey(3))
    d = tmp_path_factory.mktemp("export")
    export_agent(state, cfg, d)
    return d, cfg


def test_limiter_applies_the_envs_envelope_and_acceleration_limit(export_dir):
    d, cfg = export_dir
    policy = load_policy(d)
    limiter = policy.limiter()
    prof = robot_lib.profile(cfg.env.robot)
    prev = jnp.zeros(2, jnp.float32)
    rng = np.random.default_rng(1)
    for action in rng.uniform(-1.2, 1.2, (200, 2)).astype(np.float32):
        want = robot_lib.command(jnp.asarray(action), prev, prof, cfg.env)
        mapped = policy.command(torch.from_numpy(action[None]))[0].numpy()
        got = limiter(mapped)
        np.testing.assert_allclose(got, np.asarray(want), atol=1e-6)
        prev = want
    limiter.reset()
    np.testing.assert_array_equal(limiter.previous, [0.0, 0.0])


def test_act_returns_the_mapped_command(export_dir):
    d, _ = export_dir
    policy = load_policy(d)
    obs = np.random.default_rng(2).uniform(0, 1, (5, 28)).astype(np.float32)
    action, command, _ = policy.infer(obs)
    v, w = policy.act(obs[0])
    assert (v, w) == pytest.approx((0.5 * (action[0, 0] + 1) * 0.26, action[0, 1] * 1.82), abs=1e-6)
    np.testing.assert_allclose(policy.act(obs), command)
    assert np.all((command[:, 0] >= 0) & (command[:, 0] <= 0.26))


def _example():
    spec = importlib.util.spec_from_file_location(
        "ros2_policy_node", ROOT / "examples" / "ros2_policy_node.py"
    )
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.skipif(importlib.util.find_spec("rclpy") is not None, reason="ROS 2 is installed here")
def test_ros2_example_without_rclpy_says_so_and_exits_1():
    r = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "ros2_policy_node.py")],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 1
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and "needs ROS 2 (rclpy" in err and r.stdout == ""


def test_ros2_example_logic_without_rclpy(export_dir, env, render):
    d, _ = export_dir
    ex = _example()
    assert ex.yaw_from_quaternion(0, 0, math.sin(0.35), math.cos(0.35)) == pytest.approx(0.7)
    pose = POSES[1]
    np.testing.assert_allclose(ex.goal_in_robot_frame(GOAL, pose[:2], pose[2]), _robot_goal(pose), atol=1e-12)

    ctl = ex.PolicyController(str(d), GOAL)
    policy = load_policy(d)
    limiter = policy.limiter()
    rays = np.arange(360) * (2 * np.pi / 360)
    raw = _as_driver(render(pose, rays))
    prev = np.zeros(2, np.float32)
    for _ in range(3):  # the observation carries the last command sent, as in the simulator
        out = ctl.step(raw, 0.0, 2 * np.pi / 360, 0.12, 3.5, pose[:2], pose[2])
        obs = scan_to_observation(raw, 0.0, 2 * np.pi / 360, 0.12, 3.5, _robot_goal(pose), *prev)
        np.testing.assert_allclose(out.obs, obs, atol=1e-6)
        prev = limiter(policy.act(obs))
        assert (out.v, out.w) == pytest.approx(tuple(prev), abs=1e-6) and not out.reached
    near = ctl.step(raw, 0.0, 2 * np.pi / 360, 0.12, 3.5, GOAL + 0.1, 0.0)
    assert near.reached and (near.v, near.w) == (0.0, 0.0)


def test_the_ros2_example_drives_the_shipped_general_policy_by_default():
    ex = _example()
    folder = shipped.SHIPPED_DIR / "general"
    ctl = ex.PolicyController(ex.DEFAULT_POLICY, (2.0, 0.0))
    assert ctl.policy.folder == folder
    ranges = np.full(360, np.inf)  # nothing in range: the driver's inf
    out = ctl.step(ranges, 0.0, 2 * math.pi / 360, 0.12, 3.5, (0.0, 0.0), 0.0)
    policy = load_policy(folder)
    obs = policy.observation(ranges, 0.0, 2 * math.pi / 360, 0.12, 3.5, (2.0, 0.0), 0.0, 0.0)
    np.testing.assert_allclose(out.obs, obs, atol=1e-6)
    assert (out.v, out.w) == pytest.approx(tuple(policy.limiter()(policy.act(obs))), abs=1e-6)
    assert not out.reached


# --- malformed input never moves the robot -------------------------------------------------------------------

SCAN = dict(
    ranges=np.full(24, 2.0), angle_min=-np.pi / 2, angle_increment=np.pi / 23, range_min=0.12, range_max=3.5
)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("angle_min", np.nan),
        ("angle_min", np.inf),
        ("angle_increment", np.nan),
        ("angle_increment", -np.inf),
        ("angle_increment", 0.0),
        ("range_min", np.nan),
        ("range_max", np.inf),
        ("range_max", 0.1),  # below range_min
        ("range_min", -0.5),
        ("goal_xy_robot", (np.nan, 1.0)),
        ("goal_xy_robot", (1.0, np.inf)),
        ("goal_xy_robot", (1.0,)),
        ("v", np.nan),
        ("w", np.inf),
        ("ranges", ["a"] * 24),
    ],
)
def test_malformed_scan_goal_or_command_raises_naming_the_field(field, value):
    fields = {**SCAN, "goal_xy_robot": (1.0, 0.5), "v": 0.1, "w": 0.0, field: value}
    with pytest.raises(ValueError, match=field.split("_xy")[0]):
        scan_to_observation(**fields)
    # the same scan with the field as it should be is an observation
    assert np.isfinite(scan_to_observation(**{**SCAN, "goal_xy_robot": (1.0, 0.5), "v": 0.1, "w": 0.0})).all()


def test_non_finite_observation_is_refused_by_both_backends(export_dir, tmp_path):
    d, cfg = export_dir
    obs = np.random.default_rng(4).uniform(0, 1, (3, 28)).astype(np.float32)
    obs[1, 25] = np.nan
    policy = load_policy(d)
    with pytest.raises(ValueError, match=r"row 1, column 25 \(goal_heading_rad\)"):
        policy.act(obs)
    with pytest.raises(ValueError, match=r"column 3 \(beam 3\)"):
        policy.act(np.where(np.arange(28) == 3, np.inf, obs[0]))
    state = make_agent(cfg.agent, 28, 2).init(jax.random.PRNGKey(3))
    export_agent(state, cfg, tmp_path / "o", onnx=True)
    with pytest.raises(ValueError, match="not finite"):
        load_policy(tmp_path / "o", backend="onnx").infer(obs)


def test_outputs_that_are_not_finite_command_a_stop(export_dir):
    # Weights that overflow (finite, but 1e38 x 1e38 is inf, and inf - inf NaN) on some rows only.
    d, _ = export_dir
    policy = load_policy(d)
    obs = np.random.default_rng(5).uniform(0, 1, (6, 28)).astype(np.float32)
    obs[::2, 0] = 0.0  # rows 0, 2, 4 do not feed the poisoned input
    with torch.no_grad():
        for actor in policy.actors:
            actor.hidden[0].weight[:, 0] = 1e38
            actor.hidden[0].weight[:, 1] = -1e38
        obs[1::2, :2] = 10.0
    action, command, _ = policy.infer(obs)
    assert np.isfinite(command).all()
    bad = ~np.isfinite(action).all(axis=1)
    assert bad[1::2].all() and not bad[::2].any()
    np.testing.assert_array_equal(command[bad], 0.0)
    assert policy.act(obs[1]) == (0.0, 0.0)


def test_an_export_with_non_finite_weights_is_refused(export_dir, tmp_path):
    from safetensors.numpy import load_file, save_file

    from darcjax.deploy import spec as speclib

    d, cfg = export_dir
    state = make_agent(cfg.agent, 28, 2).init(jax.random.PRNGKey(3))
    poisoned = jax.tree.map(lambda x: x, state)
    k = poisoned.actors[0]["params"]["out"]["bias"]
    poisoned.actors[0]["params"]["out"]["bias"] = k.at[0].set(jnp.nan)
    with pytest.raises(speclib.ExportError, match="NaN or infinite"):
        export_agent(poisoned, cfg, tmp_path / "x")
    assert not (tmp_path / "x").exists()
    # written by something else, with a matching checksum: the runtime refuses it too
    import shutil

    copy = Path(shutil.copytree(d, tmp_path / "copy"))
    tensors = load_file(copy / speclib.WEIGHTS_FILE)
    tensors["critics.1.out.bias"][0] = np.inf
    save_file(tensors, str(copy / speclib.WEIGHTS_FILE), metadata={"format": speclib.FORMAT})
    spec = json.loads((copy / speclib.SPEC_FILE).read_text())
    spec["files"][speclib.WEIGHTS_FILE] = speclib.sha256(copy / speclib.WEIGHTS_FILE)
    (copy / speclib.SPEC_FILE).write_text(json.dumps(spec))
    with pytest.raises(speclib.ExportError, match=r"critics.1.out.bias hold NaN or infinite"):
        load_policy(copy)


def test_limiter_brakes_on_a_non_finite_command_and_recovers_on_the_next(export_dir):
    d, cfg = export_dir
    policy = load_policy(d)
    prof = robot_lib.profile(cfg.env.robot)
    limiter = policy.limiter()
    prev = jnp.zeros(2, jnp.float32)
    commands = [
        (0.25, 0.5),
        (0.25, 0.5),
        (np.nan, 0.3),
        (0.2, -0.1),
        (0.1, np.inf),
        (np.nan, np.nan),
        (0.2, 0.4),
    ]
    for c in commands:
        # The simulator's chain on the command, where a non-finite one is a stop (0, 0) request.
        target = (0.0, 0.0) if not np.isfinite(c).all() else c
        a = np.array(
            [2 * target[0] / prof.max_linear_velocity - 1, target[1] / robot_lib.angular_range(prof, cfg.env)]
        )
        want = robot_lib.command(jnp.asarray(a, jnp.float32), prev, prof, cfg.env)
        got = limiter(c)
        assert np.isfinite(got).all()
        np.testing.assert_allclose(got, np.asarray(want), atol=1e-6)
        prev = want
    assert limiter.non_finite == 3
    with pytest.raises(ValueError, match="previous must be finite"):
        limiter.reset((np.nan, 0.0))
    with pytest.raises(ValueError, match="command must be two numbers"):
        limiter((0.1, 0.2, 0.3))


def test_a_shipped_name_loads_the_packaged_export_and_a_folder_of_that_name_wins(
    export_dir, tmp_path, monkeypatch
):
    d, _ = export_dir
    packaged = tmp_path / "policies"
    shutil.copytree(d, packaged / "demo")
    (packaged / "empty").mkdir()  # no policy.json: not a shipped policy
    monkeypatch.setattr(shipped, "SHIPPED_DIR", packaged)
    assert shipped.shipped_names() == ["demo"]
    obs = np.zeros(28, np.float32)
    want = load_policy(d).act(obs)
    monkeypatch.chdir(tmp_path)
    assert load_policy("demo").act(obs) == want
    assert load_policy("demo").folder == packaged / "demo"
    # A folder of the same name in the working directory is what the user meant.
    shutil.copytree(d, tmp_path / "demo")
    assert load_policy("demo").folder == Path("demo")
    with pytest.raises(ExportError, match=r"nope: no such export folder \(shipped policies: demo\)"):
        load_policy("nope")
