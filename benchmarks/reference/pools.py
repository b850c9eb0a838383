"""The ordinary and excellent replay pools in NumPy (algorithm.md section 4), one transition at a time.

The semantics are darcjax.algo.pools' (the JAX version), written as a user of the paper's code would:

- every transition goes into the ordinary ring buffer; one whose reward is strictly above the threshold
  also goes into the excellent ring buffer;
- the threshold starts at +inf (nothing is admitted before the first :meth:`DualPool.repartition`);
- threshold, for N valid ordinary rows and P = ``excellent_quantile`` (to 4 decimal places):
  k = floor(N * P), the threshold is the (k+1)-th largest stored reward, -inf when k = N, +inf when N = 0;
- a batch of n takes round(n * M) rows (halves up) from the excellent pool at shuffled positions and the rest
  from the ordinary pool, uniform with replacement, provided the excellent pool holds that many valid rows
  (else all n from the ordinary pool; all from the excellent pool when the ordinary one is empty and
  M > 0; with M = 0 the excellent pool is never read);
- a re-partition recomputes the threshold from all valid ordinary rows and rebuilds the excellent pool from
  the rows above it, best first (ties in storage order), up to its capacity;
- demonstrations, if any, occupy a pinned prefix of the pool ``demonstrations_into`` names (when
  ``pin_demonstrations``) that neither wrap-around nor a re-partition touches.

Batches are dicts of NumPy arrays: ``obs`` (n, obs_size), ``action`` (n, action_size), ``reward`` (n,),
``next_obs`` (n, obs_size), ``terminal`` (n,) and ``truncated`` (n,) (float32 and bool).
"""

from __future__ import annotations

import numpy as np

from darcjax.config import PoolsConfig, excellent_count

FIELDS = ("obs", "action", "reward", "next_obs", "terminal", "truncated")
_QUANTILE_SCALE = 10_000  # P in units of 1e-4, so that floor(N * P) is exact integer arithmetic


class Ring:
    """A ring buffer of ``capacity`` rows; rows ``[0, size)`` are valid; writes wrap over
    ``[pinned, capacity)``."""

    def __init__(self, capacity: int, obs_size: int, action_size: int) -> None:
        self.capacity = capacity
        self.data = {
            "obs": np.zeros((capacity, obs_size), np.float32),
            "action": np.zeros((capacity, action_size), np.float32),
            "reward": np.zeros((capacity,), np.float32),
            "next_obs": np.zeros((capacity, obs_size), np.float32),
            "terminal": np.zeros((capacity,), bool),
            "truncated": np.zeros((capacity,), bool),
        }
        self.pinned = 0
        self.ptr = 0
        self.size = 0

    def add(self, row: dict[str, np.ndarray]) -> None:
        """Append one transition (each field without the leading axis)."""
        if self.capacity == self.pinned:
            return
        for name in FIELDS:
            self.data[name][self.ptr] = row[name]
        self.ptr = self.ptr + 1 if self.ptr + 1 < self.capacity else self.pinned
        self.size = min(self.size + 1, self.capacity)

    def pin(self, rows: dict[str, np.ndarray], pin: bool) -> None:
        """Put ``rows`` (leading axis n) first in the empty ring; pinned, wrap-around never overwrites them."""
        n = int(rows["reward"].shape[0])
        if n > self.capacity or (pin and n == self.capacity and n > 0):
            raise ValueError(f"{n} demonstrations do not fit a pool of {self.capacity} rows")
        for name in FIELDS:
            self.data[name][:n] = rows[name]
        self.size = n
        self.ptr = n % self.capacity
        self.pinned = n if pin else 0

    def gather(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        return {name: self.data[name][idx] for name in FIELDS}


def quantile_rank(n_valid: int, quantile: float) -> int:
    """k = floor(n_valid * P), P rounded to 4 decimal places (exact in Python integers)."""
    return (n_valid * round(quantile * _QUANTILE_SCALE)) // _QUANTILE_SCALE


class DualPool:
    """Ordinary + excellent pools with the admission threshold (see the module docstring)."""

    def __init__(
        self,
        cfg: PoolsConfig,
        obs_size: int,
        action_size: int,
        demonstrations: dict[str, np.ndarray] | None = None,
    ) -> None:
        self.mix_ratio = cfg.mix_ratio
        self.excellent_quantile = cfg.excellent_quantile
        self.ordinary = Ring(cfg.ordinary_capacity, obs_size, action_size)
        self.excellent = Ring(cfg.excellent_capacity, obs_size, action_size)
        self.threshold = np.float32(np.inf)
        if demonstrations is not None:
            into = self.excellent if cfg.demonstrations_into == "excellent" else self.ordinary
            into.pin(demonstrations, cfg.pin_demonstrations)

    def add(self, row: dict[str, np.ndarray]) -> None:
        """Store one transition: always in the ordinary pool, above the threshold also in the excellent one."""
        self.ordinary.add(row)
        if row["reward"] > self.threshold:
            self.excellent.add(row)

    def sample(self, rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
        """A batch of n transitions mixing the two pools (see the module docstring)."""
        size_o, size_e = self.ordinary.size, self.excellent.size
        want = excellent_count(n, self.mix_ratio)
        if want == 0:
            n_exc = 0  # M = 0: the excellent pool is never read
        elif size_o == 0:
            n_exc = n if size_e > 0 else 0
        else:
            n_exc = want if size_e >= want else 0
        batch = self.ordinary.gather(rng.integers(0, max(size_o, 1), n))
        if n_exc:
            at = rng.permutation(n)[:n_exc]  # the batch positions that take excellent rows
            exc = self.excellent.gather(rng.integers(0, size_e, n_exc))
            for name in FIELDS:
                batch[name][at] = exc[name]
        return batch

    def repartition(self) -> None:
        """New threshold from all valid ordinary rows; the excellent pool rebuilt from those above it."""
        n = self.ordinary.size
        rewards = self.ordinary.data["reward"][:n]
        order = np.argsort(-rewards, kind="stable")  # best first, ties in storage order
        k = quantile_rank(n, self.excellent_quantile)
        if n == 0:
            self.threshold = np.float32(np.inf)
        elif k >= n:
            self.threshold = np.float32(-np.inf)
        else:
            self.threshold = np.float32(rewards[order[k]])
        exc = self.excellent
        room = exc.capacity - exc.pinned
        if room == 0:
            return
        kept = min(int(np.count_nonzero(rewards > self.threshold)), room)
        rows = self.ordinary.gather(order[:kept])
        for name in FIELDS:
            exc.data[name][exc.pinned : exc.pinned + kept] = rows[name]
        exc.size = exc.pinned + kept
        exc.ptr = exc.pinned + kept % room
