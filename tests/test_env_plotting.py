"""Top-down drawings render headless to non-trivial PNGs."""

import jax
import numpy as np
from matplotlib.figure import Figure

from darcjax import plotting
from darcjax.env import make
from darcjax.env.layouts import arena


def test_draw_layouts_and_env_state(tmp_path):
    env = make("corridor_3m", obstacle_jitter=0.2, start_variants=2, goal_candidates=4)
    state = env.reset(jax.random.key(0))
    fig = Figure(figsize=(10, 3))
    ax = fig.add_subplot()
    plotting.draw_state(ax, env, state)
    xy = np.stack([np.linspace(0, 10, 50), 0.5 * np.sin(np.linspace(0, 6, 50))], axis=-1)
    plotting.draw_trajectory(ax, xy, goal=np.asarray(state.goal), goal_radius=0.5, color="tab:orange")
    path = tmp_path / "corridor.png"
    fig.savefig(path, dpi=80)
    assert path.exists() and path.stat().st_size > 10_000
    # the robot, its beams and the obstacles were all drawn
    assert len(ax.patches) >= 4 + len(env.slots) + 1
    assert len(ax.lines) >= env.config.lidar_beams

    fig = Figure(figsize=(6, 6))
    ax = fig.add_subplot()
    plotting.draw_arena(ax, arena("maze"))
    plotting.draw_robot(ax, np.array([0.0, 0.0, 0.5]), 0.15)
    path = tmp_path / "maze.png"
    fig.savefig(path, dpi=80)
    assert path.exists() and path.stat().st_size > 10_000
