"""Top-down drawings of arenas, the robot, its lidar beams and trajectories, learning curves (per seed, or
mean and spread over seeds), the observation, the reward terms, the wheel envelope and env throughput
(matplotlib, Agg-safe).

``draw_*`` functions draw into a given ``matplotlib.axes.Axes`` and return it; ``plot_*`` functions draw
into ``ax`` or a new Figure, save it to ``path`` if given, and return the Figure. Nothing here imports pyplot,
so ``fig = matplotlib.figure.Figure(); ax = fig.add_subplot(); ...; fig.savefig("x.png")`` works headless.
Units: metres, radians.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.patches import Circle, Polygon, Rectangle

from darcjax.env.layouts import Box, Disc, Layout, Obstacle

if TYPE_CHECKING:
    from darcjax.config import RewardConfig
    from darcjax.env.robot import RobotProfile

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


def _figure_and_axes(ax: Axes | None, figsize: tuple[float, float]) -> tuple[Any, Axes]:
    from matplotlib.figure import Figure

    fig = ax.figure if ax is not None else Figure(figsize=figsize)
    return fig, (ax if ax is not None else fig.add_subplot())


def _save(fig: Any, path: str | None) -> Any:
    if path:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    return fig


def trajectory_layouts(env: Any, outcomes: Any) -> list[tuple[Layout, list[int]]]:
    """The layouts the traced episodes of ``outcomes`` (one seed, no seed axis) ran in, each with the trace
    indices that ran in it, in order of first appearance: ``env.variants[outcomes.variant[i]]`` for trace i
    (``env`` must be the env the episodes ran in), or ``env``'s variant 0 for all when ``outcomes.variant``
    is None (outcomes recorded without it)."""
    n = np.asarray(outcomes.trajectory).shape[1]
    variant = getattr(outcomes, "variant", None)
    if variant is None:
        return [(env.variants[0], list(range(n)))]
    groups: dict[int, tuple[Layout, list[int]]] = {}
    for i, v in enumerate(np.asarray(variant).reshape(-1)[:n]):
        lay = env.variants[int(v)]
        # Unjittered fixed arenas repeat one Layout object in every variant: one panel for all their traces.
        groups.setdefault(id(lay), (lay, []))[1].append(i)
    return list(groups.values())


def plot_trajectories(
    env: Any, outcomes: Any, path: str | None = None, ax: Axes | None = None, ncols: int = 3
) -> Any:
    """Draw the traced episodes of one seed's evaluation ``outcomes`` (:class:`darcjax.evaluation.Outcomes`,
    no seed axis) coloured by outcome, each over the layout it ran in (:func:`trajectory_layouts`; ``env``
    must be the env the episodes ran in, e.g. the trainer's ``eval_env``): one panel when all share one
    layout (into ``ax`` if given), else one panel per layout, ``ncols`` a row, titled by its bank variant.
    Save to ``path`` if given. Returns the figure."""
    groups = trajectory_layouts(env, outcomes)
    if len(groups) > 1 and ax is not None:
        raise ValueError(
            f"the traces ran in {len(groups)} layouts; they need a figure of their own (ax=None)"
        )
    if len(groups) == 1:
        fig, ax = _figure_and_axes(ax, (10, 5))
        axes = [ax]
    else:
        from matplotlib.figure import Figure

        ncols = max(1, min(ncols, len(groups)))
        nrows = -(-len(groups) // ncols)
        fig = Figure(figsize=(4.5 * ncols, 4.5 * nrows))
        axes = [fig.add_subplot(nrows, ncols, k + 1) for k in range(len(groups))]
    traj, goals = np.asarray(outcomes.trajectory), np.asarray(outcomes.goal)
    variant = getattr(outcomes, "variant", None)
    for a, (layout, traces) in zip(axes, groups, strict=True):
        draw_arena(a, layout)
        for i in traces:
            xy = traj[:, i][~np.isnan(traj[:, i, 0])]
            kind = "success" if outcomes.success[i] else "collision" if outcomes.collision[i] else "timeout"
            draw_trajectory(a, xy, goals[i], env.config.goal_radius, color=_OUTCOME_COLORS[kind])
        if len(groups) > 1:
            a.set_title(f"variant {int(np.asarray(variant)[traces[0]])}: traces {traces}", fontsize=9)
    for kind, color in _OUTCOME_COLORS.items():
        axes[0].plot([], [], color=color, label=kind)
    axes[0].legend(loc="upper right", fontsize=8)
    if len(groups) > 1:
        fig.tight_layout()
    return _save(fig, path)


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
    return _save(fig, path)


def plot_arenas(
    arenas: dict[str, Any],
    ncols: int = 3,
    panel: tuple[float, float] = (4.0, 4.0),
    path: str | None = None,
    **kwargs: Any,
) -> Any:
    """One panel per ``label -> Layout or NavEnv`` (drawn by :func:`draw_arena` with ``kwargs``), titled by
    the label, ``ncols`` panels a row, each ``panel`` (width, height) inches; save to ``path`` if given.
    Returns the figure."""
    from matplotlib.figure import Figure

    n = len(arenas)
    ncols = max(1, min(ncols, n))
    nrows = -(-n // ncols)
    fig = Figure(figsize=(panel[0] * ncols, panel[1] * nrows))
    for i, (label, item) in enumerate(arenas.items()):
        ax = fig.add_subplot(nrows, ncols, i + 1)
        draw_arena(ax, item, **kwargs)
        ax.set_title(label, fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


OBS_EXTRA_LABELS = ("d goal (m)", "heading (rad)", "v (m/s)", "w (rad/s)")
"""The four values after the beams in an observation."""


def plot_observation(
    obs: np.ndarray, beams: int = 24, ax: Axes | None = None, path: str | None = None
) -> Any:
    """One observation (``beams`` + 4,) as bars: the ranges divided by the lidar's maximum range (beam i at
    -fov/2 + i fov / (beams - 1) from the heading, right to left), then distance to the goal (m), heading
    error (rad), v (m/s) and w (rad/s). Returns the figure."""
    obs = np.asarray(obs, np.float64).ravel()
    if obs.size != beams + len(OBS_EXTRA_LABELS):
        raise ValueError(f"observation has {obs.size} values, expected {beams} beams + 4")
    fig, ax = _figure_and_axes(ax, (9, 3))
    ax.bar(np.arange(beams), obs[:beams], color="tab:red", alpha=0.7, label="range / max range")
    ax.bar(np.arange(beams, obs.size), obs[beams:], color="tab:blue", label="goal and motion")
    ax.axhline(0.0, color="k", lw=0.6)
    marks = list(range(0, beams - 2, max(1, beams // 4)))
    ax.set_xticks(
        [*marks, *range(beams, obs.size)],
        [*(f"beam {i}" for i in marks), *OBS_EXTRA_LABELS],
        rotation=30,
        ha="right",
        fontsize=7,
    )
    ax.set_title("observation (" + ", ".join(f"{v:.2f}" for v in obs[beams:]) + ")", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    return _save(fig, path)


def plot_seed_curves(
    runs: dict[str, list[dict]],
    key: str = "eval_success_rate",
    threshold: float | None = 0.9,
    ax: Axes | None = None,
    path: str | None = None,
    spread: str = "minmax",
    title: str | None = None,
    x: str = "env_steps",
) -> Any:
    """Mean over seeds of ``key`` against env steps (``x="env_steps"``) or training wall seconds
    (``x="wall_s"``: each evaluation's step placed at the run's wall time there,
    :func:`darcjax.analysis.wall_at`), one line per run (label -> ``metrics.csv`` rows), with the seeds'
    spread as a band (``spread``: ``minmax`` or ``std``, see :func:`darcjax.analysis.seed_curves`); a dashed
    line at ``threshold`` unless None. Returns the figure."""
    from darcjax.analysis import seed_curves, wall_at

    if x not in ("env_steps", "wall_s"):
        raise ValueError(f"x must be 'env_steps' or 'wall_s', got {x!r}")
    fig, ax = _figure_and_axes(ax, (6, 3.5))
    for label, rows in runs.items():
        steps, mean, lo, hi = seed_curves(rows, key, spread)
        if x == "wall_s":
            walls = [wall_at(rows, s) for s in steps]
            keep = np.array([w is not None for w in walls], bool)
            steps = np.array([w for w in walls if w is not None], np.float64)
            mean, lo, hi = mean[keep], lo[keep], hi[keep]
        if steps.size == 0:
            continue
        (line,) = ax.plot(steps, mean, marker="." if steps.size < 30 else None, label=label)
        ax.fill_between(steps, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    if threshold is not None:
        ax.axhline(threshold, color="0.4", ls="--", lw=0.8, label=f"threshold {threshold:g}")
    ax.set_xlabel("env steps" if x == "env_steps" else "training wall (s)")
    ax.set_ylabel(key)
    if title:
        ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    return _save(fig, path)


def plot_comparison(
    runs: dict[str, list[dict]],
    key: str = "eval_success_rate",
    threshold: float | None = 0.9,
    path: str | None = None,
) -> Any:
    """``python -m darcjax.compare --plot``: :func:`plot_seed_curves` against env steps (left) and training
    wall seconds (right), side by side. Returns the figure."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 3.5))
    plot_seed_curves(runs, key, threshold, fig.add_subplot(1, 2, 1))
    plot_seed_curves(runs, key, threshold, fig.add_subplot(1, 2, 2), x="wall_s")
    fig.tight_layout()
    return _save(fig, path)


def plot_reward_terms(
    rc: RewardConfig,
    goal_radius: float,
    collision_distance: float,
    v_max: float,
    w_max: float,
    control_dt: float = 0.1,
    points: int = 401,
    path: str | None = None,
) -> Any:
    """The five reward terms of :mod:`darcjax.env.reward` (``rc``: a RewardConfig) each over its input, one
    panel each: goal r_g over the progress d_prev - d_next in one step (m, within +-v_max * control_dt, outside
    the goal disc; arriving pays ``rc.goal_reward`` instead), clearance r_c over the nearest-obstacle distance
    d_min (m, 0 to 3 ``collision_distance``), speed r_v over v (m/s, 0 to ``v_max``), turn r_w over w (rad/s,
    +-``w_max``) and oscillation r_o over the change of w between steps (rad/s, +-2 ``w_max``). Returns the
    figure."""
    from matplotlib.figure import Figure

    from darcjax.env import reward as rw

    step = v_max * control_dt
    progress = np.linspace(-step, step, points)
    far = goal_radius + 1.0
    d_min = np.linspace(0.0, 3.0 * collision_distance, points)
    v = np.linspace(0.0, v_max, points)
    w = np.linspace(-w_max, w_max, points)
    dw = np.linspace(-2.0 * w_max, 2.0 * w_max, points)
    panels = (
        (
            "goal r_g",
            "progress d_prev - d_next (m/step)",
            progress,
            rw.goal_term(far + progress, far, goal_radius, rc),
        ),
        (
            "clearance r_c",
            "nearest obstacle d_min (m)",
            d_min,
            rw.clearance_term(d_min, collision_distance, rc),
        ),
        ("speed r_v", "v (m/s)", v, rw.speed_term(v, rc)),
        ("turn r_w", "w (rad/s)", w, rw.turn_term(w, rc)),
        ("oscillation r_o", "w - w_prev (rad/s)", dw, rw.oscillation_term(dw, np.zeros_like(dw), rc)),
    )
    fig = Figure(figsize=(3.2 * len(panels), 3.0))
    for i, (title, xlabel, x, y) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), i + 1)
        ax.plot(x, np.asarray(y), color="tab:purple")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(xlabel, fontsize=8)
    fig.axes[0].set_title(f"goal r_g (arrival: {rc.goal_reward:g})", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def plot_wheel_envelope(
    robot: RobotProfile,
    w_max: float,
    actions: np.ndarray | None = None,
    fixed_v: float | None = None,
    ax: Axes | None = None,
    path: str | None = None,
) -> Any:
    """The (w, v) commands a differential drive can follow, forward only: the triangle
    ``v + |w| L/2 <= v_max``, v >= 0 (``robot``: a :class:`darcjax.env.robot.RobotProfile`); the action
    mapping's box [-w_max, w_max] x [0, v_max] rad/s x m/s (dashed); and for ``actions`` (N, 2) in [-1, 1] where
    they land after the mapping (grey) and after the wheel envelope (blue). Acceleration limits are left out.
    Returns the figure."""
    fig, ax = _figure_and_axes(ax, (5, 3.5))
    v_max = robot.wheel_radius * robot.max_wheel_speed
    w_top = 2.0 * v_max / robot.wheel_separation
    tri = np.array([[-w_top, 0.0], [0.0, v_max], [w_top, 0.0]])
    ax.add_patch(Polygon(tri, closed=True, color="tab:green", alpha=0.2, label="wheel envelope"))
    ax.add_patch(
        Rectangle((-w_max, 0.0), 2 * w_max, v_max, fill=False, ls="--", ec="0.3", label="action mapping")
    )
    if actions is not None:
        from darcjax.env import robot as robot_lib

        a = np.asarray(actions, np.float32).reshape(-1, 2)
        target = robot_lib.action_to_command(a, robot.max_linear_velocity, w_max, fixed_v)
        command = np.asarray(robot_lib.wheel_envelope(target, robot))
        target = np.asarray(target)
        ax.scatter(target[:, 1], target[:, 0], s=4, color="0.6", label="mapped actions")
        ax.scatter(command[:, 1], command[:, 0], s=4, color="tab:blue", label="after the envelope")
    ax.set_xlim(-1.1 * max(w_top, w_max), 1.1 * max(w_top, w_max))
    ax.set_ylim(-0.05 * v_max, 1.15 * v_max)
    ax.set_xlabel("w (rad/s)")
    ax.set_ylabel("v (m/s)")
    ax.set_title(f"{robot.name}, action w_max {w_max:g} rad/s: |v| + |w| L/2 <= {v_max:g} m/s", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    return _save(fig, path)


def plot_throughput(
    batch_sizes: Any,
    steps_per_s: Any,
    label: str | None = None,
    ax: Axes | None = None,
    path: str | None = None,
) -> Any:
    """Env steps per second (summed over the batch) against the number of environments stepped together,
    log-log, with the linear scaling of the first point dashed. ``batch_sizes`` and ``steps_per_s`` (K,).
    Returns the figure."""
    fig, ax = _figure_and_axes(ax, (5, 3.5))
    b = np.asarray(batch_sizes, np.float64)
    s = np.asarray(steps_per_s, np.float64)
    ax.plot(b, s, marker="o", label=label or "measured")
    ax.plot(b, s[0] * b / b[0], ls="--", color="0.5", lw=0.8, label="linear in batch size")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("environments stepped together")
    ax.set_ylabel("env steps / s")
    ax.legend(fontsize=7)
    return _save(fig, path)
