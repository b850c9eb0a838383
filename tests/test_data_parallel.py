"""Data-parallel training of one seed (train.data_parallel): averaged gradients against the one-device
update, the global excellent threshold against one pool holding every shard, the configuration's checks,
and (in a child process on 4 forced CPU devices) whole runs, a checkpoint and its resume."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _data_parallel import ALGOS, DEVICE_ALGOS, four_cpu_devices, split_update
from _tiny import TINY

from darcjax import config as cfglib
from darcjax import parallel
from darcjax.algo import Transition, pools
from darcjax.config import ConfigError, PoolsConfig
from darcjax.runlog import read_metrics

ROOT = Path(__file__).parent.parent
DETERMINISTIC = ("wall_s", "eval_wall_s", "env_steps_per_s")


def _close_updates(r: dict) -> None:
    assert r["moved"] > 1e-3  # the updates changed the critics: the comparison is not of untouched params
    assert r["state_diff"] <= 1e-5 * max(1.0, r["param_scale"]), r
    assert r["metrics_diff"] <= 1e-5 * max(1.0, r["metrics_scale"]), r
    assert r["replica_spread"] == 0.0, r  # every shard holds the same parameters


@pytest.mark.parametrize("algo", ALGOS)
def test_batch_split_over_shards_with_averaged_gradients_is_the_full_batch_update(algo):
    _close_updates(split_update(algo, 4, "vmap"))


def _pool(rewards: np.ndarray, capacity: int, excellent: int, quantile: float) -> pools.PoolState:
    n = len(rewards)
    rows = Transition(
        obs=np.tile(np.arange(n, dtype=np.float32)[:, None], (1, 3)),
        action=np.zeros((n, 2), np.float32),
        reward=rewards.astype(np.float32),
        next_obs=np.zeros((n, 3), np.float32),
        terminal=np.zeros(n, bool),
        truncated=np.zeros(n, bool),
    )
    cfg = PoolsConfig(ordinary_capacity=capacity, excellent_capacity=excellent, excellent_quantile=quantile)
    p = pools.init(cfg, 3, 2)
    return pools.insert(p, rows) if n else p


@pytest.mark.parametrize("quantile", [0.0, 0.1, 0.37, 1.0])
@pytest.mark.parametrize("ties", [False, True])
def test_the_shards_threshold_is_the_one_of_one_pool_holding_all_their_rows(quantile, ties):
    rng = np.random.default_rng(int(quantile * 100) + ties)
    shards, capacity = 4, 64
    sizes = [64, 0, 17, 40]  # full, empty and part-filled shards
    draw = (
        (lambda n: rng.choice([-3.0, -0.0, 0.0, 2.5, 7.0], n)) if ties else (lambda n: rng.normal(0, 50, n))
    )
    parts = [draw(n) for n in sizes]
    stacked = parallel.stack([_pool(r, capacity, 16, quantile) for r in parts])
    got = jax.vmap(lambda p: pools.repartition(p, parallel.DATA_AXIS), axis_name=parallel.DATA_AXIS)(stacked)

    joined = np.concatenate(parts)
    want = pools.repartition(_pool(joined, shards * capacity, 64, quantile)).threshold
    np.testing.assert_array_equal(np.asarray(got.threshold), np.full(shards, want))
    # independently: the (k+1)-th largest of all rows, k = floor(N P)
    k = int(np.floor(len(joined) * quantile + 1e-9))
    ref = -np.inf if k >= len(joined) else np.sort(joined.astype(np.float32))[::-1][k]
    assert float(want) == ref
    for i, r in enumerate(parts):  # each shard's excellent pool: its own rows above the global threshold
        above = np.sort(r.astype(np.float32)[r.astype(np.float32) > ref])[::-1][:16]
        size = int(got.excellent.size[i])
        np.testing.assert_array_equal(np.sort(np.asarray(got.excellent.data.reward[i][:size]))[::-1], above)


def test_shards_of_empty_pools_keep_the_infinite_threshold():
    stacked = parallel.stack([_pool(np.zeros(0), 8, 4, 0.1) for _ in range(3)])
    got = jax.vmap(lambda p: pools.repartition(p, parallel.DATA_AXIS), axis_name=parallel.DATA_AXIS)(stacked)
    assert np.all(np.asarray(got.threshold) == np.inf)


def test_global_kth_largest_is_exact_on_extreme_floats():
    values = np.array(
        [[1e-40, -1e-40, 3.4e38, -3.4e38], [0.0, -0.0, 1.0, np.nextafter(np.float32(1), 2)]], np.float32
    )
    valid = np.ones_like(values, bool)
    want = np.sort(values.ravel())[::-1]
    for k in range(values.size):
        got = jax.vmap(lambda v, m, k=k: pools.global_kth_largest(v, m, jnp.int32(k), "d"), axis_name="d")(
            values, valid
        )
        assert np.asarray(got)[0] == want[k] and np.asarray(got)[0] == np.asarray(got)[1], k


@pytest.mark.parametrize(("batch", "mix", "shards"), [(256, 0.7, 4), (16, 0.7, 4), (30, 0.5, 3), (8, 1.0, 8)])
def test_the_shards_excellent_rows_add_up_to_the_one_device_batch(batch, mix, shards):
    share = jax.vmap(lambda _: parallel.excellent_share(batch, mix, shards, "d"), axis_name="d")(
        jnp.arange(shards)
    )
    share = np.asarray(share)
    assert share.sum() == cfglib.excellent_count(batch, mix)
    assert share.max() - share.min() <= 1 and share.max() <= batch // shards


def test_sampling_takes_the_excellent_rows_asked_for():
    # ordinary rows reward -1, excellent rows reward 5: a sample's count of 5s is its excellent rows
    p = _pool(np.full(20, -1.0), 20, 10, 0.5)
    p = p.replace(excellent=_pool(np.full(10, 5.0), 10, 10, 0.5).ordinary)
    assert p.mix_ratio > 0
    for want in (0, 3, 8):
        b = pools.sample(p, jax.random.key(want), 8, jnp.int32(want))
        assert int(np.sum(np.asarray(b.reward) == 5.0)) == want
    b = pools.sample(p, jax.random.key(0), 8)  # default: round(8 * 0.7)
    assert int(np.sum(np.asarray(b.reward) == 5.0)) == 6


def test_data_parallel_sizes_must_divide():
    base = cfglib.load(ROOT / "configs" / "quick.yaml", TINY)
    assert base.train.data_parallel == 1
    assert (
        cfglib.load(ROOT / "configs" / "quick.yaml", [*TINY, "train.data_parallel=4"]).train.data_parallel
        == 4
    )
    with pytest.raises(
        ConfigError, match=r"train.data_parallel 3 must divide env.num_envs 4, agent.batch_size 16"
    ):
        cfglib.load(ROOT / "configs" / "quick.yaml", [*TINY, "train.data_parallel=3"])
    with pytest.raises(ConfigError, match="pools.excellent_capacity 500"):
        cfglib.load(ROOT / "configs" / "quick.yaml", [*TINY, "train.data_parallel=8", "env.num_envs=8"])
    with pytest.raises(ConfigError, match="train.data_parallel"):
        cfglib.load(ROOT / "configs" / "quick.yaml", [*TINY, "train.data_parallel=0"])


def test_more_devices_than_the_host_has_is_one_line_and_writes_nothing(tmp_path):
    assert jax.device_count() == 1
    with pytest.raises(ConfigError, match="needs 4 local devices, but this host has 1"):
        parallel.data_mesh(4)
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "darcjax.train",
            "--data-parallel",
            "4",
            "--out",
            str(tmp_path / "r"),
            *[a for s in TINY for a in ("--set", s)],
        ],
        capture_output=True,
        text=True,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},
        timeout=300,
    )
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and "train.data_parallel 4 needs 4 local devices" in lines[0]
    assert not (tmp_path / "r").exists()


def test_resume_refuses_a_data_parallel_flag(tmp_path):
    p = subprocess.run(
        [sys.executable, "-m", "darcjax.train", "--resume", str(tmp_path), "--data-parallel", "2"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2 and "--data-parallel" in p.stderr


@pytest.fixture(scope="module")
def four_devices(tmp_path_factory):
    """tests/_data_parallel.py in a child process with 4 CPU devices: updates, warm-up, runs."""
    out = tmp_path_factory.mktemp("dp4")
    flags = four_cpu_devices()
    p = subprocess.run(
        [sys.executable, str(ROOT / "tests" / "_data_parallel.py"), str(out)],
        capture_output=True,
        text=True,
        env={**os.environ, **flags},
        timeout=1200,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    return out, json.loads((out / "result.json").read_text())


@pytest.fixture(scope="module")
def one_device_run(tiny_finished):
    return tiny_finished


@pytest.mark.slow
def test_on_four_devices_the_split_update_is_the_one_device_update(four_devices):
    _, result = four_devices
    assert result["devices"] == 4
    assert [r["algo"] for r in result["updates"]] == list(DEVICE_ALGOS)
    for r in result["updates"]:
        _close_updates(r)


@pytest.mark.slow
def test_on_four_devices_the_warmup_threshold_is_the_global_one(four_devices):
    _, result = four_devices
    w = result["warmup"]
    # TINY: 64 warm-up transitions over 4 devices, pools of 2000 / 500 rows split in 4
    assert w["pool_shapes"] == [4, 500, 28] and w["rows"] == 64 and w["env_steps"] == 64
    assert w["distinct_rewards"] > 10
    assert w["threshold"] == [w["threshold_one_pool"]] * 4
    assert w["excellent_per_shard_ok"]


def _rows(run_dir):
    return [{k: v for k, v in r.items() if k not in DETERMINISTIC} for r in read_metrics(run_dir)]


@pytest.mark.slow
def test_on_four_devices_a_run_logs_as_one_device_does(four_devices, one_device_run):
    out, _ = four_devices
    dp, one = read_metrics(out / "whole"), read_metrics(one_device_run)
    assert [r["env_steps"] for r in dp] == [r["env_steps"] for r in one] == [84, 104, 124, 144]
    assert dp[0].keys() == one[0].keys()
    for r in dp:
        for k in ("critic_loss", "actor_loss", "q_value", "reward_mean", "excellent_fraction", "threshold"):
            assert np.isfinite(r[k]), k
        assert 0 <= r["excellent_fraction"] <= 1
    final = json.loads((out / "whole" / "eval.json").read_text())["final"]
    assert final["env_steps"] == 144 and final["episodes"] == 4


@pytest.mark.slow
def test_on_four_devices_each_shard_knows_where_its_rows_sit_in_the_whole_axis(four_devices):
    got = four_devices[1]["row_index"]
    assert got["index"] == list(range(12))
    # so environment e explores as on one device: 0.1 + 0.3 e / 11 (agent.exploration_noise_max)
    np.testing.assert_allclose(got["noise"], [0.1 + 0.3 * e / 11 for e in range(12)], rtol=1e-6)


@pytest.mark.slow
def test_on_four_devices_a_checkpoint_resumes_to_the_uninterrupted_run(four_devices):
    out, result = four_devices
    assert result["stopped_early"]
    whole, resumed = _rows(out / "whole"), _rows(out / "resumed")
    assert len(whole) == len(resumed) == 4
    for a, b in zip(whole, resumed, strict=True):
        assert a.keys() == b.keys()
        for k in a:
            np.testing.assert_allclose(a[k], b[k], rtol=1e-6, atol=1e-6, err_msg=k, equal_nan=True)
    a, b = (json.loads((out / x / "eval.json").read_text())["final"] for x in ("whole", "resumed"))
    assert a == b
