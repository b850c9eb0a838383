"""Agent update throughput: jitted ``lax.scan`` of updates, vmapped over seeds, compile excluded.

One JSON line per (algo, batch_size, seeds) on stdout. ``updates_per_s`` counts agent updates per second of
each seed (one DARC / DA-DDPG update = one cross update of both pairs, 2 minibatches; TD3 and DDPG: 1);
``seed_updates_per_s`` multiplies by the seeds and ``samples_per_s`` by the transitions each update reads.

    python benchmarks/update_throughput.py                          # full sweep (for the GPU)
    python benchmarks/update_throughput.py --algos darc td3 --batch-sizes 256 --seeds 1 4 --updates 20
    python benchmarks/update_throughput.py --with-pools             # also sample from the pools each update
    python benchmarks/update_throughput.py --compile-workers 16     # compile all cells side by side first

Compilation is ahead of time and excluded from the rates; with ``--compile-workers`` above 1 every cell is
compiled first, in parallel threads (``compile_s`` is then that cell's compile under contention), and the
cells are then timed one after another.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from _compile import add_workers_option, timed_rows

from darcjax.algo import Transition, make_agent, pools
from darcjax.config import AgentConfig, PoolsConfig

OBS, ACT = 28, 2


def random_transitions(key: jax.Array, shape: tuple[int, ...]) -> Transition:
    k = jax.random.split(key, 4)
    return Transition(
        obs=jax.random.uniform(k[0], (*shape, OBS)),
        action=jax.random.uniform(k[1], (*shape, ACT), minval=-1, maxval=1),
        reward=jax.random.normal(k[2], shape),
        next_obs=jax.random.uniform(k[3], (*shape, OBS)),
        terminal=jnp.zeros(shape, bool),
        truncated=jnp.zeros(shape, bool),
    )


def prepare(
    algo: str,
    batch_size: int,
    seeds: int,
    updates: int,
    repeats: int,
    pool_capacity: int,
    compute_dtype: str = "float32",
) -> Callable[[], dict]:
    """Build and compile one cell; returns the function that times it and gives its JSON row."""
    cfg = AgentConfig(algo=algo, batch_size=batch_size, compute_dtype=compute_dtype)
    agent = make_agent(cfg, OBS, ACT)
    key = jax.random.key(0)
    states = jax.vmap(agent.init)(jax.random.split(key, seeds))
    shape = (agent.minibatches, batch_size)

    if pool_capacity:
        pcfg = PoolsConfig(ordinary_capacity=pool_capacity, excellent_capacity=pool_capacity // 10)

        def fill(k: jax.Array) -> pools.PoolState:
            p = pools.insert(pools.init(pcfg, OBS, ACT), random_transitions(k, (pool_capacity,)))
            return pools.repartition(p)

        data = jax.jit(jax.vmap(fill))(jax.random.split(jax.random.key(1), seeds))

        def get_batch(data: pools.PoolState, k: jax.Array) -> Transition:
            return pools.sample_minibatches(data, k, agent.minibatches, batch_size)
    else:
        # A fixed batch per seed: measures the update alone.
        data = jax.vmap(lambda k: random_transitions(k, shape))(jax.random.split(jax.random.key(1), seeds))

        def get_batch(data: Transition, k: jax.Array) -> Transition:
            return data

    def one_seed(state, data, key):  # noqa: ANN001, ANN202
        def body(state, k):  # noqa: ANN001, ANN202
            k_batch, k_update = jax.random.split(k)
            state, metrics = agent.update(state, get_batch(data, k_batch), k_update)
            return state, metrics["critic_loss"]

        return jax.lax.scan(body, state, jax.random.split(key, updates))

    run = jax.jit(jax.vmap(one_seed), donate_argnums=0)
    keys = jax.random.split(jax.random.key(2), seeds)
    t0 = time.perf_counter()
    compiled = run.lower(states, data, keys).compile()
    compile_s = time.perf_counter() - t0
    meta = {"algo": algo, "batch_size": batch_size, "seeds": seeds, "compute_dtype": compute_dtype}
    return lambda: (
        measure(compiled, (states, data, keys), meta, agent.minibatches, updates, repeats)
        | {
            "with_pools": bool(pool_capacity),
            "compile_s": round(compile_s, 2),
        }
    )


def measure(compiled: Any, args: tuple, meta: dict, minibatches: int, updates: int, repeats: int) -> dict:
    """Best of ``repeats`` timed runs of a compiled ``updates``-long scan, after one warm-up run."""
    states, data, keys = args
    states, losses = compiled(states, data, keys)  # warm-up run
    jax.block_until_ready((states, losses))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        states, losses = compiled(states, data, keys)
        jax.block_until_ready((states, losses))
        times.append(time.perf_counter() - t0)
    ups = updates / min(times)
    seeds, batch_size = meta["seeds"], meta["batch_size"]
    device = jax.devices()[0]
    return {
        **meta,
        "device": f"{device.platform}:{device.device_kind}",
        "updates_per_s": round(ups, 2),
        "seed_updates_per_s": round(ups * seeds, 2),
        "samples_per_s": round(ups * seeds * minibatches * batch_size, 1),
        "minibatches": minibatches,
        "updates": updates,
        "repeats": repeats,
        "finite": bool(jnp.all(jnp.isfinite(losses))),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--algos", nargs="+", default=["darc", "td3", "ddpg", "da_ddpg"])
    parser.add_argument("--batch-sizes", nargs="+", type=int, default=[256, 1024, 4096])
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 4, 16])
    parser.add_argument("--updates", type=int, default=200, help="updates per timed scan")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs; the best is reported")
    parser.add_argument(
        "--with-pools", action="store_true", help="sample each update's batch from filled pools (M=0.7)"
    )
    parser.add_argument(
        "--pool-capacity", type=int, default=100_000, help="ordinary rows per seed (--with-pools)"
    )
    parser.add_argument(
        "--compute-dtypes",
        nargs="+",
        default=["float32"],
        choices=["float32", "bfloat16"],
        help="agent.compute_dtype values (what the layers compute in)",
    )
    add_workers_option(parser)
    args = parser.parse_args()
    pool_capacity = args.pool_capacity if args.with_pools else 0
    cells = [
        (algo, batch_size, seeds, args.updates, args.repeats, pool_capacity, dtype)
        for algo in args.algos
        for batch_size in args.batch_sizes
        for seeds in args.seeds
        for dtype in args.compute_dtypes
    ]
    for row in timed_rows([lambda c=c: prepare(*c) for c in cells], args.compile_workers):
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
