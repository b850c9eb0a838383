"""Occupancy grids rasterised from a layout, and shortest-path distance fields on them.

A cell is occupied when its centre is closer than ``inflate`` metres to a wall or obstacle surface, so a
free cell is a place the robot's centre may be with that clearance. Moves are 8-connected (cost one
cell or sqrt(2) cells), and a diagonal move needs both cells it cuts past free, so 8-connected reachability
equals 4-connected reachability (no squeezing between two diagonal occupied cells).

Cell (row, col) = (iy, ix) has its centre at ``origin + ((ix + 0.5) * resolution, (iy + 0.5) * resolution)``.

- :func:`rasterise` (NumPy, build time; each surface on the cells near it only).
- :func:`distance_field` (NumPy + SciPy's Dijkstra on the grid's 8-neighbour lattice, build time): metres
  from a source cell, ``inf`` where unreachable.
- :func:`distance_field_jax` (jit/vmap-able): the same field by Bellman-Ford relaxation sweeps, for planners
  that run inside compiled code.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from darcjax.env.layouts import Layout, obstacle_sdf

# (drow, dcol, cost in cells); diagonals last.
_MOVES = ((0, 1, 1.0), (0, -1, 1.0), (1, 0, 1.0), (-1, 0, 1.0)) + tuple(
    (dr, dc, math.sqrt(2.0)) for dr in (1, -1) for dc in (1, -1)
)


@dataclass(frozen=True)
class OccupancyGrid:
    """``occupied`` (H, W) bool; ``origin`` (x, y) m of the grid's lower-left corner; ``resolution`` m."""

    occupied: np.ndarray
    origin: tuple[float, float]
    resolution: float

    @property
    def shape(self) -> tuple[int, int]:
        return self.occupied.shape

    def cell(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) of the cell containing the point (x, y)."""
        h, w = self.occupied.shape
        ix = int(np.clip(np.floor((x - self.origin[0]) / self.resolution), 0, w - 1))
        iy = int(np.clip(np.floor((y - self.origin[1]) / self.resolution), 0, h - 1))
        return iy, ix

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """World x (H, W) and y (H, W) of every cell centre."""
        h, w = self.occupied.shape
        xs = self.origin[0] + (np.arange(w) + 0.5) * self.resolution
        ys = self.origin[1] + (np.arange(h) + 0.5) * self.resolution
        return np.meshgrid(xs, ys)


def rasterise(layout: Layout, resolution: float, inflate: float) -> OccupancyGrid:
    """Grid over ``layout.bounds``; a cell is occupied when its centre is within ``inflate`` m of a
    surface.

    Each surface is evaluated only on the cells of its bounding box grown by ``inflate`` (and a cell): a
    centre outside that window is farther than ``inflate`` from the surface, so the grid equals the one
    from the signed distance over every cell, at a fraction of the work."""
    x0, x1, y0, y1 = layout.bounds
    w = int(math.ceil((x1 - x0) / resolution - 1e-9))
    h = int(math.ceil((y1 - y0) / resolution - 1e-9))
    grid = OccupancyGrid(np.zeros((h, w), bool), (x0, y0), resolution)
    px, py = grid.centres()
    occupied = np.zeros((h, w), bool)
    for ob in layout.static_boxes() + tuple(layout.obstacles):
        ex, ey = ob.extent()
        c0 = max(int(math.floor((ob.x - ex - inflate - x0) / resolution)) - 1, 0)
        c1 = min(int(math.ceil((ob.x + ex + inflate - x0) / resolution)) + 1, w)
        r0 = max(int(math.floor((ob.y - ey - inflate - y0) / resolution)) - 1, 0)
        r1 = min(int(math.ceil((ob.y + ey + inflate - y0) / resolution)) + 1, h)
        if c0 >= c1 or r0 >= r1:
            continue
        win = (slice(r0, r1), slice(c0, c1))
        occupied[win] |= obstacle_sdf(np, px[win], py[win], ob) < inflate
    # Cells whose centre falls past the far bound (the last partial row/column) are outside the arena.
    occupied |= (px > x1) | (py > y1)
    return OccupancyGrid(occupied, (x0, y0), resolution)


# Neighbour offsets (drow, dcol) in increasing flat index (row-major): the column order of a CSR row.
_ORDER = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))
_ORDER_COST = np.array([math.sqrt(2.0) if dr and dc else 1.0 for dr, dc in _ORDER])


@functools.lru_cache(maxsize=16)
def _lattice(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """(indptr, indices) of the full 8-neighbour lattice of an (H, W) grid: 8 entries per cell in
    :data:`_ORDER`, a neighbour off the grid replaced by the cell itself (its edge is never usable)."""
    r, c = np.divmod(np.arange(h * w), w)
    cols = [
        np.where(
            (r + dr >= 0) & (r + dr < h) & (c + dc >= 0) & (c + dc < w), (r + dr) * w + c + dc, r * w + c
        )
        for dr, dc in _ORDER
    ]
    indices = np.stack(cols, axis=1).ravel()
    indices.flags.writeable = False
    return np.arange(0, 8 * h * w + 1, 8), indices


def _graph(free: np.ndarray) -> csr_matrix:
    """The 8-connected graph between free cells of a (H, W) mask on the full lattice: an edge that may not
    be taken (an occupied end, a cut corner) weighs ``inf``, so it never shortens a path and Dijkstra relaxes
    exactly the edges of the free graph, in the same order."""
    h, w = free.shape
    pad = np.pad(free, 1, constant_values=False)

    def at(dr: int, dc: int) -> np.ndarray:
        return pad[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w]

    data = np.empty((h * w, 8))
    for k, (dr, dc) in enumerate(_ORDER):
        m = free & at(dr, dc)
        if dr and dc:  # no corner cutting
            m = m & at(dr, 0) & at(0, dc)
        data[:, k] = np.where(m.ravel(), _ORDER_COST[k], np.inf)
    indptr, indices = _lattice(h, w)
    return csr_matrix((data.ravel(), indices, indptr), shape=(h * w, h * w))


def distance_field(grid: OccupancyGrid, source: tuple[int, int]) -> np.ndarray:
    """Shortest 8-connected path length (m) from ``source`` (row, col) to every cell, (H, W) float64;
    ``inf`` for occupied or unreachable cells (all ``inf`` if the source is occupied)."""
    free = ~grid.occupied
    h, w = free.shape
    out = np.full((h, w), np.inf)
    if not free[source]:
        return out
    dist = dijkstra(_graph(free), directed=True, indices=source[0] * w + source[1])
    out = dist.reshape(h, w) * grid.resolution
    out[~free] = np.inf
    return out


def _shift(a: jax.Array, dr: int, dc: int, fill: float | bool) -> jax.Array:
    """out[r, c] = a[r + dr, c + dc], ``fill`` outside."""
    h, w = a.shape
    padded = jnp.pad(a, ((1, 1), (1, 1)), constant_values=fill)
    return jax.lax.dynamic_slice(padded, (1 + dr, 1 + dc), (h, w))


def distance_field_jax(
    occupied: jax.Array, source: jax.Array, resolution: float, max_sweeps: int | None = None
) -> jax.Array:
    """JAX version of :func:`distance_field`: ``occupied`` (H, W) bool, ``source`` (2,) int32 (row, col) ->
    (H, W) float32 metres, ``inf`` where unreachable. Relaxation sweeps until nothing changes (at most
    ``max_sweeps``, default H * W); jit- and vmap-able (under vmap every lane runs the longest loop)."""
    occupied = jnp.asarray(occupied, bool)
    free = ~occupied
    h, w = occupied.shape
    inf = jnp.float32(jnp.inf)
    d0 = jnp.full((h, w), inf).at[source[0], source[1]].set(0.0)
    d0 = jnp.where(free, d0, inf)
    allowed = []
    for dr, dc, _ in _MOVES:
        ok = free & _shift(free, dr, dc, False)
        if dr and dc:
            ok &= _shift(free, dr, 0, False) & _shift(free, 0, dc, False)
        allowed.append(ok)
    limit = h * w if max_sweeps is None else max_sweeps

    def sweep(d: jax.Array) -> jax.Array:
        for (dr, dc, cost), ok in zip(_MOVES, allowed, strict=True):
            d = jnp.minimum(d, jnp.where(ok, _shift(d, dr, dc, jnp.inf) + cost, inf))
        return d

    return relax(sweep, d0, limit) * resolution


def relax(
    round_fn: Callable[[jax.Array], jax.Array], d0: jax.Array, max_rounds: int, tol: float = 0.0
) -> jax.Array:
    """Repeat ``round_fn`` (a relaxation that only lowers values) from ``d0`` until no value drops by more
    than ``tol`` (tol 0: until nothing changes), at most ``max_rounds`` rounds; a ``lax.while_loop``."""

    def cond(carry: tuple[jax.Array, jax.Array, jax.Array]) -> jax.Array:
        _, changed, i = carry
        return changed & (i < max_rounds)

    def body(carry: tuple[jax.Array, jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array, jax.Array]:
        d, _, i = carry
        new = round_fn(d)
        # inf - inf would be NaN: compare only where the new value is finite.
        dropped = jnp.isfinite(new) & ~(new >= d - tol)
        return new, jnp.any(dropped), i + 1

    d, _, _ = jax.lax.while_loop(cond, body, (d0, jnp.array(True), jnp.int32(0)))
    return d
