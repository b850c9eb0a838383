"""The start bank: the default-config episodes are bit-identical to those of the code before the layout
mix (a reference file), built or loaded from the cache; cache keys; procedural bank shapes and resets."""

import sys
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data"
sys.path.insert(0, str(DATA))
import make_default_episodes as ref  # noqa: E402


@pytest.fixture(scope="module")
def reference():
    with np.load(DATA / "default_episodes.npz") as z:
        return {k: z[k] for k in z.files}


@pytest.mark.xla_default
@pytest.mark.parametrize("name", list(ref.CASES))
def test_default_episodes_are_bit_identical_to_the_reference(name, reference, tmp_path, monkeypatch):
    from darcjax.env import make

    monkeypatch.setenv("DARCJAX_CACHE_DIR", str(tmp_path))
    arena, overrides = ref.CASES[name]
    got = ref.rollout(arena, overrides)  # built: nothing in the cache folder yet
    for k, v in got.items():
        np.testing.assert_array_equal(v, reference[f"{name}/{k}"], err_msg=f"{name}: {k}")
    # the same env loaded from the cache file that build wrote: the same bank, bit for bit, and the same
    # model (so the same episodes)
    assert len(list((tmp_path / "banks").glob("*.npz"))) == 1
    cached = make(arena, **overrides)
    for k in ref.BANK_FIELDS:
        assert ref.digest(np.asarray(getattr(cached.bank, k))) == reference[f"{name}/bank_{k}"], (name, k)
    assert cached.xml == make(arena, bank_cache=False, **overrides).xml


# --- the cache ---------------------------------------------------------------------------------------------


def _bank_arrays(env):
    return {k: np.asarray(getattr(env.bank, k)) for k in ref.BANK_FIELDS}


def test_the_cache_file_is_keyed_by_what_makes_the_bank_and_reloads_it_exactly(tmp_path, monkeypatch):
    from darcjax.config import EnvConfig
    from darcjax.env import bank, make

    monkeypatch.setenv("DARCJAX_CACHE_DIR", str(tmp_path))
    kw = dict(obstacle_jitter=0.2, start_variants=6, goal_candidates=8)
    make("corridor_2m", bank_cache=False, **kw)
    assert not (tmp_path / "banks").exists()  # off: nothing written
    built = make("corridor_2m", **kw)
    files = list((tmp_path / "banks").glob("*.npz"))
    assert len(files) == 1
    loaded = make("corridor_2m", num_envs=3, lidar_noise=0.05, max_steps=9, **kw)  # fields that never matter
    assert list((tmp_path / "banks").glob("*.npz")) == files
    for k, v in _bank_arrays(built).items():
        np.testing.assert_array_equal(_bank_arrays(loaded)[k], v, err_msg=k)
    assert [v.obstacles for v in loaded.variants] == [v.obstacles for v in built.variants]
    assert loaded.xml == built.xml and loaded.slots == built.slots
    # a field that changes the bank is another key: a second file
    other = make("corridor_2m", **{**kw, "goal_candidates": 9})
    assert len(list((tmp_path / "banks").glob("*.npz"))) == 2 and other.bank.goals.shape[1] == 9
    # a corrupt file is ignored and rewritten
    cfg = EnvConfig(arena="corridor_2m", **kw).resolved()
    path = bank.cache_path(bank_layout("corridor_2m"), cfg)
    assert path == files[0]
    path.write_bytes(b"not an npz")
    again = make("corridor_2m", **kw)
    np.testing.assert_array_equal(np.asarray(again.bank.scan), _bank_arrays(built)["scan"])
    assert bank.load(path, path.stem) is not None


@pytest.mark.parametrize(
    ("arena", "kw"), [("open", {}), ("corridor_3m", {"lidar_backend": "planar", "obstacle_jitter": 0.2})]
)
def test_a_bank_without_geom_poses_is_read_back_from_the_cache(arena, kw, tmp_path, monkeypatch):
    # Beams that do not read mocap geoms (no mocap obstacles, or the planar backend) leave the geoms' poses
    # out of the bank; the file written must still be the one the next build reads, with no scans cast.
    from darcjax.env import bank, make

    monkeypatch.setenv("DARCJAX_CACHE_DIR", str(tmp_path))
    built = make(arena, **kw)
    assert built.bank.geom_xpos.shape[1] == 0
    monkeypatch.setattr(bank, "start_scans", lambda *a, **k: pytest.fail("scans cast again: cache not read"))
    loaded = make(arena, **kw)
    for k, v in _bank_arrays(built).items():
        np.testing.assert_array_equal(_bank_arrays(loaded)[k], v, err_msg=k)


def bank_layout(name):
    from darcjax.env import layouts

    return layouts.arena(name)


def test_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    from darcjax.env.bank import cache_dir

    monkeypatch.delenv("DARCJAX_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache_dir() == tmp_path / "darcjax"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert cache_dir() == Path.home() / ".cache" / "darcjax"
    monkeypatch.setenv("DARCJAX_CACHE_DIR", str(tmp_path / "x"))
    assert cache_dir() == tmp_path / "x"


def test_layouts_round_trip_through_plain_data():
    import json
    import math

    from darcjax.env import layouts

    rng = np.random.default_rng(3)
    for lay in (
        *(layouts.arena(n) for n in layouts.ARENAS),
        layouts.random_layout(rng, 0.35),
        layouts.corridor_layout(rng, 0.35),
    ):
        back = layouts.layout_from_dict(json.loads(json.dumps(layouts.layout_to_dict(lay))))
        assert back == lay
    assert math.isinf(
        layouts.layout_from_dict(layouts.layout_to_dict(layouts.arena("maze"))).goal_distance[1]
    )


# --- procedural banks ------------------------------------------------------------------------------------


def test_assignment_interleaves_families_in_their_shares_in_every_prefix():
    from darcjax.env.families import assign

    weights = {"corridor": 0.4, "rooms": 0.3, "corridor_3m": 0.15, "corridor_2m": 0.15, "unused": 0.0}
    plan = assign(weights, 200)
    for n in (1, 7, 20, 57, 200):
        counts = {f: sum(1 for g, _ in plan[:n] if g == f) for f in weights}
        for f, w in weights.items():
            assert abs(counts[f] - w * n) < 1.0, (n, f, counts)
    # indices count up per family, so a family's layouts are those of any smaller bank
    for f in weights:
        assert [i for g, i in plan if g == f] == list(range(sum(1 for g, _ in plan if g == f)))
    assert assign(weights, 57) == plan[:57]


@pytest.fixture(scope="module")
def mix_env():
    from darcjax.env import make

    return make("mix", mix_layouts=40, goal_candidates=16, lidar_noise=0.0)


def test_mix_bank_shapes_families_and_slots(mix_env):
    from darcjax.env.bank import PARK
    from darcjax.env.families import FAMILIES, assign

    env = mix_env
    n, m = 40, len(env.slots)
    b = env.bank
    assert b.qpos.shape == (n, 3) and b.obstacles.shape == (n, m, 3) and b.mocap_pos.shape == (n, m, 3)
    assert b.mocap_quat.shape == (n, m, 4) and b.scan.shape == (n, 24)
    assert b.goals.shape == (n, 16, 2) and b.goal_path.shape == (n, 16)
    assert env.mj_model.nmocap == m  # every slot a mocap body: one model for every layout
    names = [v.name for v in env.variants]
    assert names == [f for f, _ in assign(env.config.mix_weights(), n)]
    # slots: four enclosing walls, then each family's shapes up to its largest count
    assert all(s.shape == env.slots[0].shape for s in env.slots[:4])
    for fam in FAMILIES.values():
        for shape, count in fam.shapes:
            same = [
                s
                for s in env.slots[4:]
                if sorted(s.shape[1:]) == sorted(shape.shape[1:]) and s.shape[0] == shape.shape[0]
            ]
            assert len(same) >= count, (fam.name, shape)
    poses = np.asarray(b.obstacles)
    parked = np.abs(poses[..., 0]) >= PARK
    assert not parked[:, :4].any()  # every variant uses the four walls
    for i, lay in enumerate(env.variants):
        assert (~parked[i, 4:]).sum() == len(lay.obstacles)
        # the bank's obstacle arrays give the layout's own geometry: clearance agrees with its SDF
        from darcjax.env.layouts import layout_sdf

        rng = np.random.default_rng(i)
        x0, x1, y0, y1 = lay.bounds
        pts = np.stack([rng.uniform(x0, x1, 20), rng.uniform(y0, y1, 20)], 1)
        want = layout_sdf(lay, pts[:, 0], pts[:, 1])
        got = np.array([float(env.clearance(p, b.obstacles[i])) for p in pts.astype(np.float32)])
        np.testing.assert_allclose(got, want, atol=1e-4)
    # distinct layouts: no two variants share their obstacles
    keys = {tuple(sorted((o.x, o.y) for o in v.obstacles)) for v in env.variants}
    assert len(keys) == n
    # every layout lies in the model's canvas
    cx0, cx1, cy0, cy1 = env.layout.bounds
    assert all(
        cx0 <= v.bounds[0] and v.bounds[1] <= cx1 and cy0 <= v.bounds[2] and v.bounds[3] <= cy1
        for v in env.variants
    )


def test_start_scans_match_a_scan_cast_in_the_stepped_model(mix_env):
    import jax
    from mujoco import mjx

    env = mix_env
    for v in (0, 1, 2, 3, 17):
        d = env.data0.replace(
            qpos=env.bank.qpos[v], mocap_pos=env.bank.mocap_pos[v], mocap_quat=env.bank.mocap_quat[v]
        )
        d = mjx.kinematics(env.model, d)
        np.testing.assert_allclose(
            np.asarray(jax.jit(env.scan)(d, env.bank.qpos[v])), np.asarray(env.bank.scan[v]), atol=1e-5
        )
        # the start sees the variant's own walls: no beam reads past the layout's diagonal
        x0, x1, y0, y1 = env.variants[v].bounds
        assert (
            float(np.asarray(env.bank.scan[v]).max())
            <= min(np.hypot(x1 - x0, y1 - y0), env.config.lidar_max_range) + 1e-4
        )


def test_a_batch_of_resets_starts_on_distinct_layouts_and_later_ones_on_each_equally(mix_env):
    import jax

    env = mix_env
    reset = jax.jit(env.reset_batch, static_argnums=1)
    v = np.asarray(reset(jax.random.key(0), 40).variant)
    assert sorted(v.tolist()) == list(range(40))
    v = np.asarray(reset(jax.random.key(1), 100).variant)  # 2.5 banks: each layout 2 or 3 times
    counts = np.bincount(v, minlength=40)
    assert counts.min() == 2 and counts.max() == 3
    # a reset to a variant gives that variant's start and one of its goals
    s = jax.jit(env.reset_to)(jax.random.key(2), 41)
    assert int(s.variant) == 1
    np.testing.assert_array_equal(np.asarray(s.data.qpos), np.asarray(env.bank.qpos[1]))
    assert np.isclose(np.asarray(env.bank.goals[1]), np.asarray(s.goal)).all(axis=1).any()


@pytest.mark.slow
def test_the_default_mix_bank_gives_4096_environments_4096_distinct_layouts():
    import jax

    from darcjax.config import EnvConfig
    from darcjax.env import make

    assert EnvConfig().mix_layouts >= 4096
    env = make("mix", goal_candidates=4)
    assert env.num_variants == 4096
    keys = {
        tuple(sorted((round(o.x, 6), round(o.y, 6)) for o in v.obstacles)) + (v.bounds,) for v in env.variants
    }
    assert len(keys) == 4096
    v = np.asarray(jax.jit(env.reset_batch, static_argnums=1)(jax.random.key(0), 4096).variant)
    assert len(set(v.tolist())) == 4096
    shares = {f: sum(1 for x in env.variants if x.name == f) / 4096 for f in env.config.mix_weights()}
    for f, w in env.config.mix_weights().items():
        assert abs(shares[f] - w) < 1 / 4096 + 1e-9


def test_start_and_goal_ranges_come_from_the_config():
    from darcjax.env import make

    yaw, dist, off = (0.5, 0.7), (4.0, 5.0), (1.5, 2.0)
    env = make(
        "open", start_yaw=yaw, goal_distance=dist, start_offset=off, start_variants=12, goal_candidates=16
    )
    q = np.asarray(env.bank.qpos)
    assert (q[:, 2] >= yaw[0]).all() and (q[:, 2] <= yaw[1]).all()
    assert (np.abs(q[:, 0]) <= off[0]).all() and (np.abs(q[:, 1]) <= off[1]).all()
    assert len({tuple(x) for x in q[:, :2].round(6)}) == 12  # every variant its own start
    d = np.linalg.norm(np.asarray(env.bank.goals) - q[:, None, :2], axis=-1)
    assert (d >= dist[0] - 1e-5).all() and (d <= dist[1] + 1e-5).all()
    # the procedural banks take them too
    mix = make(
        "mix",
        mix={"corridor": 1, "rooms": 1},
        mix_layouts=6,
        goal_candidates=8,
        start_yaw=yaw,
        goal_distance=(3.0, 4.0),
    )
    q = np.asarray(mix.bank.qpos)
    assert (q[:, 2] >= yaw[0]).all() and (q[:, 2] <= yaw[1]).all()
    d = np.linalg.norm(np.asarray(mix.bank.goals) - q[:, None, :2], axis=-1)
    assert (d >= 3.0 - 1e-5).all() and (d <= 4.0 + 1e-5).all()
    # a range a layout cannot meet (the named corridors' goals lie 9-13 m away) is refused, saying why
    from darcjax.env import LayoutError

    with pytest.raises(LayoutError, match="corridor_3m.*no goal reachable.*distance"):
        make("mix", mix={"corridor_3m": 1}, mix_layouts=2, goal_distance=(3.0, 4.0))
