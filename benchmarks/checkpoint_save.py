"""Checkpoint save time: a config's full checkpoint tree written by orbax as device arrays and as host
(NumPy) arrays, the choice :class:`darcjax.checkpoints.Checkpoints` makes.

One JSON line per variant on stdout: ``leaves`` and ``mbytes`` of the tree, ``save_s`` the median of
``--repeats`` saves after an untimed one (each into a fresh step folder, waited on, checksums left out),
and for the host variant the transfer it adds (``to_host_s``, included in ``save_s``).

    python benchmarks/checkpoint_save.py --config configs/quick.yaml --set env.num_envs=4
    python benchmarks/checkpoint_save.py --config configs/corridor_3m.yaml --repeats 5
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import jax
import orbax.checkpoint as ocp

from darcjax import config as cfglib
from darcjax.checkpoints import _to_host, _to_saved
from darcjax.run_folder import checkpoint_tree
from darcjax.trainer import make_trainer


def save_times(tree: dict, host: bool, repeats: int, root: Path) -> tuple[list[float], list[float]]:
    """(save seconds, host-transfer seconds) of ``repeats`` orbax saves of ``tree``."""
    opts = ocp.CheckpointManagerOptions(create=True, enable_async_checkpointing=False)
    mgr = ocp.CheckpointManager(root, options=opts)
    saves, transfers = [], []
    for step in range(-1, repeats):  # step -1: untimed, so one-off set-up costs neither variant
        t0 = time.perf_counter()
        leaves = _to_host(tree) if host else _to_saved(tree)
        t1 = time.perf_counter()
        mgr.save(step + 1, args=ocp.args.Composite(state=ocp.args.StandardSave(leaves)))
        mgr.wait_until_finished()
        if step >= 0:
            saves.append(time.perf_counter() - t0)
            transfers.append(t1 - t0)
    mgr.close()
    return saves, transfers


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default=str(cfglib.builtin_config_path("quick")))
    p.add_argument("--set", action="append", default=[], help="config override, as for darcjax.train")
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    cfg = cfglib.load(a.config, a.set)
    trainer = make_trainer(cfg)
    state = jax.block_until_ready(jax.jit(trainer.init)(jax.random.PRNGKey(0)))
    tree = checkpoint_tree(state, with_pools=True)
    leaves = _to_saved(tree)
    mbytes = sum(x.nbytes for x in jax.tree.leaves(leaves)) / 2**20
    tmp = Path(tempfile.mkdtemp(prefix="darcjax-ckpt-bench-"))
    try:
        for host in (False, True):
            saves, transfers = save_times(tree, host, a.repeats, tmp / ("host" if host else "device"))
            row = {
                "variant": "host" if host else "device",
                "config": a.config,
                "overrides": a.set,
                "leaves": len(leaves),
                "mbytes": round(mbytes, 3),
                "save_s": round(statistics.median(saves), 4),
                "to_host_s": round(statistics.median(transfers), 4) if host else None,
                "repeats": a.repeats,
                "device": jax.devices()[0].device_kind,
                "jax": jax.__version__,
                "orbax": ocp.__version__,
            }
            print(json.dumps(row), flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
