"""Top-down drawings of arenas, the robot, its lidar beams and trajectories (matplotlib, Agg-safe).

Every function draws into a given ``matplotlib.axes.Axes`` and returns it; nothing here imports pyplot, so
``fig = matplotlib.figure.Figure(); ax = fig.add_subplot(); ...; fig.savefig("x.png")`` works headless.
Units: metres, radians.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.patches import Circle, Polygon, Rectangle

from darcjax.env.layouts import Box, Disc, Layout, Obstacle

_PARKED = 500.0  # metres: slots beyond this are unused (the env parks them ~1000 m away)


def _box_corners(b: Box) -> np.ndarray:
    c, s = np.cos(b.yaw), np.sin(b.yaw)
    local = np.array([[-b.hx, -b.hy], [b.hx, -b.hy], [b.hx, b.hy], [-b.hx, b.hy]])
    return local @ np.array([[c, s], [-s, c]]) + np.array([b.x, b.y])


def _draw_obstacle(ax: Axes, ob: Obstacle, color: str) -> None:
    if isinstance(ob, Disc):
        ax.add_patch(Circle((ob.x, ob.y), ob.radius, color=color))
    else:
        ax.add_patch(Polygon(_box_corners(ob), closed=True, color=color))


def _layout_of(env_or_layout: Any, variant: int, obstacles: np.ndarray | None) -> Layout:
    """The layout to draw: a Layout as is; an env's bank variant, or its slots at ``obstacles`` poses."""
    if isinstance(env_or_layout, Layout):
        return env_or_layout
    env = env_or_layout
    if obstacles is None:
        return env.variants[variant]
    poses = np.asarray(obstacles)
    obs = tuple(_moved(slot, p) for slot, p in zip(env.slots, poses, strict=True) if abs(p[0]) < _PARKED)
    return env.layout.with_obstacles(obs)


def _moved(ob: Obstacle, pose: np.ndarray) -> Obstacle:
    return replace(ob, x=float(pose[0]), y=float(pose[1]), yaw=float(pose[2]))


def draw_arena(
    ax: Axes,
    env_or_layout: Any,
    variant: int = 0,
    obstacles: np.ndarray | None = None,
    goal_regions: bool = True,
    wall_color: str = "0.3",
    obstacle_color: str = "0.55",
) -> Axes:
    """Walls, obstacles, goal regions and the start of a :class:`Layout` or a ``NavEnv`` (its bank
    ``variant``, or its movable obstacles at ``obstacles`` (M, 3) poses, e.g. ``state.obstacles``)."""
    layout = _layout_of(env_or_layout, variant, obstacles)
    for b in layout.static_boxes():
        _draw_obstacle(ax, b, wall_color)
    for ob in layout.obstacles:
        _draw_obstacle(ax, ob, obstacle_color)
    if goal_regions:
        for x0, x1, y0, y1 in layout.goal_regions:
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ls="--", ec="tab:green", lw=0.8))
    ax.plot(*layout.start, marker="x", color="k", ms=6)
    x0, x1, y0, y1 = layout.bounds
    t = layout.wall_thickness
    ax.set_xlim(x0 - 2 * t, x1 + 2 * t)
    ax.set_ylim(y0 - 2 * t, y1 + 2 * t)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return ax


def draw_robot(
    ax: Axes,
    pose: np.ndarray,
    radius: float,
    ranges: np.ndarray | None = None,
    angles: np.ndarray | None = None,
    color: str = "tab:blue",
) -> Axes:
    """The robot at ``pose`` (x, y, yaw) as a disc with a heading tick; with ``ranges`` (B,) m and beam
    ``angles`` (B,) rad (relative to the heading) also its beams."""
    x, y, yaw = (float(v) for v in np.asarray(pose)[:3])
    if ranges is not None and angles is not None:
        a = yaw + np.asarray(angles)
        r = np.asarray(ranges)
        ends = np.stack([x + r * np.cos(a), y + r * np.sin(a)], axis=-1)
        for ex, ey in ends:
            ax.plot([x, ex], [y, ey], color="tab:red", lw=0.5, alpha=0.7)
        ax.scatter(ends[:, 0], ends[:, 1], s=4, color="tab:red", zorder=3)
    ax.add_patch(Circle((x, y), radius, color=color, zorder=4))
    ax.plot(
        [x, x + 1.5 * radius * np.cos(yaw)], [y, y + 1.5 * radius * np.sin(yaw)], color="k", lw=1.2, zorder=5
    )
    return ax


def draw_trajectory(
    ax: Axes, xy: np.ndarray, goal: np.ndarray | None = None, goal_radius: float | None = None, **kwargs: Any
) -> Axes:
    """A path ``xy`` (T, 2) m; optionally the goal (2,) with its arrival circle."""
    xy = np.asarray(xy)
    ax.plot(xy[:, 0], xy[:, 1], **{"lw": 1.2, **kwargs})
    if goal is not None:
        g = np.asarray(goal)
        ax.plot(g[0], g[1], marker="*", color="tab:green", ms=10)
        if goal_radius:
            ax.add_patch(Circle((g[0], g[1]), goal_radius, fill=False, ec="tab:green"))
    return ax


def draw_state(ax: Axes, env: Any, state: Any) -> Axes:
    """One (unbatched) ``EnvState``: the arena with the episode's obstacles, the goal, the robot and the
    beams it observes (``state.obs`` ranges)."""
    draw_arena(ax, env, obstacles=np.asarray(state.obstacles))
    beams = env.config.lidar_beams
    ranges = np.asarray(state.obs[:beams]) * env.config.lidar_max_range
    draw_robot(ax, np.asarray(state.data.qpos[:3]), env.robot.radius, ranges, env.beam_angles)
    g = np.asarray(state.goal)
    ax.plot(g[0], g[1], marker="*", color="tab:green", ms=10)
    ax.add_patch(Circle((g[0], g[1]), env.config.goal_radius, fill=False, ec="tab:green"))
    return ax


_OUTCOME_COLORS = {"success": "tab:blue", "collision": "tab:red", "timeout": "tab:orange"}


def plot_trajectories(env: Any, outcomes: Any, path: str | None = None, ax: Axes | None = None) -> Any:
    """Draw the traced episodes of one seed's evaluation ``outcomes`` (:class:`darcjax.evaluation.Outcomes`,
    no seed axis) over ``env``'s arena, coloured by outcome; save to ``path`` if given. Returns the figure."""
    from matplotlib.figure import Figure

    fig = ax.figure if ax is not None else Figure(figsize=(10, 5))
    ax = ax if ax is not None else fig.add_subplot()
    draw_arena(ax, env)
    traj, goals = np.asarray(outcomes.trajectory), np.asarray(outcomes.goal)
    for i in range(traj.shape[1]):
        xy = traj[:, i][~np.isnan(traj[:, i, 0])]
        kind = "success" if outcomes.success[i] else "collision" if outcomes.collision[i] else "timeout"
        draw_trajectory(ax, xy, goals[i], env.config.goal_radius, color=_OUTCOME_COLORS[kind])
    for kind, color in _OUTCOME_COLORS.items():
        ax.plot([], [], color=color, label=kind)
    ax.legend(loc="upper right", fontsize=8)
    if path:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    return fig


def plot_curves(
    rows: list[dict],
    keys: tuple[str, ...] = ("episode_return", "q_value", "eval_success_rate"),
    path: str | None = None,
) -> Any:
    """Learning curves from ``metrics.csv`` rows (:func:`darcjax.runlog.read_metrics`): one panel per key over
    env steps, one line per seed (NaN points, such as evaluation columns between evaluations, are skipped)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4 * len(keys), 3.2))
    seeds = sorted({int(r.get("seed", 0)) for r in rows})
    for j, key in enumerate(keys):
        ax = fig.add_subplot(1, len(keys), j + 1)
        for s in seeds:
            pts = [
                (r["env_steps"], r[key]) for r in rows if int(r.get("seed", 0)) == s and not np.isnan(r[key])
            ]
            if pts:
                x, y = zip(*pts, strict=True)
                ax.plot(x, y, marker="." if len(pts) < 30 else None, label=f"seed {s}")
        ax.set_xlabel("env steps")
        ax.set_title(key)
        if len(seeds) > 1:
            ax.legend(fontsize=7)
    fig.tight_layout()
    if path:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    return fig
