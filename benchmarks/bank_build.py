"""Start-bank build time: ``make(arena)`` cold (no cache file) and from the cache file, and the host part
(layouts, grids, goals) alone.

    python benchmarks/bank_build.py --arena mix --layouts 4096

One JSON line per arena: the bank size, ``host_s`` (layouts, occupancy grids, distance fields, goals: no
JAX), ``cold_s`` (``make`` with an empty cache folder: the host part, the model and the start scans with
their compilation), ``cached_s`` (``make`` again, loading the file the cold build wrote), the cache file's
size, device and versions. The cache folder is a fresh temporary one (``DARCJAX_CACHE_DIR``), so the user's
is neither read nor written.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import jax
import mujoco

from darcjax.config import PROCEDURAL_ARENAS, EnvConfig
from darcjax.env import layouts


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--arena", nargs="+", default=["mix"])
    p.add_argument(
        "--layouts", type=int, default=None, help="bank size (default: the config's for each arena)"
    )
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as d:
        os.environ["DARCJAX_CACHE_DIR"] = d
        from darcjax.env import bank, make

        for arena in a.arena:
            fields = (
                "mix_layouts",
                "heldout_layouts",
                "validation_layouts",
                "random_layouts",
                "start_variants",
            )
            size = {} if a.layouts is None else dict.fromkeys(fields, a.layouts)
            cfg = EnvConfig(arena=arena, **size).resolved()
            t = time.perf_counter()
            bank.host_bank(None if arena in PROCEDURAL_ARENAS else layouts.arena(arena), cfg)
            host = time.perf_counter() - t
            t = time.perf_counter()
            env = make(arena, **size)
            cold = time.perf_counter() - t
            t = time.perf_counter()
            make(arena, **size)
            cached = time.perf_counter() - t
            files = list((Path(d) / "banks").glob("*.npz"))
            row = {
                "arena": arena,
                "variants": env.num_variants,
                "slots": len(env.slots),
                "grid_resolution": env.config.grid_resolution,
                "host_s": round(host, 2),
                "cold_s": round(cold, 2),
                "cached_s": round(cached, 2),
                "cache_mb": round(sum(f.stat().st_size for f in files) / 2**20, 1),
                "device": str(jax.devices()[0].device_kind),
                "jax": jax.__version__,
                "mujoco": mujoco.__version__,
            }
            print(json.dumps(row), flush=True)
            for f in files:
                f.unlink()


if __name__ == "__main__":
    main()
