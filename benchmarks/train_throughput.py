"""Throughput of the full training loop (act, step, store, mix, learn) as compiled chunks, with a profile.

    python benchmarks/train_throughput.py --config configs/corridor_3m.yaml --num-envs 256,4096,65536
    python benchmarks/train_throughput.py --config configs/corridor_3m.yaml --batch-sizes 256,4096,32768
    python benchmarks/train_throughput.py --config configs/corridor_3m.yaml --seeds 1,16,64
    python benchmarks/train_throughput.py --config configs/corridor_3m.yaml --data-parallel 1,2,4

``--data-parallel`` sets ``train.data_parallel`` (one seed's environments, pools and batch split over that many
local devices, gradients averaged over them); on a CPU, ``XLA_FLAGS=--xla_force_host_platform_device_count=4``
makes four devices of it (they share its cores, so the rates there only show that it runs).

Prints one JSON line per (num_envs, batch, seeds, data_parallel) cell: env steps/s summed over seeds, cross updates/s, the
chunk's seconds, and a profile of one iteration from two programs of the same cell: the full chunk, and the
same chunk without learning (``updates_per_iteration`` 0: act, step, store, re-partition). ``env_share`` is
the second's time over the first's; ``bound`` names the part that takes most of the iteration (``learn``: the
U updates; ``env``: acting, stepping and storing). Compile time is excluded from the rates. XLA's flags are
the commands' (:mod:`darcjax.xla_flags`), and each line gives them.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import time
from collections.abc import Callable

import jax
import mujoco
from _compile import add_workers_option, timed_rows

from darcjax import config as cfglib
from darcjax import xla_flags
from darcjax.train import compiled, place_state
from darcjax.trainer import make_trainer, seed_keys


def _chunk_timer(cfg: cfglib.Config, seeds: int, chunks: int) -> tuple[Callable[[], float], float]:
    """Compile one cell's chunk; returns (a timer giving seconds per chunk, setup + compile seconds)."""
    tr = make_trainer(cfg)
    fns = compiled(tr)
    t0 = time.perf_counter()
    state = fns.warmup(place_state(tr, fns.init(seed_keys(0, seeds)), seeds))
    chunk = fns.chunk.lower(state, 0).compile()
    jax.block_until_ready(state)
    setup_s = time.perf_counter() - t0

    def timer() -> float:
        s, _ = chunk(state, 0)  # first call outside the timing (allocation)
        jax.block_until_ready(s)
        t = time.perf_counter()
        for c in range(1, chunks + 1):
            s, _ = chunk(s, c * cfg.train.chunk_iterations)
        jax.block_until_ready(s)
        return (time.perf_counter() - t) / chunks

    return timer, setup_s


def cell(cfg: cfglib.Config, seeds: int, chunks: int) -> Callable[[], Callable[[], dict]]:
    """A benchmark cell for :func:`timed_rows`: builds and compiles both programs, then times them."""

    def build() -> Callable[[], dict]:
        full, setup_full = _chunk_timer(cfg, seeds, chunks)
        env_only, setup_env = _chunk_timer(cfg.replace(train={"updates_per_iteration": 0}), seeds, chunks)

        def run() -> dict:
            chunk_s, env_s = full(), env_only()
            its = cfg.train.chunk_iterations
            share = env_s / chunk_s
            return {
                "arena": cfg.env.arena,
                "algo": cfg.agent.algo,
                "num_envs": cfg.env.num_envs,
                "batch_size": cfg.agent.batch_size,
                "seeds": seeds,
                "data_parallel": cfg.train.data_parallel,
                "updates_per_iteration": cfg.train.updates_per_iteration,
                "device": jax.devices()[0].device_kind,
                "devices": jax.device_count(),
                "env_steps_per_s": its * cfg.env.num_envs * seeds / chunk_s,
                "updates_per_s": its * cfg.train.updates_per_iteration * seeds / chunk_s,
                "chunk_s": chunk_s,
                "iteration_ms": 1e3 * chunk_s / its,
                "env_part_ms": 1e3 * env_s / its,
                "learn_part_ms": 1e3 * (chunk_s - env_s) / its,
                "env_share": share,
                "bound": "env" if share >= 0.5 else "learn",
                "setup_and_compile_s": setup_full + setup_env,
                "jax": jax.__version__,
                "mujoco": mujoco.__version__,
            }

        return run

    return build


def _ints(text: str | None) -> list[int | None]:
    return [int(x) for x in text.split(",")] if text else [None]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="configs/corridor_3m.yaml")
    p.add_argument("--num-envs", help="comma-separated (default: the config's)")
    p.add_argument("--batch-sizes", help="comma-separated agent.batch_size values (default: the config's)")
    p.add_argument("--seeds", default="1", help="comma-separated vmapped seed counts")
    p.add_argument(
        "--data-parallel", help="comma-separated train.data_parallel values (devices per seed; default 1)"
    )
    p.add_argument("--chunks", type=int, default=5, help="timed chunks per program")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    add_workers_option(p)
    a = p.parse_args()
    xla_flags.apply()  # as the commands do
    cells = []
    grid = itertools.product(_ints(a.num_envs), _ints(a.batch_sizes), _ints(a.seeds), _ints(a.data_parallel))
    for n, b, s, d in grid:
        over = [*a.set, *([f"env.num_envs={n}"] if n else []), *([f"agent.batch_size={b}"] if b else [])]
        over += [f"train.data_parallel={d}"] if d else []
        cells.append(cell(cfglib.load(a.config, over), s or 1, a.chunks))
    for row in timed_rows(cells, a.compile_workers):
        print(json.dumps({**row, "xla_flags": os.environ.get("XLA_FLAGS", "")}), flush=True)


if __name__ == "__main__":
    main()
