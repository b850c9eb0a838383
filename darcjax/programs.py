"""The run's XLA programs: the trainer's pure pieces vmapped over seeds, jitted, placed on the devices and
compiled side by side.

:func:`compiled` vmaps and jits ``init``, ``warmup``, ``chunk``, the evaluation and the finiteness check;
:func:`compile_programs` compiles them at once from abstract shapes; :func:`state_shardings` and
:func:`place_state` say and put where a seed-batched train state lives (the seed axis over the local
devices, or with ``train.data_parallel`` the trainer's mesh); :func:`check_run_memory` refuses a run that
cannot fit before anything is written. :class:`Recent` keeps the trainer and programs of the last few runs
of this process, so running a config again (a notebook cell re-run, a resume) builds and compiles nothing.
"""

from __future__ import annotations

import hashlib
import time
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from darcjax import memory, parallel, program_cache
from darcjax.evaluation import over_seeds
from darcjax.trainer import Trainer, finite


@dataclass
class Compiled:
    """Jitted, seed-vmapped trainer pieces (see :func:`compiled`)."""

    init: Any
    warmup: Any
    chunk: Any
    evaluate: Any
    check: Any
    trainer: Trainer
    """The trainer they come from (its mesh and specs place a data-parallel state)."""


def compiled(tr: Trainer) -> Compiled:
    """The trainer's pieces vmapped over a leading seed axis and jitted (``chunk`` takes the unbatched start
    iteration), plus ``check(state, stats)``: finiteness of the agent and of each chunk statistic (the
    threshold may be infinite)."""

    def check(state: Any, stats: Any) -> Any:
        ok = jax.tree.map(lambda x: jax.numpy.isfinite(x).all(), stats)
        # The pools' threshold is +inf before the first re-partition and -inf when all experience counts as
        # excellent (P = 1): only NaN is a fault there.
        return finite(state.agent), ok.replace(threshold=~jax.numpy.isnan(stats.threshold).any())

    return Compiled(
        init=jax.jit(jax.vmap(tr.init)),
        warmup=jax.jit(jax.vmap(tr.warmup)),
        chunk=jax.jit(jax.vmap(tr.chunk, in_axes=(0, None))),
        evaluate=over_seeds(tr.evaluate),
        check=jax.jit(check),
        trainer=tr,
    )


def _seed_sharding(seeds: int) -> NamedSharding | None:
    devices = jax.local_devices()
    if len(devices) < 2 or seeds % len(devices):
        return None
    return NamedSharding(Mesh(np.array(devices), ("seeds",)), PartitionSpec("seeds"))


def _leaf_sharding(sharding: NamedSharding, x: Any) -> NamedSharding:
    # An empty array has nothing to split; XLA hands such outputs back replicated, so they go in that way.
    return sharding if x.size else NamedSharding(sharding.mesh, PartitionSpec())


def shard_seeds(tree: Any, seeds: int) -> Any:
    """Spread the leading seed axis over all local devices when it divides evenly (else leave as is)."""
    sharding = _seed_sharding(seeds)
    if sharding is None:
        return tree
    return jax.device_put(tree, jax.tree.map(lambda x: _leaf_sharding(sharding, x), tree))


def state_shardings(tr: Trainer, state: Any, seeds: int) -> Any | None:
    """Where each leaf of a seed-batched train state (arrays or ``jax.ShapeDtypeStruct``) lives: with
    ``train.data_parallel`` > 1 the trainer's specs behind the seed axis (agent replicated; environments,
    pools and keys split over its devices; the seeds vmapped on each); otherwise the seed axis over the
    local devices when it divides evenly; None: where JAX puts it (one device)."""
    if tr.mesh is not None:
        return parallel.shardings(tr.specs, state, tr.mesh, leading=1)
    sharding = _seed_sharding(seeds)
    if sharding is None:
        return None
    return jax.tree.map(lambda x: _leaf_sharding(sharding, x), state)


def place_state(tr: Trainer, state: Any, seeds: int) -> Any:
    """``state`` put where :func:`state_shardings` says (init's output and restored checkpoints)."""
    where = state_shardings(tr, state, seeds)
    return state if where is None else jax.device_put(state, where)


@dataclass
class Programs:
    """The run's XLA executables, compiled side by side (see :func:`compile_programs`)."""

    init: Any
    warmup: Any
    chunk: Any
    evaluate: Any
    check: Any
    compile_s: float


def compile_programs(fns: Compiled, keys: jax.Array, seeds: int, identity: Any = None) -> Programs:
    """Compile init, warm-up, one chunk (with its finiteness check) and the evaluation at once, each in its
    own thread (XLA compiles with the GIL released), from abstract shapes: the compile wall is the slowest
    program's, not the sum.
    With the persistent compilation cache on (:mod:`darcjax.compile_cache`) a repeated run reads them back,
    and on one device the traced programs too (:mod:`darcjax.program_cache`: ``identity``, JSON-able, names
    what the trainer was built from besides its config, such as the demonstrations' digest).
    The state carries :func:`state_shardings`' placement (:func:`place_state`), so the executables take it
    as is."""
    t0 = time.perf_counter()
    state = jax.eval_shape(fns.init, keys)
    where = state_shardings(fns.trainer, state, seeds)
    if where is not None:
        state = jax.tree.map(lambda x, w: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=w), state, where)
    eval_keys = jax.ShapeDtypeStruct(keys.shape, keys.dtype)
    cache = program_cache.ready() if where is None and fns.trainer.mesh is None else None
    if cache is not None:
        kept, shared = cache
        parts = {
            "config": program_cache.config_part(fns.trainer.config),
            "seeds": seeds,
            "identity": identity,
        }

        def build(name: str, fn: Any, *args: Any) -> Any:
            return program_cache.compile_program(kept, name, fn, args, parts, shared)

        def chunk_and_check() -> tuple[Any, Any]:
            chunk = build("chunk", fns.chunk, state, 0)
            return chunk, build("check", fns.check, *chunk.out_info)

    else:

        def build(name: str, fn: Any, *args: Any) -> Any:
            return fn.lower(*args).compile()

        def chunk_and_check() -> tuple[Any, Any]:
            lowered = fns.chunk.lower(state, 0)
            chunk = lowered.compile()
            # The check takes the chunk's outputs as they come out of it: its shapes and its shardings.
            outputs = jax.tree.map(
                lambda info, where: jax.ShapeDtypeStruct(info.shape, info.dtype, sharding=where),
                lowered.out_info,
                chunk.output_shardings,
            )
            return chunk, fns.check.lower(*outputs).compile()

    jobs = {
        "init": lambda: build("init", fns.init, keys),
        "warmup": lambda: build("warmup", fns.warmup, state),
        "chunk": chunk_and_check,
        "evaluate": lambda: build("evaluate", fns.evaluate, state.agent, eval_keys, np.int32(0)),
    }
    with ThreadPoolExecutor(max_workers=len(jobs)) as pool:
        futures = {name: pool.submit(job) for name, job in jobs.items()}
        done = {name: f.result() for name, f in futures.items()}
    chunk, check = done.pop("chunk")
    return Programs(**done, chunk=chunk, check=check, compile_s=time.perf_counter() - t0)


def check_run_memory(tr: Trainer, fns: Compiled, keys: jax.Array, seeds: int) -> None:
    """ConfigError when the run cannot fit the devices or the host (see :mod:`darcjax.memory`)."""
    n = len(jax.local_devices())
    spread = n if n > 1 and seeds % n == 0 else 1
    if tr.mesh is not None:  # a lower bound still: the replicated agent is counted once
        spread = tr.config.train.data_parallel
    need = memory.training_need(tr, fns.init, fns.evaluate, keys, spread)
    memory.check(
        need, "lower env.num_envs, train.eval_envs, train.eval_episodes, the pools' capacities or --seeds"
    )


@dataclass
class Built:
    """What a run builds before its first step: the trainer, its jitted pieces and, once compiled, the
    programs."""

    trainer: Trainer
    fns: Compiled
    programs: Programs | None = None


class Recent:
    """What the last ``size`` builds in this process made (a run's :class:`Built`, an evaluation's jitted
    program), by everything they are built from (:meth:`key`): the whole config (as its JSON), the
    demonstrations' bytes, the number of seeds, anything else the caller names, the devices and darcjax's
    source files (their sizes and modification times: code edited and reloaded in a notebook is built
    afresh). A repeat reuses them: no env build, no trace, no compile (nor a read of the compilation cache).

    Host-side only; what is kept is pure functions and executables, so a reused run is the run built afresh.
    """

    def __init__(self, size: int) -> None:
        self.size = size
        self._built: OrderedDict[tuple, Any] = OrderedDict()

    @staticmethod
    def key(config: Any, seeds: int, demonstrations: Any = None, extra: tuple = ()) -> tuple:
        demos = None
        if demonstrations is not None:
            h = hashlib.sha256()
            for x in jax.tree.leaves(demonstrations):
                h.update(np.ascontiguousarray(x).tobytes())
            demos = h.hexdigest()
        sources = tuple(
            (str(f), st.st_size, st.st_mtime_ns)
            for f in sorted(Path(__file__).parent.rglob("*.py"))
            for st in [f.stat()]
        )
        devices = tuple(str(d) for d in jax.devices())
        return config.model_dump_json(), seeds, demos, extra, devices, sources

    def get(self, key: tuple) -> Any | None:
        built = self._built.get(key)
        if built is not None:
            self._built.move_to_end(key)
        return built

    def put(self, key: tuple, built: Any) -> Any:
        """Keep ``built`` under ``key`` (dropping the least recently used beyond ``size``); returns it."""
        self._built[key] = built
        self._built.move_to_end(key)
        while len(self._built) > self.size:
            self._built.popitem(last=False)
        return built

    def clear(self) -> None:
        self._built.clear()
