"""Config and layout validation, and goal reachability in every arena (independent BFS on the grid)."""

import math
from collections import deque

import jax
import numpy as np
import pytest

from darcjax.config import ARENAS, ConfigError, EnvConfig, RewardConfig
from darcjax.env import ARENAS as ENV_ARENAS
from darcjax.env import LayoutError, make
from darcjax.env.layouts import Box, Disc, Layout
from darcjax.env.navigation import PARK, build


def test_arena_names_agree_with_config():
    assert set(ENV_ARENAS) == set(ARENAS)


@pytest.mark.parametrize(
    ("arena", "overrides", "words"),
    [
        ("corridor_3m", {"num_envs": 0}, ["num_envs", "greater than 0", "0"]),
        ("nowhere", {}, ["arena", "nowhere", "corridor_3m"]),
        ("open", {"lidar_min_range": 4.0}, ["lidar_min_range", "lidar_max_range"]),
        ("open", {"bogus": 1}, ["bogus", "unknown"]),
        ("open", {"collision_rule": "magic"}, ["collision_rule", "magic", "clearance"]),
        ("open", {"lidar_noise": -0.1}, ["lidar_noise", "-0.1"]),
    ],
)
def test_bad_configs_rejected(arena, overrides, words):
    with pytest.raises(ConfigError) as err:
        make(arena, **overrides)
    for w in words:
        assert w in str(err.value), (w, str(err.value))


def _build(layout, **kw):
    cfg = EnvConfig(arena="open", start_variants=2, goal_candidates=4, **kw)
    return build(layout, cfg, RewardConfig())


def test_obstacle_outside_bounds_rejected():
    lay = Layout("bad", bounds=(-2.0, 2.0, -2.0, 2.0), obstacles=(Box(1.9, 0.0, 0.3, 0.3),))
    with pytest.raises(LayoutError, match="obstacle 0 .* outside the bounds"):
        _build(lay)


def test_start_inside_obstacle_rejected():
    lay = Layout("bad", bounds=(-3.0, 3.0, -3.0, 3.0), obstacles=(Disc(0.0, 0.0, 0.3),))
    with pytest.raises(LayoutError, match="start .* inside an obstacle"):
        _build(lay)
    lay = Layout("bad", bounds=(-3.0, 3.0, -3.0, 3.0), obstacles=(Disc(0.5, 0.0, 0.3),))
    with pytest.raises(LayoutError, match="only 0.200 m from an obstacle"):
        _build(lay)


def test_no_reachable_goal_rejected():
    # a wall across the corridor cuts the start off from the only goal region
    lay = Layout(
        "blocked",
        bounds=(-5.0, 5.0, -1.0, 1.0),
        obstacles=(Box(2.0, 0.0, 0.1, 1.0),),
        goal_regions=((3.0, 4.5, -0.5, 0.5),),
    )
    with pytest.raises(LayoutError, match="no goal reachable"):
        _build(lay)


def _bfs(free, src):
    """Plain 4-connected BFS reachability (independent of darcjax.env.grid's Dijkstra)."""
    h, w = free.shape
    seen = np.zeros_like(free)
    steps = np.full(free.shape, -1)
    if not free[src]:
        return seen, steps
    q = deque([src])
    seen[src] = True
    steps[src] = 0
    while q:
        r, c = q.popleft()
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            rr, cc = r + dr, c + dc
            if 0 <= rr < h and 0 <= cc < w and free[rr, cc] and not seen[rr, cc]:
                seen[rr, cc] = True
                steps[rr, cc] = steps[r, c] + 1
                q.append((rr, cc))
    return seen, steps


CASES = [
    ("open", {}),
    ("corridor_3m", {}),
    ("corridor_2m", {}),
    ("corridor_3m_test", {}),
    ("corridor_2m_test", {}),
    ("maze", {}),
    ("random", {"random_layouts": 5}),
    ("corridor_3m", {"obstacle_jitter": 0.3, "start_variants": 5}),
    ("corridor_2m", {"obstacle_jitter": 0.25, "start_variants": 5}),
]


@pytest.mark.parametrize(("arena", "overrides"), CASES, ids=[f"{a}-{sorted(o)}" for a, o in CASES])
def test_goals_reachable_with_clearance(arena, overrides):
    kw = {"start_variants": 3, "goal_candidates": 64, "lidar_noise": 0.0, **overrides}
    env = make(arena, **kw)
    cfg, bank = env.config, env.bank
    res = cfg.grid_resolution
    goals, paths = np.asarray(bank.goals), np.asarray(bank.goal_path)
    clearance = jax.jit(jax.vmap(env.clearance, in_axes=(0, None)))
    checked = {}
    for v in range(env.num_variants):
        lay = env.variants[v]
        if id(lay) not in checked:
            grid = env.grid(v)
            checked[id(lay)] = (grid, *_bfs(~grid.occupied, grid.cell(*lay.start)))
        grid, seen, steps = checked[id(lay)]
        for (gx, gy), p in zip(goals[v], paths[v], strict=True):
            cell = grid.cell(gx, gy)
            assert seen[cell], (arena, v, gx, gy)
            euclid = math.hypot(gx - lay.start[0], gy - lay.start[1])
            assert euclid - res <= p <= steps[cell] * res + 1e-4
            lo, hi = lay.goal_distance
            assert lo - 1e-6 <= euclid <= hi + 1e-6
            if lay.goal_regions:
                assert any(x0 <= gx <= x1 and y0 <= gy <= y1 for x0, x1, y0, y1 in lay.goal_regions)
        # clearance through the env's own (mocap slot) obstacle arrays, not the layout
        c = np.asarray(clearance(bank.goals[v], bank.obstacles[v]))
        assert (c >= cfg.goal_clearance - 1e-5).all(), c.min()
        assert float(env.clearance(bank.qpos[v, :2], bank.obstacles[v])) >= cfg.goal_clearance
    # resets draw from the bank
    states = jax.jit(env.reset_batch, static_argnums=1)(jax.random.key(0), 32)
    for g, v in zip(np.asarray(states.goal), np.asarray(states.variant), strict=True):
        assert np.isclose(goals[v], g).all(axis=1).any()
    if arena == "random" or overrides.get("obstacle_jitter"):
        poses = np.asarray(bank.obstacles)
        assert np.ptp(poses[..., :2], axis=0).max() > 0.05  # layouts differ across the bank
    if arena == "random":
        parked = np.abs(np.asarray(bank.obstacles)[..., 0]) >= PARK
        assert parked.any() and (~parked).any()
