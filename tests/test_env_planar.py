"""The planar lidar backend (darcjax.env.planar) against ``mjx.ray`` on every layout family, with MuJoCo's own
float64 ``mj_ray`` as the arbiter of float32 rounding; noise and dropped beams applied identically; and the
``mjx`` backend's episodes on mocap obstacles bit for bit as recorded before the bank held the geom poses."""

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from _golden import MOCAP_FILE, mocap_rollouts
from mujoco import mjx

from darcjax.env import lidar, make, planar

TOL = 1e-5  # m
SMALL = {"lidar_noise": 0.0, "start_variants": 8, "goal_candidates": 4}
ARENAS = {
    "mix": {"mix_layouts": 16},
    "random": {"random_layouts": 16},
    "heldout": {"heldout_layouts": 16},
    "corridor_3m": {},
    "corridor_2m": {"obstacle_jitter": 0.2},  # mocap obstacles on a named arena
    "maze": {},
    "open": {},
}
ANGLES = lidar.beam_angles(360, 2 * math.pi * 359 / 360)  # every degree, all round


@pytest.fixture(scope="module", params=list(ARENAS))
def env(request):
    return make(request.param, **SMALL, **ARENAS[request.param])


def _both(env, variants: np.ndarray, poses: np.ndarray, yaws: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mjx.ray ranges, planar ranges), each (n, A) m, from poses (n, 2) along yaws (n, A) rad, on bank
    variants (n,): the same float32 beam directions for both."""
    b, height = env.bank, env.robot.radius

    def one(v, xy, yaw):
        d = env.data0.replace(qpos=jnp.concatenate([xy, yaw[:1]]), mocap_pos=b.mocap_pos[v])
        d = mjx.kinematics(env.model, d.replace(mocap_quat=b.mocap_quat[v]))
        vecs = lidar.directions(jnp.float32(0), yaw)
        pnt = jnp.concatenate([xy, jnp.full((1,), height, jnp.float32)])
        ref = lidar.cast(env.model, d, pnt, vecs, env.robot_body, 0.12, 3.5)
        got = planar.cast(env.scene, d.mocap_pos, d.mocap_quat, xy, height, vecs, 0.12, 3.5)
        return ref, got, vecs

    ref, got, vecs = jax.jit(jax.vmap(one))(
        jnp.asarray(variants), jnp.asarray(poses, jnp.float32), jnp.asarray(yaws, jnp.float32)
    )
    return np.asarray(ref), np.asarray(got), np.asarray(vecs, np.float64)


def _mj_ray(env, variants, poses, vecs, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's float64 ``mj_ray`` readings (n, A) m (clipped as the lidar's) of the same beams, and their
    spread: the largest change when the origin moves by ``delta`` m along x or y (what a few float32
    roundings of the coordinates can change in the answer: large where a beam grazes a corner or runs
    nearly along a face)."""
    m, d = env.mj_model, mujoco.MjData(env.mj_model)
    b = env.bank
    geomid = np.zeros(1, np.int32)
    n, a = vecs.shape[:2]
    read = np.zeros((5, n, a))
    shifts = np.array([[0, 0], [delta, 0], [-delta, 0], [0, delta], [0, -delta]])
    for i in range(n):
        d.mocap_pos[:] = np.asarray(b.mocap_pos[variants[i]])
        d.mocap_quat[:] = np.asarray(b.mocap_quat[variants[i]])
        mujoco.mj_kinematics(m, d)
        for k, s in enumerate(shifts):
            pnt = np.array([poses[i, 0] + s[0], poses[i, 1] + s[1], env.robot.radius], np.float64)
            for j in range(a):
                r = mujoco.mj_ray(m, d, pnt, vecs[i, j], None, 1, env.robot_body, geomid)
                read[k, i, j] = 3.5 if r < 0 else r
    read = np.clip(read, 0.12, 3.5)
    return read[0], np.abs(read[1:] - read[0]).max(axis=0)


def _delta(env) -> float:
    """Eight float32 spacings at the largest coordinate of the scene (a geom's frame reaches its far end): the
    roundings of the geom's pose and frame, the origin, the beam's direction and the local transform each
    move the ray by a spacing or two there, and a grazing beam amplifies them alike. (Two spacings left 2 of
    8,640 beams of the random poses outside the bound, by 3e-5 and 6e-5 m, where mjx.ray is itself 3e-5 m
    from float64 MuJoCo.)"""
    x0, x1, y0, y1 = env.layout.bounds
    reach = max(abs(x0), abs(x1), abs(y0), abs(y1)) + 3.5
    return 8 * float(np.spacing(np.float32(reach)))


def _check(env, variants, poses, yaws, arbiter: bool = True, either=None) -> tuple[np.ndarray, np.ndarray]:
    """Assert the planar ranges equal mjx.ray's within TOL plus the float64 spread (and, with ``arbiter``,
    that both keep to that bound against float64 MuJoCo; where ``either`` (n, A) is True, equal to mjx.ray's
    or to float64 MuJoCo's); returns (mjx ranges, planar ranges)."""
    ref, got, vecs = _both(env, variants, poses, yaws)
    delta = _delta(env)
    truth, spread = _mj_ray(env, variants, poses, vecs, delta)
    allowed = TOL + spread
    if arbiter:
        # The bound describes float32 rounding: mjx.ray itself keeps to it against float64 MuJoCo, and so
        # does the planar caster.
        assert (np.abs(ref - truth) <= allowed).all(), np.abs(ref - truth).max()
        assert (np.abs(got - truth) <= allowed).all(), np.abs(got - truth).max()
    as_truth = np.zeros_like(got, bool) if either is None else either & (np.abs(got - truth) <= allowed)
    bad = (np.abs(got - ref) > allowed) & ~as_truth
    assert not bad.any(), [(ref[i, j], got[i, j], truth[i, j]) for i, j in np.argwhere(bad)[:5]]
    # Most beams are well conditioned (their reading moves by at most twice the origin's shift), so for them
    # the bound is TOL plus a few float32 spacings.
    assert (spread <= 2 * delta).mean() > 0.5
    return ref, got


def test_planar_beams_equal_mjx_ray_at_random_poses(env):
    rng = np.random.default_rng(0)
    n = 24
    variants = rng.integers(0, env.num_variants, n)
    # half near the start, half anywhere in the variant's rectangle (near its walls, in the open arena)
    start = np.asarray(env.bank.qpos)[variants, :2] + rng.uniform(-2.5, 2.5, (n, 2))
    bounds = np.array([env.variants[v].bounds for v in variants])
    anywhere = rng.uniform(bounds[:, [0, 2]], bounds[:, [1, 3]])
    poses = np.where((np.arange(n) % 2 == 0)[:, None], start, anywhere)
    yaws = rng.uniform(-math.pi, math.pi, (n, 1)) + ANGLES[None]
    ref, _ = _check(env, variants, poses, yaws, arbiter=False)
    assert (ref == 3.5).any() and (ref < 3.5).mean() > 0.1  # beams that miss everything, and hits


def _corners(env, v: int) -> np.ndarray:
    """(K, 2) m the corners of every box geom of variant ``v`` that is not parked (float64 MuJoCo)."""
    m, d = env.mj_model, mujoco.MjData(env.mj_model)
    d.mocap_pos[:] = np.asarray(env.bank.mocap_pos[v])
    d.mocap_quat[:] = np.asarray(env.bank.mocap_quat[v])
    mujoco.mj_kinematics(m, d)
    out = []
    for g in np.flatnonzero(m.geom_type == mujoco.mjtGeom.mjGEOM_BOX):
        pos, mat, (hx, hy, _) = d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3), m.geom_size[g]
        if np.abs(pos[:2]).max() > 100:  # parked
            continue
        for sx, sy in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
            out.append(pos[:2] + mat[:2, :2] @ np.array([sx * hx, sy * hy]))
    return np.array(out).reshape(-1, 2)


def test_planar_beams_equal_mjx_ray_grazing_corners(env):
    """Beams aimed at box corners from 0.5-3 m, exactly and turned by 1e-6 to 1e-3 rad either way: past the
    corner a beam reads what lies behind, before it the face, and both casters must say the same."""
    rng = np.random.default_rng(1)
    offsets = np.array([0.0, 1e-6, -1e-6, 1e-5, -1e-5, 1e-4, -1e-4, 1e-3, -1e-3])
    variants, poses, yaws = [], [], []
    for v in rng.choice(env.num_variants, size=min(4, env.num_variants), replace=False):
        corners = _corners(env, int(v))
        if not len(corners):
            continue
        for c in corners[rng.choice(len(corners), size=min(12, len(corners)), replace=False)]:
            phi, dist = rng.uniform(-math.pi, math.pi), rng.uniform(0.5, 3.0)
            origin = c + dist * np.array([math.cos(phi), math.sin(phi)])
            aim = math.atan2(c[1] - origin[1], c[0] - origin[0])
            variants.append(int(v))
            poses.append(origin)
            yaws.append(aim + offsets)
    if not variants:
        pytest.skip("no box geoms in this arena")
    # No float64 arbiter here: a beam through the corner two abutting walls share meets a crack that the
    # float32 geometry opens or closes (mjx.ray and float64 MuJoCo then disagree by metres).
    # A beam aimed exactly at a corner is a coin toss in any precision: there the planar reading must be
    # mjx.ray's or float64 MuJoCo's.
    exact = np.broadcast_to(offsets == 0, (len(variants), len(offsets)))
    _check(env, np.array(variants), np.array(poses), np.array(yaws), arbiter=False, either=exact)


def test_noise_and_dropped_beams_apply_to_the_planar_ranges_as_to_mjx():
    kw = {**SMALL, "mix_layouts": 16, "lidar_noise": 0.02, "beam_dropout": 0.3, "max_steps": 15}
    envs = [make("mix", **kw, lidar_backend=b) for b in ("mjx", "planar")]
    actions = jax.random.uniform(jax.random.key(2), (40, 8, 2), minval=-1.0, maxval=1.0)
    runs = []
    for e in envs:
        step, scan = jax.jit(jax.vmap(e.step)), jax.jit(jax.vmap(e.scan))
        s = e.reset_batch(jax.random.key(1), 8)
        rec = []
        for a in actions:
            s = step(s, a)
            # the noise-free scan of the same pose (before a reset replaced it: only steps that went on)
            rec.append(
                (s.final_obs, scan(s.data, s.data.qpos), s.terminated | s.truncated, s.data.qpos, s.reward)
            )
        runs.append([np.stack(x) for x in zip(*rec, strict=True)])
    (obs_m, clean_m, done_m, q_m, r_m), (obs_p, clean_p, done_p, q_p, r_p) = runs
    # the poses, rewards and episode ends do not depend on the caster (collisions read the clearance)
    np.testing.assert_array_equal(q_m, q_p)
    np.testing.assert_array_equal(r_m, r_p)
    np.testing.assert_array_equal(done_m, done_p)
    assert done_m.sum() >= 8  # through resets
    live = ~done_m
    beams_m, beams_p = obs_m[..., :24][live] * 3.5, obs_p[..., :24][live] * 3.5
    # the same draws on both: each reading differs by what the noise-free scans differ by (clipping can
    # only shrink it), dropped beams read max range on both
    gap = np.abs(clean_m[live] - clean_p[live])
    assert (np.abs(beams_m - beams_p) <= gap + 2e-6).all()
    dropped = beams_m == 3.5
    np.testing.assert_array_equal(dropped, beams_p == 3.5)
    assert 0.25 < dropped.mean() < 0.5  # the dropped 30 % (and the beams at max range)
    assert np.abs(beams_m - clean_m[live])[~dropped].std() > 0.01  # the noise is on


@pytest.mark.xla_default
def test_mjx_backend_episodes_on_mocap_obstacles_are_as_recorded():
    recorded = np.load(MOCAP_FILE)
    now = mocap_rollouts()
    assert recorded["mix/truncated"].sum() > 0 and recorded["jitter/truncated"].sum() > 0
    for name in recorded.files:
        np.testing.assert_array_equal(now[name], recorded[name], err_msg=name)


def test_the_unicycle_step_runs_no_kinematics_and_the_beams_see_the_new_layout_after_a_reset():
    env = make("mix", **SMALL, mix_layouts=16, max_steps=2)
    assert env.bank.geom_xpos.shape == (16, env.mj_model.ngeom, 3)
    step = jax.jit(env.step)
    s = env.reset_to(jax.random.key(0), 3)
    stale = np.asarray(s.data.xpos)  # bodies' frames: never updated by the unicycle base
    for _ in range(6):
        s = step(s, jnp.array([-1.0, 0.0]))
        fresh = mjx.kinematics(env.model, s.data)
        # the obstacles' geoms (not the hull's) where this episode's kinematics puts them
        np.testing.assert_allclose(s.data.geom_xpos[:-1], fresh.geom_xpos[:-1], atol=1e-6)
        np.testing.assert_allclose(s.data.geom_xmat[:-1], fresh.geom_xmat[:-1], atol=1e-6)
        np.testing.assert_array_equal(np.asarray(s.data.xpos), stale)
    planar_env = make("mix", **SMALL, mix_layouts=16, lidar_backend="planar")
    assert planar_env.bank.geom_xpos.shape[1] == 0  # the planar beams read the mocap poses


def test_scene_refuses_what_it_cannot_cast():
    xml = """<mujoco><asset><material name="m"/></asset><worldbody>
      <geom type="cylinder" size="0.2 0.5" material="m"/></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    with pytest.raises(ValueError, match="not a box, capsule or plane"):
        planar.scene_of(m, d, exclude_body=-1)
    tilted = xml.replace('type="cylinder" size="0.2 0.5"', 'type="box" size="0.2 0.2 0.5" euler="0.3 0 0"')
    m = mujoco.MjModel.from_xml_string(tilted)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    with pytest.raises(ValueError, match="rotated about z"):
        planar.scene_of(m, d, exclude_body=-1)
