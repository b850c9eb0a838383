"""Data-parallel checks shared by tests/test_data_parallel.py: in that process on one device (the shards
emulated by a ``vmap`` that names the axis, which the collectives accept as they do ``shard_map``'s), and in
a child process on 4 forced CPU devices (``python tests/_data_parallel.py OUT_DIR``, which writes
``OUT_DIR/result.json``).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

ROOT = Path(__file__).parent.parent
sys.path.insert(0, str(Path(__file__).parent))

from _tiny import TINY  # noqa: E402

from darcjax import parallel  # noqa: E402
from darcjax.algo import Transition, make_agent  # noqa: E402
from darcjax.config import AgentConfig  # noqa: E402
from darcjax.parallel import DATA_AXIS  # noqa: E402

OBS, ACT = 6, 2
ALGOS = ("darc", "td3", "ddpg", "da_ddpg")
DEVICE_ALGOS = ("darc",)
"""Checked on 4 real devices too (DARC: two actors and two critics through the gradient step every agent
shares; the other three agents are checked on the emulated shards only, as each agent costs a compile of
about a minute on a 2-core machine)."""
SMALL = {"actor_hidden": (16, 16), "critic_hidden": (16, 16, 16), "batch_size": 32}


def four_cpu_devices() -> dict[str, str]:
    """Environment variables for a child process on 4 forced CPU devices, with the suite's XLA flags kept
    (tests/conftest.py: its optimisation level)."""
    return {
        "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=4",
        "JAX_PLATFORMS": "cpu",
    }


UPDATES = 2  # TD3 steps its actor on the 2nd


def full_batch(minibatches: int, batch_size: int, key: jax.Array) -> Transition:
    k = jax.random.split(key, 5)
    shape = (minibatches, batch_size)
    return Transition(
        obs=jax.random.normal(k[0], (*shape, OBS)),
        action=jax.random.uniform(k[1], (*shape, ACT), minval=-1, maxval=1),
        reward=10 * jax.random.normal(k[2], shape),
        next_obs=jax.random.normal(k[3], (*shape, OBS)),
        terminal=jax.random.bernoulli(k[4], 0.2, shape),
        truncated=jnp.zeros(shape, bool),
    )


def _split(tree: object, shards: int) -> object:
    """(updates, minibatches, B, ...) -> (shards, updates, minibatches, B / shards, ...): shard i takes rows
    [i B/D, (i+1) B/D) of every minibatch."""

    def one(x: jax.Array) -> jax.Array:
        u, m, b = x.shape[:3]
        return jnp.moveaxis(x.reshape(u, m, shards, b // shards, *x.shape[3:]), 2, 0)

    return jax.tree.map(one, tree)


def split_update(algo: str, shards: int, mode: str) -> dict:
    """UPDATES updates of ``algo`` on the same full batches and smoothing noise: once on one device
    (``agent.update_with_noise``), once with every batch split over ``shards`` shards whose agent averages
    over the data axis (``mode``: ``"vmap"``, emulated on one device; ``"devices"``, ``shard_map`` over that
    many devices). Returns the largest differences: of every parameter and optimiser leaf, of the metrics,
    and between the shards' own copies of the state."""
    cfg = AgentConfig(algo=algo, **SMALL)
    single = make_agent(cfg, OBS, ACT)
    split = make_agent(cfg, OBS, ACT, DATA_AXIS)
    state = single.init(jax.random.key(1))
    keys = jax.random.split(jax.random.key(2), UPDATES)
    # (UPDATES, minibatches, B, ...): one full batch and its smoothing noise per update
    batches = jax.vmap(lambda k: full_batch(single.minibatches, cfg.batch_size, k))(keys)
    noises = jax.vmap(single.sample_noise)(jax.vmap(lambda k: jax.random.fold_in(k, 7))(keys), batches)

    def run_single(s: object) -> tuple:
        def one(s: object, bn: tuple) -> tuple:
            s, m, _ = single.update_with_noise(s, *bn)
            return s, m

        return jax.lax.scan(one, s, (batches, noises))

    def run_shard(s: object, bs: object, ns: object) -> tuple:
        def one(s: object, bn: tuple) -> tuple:
            s, m, _ = split.update_with_noise(s, *bn)
            return s, m

        return jax.lax.scan(one, s, (bs, ns))

    want_state, want_metrics = jax.jit(run_single)(state)
    bs, ns = _split(batches, shards), _split(noises, shards)
    if mode == "vmap":
        f = jax.vmap(run_shard, in_axes=(None, 0, 0), axis_name=DATA_AXIS)
        got_state, got_metrics = jax.jit(f)(state, bs, ns)
    else:
        from jax.sharding import Mesh, PartitionSpec

        mesh = Mesh(np.array(jax.devices()[:shards]), (DATA_AXIS,))

        def body(s: object, b: object, n: object) -> tuple:
            local = jax.tree.map(lambda x: x[0], (b, n))
            s, m = run_shard(s, *local)
            return jax.tree.map(lambda x: x[None], (s, m))

        # as the trainer runs its chunk; out: every shard's own copy, to compare them
        f = parallel.shard_map(
            body,
            mesh,
            (PartitionSpec(), PartitionSpec(DATA_AXIS), PartitionSpec(DATA_AXIS)),
            PartitionSpec(DATA_AXIS),
        )
        got_state, got_metrics = jax.jit(f)(state, bs, ns)

    def largest(a: object, b: object) -> float:
        pairs = zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
        return max(float(jnp.max(jnp.abs(x - y))) for x, y in pairs)

    def largest_scale(a: object) -> float:
        return max(float(jnp.max(jnp.abs(x))) for x in jax.tree.leaves(a))

    first = jax.tree.map(lambda x: x[0], got_state)
    return {
        "algo": algo,
        "state_diff": largest(jax.tree.map(lambda x: x.astype(jnp.float32), want_state), first),
        "param_scale": largest_scale(want_state.critics),
        "moved": largest(state.critics, want_state.critics),
        "metrics_diff": largest(want_metrics, jax.tree.map(lambda x: x[0], got_metrics)),
        "metrics_scale": largest_scale(want_metrics),
        "replica_spread": max(
            float(jnp.max(jnp.abs(x - x[:1]))) for x in jax.tree.leaves(got_state) if x.ndim > 0
        ),
    }


def _tiny_config(*extra: str):
    from darcjax import config as cfglib

    return cfglib.load(ROOT / "configs" / "quick.yaml", [*TINY, *extra])


def _threshold_after_warmup(shards: int) -> dict:
    """Init and warm-up of the tiny config over ``shards`` devices; the state's threshold beside the one
    ``pools.repartition`` finds on one pool holding every shard's valid rows, and each shard's excellent
    pool beside its rows above that threshold."""
    from darcjax.algo import pools
    from darcjax.train import compiled, place_state
    from darcjax.trainer import make_trainer, seed_keys

    cfg = _tiny_config(f"train.data_parallel={shards}")
    tr = make_trainer(cfg)
    fns = compiled(tr)
    state = fns.warmup(place_state(tr, fns.init(seed_keys(0, 1)), 1))
    p = jax.tree.map(lambda x: np.asarray(x)[0], state.pools)  # seed 0: (shards, ...) leaves
    rows = []
    for i in range(shards):
        ring = jax.tree.map(lambda x, i=i: x[i], p.ordinary)
        rows.append(jax.tree.map(lambda x, n=int(ring.size): x[:n], ring.data))
    joined = jax.tree.map(lambda *xs: np.concatenate(xs), *rows)
    one = pools.init(cfg.pools, tr.env.observation_size, tr.env.action_size)
    want = float(pools.repartition(pools.insert(one, joined)).threshold)
    excellent_ok = all(
        int(p.excellent.size[i]) == int(np.sum(rows[i].reward > want))
        and np.array_equal(
            np.sort(p.excellent.data.reward[i][: int(p.excellent.size[i])]),
            np.sort(rows[i].reward[rows[i].reward > want]),
        )
        for i in range(shards)
    )
    return {
        "threshold": [float(t) for t in p.threshold],
        "threshold_one_pool": want,
        "rows": int(joined.reward.shape[0]),
        "distinct_rewards": int(np.unique(joined.reward).size),
        "excellent_per_shard_ok": bool(excellent_ok),
        "pool_shapes": list(p.ordinary.data.obs.shape),
        "env_steps": int(np.asarray(state.env_steps)[0]),
    }


def _row_index(shards: int) -> dict:
    """parallel.row_index of 3 rows per shard, and the exploration noise the trainer gives those rows
    (0.1 to 0.4 over 3 * ``shards`` environments), gathered from ``shards`` devices in shard order."""
    from darcjax import parallel
    from darcjax.algo import common
    from darcjax.config import AgentConfig

    cfg = AgentConfig(exploration_noise=0.1, exploration_noise_max=0.4)
    n = 3 * shards

    def local() -> tuple:
        index = parallel.row_index(3, parallel.DATA_AXIS)
        return index, common.exploration_scales(cfg, index, n)

    mesh = parallel.data_mesh(shards)
    index, noise = jax.jit(parallel.shard_map(local, mesh, (), (parallel.SHARDED, parallel.SHARDED)))()
    return {"index": [int(i) for i in index], "noise": [float(x) for x in np.asarray(noise)[:, 0]]}


def _runs(out: Path) -> dict:
    """The tiny config over 4 devices: a whole run, and one stopped after 2 chunks then resumed."""
    from darcjax import config as cfglib
    from darcjax.train import run

    cfg = _tiny_config("train.data_parallel=4")
    quiet = {"progress": False, "log": lambda *_: None}
    run(cfg, out / "whole", **quiet)
    partial = run(cfg, out / "resumed", stop_after_chunks=2, **quiet)
    run(cfglib.load(out / "resumed" / "config.yaml"), out / "resumed", resume=True, **quiet)
    return {"stopped_early": partial.final == {}}


def main(out: Path) -> None:
    from darcjax import compile_cache

    # A cache of this call's own: the whole run compiles, the stopped and the resumed run read it back.
    compile_cache.enable(out / "jax-cache")
    result = {"devices": jax.device_count()}
    result["updates"] = [split_update(a, 4, "devices") for a in DEVICE_ALGOS]
    result.update(_runs(out))
    result["row_index"] = _row_index(4)
    result["warmup"] = _threshold_after_warmup(
        4
    )  # after the runs: their init and warm-up programs are cached
    (out / "result.json").write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
