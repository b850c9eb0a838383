"""The ordinary and excellent replay pools (algorithm.md section 4), as one pure pytree.

Everything lands in the ordinary ring buffer; transitions whose reward is strictly above the admission
threshold also land in the excellent ring buffer. A batch of n takes round(n * mix_ratio) rows from the
excellent pool and the rest from the ordinary pool. ``repartition`` recomputes the threshold from all stored
ordinary experience and rebuilds the excellent pool from it.

Conventions (tests check each):

- Valid rows of either pool are the prefix ``[0, size)``; buffers start zero-filled, so even an unfilled
  pool never yields NaN.
- The threshold starts at +inf: nothing is admitted before the first ``repartition`` (demonstrations are
  placed by ``init`` directly).
- Threshold (P = ``excellent_quantile``, N valid ordinary rows, rewards sorted descending r_(1) >= ...):
  with k = floor(N * P) (P taken to 4 decimal places so that k is exact integer arithmetic), the threshold
  is r_(k+1), the (k+1)-th largest reward; -inf when k = N (P = 1); +inf when N = 0. Equivalently it is
  NumPy's ``quantile(rewards, 1 - P, method="inverted_cdf")`` (for 0 <= P < 1, up to the rounding of
  (1 - P) * N). Admission is strict (reward > threshold), so at most k rows, i.e. at most a fraction P,
  count as excellent; rewards tied at the threshold are left out.
- Demonstrations go to the excellent pool (or, with ``demonstrations_into: ordinary``, to the ordinary
  pool); with ``pin_demonstrations`` they occupy the prefix ``[0, n_demo)`` of that pool that neither
  wrap-around nor ``repartition`` ever touches. Unpinned, they are ordinary
  excellent rows: overwritten by wrap-around and dropped by the next ``repartition``.
- Memory: ``pool_bytes`` counts the two buffers; 1 GB = 1e9 bytes.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from darcjax.config import ConfigError, PoolsConfig, excellent_count
from darcjax.types import Transition

_QUANTILE_SCALE = 10_000  # P is used in units of 1e-4 so that floor(N * P) is exact in int32


@struct.dataclass
class Ring:
    """A ring buffer of ``capacity`` rows; rows ``[0, size)`` are valid; writes go to
    ``[start, capacity)``."""

    data: Transition
    """Leading axis ``capacity``."""
    ptr: jax.Array
    """int32 (): next row to write, in ``[start, capacity)``."""
    size: jax.Array
    """int32 (): valid rows, pinned prefix included."""


@struct.dataclass
class PoolState:
    ordinary: Ring
    excellent: Ring
    threshold: jax.Array
    """float32 (): admission threshold; +inf until the first ``repartition``."""
    pinned: int = struct.field(pytree_node=False, default=0)
    """Rows ``[0, pinned)`` of the excellent pool are pinned demonstrations."""
    pinned_ordinary: int = struct.field(pytree_node=False, default=0)
    """Rows ``[0, pinned_ordinary)`` of the ordinary pool are pinned demonstrations."""
    mix_ratio: float = struct.field(pytree_node=False, default=0.0)
    excellent_quantile: float = struct.field(pytree_node=False, default=0.0)


def row_bytes(obs_size: int, action_size: int) -> int:
    """Bytes of one stored transition: float32 obs, action, reward, next_obs; two bools."""
    return 4 * (2 * obs_size + action_size + 1) + 2


def pool_bytes(cfg: PoolsConfig, obs_size: int, action_size: int) -> int:
    """Bytes of both buffers for one set of pools."""
    return (cfg.ordinary_capacity + cfg.excellent_capacity) * row_bytes(obs_size, action_size)


def check_memory(cfg: PoolsConfig, obs_size: int, action_size: int, copies: int = 1) -> None:
    """Raise :class:`ConfigError` (a ValueError) if ``copies`` sets of pools exceed ``cfg.max_memory_gb``.

    ``copies`` is the number of independent pools the run holds (one per vmapped seed).
    """
    need = copies * pool_bytes(cfg, obs_size, action_size)
    if need > cfg.max_memory_gb * 1e9:
        raise ConfigError(
            f"replay pools need {need / 1e9:.2f} GB ({copies} x (pools.ordinary_capacity "
            f"{cfg.ordinary_capacity} + pools.excellent_capacity {cfg.excellent_capacity}) rows x "
            f"{row_bytes(obs_size, action_size)} B) but pools.max_memory_gb is {cfg.max_memory_gb}; "
            "lower the capacities or raise pools.max_memory_gb"
        )


def describe(cfg: PoolsConfig, obs_size: int, action_size: int, copies: int = 1) -> str:
    """One line on the pools' size and memory for the trainer to print at start."""
    one = pool_bytes(cfg, obs_size, action_size)
    # repartition sorts the ordinary rewards (key + index) and gathers up to the excellent capacity of rows.
    rebuilt = min(cfg.excellent_capacity, cfg.ordinary_capacity) * row_bytes(obs_size, action_size)
    repartition_scratch = cfg.ordinary_capacity * 8 + rebuilt
    return (
        f"pools: ordinary {cfg.ordinary_capacity:,} + excellent {cfg.excellent_capacity:,} rows x "
        f"{row_bytes(obs_size, action_size)} B = {one / 1e9:.3f} GB"
        + (f" x {copies} copies = {copies * one / 1e9:.3f} GB" if copies != 1 else "")
        + f" (limit {cfg.max_memory_gb} GB); repartition scratch ~{repartition_scratch / 1e9:.3f} GB"
        f"; M={cfg.mix_ratio} P={cfg.excellent_quantile} K={cfg.repartition_every}"
    )


def _empty(capacity: int, obs_size: int, action_size: int) -> Transition:
    return Transition(
        obs=jnp.zeros((capacity, obs_size), jnp.float32),
        action=jnp.zeros((capacity, action_size), jnp.float32),
        reward=jnp.zeros((capacity,), jnp.float32),
        next_obs=jnp.zeros((capacity, obs_size), jnp.float32),
        terminal=jnp.zeros((capacity,), bool),
        truncated=jnp.zeros((capacity,), bool),
    )


def _as_rows(t: Transition, obs_size: int, action_size: int) -> Transition:
    """Cast to the stored dtypes and check shapes (leading axis n)."""
    rows = Transition(
        obs=jnp.asarray(t.obs, jnp.float32),
        action=jnp.asarray(t.action, jnp.float32),
        reward=jnp.asarray(t.reward, jnp.float32),
        next_obs=jnp.asarray(t.next_obs, jnp.float32),
        terminal=jnp.asarray(t.terminal, bool),
        truncated=jnp.asarray(t.truncated, bool),
    )
    n = rows.reward.shape[0] if rows.reward.ndim == 1 else None
    want = Transition(
        obs=(n, obs_size),
        action=(n, action_size),
        reward=(n,),
        next_obs=(n, obs_size),
        terminal=(n,),
        truncated=(n,),
    )
    for name in ("obs", "action", "reward", "next_obs", "terminal", "truncated"):
        if n is None or getattr(rows, name).shape != getattr(want, name):
            raise ValueError(
                f"transitions.{name} has shape {getattr(rows, name).shape}; expected {getattr(want, name)} "
                "(a batch with leading axis n)"
            )
    return rows


def _seeded(
    capacity: int, obs_size: int, action_size: int, demos: Transition | None, pin: bool, name: str
) -> Ring:
    """A ring of ``capacity`` rows whose first rows are ``demos`` (None: empty)."""
    data = _empty(capacity, obs_size, action_size)
    n = 0 if demos is None else int(demos.reward.shape[0])
    if n > capacity or (pin and n == capacity and n > 0):
        raise ConfigError(
            f"{n} demonstrations do not fit pools.{name}_capacity {capacity}"
            + (" with room left for collected experience (pinned)" if pin else "")
        )
    if n:
        data = jax.tree.map(lambda buf, x: buf.at[:n].set(x), data, demos)
    return Ring(data=data, ptr=jnp.asarray(n % capacity, jnp.int32), size=jnp.asarray(n, jnp.int32))


def init(
    cfg: PoolsConfig, obs_size: int, action_size: int, demonstrations: Transition | None = None
) -> PoolState:
    """Empty pools (threshold +inf), with ``demonstrations`` (leading axis n, NumPy or JAX) in the pool that
    ``cfg.demonstrations_into`` names.

    Checks memory before allocating anything. With ``cfg.pin_demonstrations`` the demonstrations are pinned.
    """
    check_memory(cfg, obs_size, action_size)
    demos = None if demonstrations is None else _as_rows(demonstrations, obs_size, action_size)
    n = 0 if demos is None else int(demos.reward.shape[0])
    into_excellent = cfg.demonstrations_into == "excellent"
    pin = cfg.pin_demonstrations
    return PoolState(
        ordinary=_seeded(
            cfg.ordinary_capacity, obs_size, action_size, None if into_excellent else demos, pin, "ordinary"
        ),
        excellent=_seeded(
            cfg.excellent_capacity, obs_size, action_size, demos if into_excellent else None, pin, "excellent"
        ),
        threshold=jnp.asarray(jnp.inf, jnp.float32),
        pinned=n if (pin and into_excellent) else 0,
        pinned_ordinary=n if (pin and not into_excellent) else 0,
        mix_ratio=float(cfg.mix_ratio),
        excellent_quantile=float(cfg.excellent_quantile),
    )


def _capacity(ring: Ring) -> int:
    return ring.data.reward.shape[0]


def _write(ring: Ring, rows: Transition, mask: jax.Array, start: int) -> Ring:
    """Append the rows where ``mask`` (n,) holds, in order, to the ring over ``[start, capacity)``.

    Compaction by cumsum gives each admitted row its slot; rows not admitted, and admitted rows that a later
    row of the same batch would overwrite (more than the ring holds), get an out-of-range slot and are
    dropped.
    """
    capacity = _capacity(ring)
    room = capacity - start
    if room == 0 or mask.shape[0] == 0:
        return ring
    pos = jnp.cumsum(mask.astype(jnp.int32)) - 1
    count = pos[-1] + 1
    keep = mask & (pos >= count - room)
    slot = jnp.where(keep, start + (ring.ptr - start + pos) % room, capacity)
    data = jax.tree.map(lambda buf, x: buf.at[slot].set(x, mode="drop"), ring.data, rows)
    return Ring(
        data=data,
        ptr=start + (ring.ptr - start + count) % room,
        size=jnp.minimum(ring.size + count, capacity),
    )


def insert(state: PoolState, transitions: Transition) -> PoolState:
    """Add a batch (leading axis n) to the ordinary pool, and those with reward > threshold to the
    excellent one.

    O(n). If n exceeds a pool's capacity only the last rows that fit are kept.
    """
    n = transitions.reward.shape[0]
    rows = _as_rows(transitions, state.ordinary.data.obs.shape[1], state.ordinary.data.action.shape[1])
    ordinary = _write(state.ordinary, rows, jnp.ones((n,), bool), state.pinned_ordinary)
    excellent = _write(state.excellent, rows, rows.reward > state.threshold, state.pinned)
    return state.replace(ordinary=ordinary, excellent=excellent)


def _gather(ring: Ring, idx: jax.Array) -> Transition:
    return jax.tree.map(lambda x: x[idx], ring.data)


def sample(state: PoolState, key: jax.Array, n: int, excellent: jax.Array | None = None) -> Transition:
    """n transitions (leading axis n), uniform with replacement within each pool, O(n).

    round(n * M) rows come from the excellent pool and the rest from the ordinary pool, at shuffled
    positions, provided the excellent pool holds at least round(n * M) valid rows; otherwise all n come from
    the ordinary pool (and all from the excellent pool if the ordinary one is empty). With M = 0 the excellent
    pool is never read. Sampling two empty pools returns zero rows: fill before sampling (warm-up).

    ``excellent`` (int32 (), at most n; None: round(n * M)) replaces round(n * M) when M > 0: a data-parallel
    shard's part of the whole batch's excellent rows (see :func:`darcjax.parallel.excellent_share`).
    """
    k_ord, k_exc, k_perm = jax.random.split(key, 3)
    size_o, size_e = state.ordinary.size, state.excellent.size
    rows = _gather(state.ordinary, jax.random.randint(k_ord, (n,), 0, jnp.maximum(size_o, 1)))
    want = excellent_count(n, state.mix_ratio)
    if want == 0:
        return rows
    if excellent is not None:
        want = excellent
    n_exc = jnp.where(size_o == 0, jnp.where(size_e > 0, n, 0), jnp.where(size_e >= want, want, 0))
    is_exc = jax.random.permutation(k_perm, n) < n_exc
    exc = _gather(state.excellent, jax.random.randint(k_exc, (n,), 0, jnp.maximum(size_e, 1)))

    def pick(e: jax.Array, o: jax.Array) -> jax.Array:
        return jnp.where(is_exc.reshape((n,) + (1,) * (e.ndim - 1)), e, o)

    return jax.tree.map(pick, exc, rows)


def sample_minibatches(
    state: PoolState, key: jax.Array, minibatches: int, batch_size: int, excellent: jax.Array | None = None
) -> Transition:
    """Independent ``sample`` calls stacked to leading axes (minibatches, batch_size), as
    ``Agent.update`` wants (``excellent`` as :func:`sample`'s)."""
    return jax.vmap(lambda k: sample(state, k, batch_size, excellent))(jax.random.split(key, minibatches))


def quantile_rank(n_valid: jax.Array, quantile: float) -> jax.Array:
    """k = floor(n_valid * P) exactly, with P rounded to 4 decimal places (int32 arithmetic, no overflow)."""
    p = round(quantile * _QUANTILE_SCALE)
    return (n_valid // _QUANTILE_SCALE) * p + ((n_valid % _QUANTILE_SCALE) * p) // _QUANTILE_SCALE


def _order_key(x: jax.Array) -> jax.Array:
    """float32 -> uint32 with the order of the floats (-0.0 and +0.0 the same key; no NaN). Integer
    operations only, so subnormal floats keep their own keys even where the CPU flushes them to zero."""
    bits = jax.lax.bitcast_convert_type(x.astype(jnp.float32), jnp.uint32)
    bits = jnp.where(bits == jnp.uint32(0x80000000), jnp.uint32(0), bits)  # -0.0 -> +0.0
    # Negative floats: flip every bit (a larger magnitude sorts lower); positive ones: set the sign bit.
    return jnp.where(bits >> 31 == 1, ~bits, bits | jnp.uint32(0x80000000))


def _from_order_key(key: jax.Array) -> jax.Array:
    bits = jnp.where(key >> 31 == 1, key & jnp.uint32(0x7FFFFFFF), ~key)
    return jax.lax.bitcast_convert_type(bits, jnp.float32)


def global_kth_largest(values: jax.Array, valid: jax.Array, k: jax.Array, axis_name: str) -> jax.Array:
    """The (k+1)-th largest of ``values[valid]`` over every shard of ``axis_name`` together, exactly
    (float32 (); meaningless when fewer than k + 1 values are valid). Each shard holds ``values`` and
    ``valid`` of its own (n,).

    A bisection on the floats' order keys: bit by bit from the top, keep the largest key u for which at least
    k + 1 valid values (summed over the shards) are >= u; that u is the (k+1)-th largest value itself. 32
    rounds of an O(n) count and a scalar ``psum``: no shard sees another's rewards.
    """
    keys = _order_key(values)
    bits = jnp.asarray([1 << (31 - i) for i in range(32)], jnp.uint32)

    def settle(best: jax.Array, bit: jax.Array) -> tuple[jax.Array, None]:
        candidate = best | bit
        count = jax.lax.psum(jnp.sum(valid & (keys >= candidate), dtype=jnp.int32), axis_name)
        return jnp.where(count >= k + 1, candidate, best), None

    best, _ = jax.lax.scan(settle, jnp.uint32(0), bits)
    return _from_order_key(best)


def repartition(state: PoolState, axis_name: str | None = None) -> PoolState:
    """Recompute the threshold from the valid ordinary rows; rebuild the unpinned excellent pool.

    The rebuilt pool holds the rows with reward > threshold, best first, up to its unpinned capacity.
    One sort of the ordinary rewards: O(C log C) for ordinary capacity C.

    With ``axis_name`` the pools are one data-parallel shard each: N and k count the valid rows of all
    shards, and the threshold is the (k+1)-th largest reward of all of them (:func:`global_kth_largest`,
    exact), the one a single pool holding every shard's rows would get. Each shard then rebuilds its own
    excellent pool from its own rows above that threshold (best first, up to its own capacity).
    """
    ordinary, excellent = state.ordinary, state.excellent
    cap_o = _capacity(ordinary)
    n_valid = ordinary.size
    valid = jnp.arange(cap_o) < n_valid
    # Negated so that one ascending sort puts the best valid rewards first and invalid rows last.
    neg = jnp.where(valid, -ordinary.data.reward, jnp.inf)
    order = jnp.argsort(neg)
    if axis_name is None:
        k = quantile_rank(n_valid, state.excellent_quantile)
        kth = -neg[order[jnp.clip(k, 0, cap_o - 1)]]
    else:
        n_valid = jax.lax.psum(n_valid, axis_name)
        k = quantile_rank(n_valid, state.excellent_quantile)
        kth = global_kth_largest(ordinary.data.reward, valid, k, axis_name)
    threshold = jnp.where(n_valid == 0, jnp.inf, jnp.where(k >= n_valid, -jnp.inf, kth)).astype(jnp.float32)

    start = state.pinned
    room = _capacity(excellent) - start
    if room > 0:
        take = min(room, cap_o)
        admitted = jnp.sum(valid & (ordinary.data.reward > threshold)).astype(jnp.int32)
        kept = jnp.minimum(admitted, room)
        best = _gather(ordinary, order[:take])
        data = jax.tree.map(lambda buf, x: buf.at[start : start + take].set(x), excellent.data, best)
        excellent = Ring(data=data, ptr=start + kept % room, size=start + kept)
    return state.replace(excellent=excellent, threshold=threshold)


def valid_rows(ring: Ring) -> Transition:
    """Host-side NumPy copy of the valid rows ``[0, size)`` (for tests, checkpoints and inspection)."""
    size = int(ring.size)
    return jax.tree.map(lambda x: np.asarray(x[:size]), ring.data)
