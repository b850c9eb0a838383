"""Dual replay pools: ring buffers, admission, threshold, batch mix, pinning, limits.

Rows carry their identity: row ``i`` of a stream has obs[0] = i, reward = a value drawn by the test, and
next_obs[0] = -i, so a sampled or stored row can be traced back to where it came from (and a zero row, a
never-written slot, is recognisable: ids start at 1).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from darcjax.algo import Transition, pools
from darcjax.config import ConfigError, PoolsConfig, from_dict

OBS, ACT = 3, 2
FEW = settings(max_examples=25, deadline=None)


def stream(ids, rewards=None) -> Transition:
    ids = np.asarray(ids, np.float32)
    n = len(ids)
    obs = np.zeros((n, OBS), np.float32)
    obs[:, 0] = ids
    nxt = np.zeros((n, OBS), np.float32)
    nxt[:, 0] = -ids
    return Transition(
        obs=obs,
        action=np.tile(ids[:, None], (1, ACT)) / 1000,
        reward=ids if rewards is None else np.asarray(rewards, np.float32),
        next_obs=nxt,
        terminal=(ids.astype(int) % 3 == 0),
        truncated=(ids.astype(int) % 5 == 0),
    )


def ring_order(ring) -> np.ndarray:
    """ids in the ring from oldest to newest (the ring is over the whole buffer)."""
    ids = np.asarray(ring.data.obs[:, 0])
    size, ptr, cap = int(ring.size), int(ring.ptr), ids.shape[0]
    return ids[:size] if size < cap else np.roll(ids, -ptr)


def cfg(**kw) -> PoolsConfig:
    return PoolsConfig(**{"ordinary_capacity": 8, "excellent_capacity": 4, "max_memory_gb": 1.0, **kw})


def check_rows_consistent(t: Transition):
    """Every field of every row belongs to the same stream row (no torn or garbage rows)."""
    ids = np.asarray(t.obs[..., 0])
    np.testing.assert_array_equal(np.asarray(t.next_obs[..., 0]), -ids)
    np.testing.assert_allclose(np.asarray(t.action[..., 0]), ids / 1000, rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(t.terminal), ids.astype(int) % 3 == 0)
    np.testing.assert_array_equal(np.asarray(t.truncated), ids.astype(int) % 5 == 0)


@FEW
# Shapes come from small sets: every new shape is a fresh XLA compile on the 2-core CI.
@given(
    capacity=st.sampled_from([1, 2, 3, 7, 12]),
    batches=st.lists(st.sampled_from([1, 2, 5, 13, 20]), min_size=1, max_size=6),
)
def test_ordinary_ring_keeps_last_capacity_rows_in_order(capacity, batches):
    state = pools.init(cfg(ordinary_capacity=capacity), OBS, ACT)
    next_id = 1
    for n in batches:
        state = pools.insert(state, stream(range(next_id, next_id + n)))
        next_id += n
    inserted = np.arange(1, next_id, dtype=np.float32)
    np.testing.assert_array_equal(ring_order(state.ordinary), inserted[-capacity:])
    assert int(state.ordinary.size) == min(capacity, len(inserted))
    check_rows_consistent(pools.valid_rows(state.ordinary))
    # Threshold +inf before any repartition: nothing admitted.
    assert int(state.excellent.size) == 0 and np.isposinf(float(state.threshold))


@FEW
@given(
    capacity=st.integers(1, 6),
    threshold=st.floats(-1, 1, width=32, allow_subnormal=False),
    batches=st.lists(
        st.lists(st.floats(-2, 2, width=32, allow_subnormal=False), min_size=1, max_size=10),
        min_size=1,
        max_size=5,
    ),
)
def test_excellent_admits_strictly_above_threshold_with_wraparound(capacity, threshold, batches):
    state = pools.init(cfg(excellent_capacity=capacity), OBS, ACT).replace(threshold=jnp.float32(threshold))
    next_id, admitted = 1, []
    for rewards in batches:
        ids = np.arange(next_id, next_id + len(rewards))
        state = pools.insert(state, stream(ids, rewards))
        admitted += [i for i, r in zip(ids, np.float32(rewards), strict=True) if r > np.float32(threshold)]
        next_id += len(rewards)
    np.testing.assert_array_equal(ring_order(state.excellent), np.asarray(admitted[-capacity:], np.float32))


def test_insert_jits_and_keeps_last_rows_of_an_oversized_batch():
    state = pools.init(cfg(ordinary_capacity=5), OBS, ACT)
    state = jax.jit(pools.insert)(state, stream(range(1, 13)))
    np.testing.assert_array_equal(ring_order(state.ordinary), np.arange(8, 13))


def np_threshold(rewards: np.ndarray, p: float) -> float:
    """The documented convention, independently: k = floor(N P); the (k+1)-th largest reward."""
    n = len(rewards)
    if n == 0:
        return np.inf
    k = (n * round(p * 10_000)) // 10_000
    return -np.inf if k >= n else float(np.sort(rewards)[::-1][k])


@FEW
@given(
    capacity=st.sampled_from([1, 5, 16, 40]),
    n=st.sampled_from([0, 1, 3, 17, 40, 60]),
    p=st.sampled_from([0.0, 0.125, 0.25, 0.5, 0.75, 0.875]),  # dyadic: (1 - P) N is exact for np.quantile
    ties=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_threshold_is_numpy_quantile(capacity, n, p, ties, seed):
    rng = np.random.default_rng(seed)
    rewards = (rng.integers(-3, 3, n) if ties else rng.normal(size=n)).astype(np.float32)
    state = pools.init(cfg(ordinary_capacity=capacity, excellent_capacity=64, excellent_quantile=p), OBS, ACT)
    if n:
        state = pools.insert(state, stream(np.arange(1, n + 1), rewards))
    state = pools.repartition(state)
    stored = rewards[-capacity:]
    tau = float(state.threshold)
    if len(stored) == 0:
        assert np.isposinf(tau)
    else:
        assert tau == np.quantile(stored, 1 - p, method="inverted_cdf")
        # What the convention promises: at most a fraction P strictly above, more than P at or above.
        assert np.sum(stored > tau) <= p * len(stored) < np.sum(stored >= tau)
    # The excellent pool is rebuilt from exactly the stored rows above the threshold.
    np.testing.assert_array_equal(
        np.sort(pools.valid_rows(state.excellent).reward),
        np.sort(stored[stored > tau]) if len(stored) else [],
    )
    check_rows_consistent(pools.valid_rows(state.excellent))


@FEW
@given(n=st.sampled_from([1, 2, 7, 10, 33, 50]), p=st.floats(0, 1), seed=st.integers(0, 2**16))
def test_threshold_any_fraction(n, p, seed):
    rewards = np.random.default_rng(seed).normal(size=n).astype(np.float32)
    state = pools.init(cfg(ordinary_capacity=64, excellent_capacity=64, excellent_quantile=p), OBS, ACT)
    state = pools.repartition(pools.insert(state, stream(np.arange(1, n + 1), rewards)))
    assert float(state.threshold) == np_threshold(rewards, p)


def test_threshold_edges_and_new_admissions():
    rewards = np.array([3, 1, 4, 1, 5, 9, 2, 6, 5, 3], np.float32)
    ids = np.arange(1, 11)
    base = cfg(ordinary_capacity=16, excellent_capacity=16)
    for p, tau in ((0.0, 9.0), (0.1, 6.0), (0.3, 5.0), (1.0, -np.inf)):
        state = pools.repartition(
            pools.insert(
                pools.init(base.model_copy(update={"excellent_quantile": p}), OBS, ACT), stream(ids, rewards)
            )
        )
        assert float(state.threshold) == tau, p
    # P = 0.3: threshold 5 (the 4th largest; 9 and 6 are above it, the two 5s are ties and stay out).
    state = pools.repartition(
        pools.insert(
            pools.init(base.model_copy(update={"excellent_quantile": 0.3}), OBS, ACT), stream(ids, rewards)
        )
    )
    assert sorted(pools.valid_rows(state.excellent).reward) == [6.0, 9.0]
    state = pools.insert(state, stream([11, 12, 13], [5.0, 5.5, 100.0]))
    assert sorted(pools.valid_rows(state.excellent).reward) == [5.5, 6.0, 9.0, 100.0]
    # The rebuilt pool keeps the best rows when they do not all fit.
    state = pools.repartition(
        pools.insert(
            pools.init(cfg(ordinary_capacity=16, excellent_capacity=2, excellent_quantile=0.5), OBS, ACT),
            stream(ids, rewards),
        )
    )
    assert sorted(pools.valid_rows(state.excellent).reward) == [6.0, 9.0]


def marked_pools(exc_rows, ord_rows, mix, exc_capacity=128):
    """Excellent rows carry negative ids (placed as demonstrations), ordinary rows positive ids."""
    c = cfg(ordinary_capacity=256, excellent_capacity=exc_capacity, mix_ratio=mix)
    demos = stream(-np.arange(1, exc_rows + 1), np.zeros(exc_rows)) if exc_rows else None
    state = pools.init(c, OBS, ACT, demonstrations=demos)
    if ord_rows:
        state = pools.insert(state, stream(np.arange(1, ord_rows + 1), np.zeros(ord_rows)))
    return state


def test_batch_mix_exact_per_batch_and_shuffled():
    state = marked_pools(exc_rows=40, ord_rows=100, mix=0.7)
    n = 50
    batches = jax.jit(jax.vmap(lambda k: pools.sample(state, k, n)))(
        jax.random.split(jax.random.key(0), 2000)
    )
    ids = np.asarray(batches.obs[..., 0])
    check_rows_consistent(batches)
    is_exc = ids < 0
    assert pools.excellent_count(n, 0.7) == 35
    assert np.all(is_exc.sum(1) == 35)
    # Shuffled: an excellent row is equally likely at every position of the batch (35/50 at each).
    np.testing.assert_allclose(is_exc.mean(0), 0.7, atol=0.05)
    # Uniform within each pool over exactly the valid rows.
    exc_counts = np.bincount((-ids[is_exc]).astype(int), minlength=41)[1:]
    ord_counts = np.bincount(ids[~is_exc].astype(int), minlength=101)[1:]
    assert exc_counts.min() > 0.85 * exc_counts.mean() and exc_counts.max() < 1.15 * exc_counts.mean()
    assert ord_counts.min() > 0.75 * ord_counts.mean() and ord_counts.max() < 1.25 * ord_counts.mean()
    assert set(np.unique(ids)) == set(range(-40, 0)) | set(range(1, 101))


@pytest.mark.parametrize("mix", [0.3, 0.55, 1.0])
def test_batch_mix_on_average(mix):
    state = marked_pools(exc_rows=64, ord_rows=100, mix=mix)
    batches = jax.vmap(lambda k: pools.sample(state, k, 33))(jax.random.split(jax.random.key(1), 500))
    share = np.mean(np.asarray(batches.obs[..., 0]) < 0)
    assert share == round(33 * mix + 1e-9) / 33
    assert abs(share - mix) <= 0.5 / 33 + 1e-9


@pytest.mark.parametrize("exc_rows", [0, 1, 34])
def test_empty_or_partial_excellent_pool_gives_all_ordinary(exc_rows):
    state = marked_pools(exc_rows=exc_rows, ord_rows=7, mix=0.7)  # 35 excellent rows needed out of 50
    batches = jax.vmap(lambda k: pools.sample(state, k, 50))(jax.random.split(jax.random.key(2), 200))
    ids = np.asarray(batches.obs[..., 0])
    assert np.all((ids >= 1) & (ids <= 7))  # only valid ordinary rows: no garbage, no zero rows
    check_rows_consistent(batches)
    assert np.all(np.isfinite(np.asarray(batches.reward)))


def test_ordinary_empty_falls_back_to_excellent():
    state = marked_pools(exc_rows=5, ord_rows=0, mix=0.7)
    ids = np.asarray(pools.sample(state, jax.random.key(3), 40).obs[:, 0])
    assert np.all((ids <= -1) & (ids >= -5))


def test_sample_minibatches_shape():
    state = marked_pools(exc_rows=40, ord_rows=100, mix=0.5)
    b = pools.sample_minibatches(state, jax.random.key(0), 2, 16)
    assert b.obs.shape == (2, 16, OBS) and b.reward.shape == (2, 16)
    assert np.all(np.sum(np.asarray(b.obs[..., 0]) < 0, axis=1) == 8)


@pytest.mark.parametrize("pin", [True, False])
def test_pinned_demonstrations_survive_wraparound_and_repartition(pin):
    c = cfg(ordinary_capacity=10, excellent_capacity=6, excellent_quantile=0.5, pin_demonstrations=pin)
    demos = stream([-1, -2], [0.0, 0.0])
    state = pools.init(c, OBS, ACT, demonstrations=demos)
    assert state.pinned == (2 if pin else 0) and int(state.excellent.size) == 2
    insert, repart = jax.jit(pools.insert), jax.jit(pools.repartition)
    for it in range(6):
        ids = np.arange(1 + 7 * it, 8 + 7 * it)
        state = repart(insert(state, stream(ids, ids.astype(np.float32))))  # rising rewards: all admitted
    exc_ids = np.asarray(pools.valid_rows(state.excellent).obs[:, 0])
    if pin:
        np.testing.assert_array_equal(exc_ids[:2], [-1, -2])
        check_rows_consistent(pools.valid_rows(state.excellent))
        # Ordinary holds ids 33..42 (reward = id); P = 0.5: threshold 37, the 6th largest; 38..42 are above
        # it and the 4 unpinned slots keep the best 4.
        assert float(state.threshold) == 37
        np.testing.assert_array_equal(np.sort(exc_ids[2:]), [39, 40, 41, 42])
    else:
        assert not np.any(exc_ids < 0)


def test_pinned_demonstrations_survive_insert_wraparound():
    c = cfg(ordinary_capacity=10, excellent_capacity=5)
    state = pools.init(c, OBS, ACT, demonstrations=stream([-1, -2, -3], np.zeros(3))).replace(
        threshold=jnp.float32(0)
    )
    state = pools.insert(state, stream(np.arange(1, 12)))  # 11 admitted into 2 free slots
    ids = np.asarray(state.excellent.data.obs[:, 0])
    np.testing.assert_array_equal(ids[:3], [-1, -2, -3])
    # The unpinned ring [3, 5) holds the last two admitted rows, oldest at the write pointer.
    ptr = int(state.excellent.ptr)
    assert 3 <= ptr < 5
    np.testing.assert_array_equal([ids[ptr], ids[3 + (ptr - 3 + 1) % 2]], [10, 11])
    assert int(state.excellent.size) == 5


def test_uniform_buffer_when_mix_and_quantile_are_zero():
    c = cfg(ordinary_capacity=50, excellent_capacity=50, mix_ratio=0.0, excellent_quantile=0.0)
    state = pools.init(c, OBS, ACT)
    rng = np.random.default_rng(0)
    for it in range(7):  # 140 rows through a 50-row buffer, repartitioning as the loop would
        ids = np.arange(1 + 20 * it, 21 + 20 * it)
        state = pools.repartition(pools.insert(state, stream(ids, rng.normal(size=20))))
    # A reference uniform buffer: the last 50 rows, each drawn with probability 1/50.
    np.testing.assert_array_equal(np.sort(ring_order(state.ordinary)), np.arange(91, 141))
    batches = jax.vmap(lambda k: pools.sample(state, k, 64))(jax.random.split(jax.random.key(5), 400))
    ids = np.asarray(batches.obs[..., 0]).astype(int)
    counts = np.bincount(ids.ravel(), minlength=141)
    assert counts[:91].sum() == 0
    expected = ids.size / 50
    chi2 = np.sum((counts[91:] - expected) ** 2 / expected)
    assert chi2 < 85  # 49 degrees of freedom: P(chi2 > 85) ~ 1e-3
    # P = 0 admits nothing (threshold = the largest stored reward) and M = 0 never reads the excellent pool.
    assert int(state.excellent.size) == 0
    junk = state.replace(excellent=state.excellent.replace(size=jnp.int32(50)))
    again = pools.sample(junk, jax.random.key(9), 64)
    jax.tree.map(np.testing.assert_array_equal, again, pools.sample(state, jax.random.key(9), 64))


def test_vmapped_pools_equal_separate():
    c = cfg(mix_ratio=0.5, excellent_quantile=0.5)
    states = jax.vmap(lambda _: pools.init(c, OBS, ACT))(jnp.arange(2))
    rows = jax.tree.map(lambda a, b: jnp.stack([a, b]), stream(range(1, 7)), stream(range(11, 17)))
    states = jax.vmap(pools.repartition)(jax.vmap(pools.insert)(states, rows))
    for i in range(2):
        s = pools.repartition(pools.insert(pools.init(c, OBS, ACT), jax.tree.map(lambda x, i=i: x[i], rows)))
        jax.tree.map(lambda a, b, i=i: np.testing.assert_array_equal(a[i], b), states, s)


def test_pool_bytes_matches_allocation_and_describe():
    c = cfg(ordinary_capacity=123, excellent_capacity=45)
    state = pools.init(c, 28, 2)
    allocated = sum(x.nbytes for x in jax.tree.leaves((state.ordinary.data, state.excellent.data)))
    assert pools.pool_bytes(c, 28, 2) == allocated == 168 * (4 * (28 + 2 + 1 + 28) + 2)
    text = pools.describe(PoolsConfig(), 28, 2)
    assert "0.476 GB" in text and "1,000,000" in text


def test_memory_limit_refused_before_allocation():
    huge = PoolsConfig(ordinary_capacity=10**9, excellent_capacity=10**9, max_memory_gb=16)
    with pytest.raises(ValueError, match=r"476\.00 GB .*max_memory_gb is 16"):
        pools.init(huge, 28, 2)  # would need 476 GB: must fail at once, not in the allocator
    with pytest.raises(ConfigError, match="3 x"):
        pools.check_memory(PoolsConfig(max_memory_gb=1.0), 28, 2, copies=3)
    pools.check_memory(PoolsConfig(max_memory_gb=1.0), 28, 2, copies=2)


@pytest.mark.parametrize(
    "field,value",
    [
        ("ordinary_capacity", 0),
        ("excellent_capacity", -5),
        ("mix_ratio", 1.5),
        ("mix_ratio", -0.1),
        ("excellent_quantile", 1.01),
        ("repartition_every", 0),
        ("max_memory_gb", 0),
    ],
)
def test_invalid_pool_config_rejected(field, value):
    with pytest.raises(ConfigError, match=f"pools.{field}"):
        from_dict({"pools": {field: value}})


def test_bad_demonstrations_rejected():
    with pytest.raises(ConfigError, match="do not fit"):
        pools.init(cfg(excellent_capacity=4), OBS, ACT, demonstrations=stream(range(1, 6)))
    with pytest.raises(ConfigError, match="do not fit"):
        pools.init(
            cfg(excellent_capacity=4, pin_demonstrations=True), OBS, ACT, demonstrations=stream(range(1, 5))
        )
    bad = stream(range(1, 3)).replace(obs=np.zeros((2, OBS + 1), np.float32))
    with pytest.raises(ValueError, match=r"transitions.obs has shape \(2, 4\)"):
        pools.init(cfg(), OBS, ACT, demonstrations=bad)


def test_demonstrations_into_the_ordinary_pool_are_pinned_there():
    from darcjax.config import PoolsConfig

    cfg = PoolsConfig(
        ordinary_capacity=8, excellent_capacity=4, demonstrations_into="ordinary", mix_ratio=0.0
    )
    demos = _rows_for_into_test(3, start=100.0)
    p = pools.init(cfg, 3, 2, demos)
    assert (int(p.ordinary.size), p.pinned_ordinary, int(p.excellent.size)) == (3, 3, 0)
    for k in range(4):  # 20 more rows through a ring with 5 free slots
        p = pools.insert(p, _rows_for_into_test(5, start=float(5 * k)))
    np.testing.assert_array_equal(np.asarray(p.ordinary.data.reward[:3]), [100.0, 101.0, 102.0])
    assert sorted(np.asarray(p.ordinary.data.reward[3:]).tolist()) == [15.0, 16.0, 17.0, 18.0, 19.0]


def _rows_for_into_test(n, start):
    r = start + np.arange(n, dtype=np.float32)
    return pools.Transition(
        obs=np.zeros((n, 3), np.float32),
        action=np.zeros((n, 2), np.float32),
        reward=r,
        next_obs=np.zeros((n, 3), np.float32),
        terminal=np.zeros(n, bool),
        truncated=np.zeros(n, bool),
    )
