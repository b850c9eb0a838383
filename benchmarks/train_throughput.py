"""Throughput of the full training loop (act, step, store, mix, learn) as compiled chunks.

    python benchmarks/train_throughput.py --config configs/corridor_3m.yaml --num-envs 256,1024 --seeds 1,4

Prints one JSON line per (num_envs, seeds): env steps/s summed over seeds, updates/s, chunk and compile
seconds. Compile time is excluded from the rates.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import mujoco

from darcjax import cli
from darcjax import config as cfglib
from darcjax.train import compiled, shard_seeds
from darcjax.trainer import make_trainer, seed_keys


def measure(cfg: cfglib.Config, seeds: int, chunks: int) -> dict:
    tr = make_trainer(cfg)
    fns = compiled(tr)
    t0 = time.perf_counter()
    state = shard_seeds(fns.warmup(fns.init(seed_keys(0, seeds))), seeds)
    chunk = fns.chunk.lower(state, 0).compile()
    state, _ = chunk(state, 0)
    jax.block_until_ready(state)
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for c in range(1, chunks + 1):
        state, stats = chunk(state, c * cfg.train.chunk_iterations)
    jax.block_until_ready(state)
    dt = time.perf_counter() - t0
    its = chunks * cfg.train.chunk_iterations
    return {
        "arena": cfg.env.arena,
        "algo": cfg.agent.algo,
        "num_envs": cfg.env.num_envs,
        "seeds": seeds,
        "updates_per_iteration": cfg.train.updates_per_iteration,
        "batch_size": cfg.agent.batch_size,
        "device": jax.devices()[0].device_kind,
        "devices": jax.device_count(),
        "env_steps_per_s": its * cfg.env.num_envs * seeds / dt,
        "updates_per_s": its * cfg.train.updates_per_iteration * seeds / dt,
        "chunk_s": dt / chunks,
        "setup_and_compile_s": compile_s,
        "jax": jax.__version__,
        "mujoco": mujoco.__version__,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="configs/corridor_3m.yaml")
    p.add_argument("--num-envs", default="256")
    p.add_argument("--seeds", default="1")
    p.add_argument("--chunks", type=int, default=5)
    cli.add_overrides(p)
    a = p.parse_args()
    for n in (int(x) for x in a.num_envs.split(",")):
        for s in (int(x) for x in a.seeds.split(",")):
            cfg = cfglib.load(a.config, [*a.set, f"env.num_envs={n}"])
            print(json.dumps(measure(cfg, s, a.chunks)), flush=True)


if __name__ == "__main__":
    main()
