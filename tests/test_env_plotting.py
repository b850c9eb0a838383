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


def test_every_arena_one_panel(tmp_path):
    from darcjax.config import ARENAS, PROCEDURAL_ARENAS

    # the procedural banks have no single layout (their layouts are an env's variants)
    fixed = {name: arena(name) for name in ARENAS if name not in PROCEDURAL_ARENAS}
    fig = plotting.plot_arenas(fixed, ncols=4, path=str(tmp_path / "a.png"))
    assert (tmp_path / "a.png").stat().st_size > 10_000
    assert [ax.get_title() for ax in fig.axes] == list(fixed)
    assert fig.get_size_inches().tolist() == [16.0, 8.0]


def test_reward_terms_follow_the_reward_functions(tmp_path):
    from darcjax.config import RewardConfig

    rc = RewardConfig()
    fig = plotting.plot_reward_terms(rc, 0.5, 0.2, 0.26, 1.82, 0.1, path=str(tmp_path / "r.png"))
    assert (tmp_path / "r.png").stat().st_size > 10_000
    goal, clearance, speed, turn, oscillation = (ax.lines[0] for ax in fig.axes)
    assert len(fig.axes) == 5
    np.testing.assert_allclose(
        goal.get_ydata()[[0, -1]], [-rc.progress_gain * 0.026, rc.progress_gain * 0.026], rtol=1e-5
    )
    x, y = clearance.get_xdata(), clearance.get_ydata()
    assert np.all(y[x < 0.2] == rc.collision_penalty) and np.all(y[x >= 0.4] == 0)
    assert (
        speed.get_ydata()[-1] == np.float32(rc.speed_gain * 0.26) and speed.get_ydata()[0] == rc.slow_penalty
    )
    assert (
        turn.get_ydata().min() == rc.turn_sharp_penalty and turn.get_ydata().max() == rc.turn_straight_penalty
    )
    assert oscillation.get_ydata().max() == 0 and oscillation.get_ydata()[0] < -rc.oscillation_gain * 3


def test_wheel_envelope_commands_stay_inside(tmp_path):
    from darcjax.env.robot import profile

    robot = profile("waffle")
    actions = np.random.default_rng(0).uniform(-1, 1, (500, 2))
    fig = plotting.plot_wheel_envelope(robot, 1.82, actions, path=str(tmp_path / "w.png"))
    assert (tmp_path / "w.png").stat().st_size > 10_000
    ax = fig.axes[0]
    assert len(ax.patches) == 2 and len(ax.collections) == 2
    target, command = (c.get_offsets() for c in ax.collections)  # (w, v) points
    assert target.shape == command.shape == (500, 2)
    assert np.all(command[:, 1] + np.abs(command[:, 0]) * robot.wheel_separation / 2 <= 0.26 + 1e-6)
    outside = target[:, 1] + np.abs(target[:, 0]) * robot.wheel_separation / 2 > 0.26 + 1e-6
    assert 0.2 < outside.mean() < 0.9  # the envelope really scaled part of the mapped actions down
    curvature = np.abs(target[:, 1]) > 1e-3
    np.testing.assert_allclose(
        (command[:, 0] / command[:, 1])[curvature], (target[:, 0] / target[:, 1])[curvature], rtol=1e-4
    )
