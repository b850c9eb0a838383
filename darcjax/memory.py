"""Lower bounds on the memory a run or an evaluation needs, checked against the machine before any work.

Each bound adds only buffers that must exist at the same time, taken from the programs' shapes
(``jax.eval_shape``, nothing is allocated): the train state (agent, pools, every environment) twice, since a
chunk's output is written while its input is alive; an evaluation round's environments and outcomes; on
the host, the outcomes of every round of an evaluation, which are kept until they are joined. XLA's scratch
space is not counted, so a config refused here could never run, while one accepted may still run out.

The device's memory is what its allocator reports (``memory_stats()["bytes_limit"]``); a CPU's is the host's
physical memory, which then holds the device buffers and the host's together.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import jax
import numpy as np

from darcjax.config import ConfigError

GB = 1e9


def tree_bytes(tree: Any) -> int:
    """Bytes of every array leaf of ``tree`` (arrays or ``jax.ShapeDtypeStruct``)."""
    return sum(math.prod(x.shape) * np.dtype(x.dtype).itemsize for x in jax.tree.leaves(tree))


def host_memory() -> int:
    """Physical memory of this machine in bytes."""
    return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def device_memory(device: Any) -> int | None:
    """Bytes the device's allocator may use; None where it does not say (a CPU)."""
    stats = device.memory_stats() if hasattr(device, "memory_stats") else None
    return int(stats["bytes_limit"]) if stats and stats.get("bytes_limit") else None


@dataclass(frozen=True)
class Need:
    """Lower bounds in bytes, by what holds them: ``device`` (spread over ``devices`` devices) and ``host``."""

    device: dict[str, int] = field(default_factory=dict)
    host: dict[str, int] = field(default_factory=dict)
    devices: int = 1


def check(need: Need, advice: str, devices: list[Any] | None = None, host: int | None = None) -> None:
    """Raise :class:`ConfigError` when ``need`` exceeds the memory of ``devices`` (default the local ones) or
    of the host; the message gives each part, the total, what there is, and ``advice``."""
    devices = jax.local_devices() if devices is None else devices
    host = host_memory() if host is None else host
    used = devices[: need.devices]
    limits = [device_memory(d) for d in used]

    def parts(d: dict[str, int]) -> str:
        return " + ".join(f"{k} {v / GB:.2f} GB" for k, v in d.items())

    dev_total, host_total = sum(need.device.values()), sum(need.host.values())
    if any(lim is None for lim in limits):  # device buffers live in host memory (a CPU)
        total = dev_total + host_total
        if total > host:
            raise ConfigError(
                f"needs at least {total / GB:.2f} GB of memory ({parts({**need.device, **need.host})}) but this "
                f"machine has {host / GB:.2f} GB; {advice}"
            )
        return
    per_device = dev_total / len(used)
    if per_device > min(limits):
        spread = f" over {len(used)} devices" if len(used) > 1 else ""
        raise ConfigError(
            f"needs at least {per_device / GB:.2f} GB per device ({parts(need.device)}{spread}) but "
            f"{used[0].device_kind} has {min(limits) / GB:.2f} GB; {advice}"
        )
    if host_total > host:
        raise ConfigError(
            f"needs at least {host_total / GB:.2f} GB of host memory ({parts(need.host)}) but this machine "
            f"has {host / GB:.2f} GB; {advice}"
        )


def _evaluation(
    eval_env: Any,
    evaluate_fn: Callable,
    agent: Any,
    keys: jax.Array,
    envs: int,
    episodes: int,
    out_info: Any = None,
) -> tuple[dict[str, int], dict[str, int]]:
    """(device, host) parts of an evaluation of ``episodes`` episodes per seed in rounds of ``envs``;
    ``out_info``: the outputs' shapes of a round, when known (else read from ``evaluate_fn``)."""
    seeds = keys.shape[0]
    reset = jax.vmap(jax.vmap(eval_env.reset))
    env_keys = jax.ShapeDtypeStruct((seeds, envs, *keys.shape[1:]), keys.dtype)
    states = tree_bytes(jax.eval_shape(reset, env_keys))
    # The evaluation takes (agent, keys, first episode index); see darcjax.train.evaluate_agent. A compiled
    # program knows its outputs' shapes (tracing the evaluation again to learn them costs seconds).
    info = out_info if out_info is not None else getattr(evaluate_fn, "out_info", None)
    outcomes = tree_bytes(info if info is not None else jax.eval_shape(evaluate_fn, agent, keys, np.int32(0)))
    rounds = math.ceil(episodes / envs)
    device = {
        f"evaluation environments ({envs:,} per seed)": states,
        "a round's evaluation outcomes": outcomes,
    }
    return device, {f"the outcomes of {rounds:,} evaluation round(s)": rounds * outcomes}


def training_need(
    trainer: Any, init_fn: Callable, evaluate_fn: Callable, keys: jax.Array, devices: int = 1
) -> Need:
    """Lower bound of a run of ``trainer`` with the seed-vmapped ``init_fn`` and ``evaluate_fn`` for
    ``keys`` (seeds, 2), its seeds spread over ``devices``."""
    tc = trainer.config.train
    state = jax.eval_shape(init_fn, keys)
    device, host = _evaluation(
        trainer.eval_env, evaluate_fn, state.agent, keys, tc.eval_envs, tc.eval_episodes
    )
    train = {"2 train states (a chunk's input and output)": 2 * tree_bytes(state)}
    return Need({**train, **device}, host, devices)


def evaluation_need(
    eval_env: Any,
    evaluate_fn: Callable,
    agent: Any,
    keys: jax.Array,
    envs: int,
    episodes: int,
    out_info: Any = None,
) -> Need:
    """Lower bound of ``episodes`` episodes per seed in rounds of ``envs`` environments (``agent`` and
    ``keys`` with a leading seed axis), the agent included; ``out_info`` as in :func:`_evaluation` (a
    program lowered but not yet compiled knows it)."""
    device, host = _evaluation(eval_env, evaluate_fn, agent, keys, envs, episodes, out_info)
    return Need({"agent": tree_bytes(agent), **device}, host)


__all__ = ["Need", "check", "device_memory", "evaluation_need", "host_memory", "training_need", "tree_bytes"]
