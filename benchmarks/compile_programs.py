"""Trace and compile seconds of each program ``python -m darcjax.train`` builds, one after another.

One JSON line: for init, warm-up, one chunk and the evaluation, the seconds of tracing and lowering
(``trace_s``), of XLA's compile (``compile_s``) and the lowered program's size (``hlo_mb``, MB of StableHLO
text, constants included). The persistent compilation cache is off, so every figure is a cold compile.
``python -m darcjax.train`` compiles the four side by side, so its "compiled in" line is about the slowest of
them, not the sum. XLA's flags are the commands' (:mod:`darcjax.xla_flags`), and the line gives them.

    python benchmarks/compile_programs.py --config configs/corridor_3m.yaml
    python benchmarks/compile_programs.py --config configs/general.yaml --programs init evaluate
    python benchmarks/compile_programs.py --config configs/corridor_3m_fast.yaml --programs init agent_init env_reset pools_init
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import numpy as np

from darcjax import __version__, xla_flags
from darcjax import config as cfglib
from darcjax.algo import pools
from darcjax.train import compiled
from darcjax.trainer import make_trainer

PROGRAMS = ("init", "warmup", "chunk", "evaluate")
INIT_PARTS = ("agent_init", "env_reset", "pools_init")
"""The init program's three parts, each compiled alone (one seed; asked for by name): the networks and
optimiser states, the environments' first reset from the start bank, and the empty pools."""


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="configs/corridor_3m.yaml")
    p.add_argument("--programs", nargs="+", choices=PROGRAMS + INIT_PARTS, default=list(PROGRAMS))
    p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    a = p.parse_args()
    xla_flags.apply()  # as the commands do
    jax.config.update("jax_enable_compilation_cache", False)
    cfg = cfglib.load(a.config, a.set)
    t0 = time.perf_counter()
    tr = make_trainer(cfg)
    build_s = time.perf_counter() - t0
    fns = compiled(tr)
    keys = jax.random.split(jax.random.key(cfg.train.seed), 1)
    state = jax.eval_shape(fns.init, keys)
    eval_keys = jax.ShapeDtypeStruct(keys.shape, keys.dtype)
    args = {
        "init": (fns.init, (keys,)),
        "warmup": (fns.warmup, (state,)),
        "chunk": (fns.chunk, (state, 0)),
        "evaluate": (fns.evaluate, (state.agent, eval_keys, np.int32(0))),
        "agent_init": (jax.jit(jax.vmap(tr.agent.init)), (keys,)),
        "env_reset": (jax.jit(jax.vmap(lambda k: tr.env.reset_batch(k, cfg.env.num_envs))), (keys,)),
        "pools_init": (
            jax.jit(lambda: pools.init(cfg.pools, tr.env.observation_size, tr.env.action_size)),
            (),
        ),
    }
    row: dict = {
        "config": a.config,
        "set": a.set,
        "device": str(jax.devices()[0].device_kind),
        "darcjax": __version__,
        "jax": jax.__version__,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "build_s": round(build_s, 2),
    }
    for name in a.programs:
        fn, fn_args = args[name]
        t = time.perf_counter()
        lowered = fn.lower(*fn_args)
        t1 = time.perf_counter()
        lowered.compile()
        t2 = time.perf_counter()
        row[name] = {
            "trace_s": round(t1 - t, 2),
            "compile_s": round(t2 - t1, 2),
            "hlo_mb": round(len(lowered.as_text()) / 1e6, 2),
        }
    print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
