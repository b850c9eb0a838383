"""The expert: its weighted distance field on hand-made grids, the action inversion, and the controller's
clearance and success in a narrow corridor (run in the real MJX env)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from darcjax.config import EnvConfig, RewardConfig
from darcjax.env import grid as gridlib
from darcjax.env import navigation
from darcjax.env import robot as robot_lib
from darcjax.env.layouts import Box, Disc, Layout
from darcjax.planner import PlannerConfig, command_to_action, cost_field, make_planner, make_planner_rollout

S2 = math.sqrt(2.0)


def field(occupied, source, res=1.0, cost=None):
    occupied = np.asarray(occupied, bool)
    c = np.where(occupied, np.inf, 1.0 if cost is None else cost).astype(np.float32)
    return np.asarray(jax.jit(cost_field, static_argnums=(2,))(jnp.asarray(c), jnp.array(source), res))


def test_straight_row_by_hand():
    occ = np.ones((3, 7), bool)
    occ[1] = False
    d = field(occ, (1, 2), res=0.5)
    np.testing.assert_allclose(d[1], 0.5 * np.abs(np.arange(7) - 2), rtol=1e-6)
    assert np.isinf(d[0]).all() and np.isinf(d[2]).all()


def test_wall_detour_by_hand():
    # Wall in column 2, rows 0-3; the only way across is cell (4, 2), entered and left straight (no corner
    # cutting past the wall): (0,0)->(4,1) is 3 + sqrt2, (4,1)->(4,3) is 2, (4,3)->(0,4) is 3 + sqrt2 cells.
    occ = np.zeros((5, 5), bool)
    occ[0:4, 2] = True
    d = field(occ, (0, 0), res=0.5)
    assert d[0, 4] == pytest.approx(0.5 * (8 + 2 * S2), rel=1e-6)
    assert d[4, 2] == pytest.approx(0.5 * (3 + S2 + 1), rel=1e-6)
    assert np.isinf(d[occ]).all()


def test_u_turn_by_hand():
    # A wall along row 2 from column 0 to 4 leaves column 5 open: from (0,0) to (4,0), straight-line 4 cells
    # apart, the path must go round: (0,0)->(1,5) 4 + sqrt2, (1,5)->(3,5) 2, (3,5)->(4,0) 4 + sqrt2.
    occ = np.zeros((5, 6), bool)
    occ[2, 0:5] = True
    d = field(occ, (0, 0))
    assert d[4, 0] == pytest.approx(10 + 2 * S2, rel=1e-6)
    # and the field decreases monotonically along the way back up the far side
    assert d[4, 0] > d[4, 4] > d[3, 5] > d[1, 5]


def test_unreachable_goal_and_walled_source():
    occ = np.zeros((7, 7), bool)
    occ[1:6, 1] = occ[1:6, 5] = occ[1, 1:6] = occ[5, 1:6] = True  # a closed ring around (3, 3)
    d = field(occ, (3, 3))
    inside = np.zeros_like(occ)
    inside[2:5, 2:5] = True
    assert np.isfinite(d[inside]).all() and d[3, 3] == 0 and d[2, 2] == pytest.approx(S2)
    assert np.isinf(d[~inside]).all()
    d = field(occ, (1, 1))  # the source is itself a wall: nothing else is reachable
    assert d[1, 1] == 0 and np.isinf(np.delete(d.ravel(), 1 * 7 + 1)).all()


def test_cell_costs_weight_edges():
    occ = np.zeros((1, 5), bool)
    cost = np.array([[1.0, 1.0, 3.0, 1.0, 1.0]])
    d = field(occ, (0, 0), cost=cost)
    # an edge costs the mean of its cells' costs: 1, then 2, 2, then 1
    np.testing.assert_allclose(d[0], [0, 1, 3, 5, 6], rtol=1e-6)


def test_matches_dijkstra_on_random_grids_under_vmap():
    rng = np.random.default_rng(0)
    occ = rng.random((4, 23, 31)) < 0.3
    srcs = np.array([[0, 0], [11, 15], [22, 30], [5, 20]])
    for i, (r, c) in enumerate(srcs):
        occ[i, r, c] = False
    cost = jnp.where(jnp.asarray(occ), jnp.inf, 1.0)
    out = np.asarray(jax.jit(jax.vmap(lambda cc, s: cost_field(cc, s, 0.1)))(cost, jnp.asarray(srcs)))
    for i in range(4):
        ref = gridlib.distance_field(gridlib.OccupancyGrid(occ[i], (0.0, 0.0), 0.1), tuple(srcs[i]))
        np.testing.assert_array_equal(np.isfinite(out[i]), np.isfinite(ref))
        np.testing.assert_allclose(out[i][np.isfinite(ref)], ref[np.isfinite(ref)], rtol=1e-5, atol=1e-6)


def test_command_to_action_inverts_the_env_mapping():
    prof = robot_lib.profile("waffle")
    cmds = jnp.array([[0.0, 0.0], [0.26, 0.6], [0.13, -0.3], [0.05, 0.57]])
    acts = command_to_action(cmds, prof.max_linear_velocity, 0.6)
    assert acts.min() >= -1 and acts.max() <= 1
    back = jax.vmap(lambda a: robot_lib.action_to_command(a, prof.max_linear_velocity, 0.6))(acts)
    np.testing.assert_allclose(back, cmds, atol=1e-6)


def narrow_env():
    """A 1.2 m corridor with a disc and a box that leave gaps of 0.83 m (centre clearance 0.415 m)."""
    lay = Layout(
        "narrow",
        bounds=(-1.0, 8.0, -0.6, 0.6),
        obstacles=(Disc(2.5, 0.35, 0.12), Box(5.0, -0.35, 0.12, 0.12)),
        start_yaw=(-0.3, 0.3),
        goal_regions=((6.5, 7.5, -0.2, 0.2),),
        goal_distance=(6.0, 9.0),
    )
    cfg = EnvConfig(
        arena="open",
        max_angular_velocity=0.6,
        max_steps=500,
        start_variants=8,
        goal_candidates=8,
        lidar_noise=0.01,
    )
    return navigation.build(lay, cfg, RewardConfig())


def test_controller_keeps_clearance_in_a_narrow_corridor():
    env = narrow_env()
    planner = make_planner(env, PlannerConfig())
    n = 6
    rollout = jax.jit(make_planner_rollout(env, planner, n, record=True))
    out, rec = jax.device_get(rollout(jax.random.split(jax.random.PRNGKey(1), n)))
    assert out.success.all(), (out.collision, out.timeout)
    clear = np.where(rec.valid, rec.clearance, np.inf).min(axis=0)
    dn = env.config.collision_distance
    assert (clear > dn).all(), clear
    # the obstacles make the corridor narrow enough that clearance is actually tested
    assert (clear < 0.45).all(), clear
    # the turn rate stays below the reward's sharp-turn band, and every step ends in its own record
    w = np.abs(rec.transitions.next_obs[..., -1])[rec.valid]
    assert w.max() < env.reward_config.turn_sharp_from
    last = rec.valid.sum(axis=0) - 1
    assert rec.transitions.terminal[last, np.arange(n)].all()
    # arrival pays the goal reward; the other terms of that step add at most a few points either way
    assert (rec.transitions.reward[last, np.arange(n)] > env.reward_config.goal_reward - 10).all()
