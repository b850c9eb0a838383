"""Domain randomisation of the env (dropped beams, per-episode wheel-speed and acceleration factors, control
latency): off by default with the recorded episodes unchanged bit for bit; each one against hand-computed
numbers, a binomial bound or the deploy runtime."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _golden import FILE, rollout

from darcjax.config import ConfigError, EnvConfig
from darcjax.deploy import scan_to_observation
from darcjax.env import make
from darcjax.env import robot as rb

STOP = jnp.array([-1.0, 0.0])  # v = 0, w = 0
FULL = jnp.array([1.0, 0.0])  # v = v_max, w = 0
LEFT = jnp.array([-1.0, 1.0])  # v = 0, w = +w_max
SMALL = {"start_variants": 4, "goal_candidates": 8}
OFF = {"beam_dropout": 0.0, "wheel_speed_scale": 1.0, "acceleration_scale": (1.0, 1.0), "control_latency": 0}


@pytest.mark.xla_default
def test_every_field_at_its_off_default_leaves_the_recorded_episodes_bit_identical():
    assert all(EnvConfig(**OFF).model_dump()[k] == v for k, v in EnvConfig().model_dump().items())
    recorded = np.load(FILE)
    now = rollout(**OFF)
    assert recorded["truncated"].sum() > 0  # the recording runs through auto-resets
    for name in recorded.files:
        np.testing.assert_array_equal(now[name], recorded[name], err_msg=name)


def test_factor_ranges_are_validated_and_one_number_is_a_fixed_factor():
    assert EnvConfig(wheel_speed_scale=0.8).wheel_speed_scale == (0.8, 0.8)
    assert EnvConfig(acceleration_scale=[0.5, 1.5]).randomised_limits
    assert not EnvConfig().randomised_limits
    for bad in ({"wheel_speed_scale": (1.2, 0.8)}, {"acceleration_scale": (0.0, 1.0)}, {"beam_dropout": 1.5}):
        with pytest.raises(ConfigError):
            make("open", **bad)
    with pytest.raises(ConfigError):
        make("open", control_latency=-1)


# ---- dropped beams


@pytest.fixture(scope="module")
def dropout_run():
    """(p, obs (T, N, 28) of every step with the first observations in front, the noise-free scans (N, 24) m)
    of 64 corridor_3m robots standing still for 150 steps, no range noise, for p in 0, 0.3, 1."""
    out = {}
    for p in (0.0, 0.3, 1.0):
        env = make("corridor_3m", lidar_noise=0.0, beam_dropout=p, **SMALL)
        step = jax.vmap(env.step)

        @jax.jit
        def run(key, env=env, step=step):
            s0 = env.reset_batch(key, 64)

            def body(s, _):
                s = step(s, jnp.broadcast_to(STOP, (64, 2)))
                return s, s.obs

            return s0, jax.lax.scan(body, s0, None, length=150)[1]

        s0, obs = run(jax.random.key(3))
        clean = np.asarray(env.bank.scan)[np.asarray(s0.variant)]
        out[p] = (env, np.concatenate([np.asarray(s0.obs)[None], np.asarray(obs)]), clean)
    return out


def test_no_beam_drops_at_p0_and_every_beam_drops_at_p1(dropout_run):
    env, obs, clean = dropout_run[0.0]
    # standing still, every step reads the start's noise-free scan
    np.testing.assert_allclose(obs[..., :24], np.broadcast_to(clean / 3.5, obs[..., :24].shape), atol=2e-6)
    assert (clean < 3.4).mean() > 0.5  # most beams see a wall: a dropped one would show
    env1, obs1, _ = dropout_run[1.0]
    no_return = env1.observe(jnp.full(24, 3.5), jnp.zeros(3), jnp.ones(2), jnp.zeros(2))[0]
    assert (obs1[..., :24] == float(no_return)).all()  # first observations included
    np.testing.assert_array_equal(obs1[..., 24:], obs[..., 24:])  # goal, v and w untouched


def test_the_drop_rate_over_many_steps_is_p_within_a_binomial_bound(dropout_run):
    p = 0.3
    _, obs, clean = dropout_run[p]
    seen = np.broadcast_to(clean < 3.4, obs[..., :24].shape)  # beams that hit something
    dropped = obs[..., :24] == 1.0
    # a beam that hits something reads its clean range unless dropped
    np.testing.assert_allclose(
        obs[..., :24][seen & ~dropped], np.broadcast_to(clean / 3.5, seen.shape)[seen & ~dropped], atol=2e-6
    )
    n = int(seen.sum())
    rate = dropped[seen].sum() / n
    bound = 5 * math.sqrt(p * (1 - p) / n)  # five binomial standard deviations (about 0.004 here)
    assert n > 100_000 and abs(rate - p) < bound, (rate, n, bound)
    # beams drop independently: the share of beam pairs both dropped is p^2 within the same kind of bound
    both = (dropped[..., :-1] & dropped[..., 1:])[seen[..., :-1] & seen[..., 1:]]
    assert abs(both.mean() - p * p) < 5 * math.sqrt(p * p * (1 - p * p) / both.size)


def test_the_runtime_reads_a_ros_no_return_as_the_simulator_writes_a_dropped_beam(dropout_run):
    env, obs, _ = dropout_run[1.0]
    sim_dropped = obs[0, 0, :24]  # every beam dropped
    rays = np.full(360, 1.0)  # a 360-ray LDS-01 scan: 1 m everywhere...
    angles = np.asarray(env.beam_angles)
    for i in (0, 7, 23):
        for no_return in (np.inf, np.nan):
            r = rays.copy()
            r[int(round(math.degrees(angles[i]))) % 360] = no_return  # ... but nothing at beam i
            out = scan_to_observation(r, 0.0, math.radians(1.0), 0.12, 3.5, (2.0, 0.0), 0.0, 0.0)
            assert out[i] == sim_dropped[i], (i, no_return)
            assert (np.delete(out[:24], i) == np.float32(1.0 / 3.5)).all()


# ---- per-episode wheel-speed and acceleration factors


@pytest.fixture(scope="module")
def limits_env():
    return make("open", lidar_noise=0.0, wheel_speed_scale=(0.5, 0.9), acceleration_scale=(0.3, 0.6), **SMALL)


def test_episode_factors_stay_inside_the_drawn_range_and_change_at_each_reset(limits_env):
    env = limits_env
    scale = np.asarray(jax.jit(env.reset_batch, static_argnums=1)(jax.random.key(0), 2000).limit_scale)
    lo, hi = np.array([0.5, 0.3]), np.array([0.9, 0.6])
    assert ((scale >= lo) & (scale <= hi)).all()
    # uniform: each decile of each range holds about a tenth of the episodes
    deciles = np.floor((scale - lo) / (hi - lo) * 10).clip(0, 9)
    for k in range(2):
        counts = np.bincount(deciles[:, k].astype(int), minlength=10)
        assert (np.abs(counts - 200) < 5 * math.sqrt(2000 * 0.1 * 0.9)).all(), counts


def test_the_executed_command_stays_inside_the_scaled_envelope_and_acceleration_limit(limits_env):
    env, prof = limits_env, limits_env.robot
    step = jax.vmap(env.step)

    @jax.jit
    def run(key):
        k0, k1 = jax.random.split(key)
        s0 = env.reset_batch(k0, 256)

        def body(s, k):
            a = jax.random.uniform(k, (256, 2), minval=-1.0, maxval=1.0)
            a = a.at[:, 0].set(
                jnp.where(jax.random.bernoulli(k, 0.7, (256,)), 1.0, a[:, 0])
            )  # mostly full speed
            nxt = step(s, a)
            return nxt, (s.limit_scale, s.prev_command, nxt.final_obs[:, 26:], nxt.metrics.finished)

        return jax.lax.scan(body, s0, jax.random.split(k1, 30))[1]

    scale, prev, executed, _ = (np.asarray(x, np.float64) for x in run(jax.random.key(1)))
    limit = prof.wheel_radius * prof.max_wheel_speed * scale[..., 0]
    demand = np.abs(executed[..., 0]) + np.abs(executed[..., 1]) * prof.wheel_separation / 2
    assert (demand <= limit * (1 + 1e-5)).all()
    assert (demand >= limit * (1 - 1e-5)).any()  # and is reached (exactly so in the straight test below)
    accel = (
        np.array([env.config.linear_acceleration, env.config.angular_acceleration]) * env.config.control_dt
    )
    assert (np.abs(executed - prev) <= accel * scale[..., 1:] * (1 + 1e-5) + 1e-7).all()


def test_straight_from_rest_the_robot_reaches_the_scaled_speed_at_the_scaled_acceleration(limits_env):
    env = limits_env
    step = jax.jit(env.step)
    s = jax.jit(env.reset)(jax.random.key(5))
    s = s.replace(data=s.data.replace(qpos=jnp.array([0.0, 0.0, 0.0])), goal=jnp.array([50.0, 0.0]))
    ws, acc = (float(x) for x in s.limit_scale)
    dv = 2.5 * acc * 0.1  # m/s per step
    v_top = 0.26 * ws
    speeds = []
    for _ in range(8):
        s = step(s, FULL)
        speeds.append(float(s.obs[26]))
    want = [min((k + 1) * dv, v_top) for k in range(8)]
    np.testing.assert_allclose(speeds, want, rtol=1e-5)
    assert want[-1] == v_top and want[0] < v_top  # both limits act
    np.testing.assert_allclose(float(s.data.qpos[0]), 0.1 * sum(want), rtol=1e-5)


def test_the_command_chain_keeps_scaled_limits_from_any_feasible_previous_command():
    rng = np.random.default_rng(7)
    n = 4096
    cfg = EnvConfig()
    for prof in (rb.PROFILES["waffle"], rb.PROFILES["burger"]):
        scale = jnp.asarray(rng.uniform([0.4, 0.2], [1.3, 1.5], (n, 2)), jnp.float32)
        prev = jnp.zeros((n, 2))
        for _ in range(4):
            out = rb.command(jnp.asarray(rng.uniform(-1, 1, (n, 2)), jnp.float32), prev, prof, cfg, scale)
            wheels = np.abs(np.asarray(rb.wheel_speeds(out, prof)))
            assert (wheels.max(axis=1) <= prof.max_wheel_speed * np.asarray(scale[:, 0]) * (1 + 1e-5)).all()
            step = np.array([cfg.linear_acceleration, cfg.angular_acceleration]) * cfg.control_dt
            lim = step * np.asarray(scale[:, 1:]) * (1 + 1e-5) + 1e-7
            assert (np.abs(np.asarray(out - prev)) <= lim).all()
            prev = out
    # factors of one give the nominal chain exactly
    actions = jnp.asarray(rng.uniform(-1, 1, (n, 2)), jnp.float32)
    prev = rb.command(actions[::-1], jnp.zeros((n, 2)), rb.PROFILES["waffle"], cfg)
    np.testing.assert_array_equal(
        rb.command(actions, prev, rb.PROFILES["waffle"], cfg, jnp.ones((n, 2))),
        rb.command(actions, prev, rb.PROFILES["waffle"], cfg),
    )


# ---- control latency


def test_one_step_of_latency_executes_the_previous_command_by_hand():
    env = make("open", lidar_noise=0.0, control_latency=1, **SMALL)
    step = jax.jit(env.step)
    s = jax.jit(env.reset)(jax.random.key(0))
    s = s.replace(data=s.data.replace(qpos=jnp.array([0.0, 0.0, 0.0])), goal=jnp.array([8.0, 0.0]))
    np.testing.assert_array_equal(s.command_queue, [[0.0, 0.0]])
    # step 1, turn left: executes the queued stop; computes w = 3.2 * 0.1 = 0.32 rad/s (acceleration limit)
    s1 = step(s, LEFT)
    np.testing.assert_allclose(s1.data.qpos, [0.0, 0.0, 0.0], atol=1e-7)
    np.testing.assert_array_equal(s1.obs[26:], [0.0, 0.0])  # the observation shows what was executed
    assert float(s1.reward_terms["speed"]) == env.reward_config.slow_penalty  # and so does the reward
    np.testing.assert_allclose(s1.command_queue, [[0.0, 0.32]], rtol=1e-6)
    # step 2, full forward: executes the turn, 0.1 s at 0.32 rad/s; computes v = 2.5 * 0.1 = 0.25 m/s and
    # w = 0.32 - 0.32 = 0 (limited relative to the last command computed)
    s2 = step(s1, FULL)
    np.testing.assert_allclose(s2.data.qpos, [0.0, 0.0, 0.032], atol=1e-6)
    np.testing.assert_allclose(s2.obs[26:], [0.0, 0.32], rtol=1e-6)
    np.testing.assert_allclose(s2.command_queue, [[0.25, 0.0]], rtol=1e-6)
    # step 3, stop: executes 0.25 m/s along yaw 0.032 for 0.1 s
    s3 = step(s2, STOP)
    want = [0.025 * math.cos(0.032), 0.025 * math.sin(0.032), 0.032]
    np.testing.assert_allclose(s3.data.qpos, want, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(s3.obs[26:], [0.25, 0.0], rtol=1e-6, atol=1e-7)
    # without latency the same actions turn at once
    now = make("open", lidar_noise=0.0, **SMALL)
    t = jax.jit(now.reset)(jax.random.key(0))
    t = now.step(t.replace(data=t.data.replace(qpos=jnp.array([0.0, 0.0, 0.0]))), LEFT)
    np.testing.assert_allclose(t.data.qpos, [0.0, 0.0, 0.032], atol=1e-6)


def test_latency_restarts_from_stop_commands_at_each_episode():
    env = make("open", lidar_noise=0.0, control_latency=2, max_steps=3, **SMALL)
    step = jax.jit(env.step)
    s = jax.jit(env.reset)(jax.random.key(0))
    assert s.command_queue.shape == (2, 2)
    executed = []
    for _ in range(5):
        s = step(s, FULL)
        executed.append(float(s.final_obs[26]))
    # two stops, then 0.25 m/s (computed at step 1); the step limit (3) restarts the queue: two stops again
    np.testing.assert_allclose(executed, [0.0, 0.0, 0.25, 0.0, 0.0], atol=1e-7)
    assert bool(s.metrics.timeout)
