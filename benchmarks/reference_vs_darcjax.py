"""End-to-end env steps/s of the reference pipeline and of darcjax's compiled loop on one config, one device.

    python benchmarks/reference_vs_darcjax.py [--config configs/quick.yaml] [--set section.field=value ...]
        [--device cpu|cuda] [--env-device cpu|cuda] [--reference-steps N] [--chunks C] [--torch-threads T]
        [--darcjax-config configs/NAME.yaml] [--darcjax-set section.field=value ...]

Both run the same training iteration (act, step, store, re-partition every K, U cross updates per
env.num_envs env steps) from the same config in one process:

- reference (benchmarks/reference): one env stepped from Python, NumPy pools, torch DARC; ``N`` trained
  steps (default one darcjax chunk) after its warm-up, no evaluation;
- darcjax: the trainer's compiled chunk (``darcjax.train.compiled``) after init, warm-up and one untimed
  chunk (its compilation), ``C`` timed chunks.

``--darcjax-config`` / ``--darcjax-set`` give darcjax a config of its own (default: the same one), to time
the reference on the paper's settings against darcjax on settings chosen for speed (more environments,
fewer updates per env step); the lines then name both, and the ratio compares pipelines, not one iteration.

Set-up, compilation and warm-up are excluded from both rates. ``--device`` is darcjax's JAX device and the
reference's torch device; ``--env-device`` is the reference env's JAX device (default cpu, where the paper's
code runs its simulator). Prints one JSON line per pipeline, then one with the ratio darcjax / reference of
env steps/s, the device and the versions.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for `benchmarks.reference` as a script

# Imported first: it sets the JAX and OpenMP environment before jax and torch load.
from benchmarks.reference import train as reference  # noqa: E402, I001
from benchmarks.reference.darc import unsupported  # noqa: E402

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402

from darcjax import __version__, cli  # noqa: E402
from darcjax import config as cfglib  # noqa: E402
from darcjax.train import compiled  # noqa: E402
from darcjax.trainer import make_trainer, seed_keys  # noqa: E402


def measure_darcjax(cfg: cfglib.Config, chunks: int) -> dict:
    """Env steps/s and cross updates/s of ``chunks`` compiled chunks of one seed."""
    tr = make_trainer(cfg)
    fns = compiled(tr)
    t0 = time.perf_counter()
    state = fns.warmup(fns.init(seed_keys(cfg.train.seed, 1)))
    chunk = fns.chunk.lower(state, 0).compile()
    state, _ = chunk(state, 0)
    jax.block_until_ready(state)
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for c in range(1, chunks + 1):
        state, _ = chunk(state, c * cfg.train.chunk_iterations)
    jax.block_until_ready(state)
    dt = time.perf_counter() - t0
    its = chunks * cfg.train.chunk_iterations
    return {
        "pipeline": "darcjax",
        "trained_steps": its * cfg.env.num_envs,
        "updates": its * cfg.train.updates_per_iteration,
        "seconds": dt,
        "env_steps_per_s": its * cfg.env.num_envs / dt,
        "updates_per_s": its * cfg.train.updates_per_iteration / dt,
        "setup_compile_warmup_s": compile_s,
        "jax_device": jax.devices()[0].device_kind,
    }


def measure_reference(
    cfg: cfglib.Config, steps: int, device: str, env_device: str, threads: int | None
) -> dict:
    final = reference.run(
        cfg, device=device, env_device=env_device, steps=steps, evaluate=False, torch_threads=threads
    )
    keep = (
        "trained_steps",
        "updates",
        "env_steps_per_s",
        "updates_per_s",
        "compile_s",
        "warmup_s",
        "seconds",
    )
    return {
        "pipeline": "reference",
        **{k: final[k] for k in keep},
        "torch_device": final["device"],
        "env_device": env_device,
        "torch_threads": final["torch_threads"],
    }


def main() -> None:
    p = cli.Parser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", default="configs/quick.yaml")
    cli.add_overrides(p)
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    p.add_argument("--env-device", choices=("cpu", "cuda"), default="cpu")
    p.add_argument("--reference-steps", type=int, help="reference trained steps (default: one darcjax chunk)")
    p.add_argument("--chunks", type=int, default=3, help="timed darcjax chunks (default 3)")
    p.add_argument("--torch-threads", type=int, help="torch intra-op threads (default: torch's)")
    p.add_argument("--darcjax-config", help="darcjax's config (default: --config, with --set)")
    p.add_argument(
        "--darcjax-set", action="append", default=[], metavar="KEY=VALUE", help="override of darcjax's config"
    )
    a = p.parse_args()
    own = a.darcjax_config is not None or bool(a.darcjax_set)
    dpath, dsets = (a.darcjax_config or a.config, a.darcjax_set) if own else (a.config, a.set)
    try:
        cfg = cfglib.load(a.config, a.set)
        dcfg = cfglib.load(dpath, dsets)
    except cfglib.ConfigError as e:
        p.error(str(e))
    if cfg.agent.algo != "darc":
        p.error(f"the reference pipeline implements DARC only (agent.algo is {cfg.agent.algo!r})")
    if off := unsupported(cfg.agent):
        p.error(f"the reference pipeline implements the paper's DARC, without {', '.join(off)} (--config)")
    steps = a.reference_steps or cfg.train.chunk_iterations * cfg.env.num_envs

    def settings(c: cfglib.Config, path: str, overrides: list[str]) -> dict:
        return {
            "config": path,
            "overrides": overrides,
            "arena": c.env.arena,
            "num_envs": c.env.num_envs,
            "updates_per_iteration": c.train.updates_per_iteration,
            "batch_size": c.agent.batch_size,
        }

    common = settings(cfg, a.config, a.set)
    dcommon = settings(dcfg, dpath, dsets)
    ref = measure_reference(cfg, steps, a.device, a.env_device, a.torch_threads)
    print(json.dumps({**common, **ref}), flush=True)
    with reference.on_device(a.device):
        djx = measure_darcjax(dcfg, a.chunks)
    print(json.dumps({**dcommon, **djx}), flush=True)
    summary = {
        **common,
        **({"darcjax_settings": dcommon} if own else {}),
        "ratio_env_steps_per_s": djx["env_steps_per_s"] / ref["env_steps_per_s"],
        "ratio_updates_per_s": djx["updates_per_s"] / ref["updates_per_s"],
        "darcjax_env_steps_per_s": djx["env_steps_per_s"],
        "reference_env_steps_per_s": ref["env_steps_per_s"],
        "device": a.device,
        "jax_device": djx["jax_device"],
        "env_device": a.env_device,
        "host": platform.processor() or platform.machine(),
        "darcjax": __version__,
        **reference.versions(),
    }
    print(json.dumps(summary), flush=True)


if __name__ == "__main__":
    main()
