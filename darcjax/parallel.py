"""Data-parallel training of one seed over the devices of one host (``train.data_parallel`` = D > 1).

The trainer's pieces run under ``jax.shard_map`` over a one-axis mesh (:data:`DATA_AXIS`) of the first D
local devices. The train state has two kinds of leaves:

- replicated (``PartitionSpec()``): the agent (parameters, targets, Adam states) and the env-step counter;
  every device takes the same optimiser step because the gradients are averaged (``lax.pmean``) first;
- sharded (``PartitionSpec(DATA_AXIS)``): the environments (leading axis ``env.num_envs``, num_envs / D per
  device), and the pools and the PRNG key with a leading shard axis D (each device's pools hold
  ``capacity / D`` rows and their own ring pointers; each device draws its own noise).

With several seeds, the seed axis is vmapped in front of all of these on every device.

:func:`shard_map` turns JAX's varying-axes typing off (``check_vma=False``): the collectives are explicit,
as under a ``vmap`` that names the axis. With the typing on, the gradient of a replicated parameter is
already summed over the devices by JAX's transpose, and ``gradient_step``'s ``pmean`` would then average a
sum (the gradients D times too large).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from darcjax.config import ConfigError, excellent_count

DATA_AXIS = "data"
"""Name of the mesh axis (and of the collectives' axis) that the data-parallel shards run along."""

REPLICATED = PartitionSpec()
SHARDED = PartitionSpec(DATA_AXIS)


def data_mesh(shards: int, devices: Sequence[Any] | None = None) -> Mesh:
    """A mesh of the first ``shards`` local devices along :data:`DATA_AXIS`; :class:`ConfigError` (one line)
    when the host has fewer."""
    devices = list(jax.local_devices() if devices is None else devices)
    if shards > len(devices):
        raise ConfigError(
            f"train.data_parallel {shards} needs {shards} local devices, but this host has {len(devices)} "
            f"({devices[0].platform}); lower train.data_parallel (on a CPU, XLA_FLAGS="
            f"--xla_force_host_platform_device_count={shards} makes {shards} devices of it)"
        )
    return Mesh(np.array(devices[:shards]), (DATA_AXIS,))


def shard_map(f: Callable, mesh: Mesh, in_specs: Any, out_specs: Any) -> Callable:
    """``jax.shard_map`` of ``f`` over ``mesh`` with explicit collectives (see the module docstring): a
    value declared replicated (``PartitionSpec()``) must be made equal on every device by the program
    itself (``pmean`` of gradients, ``psum`` of counts)."""
    return jax.shard_map(f, mesh=mesh, in_specs=in_specs, out_specs=out_specs, check_vma=False)


def excellent_share(batch_size: int, mix_ratio: float, shards: int, axis_name: str) -> jax.Array:
    """int32 (): the excellent rows this shard draws for a whole batch of ``batch_size`` rows: round(B * M)
    split as evenly as integers allow (the first ``round(B * M) % D`` shards take one more), so the shards'
    minibatches of ``B / D`` rows together hold exactly the one-device batch's round(B * M)."""
    want = excellent_count(batch_size, mix_ratio)
    first = jax.lax.axis_index(axis_name) < want % shards
    return (want // shards + first.astype(jnp.int32)).astype(jnp.int32)


def row_index(n_local: int, axis_name: str | None) -> jax.Array:
    """int32 (n_local,): the indices, in the whole sharded axis, of this shard's ``n_local`` rows (a shard holds
    a contiguous block: shard d has d * n_local ..); ``arange(n_local)`` with no axis (one device)."""
    index = jnp.arange(n_local, dtype=jnp.int32)
    return index if axis_name is None else index + jax.lax.axis_index(axis_name) * n_local


def split_rows(tree: Any, shards: int, what: str) -> list[Any]:
    """``tree`` (leaves with one leading row axis n, NumPy or JAX) cut into ``shards`` contiguous parts of
    n / D rows; :class:`ConfigError` naming ``what`` when D does not divide n."""
    n = int(jax.tree.leaves(tree)[0].shape[0])
    if n % shards:
        raise ConfigError(
            f"{n} {what} cannot be split evenly over train.data_parallel {shards} devices; record a multiple "
            f"of {shards} or change train.data_parallel"
        )
    per = n // shards
    return [jax.tree.map(lambda x, i=i: x[i * per : (i + 1) * per], tree) for i in range(shards)]


def stack(trees: Sequence[Any]) -> Any:
    """Equal pytrees stacked along a new leading shard axis."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


def local(tree: Any) -> Any:
    """Inside ``shard_map``: a shard's (1, ...) block of a leading-shard-axis tree, without that axis."""
    return jax.tree.map(lambda x: x[0], tree)


def unlocal(tree: Any) -> Any:
    """The inverse of :func:`local`: put the leading shard axis (of length 1) back."""
    return jax.tree.map(lambda x: x[None], tree)


def shardings(specs: Any, tree: Any, mesh: Mesh, leading: int = 0) -> Any:
    """A ``NamedSharding`` for every leaf of ``tree`` (arrays or ``jax.ShapeDtypeStruct``): its spec in
    ``specs`` (a prefix of ``tree``) behind ``leading`` unsharded axes (a vmapped seed axis). Empty arrays
    are replicated: there is nothing to split, and XLA hands them back that way."""

    def one(spec: PartitionSpec, sub: Any) -> Any:
        full = PartitionSpec(*([None] * leading), *spec)
        return jax.tree.map(
            lambda x: NamedSharding(mesh, full if x.size else REPLICATED),
            sub,
        )

    return jax.tree.map(one, specs, tree, is_leaf=lambda x: isinstance(x, PartitionSpec))


def place(tree: Any, specs: Any, mesh: Mesh, leading: int = 0) -> Any:
    """``tree`` put on the mesh as :func:`shardings` says (restored checkpoints come back unsharded)."""
    return jax.device_put(tree, shardings(specs, tree, mesh, leading))


__all__ = [
    "DATA_AXIS",
    "REPLICATED",
    "SHARDED",
    "data_mesh",
    "excellent_share",
    "local",
    "place",
    "row_index",
    "shard_map",
    "shardings",
    "split_rows",
    "stack",
    "unlocal",
]
