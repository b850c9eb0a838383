"""Occupancy grid rasterisation and distance fields against hand geometry and a plain BFS."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from darcjax.env import grid as gridlib
from darcjax.env.layouts import Disc, Layout, arena


def test_rasterise_disc_and_walls_by_hand():
    lay = Layout("t", bounds=(-2.0, 2.0, -2.0, 2.0), obstacles=(Disc(0.5, 0.5, 0.3),))
    g = gridlib.rasterise(lay, 0.1, 0.2)
    assert g.shape == (40, 40) and g.origin == (-2.0, -2.0)
    xs = -2.0 + 0.05 + 0.1 * np.arange(40)
    expected = np.zeros((40, 40), bool)
    for iy, y in enumerate(xs):
        for ix, x in enumerate(xs):
            near_disc = math.hypot(x - 0.5, y - 0.5) - 0.3 < 0.2
            near_wall = min(x + 2, 2 - x, y + 2, 2 - y) < 0.2
            expected[iy, ix] = near_disc or near_wall
    np.testing.assert_array_equal(g.occupied, expected)
    assert g.cell(0.5, 0.5) == (25, 25)


def test_distance_field_hand_numbers():
    g = gridlib.OccupancyGrid(np.zeros((10, 10), bool), (0.0, 0.0), 0.1)
    d = gridlib.distance_field(g, (0, 0))
    assert d[9, 9] == pytest.approx(9 * math.sqrt(2) * 0.1)
    assert d[9, 0] == pytest.approx(0.9)
    assert d[9, 3] == pytest.approx((3 * math.sqrt(2) + 6) * 0.1)


def test_no_corner_cutting_and_occupied_source():
    occ = np.array([[False, True], [True, False]])
    g = gridlib.OccupancyGrid(occ, (0.0, 0.0), 1.0)
    d = gridlib.distance_field(g, (0, 0))
    assert d[0, 0] == 0 and np.isinf(d[1, 1])
    assert np.isinf(gridlib.distance_field(g, (0, 1))).all()


def test_wall_detour_length():
    # a wall from row 0 to row 7 at col 5 forces a detour over its top end
    occ = np.zeros((10, 11), bool)
    occ[:8, 5] = True
    g = gridlib.OccupancyGrid(occ, (0.0, 0.0), 1.0)
    d = gridlib.distance_field(g, (0, 0))
    # bounded by the straight line below and by a 4-connected detour (up 8, across 10, down 8) above
    assert d[0, 10] >= math.hypot(10, 0)
    assert np.isfinite(d[0, 10])
    assert d[0, 10] <= 8 + 10 + 8
    assert np.isinf(d[3, 5])  # inside the wall


def test_jax_field_matches_numpy_under_jit_and_vmap():
    g = gridlib.rasterise(arena("corridor_2m"), 0.1, 0.35)
    srcs = [g.cell(0.0, 0.0), g.cell(10.0, 0.0)]
    ref = [gridlib.distance_field(g, s) for s in srcs]
    fn = jax.jit(jax.vmap(lambda s: gridlib.distance_field_jax(jnp.asarray(g.occupied), s, g.resolution)))
    out = np.asarray(fn(jnp.array(srcs)))
    for r, o in zip(ref, out, strict=True):
        np.testing.assert_array_equal(np.isfinite(r), np.isfinite(o))
        np.testing.assert_allclose(o[np.isfinite(r)], r[np.isfinite(r)], rtol=1e-5)
