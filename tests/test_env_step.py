"""reset / step: rewards on constructed states, arrival, collision from behind, truncation, auto-reset,
vmap and compile-once. Test envs are small (few variants, short episodes) to keep XLA compiles cheap."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from mujoco import mjx

from darcjax.env import EnvState, make

STOP = jnp.array([-1.0, 0.0])  # v = 0, w = 0
FULL = jnp.array([1.0, 0.0])  # v = v_max, w = 0


@pytest.fixture(scope="module")
def env():
    return make("open", lidar_noise=0.0, max_steps=5, start_variants=4, goal_candidates=16)


@pytest.fixture(scope="module")
def step(env):
    return jax.jit(env.step)


@pytest.fixture(scope="module")
def state0(env):
    return jax.jit(env.reset)(jax.random.key(0))


def place(state, pose, goal, prev=(0.0, 0.0)):
    """The state with the robot at ``pose`` (x, y, yaw), a goal, the last command, and a fresh episode."""
    return state.replace(
        data=state.data.replace(qpos=jnp.array(pose, jnp.float32), qvel=jnp.zeros(3)),
        goal=jnp.array(goal, jnp.float32),
        prev_command=jnp.array(prev, jnp.float32),
        step=jnp.int32(0),
    )


def test_sizes_and_reset(env, state0):
    assert env.observation_size == 28 and env.action_size == 2
    assert isinstance(state0, EnvState)
    assert state0.obs.shape == (28,) and state0.final_obs.shape == (28,)
    v = int(state0.variant)
    np.testing.assert_allclose(state0.data.qpos, env.bank.qpos[v])
    # obs: ranges / 3.5, then distance and heading error to the goal, then v = w = 0
    start, yaw, goal = np.asarray(env.bank.qpos[v, :2]), float(env.bank.qpos[v, 2]), np.asarray(state0.goal)
    assert float(state0.obs[24]) == pytest.approx(np.linalg.norm(goal - start), rel=1e-5)
    err = (math.atan2(goal[1] - start[1], goal[0] - start[0]) - yaw + math.pi) % (2 * math.pi) - math.pi
    assert float(state0.obs[25]) == pytest.approx(err, abs=1e-5)
    np.testing.assert_array_equal(state0.obs[26:], [0.0, 0.0])
    assert 3.0 <= float(state0.obs[24]) <= 9.0  # open's goal distance range


def test_straight_step_reward_by_hand(env, step, state0):
    s = step(place(state0, (0.0, 0.0, 0.0), (5.0, 0.0), prev=(0.26, 0.0)), FULL)
    # 0.1 s at 0.26 m/s: 0.026 m along x
    np.testing.assert_allclose(s.data.qpos, [0.026, 0.0, 0.0], atol=1e-6)
    expected = {"goal": 420 * 0.026, "turn": -0.5, "clearance": 0.0, "oscillation": 0.0, "speed": 2.6}
    for k, v in expected.items():
        assert float(s.reward_terms[k]) == pytest.approx(v, abs=1e-3), k
    assert float(s.reward) == pytest.approx(13.02, abs=1e-3)
    assert float(s.final_obs[24]) == pytest.approx(5.0 - 0.026, abs=1e-5)
    np.testing.assert_allclose(s.final_obs[26:], [0.26, 0.0], atol=1e-6)
    assert not bool(s.terminated) and not bool(s.truncated)
    assert float(s.metrics.running_path_length) == pytest.approx(0.026, abs=1e-6)


def test_turning_step_reward_by_hand(env, step, state0):
    # action (1, 1) from (0.26, 0): envelope -> (0.129708, 0.907957); accel -> w = 0 + 3.2 * 0.1 = 0.32
    s = step(place(state0, (0.0, 0.0, 0.0), (0.0, 5.0), prev=(0.26, 0.0)), jnp.array([1.0, 1.0]))
    np.testing.assert_allclose(s.prev_command, [0.12970816, 0.32], rtol=1e-5)
    np.testing.assert_allclose(s.data.qpos[2], 0.032, atol=1e-6)  # yaw: 0.32 rad/s * 0.1 s
    d_next = float(np.linalg.norm(np.array([0.0, 5.0]) - np.asarray(s.data.qpos[:2])))
    expected = {
        "goal": 420 * (5.0 - d_next),
        "turn": -2.0,
        "clearance": 0.0,
        "oscillation": 0.0,
        "speed": -2.0,
    }
    for k, v in expected.items():
        assert float(s.reward_terms[k]) == pytest.approx(v, abs=1e-3), k
    # and an oscillation: w jumps from -0.32 to 0.32 (dw = 0.64 > 0.6) -> -5 * 0.64
    s = step(place(state0, (0.0, 0.0, 0.0), (0.0, 5.0), prev=(0.1, -0.32)), jnp.array([-1.0, 1.0]))
    assert float(s.prev_command[1]) == pytest.approx(0.0, abs=1e-6)  # accel: -0.32 + 0.32
    s = step(place(state0, (0.0, 0.0, 0.0), (0.0, 5.0), prev=(0.1, -0.32)), jnp.array([-0.3, 0.5]))
    dw = float(s.prev_command[1]) + 0.32
    assert float(s.reward_terms["oscillation"]) == pytest.approx(-5 * dw if dw > 0.6 else 0.0, abs=1e-4)


def test_goal_arrival_and_auto_reset(env, step, state0):
    s0 = place(state0, (0.0, 0.0, 0.0), (0.52, 0.0), prev=(0.26, 0.0))
    s = step(s0, FULL)
    # 0.52 - 0.026 = 0.494 < 0.5: arrival, +400 instead of progress
    assert float(s.reward_terms["goal"]) == pytest.approx(400.0)
    assert float(s.reward) == pytest.approx(400 - 0.5 + 2.6, abs=1e-3)
    assert bool(s.terminated) and not bool(s.truncated)
    m = s.metrics
    assert bool(m.finished) and bool(m.success) and not bool(m.collision) and not bool(m.timeout)
    assert int(m.episode_length) == 1
    assert float(m.episode_return) == pytest.approx(402.1, abs=1e-3)
    assert float(m.episode_path_length) == pytest.approx(0.026, abs=1e-6)
    assert float(m.episode_shortest_path) == pytest.approx(float(s0.metrics.shortest_path))
    # final_obs is the arrival observation; obs is the new episode's start
    assert float(s.final_obs[24]) == pytest.approx(0.494, abs=1e-5)
    v = int(s.variant)
    assert int(s.step) == 0
    np.testing.assert_allclose(s.data.qpos, env.bank.qpos[v])
    np.testing.assert_array_equal(s.data.qvel, np.zeros(3))
    np.testing.assert_array_equal(s.prev_command, [0.0, 0.0])
    np.testing.assert_allclose(s.obs[:24], env.bank.scan[v] / 3.5, atol=1e-6)
    goal_idx = np.flatnonzero(np.isclose(env.bank.goals[v], s.goal).all(axis=1))
    assert goal_idx.size
    assert float(m.shortest_path) == pytest.approx(float(env.bank.goal_path[v, goal_idx[0]]) - 0.5)
    assert float(s.obs[24]) == pytest.approx(float(np.linalg.norm(s.goal - env.bank.qpos[v, :2])), rel=1e-5)
    assert float(m.running_return) == 0 and int(m.running_length) == 0
    # the new episode runs: one more step moves the robot from its start
    s2 = step(s, FULL)
    assert int(s2.step) == 1 and not bool(s2.metrics.finished)
    assert bool(s2.metrics.success)  # the last finished episode's outcome is kept
    assert float(jnp.linalg.norm(s2.data.qpos[:2] - s.data.qpos[:2])) == pytest.approx(0.025, abs=1e-5)


def test_truncation_at_step_limit(env, step, state0):
    s = place(state0, (0.0, 0.0, 0.0), (5.0, 0.0))
    for i in range(5):
        s = step(s, STOP)
        if i < 4:
            assert not bool(s.truncated) and not bool(s.metrics.finished) and int(s.step) == i + 1
    assert bool(s.truncated) and not bool(s.terminated)
    m = s.metrics
    assert bool(m.finished) and bool(m.timeout) and not bool(m.success) and not bool(m.collision)
    assert int(m.episode_length) == 5
    # standing still: turn -0.5, speed -2 each step
    assert float(m.episode_return) == pytest.approx(5 * -2.5, abs=1e-4)
    assert int(s.step) == 0


def test_collision_from_behind(env, step, state0):
    # back 0.15 m from the wall x = 10, facing away: no beam points at the wall
    s = step(place(state0, (9.85, 0.0, math.pi), (0.0, 0.0)), STOP)
    beams = np.asarray(s.final_obs[:24]) * 3.5
    assert beams.min() > 2 * env.config.collision_distance
    assert float(s.clearance) == pytest.approx(0.15, abs=1e-5)
    assert bool(s.terminated) and bool(s.metrics.collision) and not bool(s.metrics.success)
    assert float(s.reward_terms["clearance"]) == pytest.approx(-200.0)
    # the paper's beam rule misses it
    beam_env = make(
        "open", lidar_noise=0.0, max_steps=5, start_variants=2, goal_candidates=4, collision_rule="beams"
    )
    s0 = beam_env.reset(jax.random.key(0))
    sb = jax.jit(beam_env.step)(place(s0, (9.85, 0.0, math.pi), (0.0, 0.0)), STOP)
    assert not bool(sb.terminated)
    assert float(sb.reward_terms["clearance"]) == 0.0
    # ... but sees a wall ahead: facing the wall at 0.15 m the middle beams read 0.15 / cos(pi/46)
    sb = jax.jit(beam_env.step)(place(s0, (9.85, 0.0, 0.0), (0.0, 0.0)), STOP)
    assert bool(sb.terminated) and bool(sb.metrics.collision)


def test_vmap_jit_compiles_once_and_matches_single(env, step):
    # states from a jitted reset (eagerly computed arrays are placed differently and key a second entry)
    states = jax.jit(env.reset_batch, static_argnums=1)(jax.random.key(3), 8)
    vstep = jax.jit(jax.vmap(env.step))
    actions = jax.random.uniform(jax.random.key(4), (8, 2), minval=-1, maxval=1)
    out = states
    for _ in range(3):
        out = vstep(out, actions)
    assert vstep._cache_size() == 1
    assert out.obs.shape == (8, 28) and out.reward.shape == (8,)
    one = jax.tree.map(lambda x: x[5], states)
    single = step(one, actions[5])
    batched = vstep(states, actions)
    np.testing.assert_allclose(batched.data.qpos[5], single.data.qpos, atol=1e-5)
    np.testing.assert_allclose(batched.final_obs[5], single.final_obs, atol=1e-5)
    # different envs got different starts
    assert len({tuple(np.round(np.asarray(g), 3)) for g in states.goal}) > 1


def test_auto_reset_with_jitter_rescans_the_new_layout():
    env = make(
        "corridor_3m", lidar_noise=0.0, obstacle_jitter=0.3, max_steps=2, start_variants=8, goal_candidates=8
    )
    step = jax.jit(env.step)
    fresh_scan = jax.jit(lambda d: env.scan(mjx.kinematics(env.model, d), d.qpos))
    s = env.reset(jax.random.key(7))
    seen = set()
    for _ in range(8):
        s = step(step(s, STOP), STOP)
        assert bool(s.truncated) and int(s.step) == 0
        v = int(s.variant)
        seen.add(v)
        np.testing.assert_allclose(s.obstacles, env.bank.obstacles[v])
        np.testing.assert_allclose(s.data.mocap_pos[:, :2], s.obstacles[:, :2], atol=1e-6)
        # an independent scan of the new episode's data (its qpos and mocap obstacles) matches obs
        fresh = np.asarray(fresh_scan(s.data))
        np.testing.assert_allclose(np.asarray(s.obs[:24]) * 3.5, fresh, atol=1e-4)
    assert len(seen) > 1
    # the jittered variants really differ
    assert np.ptp(np.asarray(env.bank.obstacles)[..., :2], axis=0).max() > 0.05


def test_lidar_noise_on_by_default_and_fresh_each_reset():
    env = make("open", start_variants=1, goal_candidates=2)
    assert env.config.lidar_noise == 0.01
    a, b = jax.vmap(env.reset)(jax.random.split(jax.random.key(0), 2)).obs[:, :24]
    base = np.asarray(env.bank.scan[0]) / 3.5
    assert not np.allclose(a, b)
    assert np.abs(np.asarray(a) - base).max() < 0.06 / 3.5  # within 6 sigma of the clean scan


@pytest.mark.parametrize("contacts", [True, False])
def test_contacts_toggle(contacts):
    # collision_distance below the hull radius, so the hull touches the wall before the episode ends
    env = make(
        "open",
        lidar_noise=0.0,
        collision_distance=0.01,
        start_variants=1,
        goal_candidates=2,
        contacts=contacts,
        substeps=5,  # contact needs short physics steps: at one 0.1 s step the soft contact sinks ~2 cm
    )
    step = jax.jit(env.step)
    s = place(env.reset(jax.random.key(0)), (9.6, 0.0, 0.0), (-5.0, 0.0), prev=(0.26, 0.0))
    for _ in range(25):  # 0.65 m of commanded travel toward the wall x = 10
        s = step(s, FULL)
        if bool(s.terminated):
            break
    if contacts:
        # the 0.15 m hull stops at the wall (a few mm of soft-contact penetration at most)
        assert not bool(s.terminated)
        assert 10.0 - 0.15 - 0.01 < float(s.data.qpos[0]) < 10.0 - 0.15 + 0.01
    else:
        assert bool(s.terminated) and bool(s.metrics.collision)
        assert float(s.clearance) < 0.01


def test_one_substep_matches_five_within_a_millimetre():
    """The default of one physics step per control period drives the same arcs as five substeps, to within a
    millimetre a step."""
    envs = [make("open", lidar_noise=0.0, start_variants=2, goal_candidates=4, substeps=n) for n in (1, 5)]
    finals = []
    for e in envs:
        s = jax.jit(e.reset)(jax.random.key(1))
        s = s.replace(data=s.data.replace(qpos=jnp.zeros(3), qvel=jnp.zeros(3)), goal=jnp.array([8.0, 0.0]))
        step = jax.jit(e.step)
        for _ in range(20):  # 2 s at full speed turning at 0.6 rad/s (its accel limit reached after 2 steps)
            s = step(s, jnp.array([1.0, 0.6 / 1.82]))
        finals.append(np.asarray(s.data.qpos))
    np.testing.assert_allclose(finals[0][2], finals[1][2], atol=1e-5)  # same heading
    # Per step, one substep drives straight then turns: lateral error about v dt (w dt) / 2 = 0.5 mm at
    # v 0.174 m/s (the wheel envelope at w 0.6), so under 1 mm per step over the 20 steps.
    assert np.linalg.norm(finals[0][:2] - finals[1][:2]) < 1e-3 * 20
    assert np.linalg.norm(finals[0][:2]) > 0.3  # it did move


def test_fixed_obstacles_are_world_geoms_that_the_beams_see_as_mocap_bodies_would():
    import mujoco

    from darcjax.env import lidar, mjcf

    env = make("corridor_3m", lidar_noise=0.0, start_variants=4, goal_candidates=4)
    assert env.mj_model.nmocap == 0 and env.mj_model.nbody == 2
    assert env.bank.mocap_pos.shape == (4, 0, 3) and env.bank.mocap_quat.shape == (4, 0, 4)
    assert env.bank.obstacles.shape == (4, len(env.slots), 3)  # poses kept for the clearance
    jittered = make("corridor_3m", obstacle_jitter=0.1, start_variants=4, goal_candidates=4)
    assert jittered.mj_model.nmocap == len(jittered.slots) == len(env.slots) > 0
    # the same layout with its obstacles as mocap bodies (the build for moving obstacles)
    c = env.config
    xml = mjcf.build(
        env.layout.bounds,
        tuple(env.layout.walls),
        env.slots,
        env.robot,
        c.control_dt,
        False,
        env.layout.height,
    )
    mm = mujoco.MjModel.from_xml_string(xml)
    mocap_model, mocap_data0 = mjx.put_model(mm), mjx.put_data(mm, mujoco.MjData(mm))
    angles = jnp.asarray(env.beam_angles)

    mocap_robot = mujoco.mj_name2id(mm, mujoco.mjtObj.mjOBJ_BODY, mjcf.ROBOT_BODY)

    def ranges(model, data0, robot_body, pose):
        d = mjx.kinematics(model, data0.replace(qpos=pose))
        return lidar.scan(model, d, pose, angles, env.robot.radius, robot_body, 0.12, 3.5)

    rng = np.random.default_rng(0)
    for _ in range(6):
        pose = jnp.asarray([rng.uniform(-12, 12), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)], jnp.float32)
        a = ranges(env.model, env.data0, env.robot_body, pose)
        b = ranges(mocap_model, mocap_data0, mocap_robot, pose)
        np.testing.assert_allclose(a, b, atol=1e-5)
    assert float(jnp.min(a)) < 3.5  # the poses see obstacles, not only free space


@pytest.mark.parametrize(
    "arena, extra",
    [("open", {}), ("corridor_3m", {"obstacle_jitter": 0.1})],  # world geoms only; mocap obstacles
)
def test_unicycle_base_follows_mjx_step_through_resets(arena, extra):
    """The written-out base update (the default without contacts) drives the same poses, scans and episode
    ends as ``mjx.step``, over random actions and several auto-resets."""
    kw = dict(lidar_noise=0.0, start_variants=4, goal_candidates=4, max_steps=30, **extra)
    ref, fast = make(arena, base_dynamics="mjx", **kw), make(arena, **kw)
    assert (ref.config.base_dynamics, fast.config.base_dynamics) == ("mjx", "unicycle")
    steps = [jax.jit(jax.vmap(e.step)) for e in (ref, fast)]
    states = [jax.vmap(e.reset)(jax.random.split(jax.random.key(3), 8)) for e in (ref, fast)]
    actions = jax.random.uniform(jax.random.key(4), (70, 8, 2), minval=-1.0, maxval=1.0)
    resets = 0
    for a in actions:
        states = [f(s, a) for f, s in zip(steps, states, strict=True)]
        r, u = states
        np.testing.assert_allclose(u.data.qpos, r.data.qpos, atol=1e-4)
        np.testing.assert_allclose(u.final_obs, r.final_obs, atol=1e-4)
        np.testing.assert_array_equal(u.terminated | u.truncated, r.terminated | r.truncated)
        resets += int(jnp.sum(r.terminated | r.truncated))
    assert resets >= 8  # the auto-reset (new obstacles, for the jittered corridor) was exercised
