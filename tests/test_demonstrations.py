"""Demonstration files: recorded transitions equal the env's own step outputs on replay, round-trip through
the file, and mismatched, corrupt or truncated files are refused; the CLI's bad input exits 2."""

import json
import zipfile

import jax
import numpy as np
import pytest

from darcjax import collect as collect_cli
from darcjax import config as cfglib
from darcjax import demonstrations as dm
from darcjax.config import ConfigError

SEED, N_ENVS, STEPS, N = 3, 4, 40, 100  # 100 rows = episodes 0 and 1 whole, episode 2 cut at 20 steps


@pytest.fixture(scope="module")
def cfg():
    return cfglib.load(cfglib.builtin_config_path("quick"), ["env.num_envs=4", "env.lidar_noise=0.01"])


@pytest.fixture(scope="module")
def demos(cfg):
    return dm.collect(cfg, N, seed=SEED, max_episode_steps=STEPS, num_envs=N_ENVS, log=lambda _: None)


@pytest.fixture(scope="module")
def saved(demos, tmp_path_factory):
    return dm.save(tmp_path_factory.mktemp("demos") / "d.npz", demos)


def test_layout_of_the_recording(demos):
    assert len(demos) == N
    np.testing.assert_array_equal(demos.episode, np.repeat([0, 1, 2], [STEPS, STEPS, N - 2 * STEPS]))
    np.testing.assert_array_equal(
        demos.step, np.concatenate([np.arange(STEPS)] * 2 + [np.arange(N - 2 * STEPS)])
    )
    # 40 steps cannot reach goals 3-9 m away: each whole episode ends in a truncation, never a terminal
    t = demos.transitions
    assert t.truncated[demos.step == STEPS - 1].all() and t.truncated.sum() == 2 and not t.terminal.any()
    assert np.abs(t.action).max() <= 1.0 and t.obs.shape == (N, 28)


def test_replay_matches_the_envs_own_step_outputs(cfg, demos):
    """Replay the recorded actions from the same reset keys in a plain loop of jitted env steps, building
    transitions exactly as the trainer does, and compare every recorded row."""
    env = dm.make_env(cfg, "open", STEPS)
    step = jax.jit(jax.vmap(env.step))
    state = jax.jit(jax.vmap(env.reset))(dm.reset_keys(SEED, 0, 0, N_ENVS))
    actions = np.zeros((STEPS, N_ENVS, 2), np.float32)
    actions[demos.step, demos.episode] = demos.transitions.action
    rows = {(int(e), int(s)): i for i, (e, s) in enumerate(zip(demos.episode, demos.step, strict=True))}
    t = demos.transitions
    compared = 0
    for k in range(STEPS):
        nxt = step(state, actions[k])
        for b in range(N_ENVS):
            i = rows.get((b, k))
            if i is None:
                continue
            np.testing.assert_allclose(t.obs[i], np.asarray(state.obs[b]), atol=1e-5)
            np.testing.assert_allclose(t.next_obs[i], np.asarray(nxt.final_obs[b]), atol=1e-5)
            np.testing.assert_allclose(t.reward[i], np.asarray(nxt.reward[b]), atol=1e-4)
            assert t.terminal[i] == bool(nxt.terminated[b]) and t.truncated[i] == bool(nxt.truncated[b])
            compared += 1
        state = nxt
    assert compared == N
    # the robot got closer to its goals (after turning toward them): not a standing-still recording
    assert (t.obs[:, 24] - t.next_obs[:, 24]).sum() > 0.2


def test_round_trip_and_load_for_config(cfg, demos, saved):
    back = dm.load(saved)
    for k, a in demos.arrays().items():
        np.testing.assert_array_equal(back.arrays()[k], a)
    assert back.metadata["sha256"] == dm.checksum(demos.arrays())
    assert back.metadata["seed"] == SEED and back.metadata["arenas"] == ["open"]
    assert back.metadata["reward"]["goal_reward"] == cfg.reward.goal_reward
    assert back.metadata["observation"]["extra"] == list(dm.OBS_EXTRA_ORDER)
    notes = []
    t = dm.load_for_config(saved, cfg, log=notes.append)
    assert notes == []
    assert isinstance(t.obs, np.ndarray) and t.obs.shape == (N, 28) and t.reward.dtype == np.float32
    np.testing.assert_array_equal(t.action, demos.transitions.action)
    # another arena, episode limit or noise is fine: the recording is still the learner's kind of experience
    other = cfg.replace(env={"arena": "corridor_3m", "max_steps": 50, "lidar_noise": 0.0})
    dm.load_for_config(saved, other, log=notes.append)
    assert len(notes) == 1 and "recorded in open, not in corridor_3m" in notes[0]


@pytest.mark.parametrize(
    ("section", "field", "value", "named"),
    [
        ("reward", "goal_reward", 300.0, "reward.goal_reward: file has 400.0, config has 300.0"),
        ("env", "max_angular_velocity", 1.0, "action.w_max: file has 0.6, config has 1.0"),
        ("env", "lidar_beams", 16, "observation.lidar_beams: file has 24, config has 16"),
        ("env", "collision_distance", 0.25, "reward.collision_distance: file has 0.2, config has 0.25"),
        ("env", "fixed_linear_velocity", 0.2, "action.fixed_linear_velocity: file has None, config has 0.2"),
        ("env", "linear_acceleration", 1.0, "action.linear_acceleration: file has 2.5, config has 1.0"),
        ("env", "angular_acceleration", 1.0, "action.angular_acceleration: file has 3.2, config has 1.0"),
        ("env", "robot", "burger", "action.wheel_separation: file has 0.287, config has 0.16"),
    ],
)
def test_mismatch_refused_naming_the_field(cfg, saved, section, field, value, named):
    other = cfg.replace(**{section: {field: value}})
    with pytest.raises(ConfigError) as err:
        dm.load_for_config(saved, other)
    assert named in str(err.value)


def test_a_file_without_the_command_limits_must_be_re_recorded(cfg, saved, tmp_path):
    """A file recorded before the acceleration limits and wheel geometry were part of the signature."""
    with np.load(saved, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["metadata"][()]))
    for k in ("linear_acceleration", "angular_acceleration", "wheel_radius", "wheel_separation"):
        del meta["action"][k]
    arrays["metadata"] = np.array(json.dumps(meta, sort_keys=True))
    old = tmp_path / "old.npz"
    np.savez(old, **arrays)
    dm.load(old)  # still a well-formed file
    with pytest.raises(ConfigError) as err:
        dm.load_for_config(old, cfg)
    msg = str(err.value)
    assert "action.linear_acceleration: missing from the file (config has 2.5)" in msg
    assert "action.wheel_separation: missing from the file (config has 0.287)" in msg
    assert "re-record it (python -m darcjax.collect)" in msg


def test_corrupt_or_truncated_files_refused(saved, tmp_path):
    raw = saved.read_bytes()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ConfigError, match="truncated or corrupt"):
        dm.load(cut)
    # one flipped byte inside the obs array's data (the zip's CRC or the sha256 catches it)
    with zipfile.ZipFile(saved) as z:
        info = z.getinfo("obs.npy")
    flipped = bytearray(raw)
    flipped[info.header_offset + 200] ^= 0xFF
    bad = tmp_path / "flipped.npz"
    bad.write_bytes(bytes(flipped))
    with pytest.raises(ConfigError, match="corrupt"):
        dm.load(bad)
    # a well-formed file whose arrays no longer match the metadata's checksum
    with np.load(saved, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["reward"] = arrays["reward"] + 1.0
    tampered = tmp_path / "tampered.npz"
    np.savez(tampered, **arrays)
    with pytest.raises(ConfigError, match="checksum mismatch"):
        dm.load(tampered)
    # metadata claiming another format, and a file that is not an npz at all
    meta = json.loads(str(arrays["metadata"][()]))
    arrays["metadata"] = np.array(json.dumps({**meta, "format": "something-else"}))
    np.savez(tmp_path / "other.npz", **arrays)
    with pytest.raises(ConfigError, match="not a darcjax demonstration file"):
        dm.load(tmp_path / "other.npz")
    (tmp_path / "text.npz").write_text("hello")
    with pytest.raises(ConfigError, match="truncated or corrupt"):
        dm.load(tmp_path / "text.npz")
    with pytest.raises(ConfigError, match="file not found"):
        dm.load(tmp_path / "missing.npz")


def test_cli_records_the_same_file_as_the_api(demos, tmp_path, capsys):
    out = tmp_path / "cli.npz"
    quick = str(cfglib.builtin_config_path("quick"))
    # the CLI reads the config as is; pass the same env settings through a derived config file
    cfg_file = tmp_path / "c.yaml"
    cfg_file.write_text(f"base: {quick}\nenv:\n  num_envs: 4\n  lidar_noise: 0.01\n")
    rc = collect_cli.main(
        [
            "--config",
            str(cfg_file),
            "--transitions",
            str(N),
            "--out",
            str(out),
            "--seed",
            str(SEED),
            "--max-episode-steps",
            str(STEPS),
            "--num-envs",
            str(N_ENVS),
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "planner success rate" in text and "kept rewards" in text and "positive_share" in text
    back = dm.load(out)
    for k, a in demos.arrays().items():
        np.testing.assert_array_equal(back.arrays()[k], a)


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--transitions", "0"], "--transitions must be at least 1"),
        (["--arenas", "corridor_3m,nowhere"], "unknown arena 'nowhere'"),
        (["--arenas", "maze,maze"], "listed twice"),
        (["--max-episode-steps", "0"], "--max-episode-steps must be at least 1"),
        (["--num-envs", "-1"], "--num-envs must be at least 1"),
        (["--out", "x.txt"], "must end in .npz"),
        (["--config", "missing.yaml"], "config file not found"),
        (["--transitions", "ten"], "invalid int value"),
        (["--set", "planner.resolution=0"], "planner.resolution: Input should be greater than 0"),
        (["--set", "planner.speed=1"], "planner.speed: unknown key"),
    ],
)
def test_cli_bad_input_exits_2_with_one_line(args, says, tmp_path, capsys):
    base = {
        "--config": str(cfglib.builtin_config_path("quick")),
        "--transitions": "10",
        "--out": str(tmp_path / "d.npz"),
    }
    for flag, value in zip(args[::2], args[1::2], strict=False):
        base[flag] = value
    argv = [x for kv in base.items() for x in kv] + [a for a in args if a.startswith("--") and a not in base]
    with pytest.raises(SystemExit) as e:
        collect_cli.parse_args(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert says in err and len(err.splitlines()) == 1
    assert not (tmp_path / "d.npz").exists()


def test_the_configs_planner_section_drives_the_expert(cfg, demos):
    tuned = cfg.replace(planner={"heading_gain": 0.5})
    other = dm.collect(tuned, STEPS, seed=SEED, max_episode_steps=STEPS, num_envs=N_ENVS, log=lambda _: None)
    assert other.metadata["planner"]["heading_gain"] == 0.5
    assert demos.metadata["planner"] == cfg.planner.to_dict()
    # same tasks (seed), another turn gain: other commands
    assert not np.allclose(other.transitions.action, demos.transitions.action[:STEPS])


def test_cli_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "d.npz"
    out.write_bytes(b"old")
    with pytest.raises(SystemExit) as e:
        collect_cli.parse_args(
            ["--config", str(cfglib.builtin_config_path("quick")), "--transitions", "5", "--out", str(out)]
        )
    assert e.value.code == 2 and "already exists" in capsys.readouterr().err
    assert out.read_bytes() == b"old"


def test_shipped_darc_pee_demonstrations_load():
    cfg = cfglib.load(cfglib.builtin_config_path("darc_pee"))
    assert cfg.pools.demonstrations_into == "ordinary" and cfg.pools.mix_ratio == 0.0
    t = dm.load_for_config(cfg.pools.demonstrations, cfg)
    assert t.reward.shape == (2000,)
    meta = dm.load(cfg.pools.demonstrations).metadata
    assert meta["arenas"] == ["corridor_3m"] and meta["collection"][0]["success_rate"] >= 0.95


def test_shipped_corridor_2m_demonstrations_load_for_the_2m_ablation():
    # The paper's 2 m corridor arms (its Fig. 10): darc_pee.yaml on corridor_2m with the 2 m recording.
    over = [
        "env.arena=corridor_2m",
        "train.eval_arena=corridor_2m",
        "pools.demonstrations=demos/corridor_2m.npz",
    ]
    cfg = cfglib.load(cfglib.builtin_config_path("darc_pee"), over)
    t = dm.load_for_config(cfg.pools.demonstrations, cfg)
    assert t.reward.shape == (2000,)
    meta = dm.load(cfg.pools.demonstrations).metadata
    assert meta["arenas"] == ["corridor_2m"] and meta["collection"][0]["success_rate"] >= 0.95
