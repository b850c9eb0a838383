"""The classical expert that records "priority excellent experience" (algorithm.md section 5).

A global planner plus a local controller, written as a policy that runs in the same jitted, vmapped
:class:`~darcjax.env.navigation.NavEnv` as the learner. It may read the map (the arena's walls, each episode's
obstacle poses and goal, the robot's pose from ``EnvState.data.qpos``); the learner never does. Its output is
the learner's action in [-1, 1]^2, so the env applies the same envelope and acceleration limits, noise,
rewards and termination as for the learner.

Global planner
    At the start of an episode (:meth:`Planner.begin`) the arena is rasterised at ``PlannerConfig.resolution``
    from the exact signed distance to every wall and obstacle, and turned into a cost map: cells closer than
    ``lethal_clearance`` to a surface are walls; inside the inflation radius (robot radius + ``inflation_margin``)
    a cell costs more the nearer it is (a quadratic ramp reaching ``1 + inflation_cost`` at the env's collision
    distance). A cost map rather than a hard inflation keeps the field finite at the robot's cell when it is
    inside the inflation. The weighted 8-connected shortest-path field to the goal (:func:`cost_field`) is
    computed by fast sweeping: alternating row-ordered passes (down, up, right, left), each a ``lax.scan`` over
    rows whose within-row relaxation is an exact min-plus prefix scan (``lax.associative_scan``); passes repeat
    until nothing changes. A path monotone in one axis is settled by one pass, so corridors converge in one or
    two rounds and the maze in a few more.

Local controller (:meth:`Planner.act`)
    Follows a look-ahead point ``lookahead`` metres down the field (steepest descent over the 8 neighbours),
    with a proportional turn rate capped below the reward's sharp-turn band and the action range; speed falls
    with the heading error (zero beyond ``turn_in_place_angle``: turn in place), near obstacles, and to stay
    inside the wheel envelope (so the env does not rescale the command). A one-step look-ahead of the motion
    stops forward motion that would bring the robot within ``safety_margin`` of the collision distance.
    Recovery: if the field value at the robot has not dropped by ``stuck_progress`` m for ``stuck_steps`` steps,
    it turns in place toward the field's immediate descent direction for ``recovery_steps`` steps.

Episode-synchronous use (:func:`make_planner_rollout`): reset all environments, compute every field once
(vmapped), then step until each environment's first episode ends; later steps (after the env's auto-reset)
are masked. This keeps the expensive field out of the per-step auto-reset branch.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from darcjax.config import PlannerConfig
from darcjax.env import grid as grid_lib
from darcjax.env import robot as robot_lib
from darcjax.env.layouts import Box, box_sdf, disc_sdf
from darcjax.evaluation import Outcomes, empty_record, update_record
from darcjax.types import Transition

_SQRT2 = math.sqrt(2.0)
# 8 neighbours (drow, dcol) for the descent.
_NEIGHBOURS = ((0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1))


# --- the weighted distance field --------------------------------------------------------------------------


def _shift_cols(a: jax.Array, dc: int, fill: float) -> jax.Array:
    """out[..., c] = a[..., c + dc] (dc in {-1, 1}), ``fill`` outside."""
    pad = jnp.full(a.shape[:-1] + (1,), fill, a.dtype)
    return jnp.concatenate([a[..., 1:], pad], -1) if dc == 1 else jnp.concatenate([pad, a[..., :-1]], -1)


@struct.dataclass
class _Edges:
    """Edge costs (m) into each cell (r, c) of one sweep orientation, (H, W) each; inf where not allowed.

    ``h``: from (r, c - 1); ``v``: from (r - 1, c); ``dl``: from (r - 1, c - 1); ``dr``: from (r - 1, c + 1).
    """

    h: jax.Array
    v: jax.Array
    dl: jax.Array
    dr: jax.Array


def _edges(cell_cost: jax.Array, resolution: float) -> _Edges:
    """Edge costs from per-cell costs (H, W) (inf = wall): the mean of the two cells' costs times the step
    length; a diagonal also needs the two cells it cuts past passable (no corner cutting)."""
    inf = jnp.float32(jnp.inf)
    c = cell_cost
    up = jnp.concatenate([jnp.full_like(c[:1], inf), c[:-1]], 0)  # cost of (r - 1, c)
    left = _shift_cols(c, -1, inf)  # (r, c - 1)
    right = _shift_cols(c, 1, inf)  # (r, c + 1)
    up_left = _shift_cols(up, -1, inf)
    up_right = _shift_cols(up, 1, inf)

    def mean(a: jax.Array, b: jax.Array) -> jax.Array:
        return 0.5 * (a + b) * resolution

    corner_l = jnp.isfinite(up) & jnp.isfinite(left)
    corner_r = jnp.isfinite(up) & jnp.isfinite(right)
    return _Edges(
        h=mean(c, left),
        v=mean(c, up),
        dl=jnp.where(corner_l, _SQRT2 * mean(c, up_left), inf),
        dr=jnp.where(corner_r, _SQRT2 * mean(c, up_right), inf),
    )


def _row_closure(row: jax.Array, h: jax.Array) -> jax.Array:
    """Exact shortest distances within one row (W,) given edge costs ``h`` (W,) into each cell from its left
    neighbour: a min-plus prefix scan left to right, then right to left."""

    # Element i = (a_i, b_i) stands for x -> min(x + a_i, b_i); composing keeps the form, so the scan is exact.
    def combine(
        x: tuple[jax.Array, jax.Array], y: tuple[jax.Array, jax.Array]
    ) -> tuple[jax.Array, jax.Array]:
        return x[0] + y[0], jnp.minimum(x[1] + y[0], y[1])

    _, fwd = jax.lax.associative_scan(combine, (h, row))
    h_back = _shift_cols(h, 1, jnp.inf)  # cost into cell i from its right neighbour i + 1
    _, bwd = jax.lax.associative_scan(combine, (h_back[::-1], fwd[::-1]))
    return bwd[::-1]


def _down_pass(d: jax.Array, e: _Edges) -> jax.Array:
    """One top-to-bottom pass (row r from row r - 1, then the row's own closure): settles every path that is
    monotone in the row index."""

    def step(prev: jax.Array, xs: tuple[jax.Array, ...]) -> tuple[jax.Array, jax.Array]:
        row, h, v, dl, dr = xs
        cand = jnp.minimum(
            prev + v, jnp.minimum(_shift_cols(prev, -1, jnp.inf) + dl, _shift_cols(prev, 1, jnp.inf) + dr)
        )
        row = _row_closure(jnp.minimum(row, cand), h)
        return row, row

    first = _row_closure(d[0], e.h[0])
    _, rest = jax.lax.scan(step, first, (d[1:], e.h[1:], e.v[1:], e.dl[1:], e.dr[1:]))
    return jnp.concatenate([first[None], rest], 0)


def cost_field(
    cell_cost: jax.Array, source: jax.Array, resolution: float, max_sweeps: int = 64, tol: float = 1e-5
) -> jax.Array:
    """Weighted 8-connected shortest-path length (m) from every cell to ``source``.

    ``cell_cost`` (H, W) float32 >= 1 per cell (``inf`` = wall); an edge costs the mean of its two cells'
    costs times its length (``resolution`` or ``sqrt(2) * resolution``); diagonals need both cells they cut
    past passable. ``source`` (2,) int32 (row, col) is set to 0 even if it is a wall (then nothing else is
    reachable). Returns (H, W) float32, ``inf`` where unreachable. With unit costs it equals
    :func:`darcjax.env.grid.distance_field` on the same free mask. Rounds of four sweeping passes repeat
    until no value drops by more than ``tol`` m, at most ``max_sweeps`` rounds. jit- and vmap-able.
    """
    cell_cost = jnp.asarray(cell_cost, jnp.float32)
    h, w = cell_cost.shape
    d0 = jnp.full((h, w), jnp.inf, jnp.float32).at[source[0], source[1]].set(0.0)
    orient = (
        _edges(cell_cost, resolution),
        _edges(cell_cost[::-1], resolution),
        _edges(cell_cost.T, resolution),
        _edges(cell_cost.T[::-1], resolution),
    )

    def round_(d: jax.Array) -> jax.Array:
        d = _down_pass(d, orient[0])
        d = _down_pass(d[::-1], orient[1])[::-1]
        d = _down_pass(d.T, orient[2]).T
        return _down_pass(d.T[::-1], orient[3])[::-1].T

    return grid_lib.relax(round_, d0, max_sweeps, tol)


# --- the expert policy ------------------------------------------------------------------------------------


@struct.dataclass
class PlannerState:
    """Per-environment planner memory (add leading axes with vmap)."""

    field: jax.Array
    """(H, W) float32 m: weighted distance to this episode's goal."""
    best: jax.Array
    """() float32: lowest field value reached at the robot's cell so far."""
    since_best: jax.Array
    """() int32: steps since ``best`` last dropped by ``stuck_progress``."""
    recovery: jax.Array
    """() int32: recovery steps left (0: normal following)."""


def command_to_action(command: jax.Array, v_max: float, w_max: float) -> jax.Array:
    """Inverse of :func:`darcjax.env.robot.action_to_command`: (v m/s, w rad/s) (..., 2) -> action in
    [-1, 1]^2 (clipped). With a fixed linear velocity the env ignores the first component."""
    a0 = 2.0 * command[..., 0] / v_max - 1.0
    a1 = command[..., 1] / w_max
    return jnp.clip(jnp.stack([a0, a1], -1), -1.0, 1.0).astype(jnp.float32)


@dataclass(frozen=True, eq=False)
class Planner:
    """The expert for one env; build with :func:`make_planner`. ``begin`` and ``act`` are per environment
    (vmap them); the grid covers ``env.layout.bounds`` with ``shape`` (H, W) cells of ``cfg.resolution``."""

    env: Any
    cfg: PlannerConfig
    shape: tuple[int, int]
    origin: tuple[float, float]

    # ---- geometry
    def _centres(self) -> tuple[jax.Array, jax.Array]:
        h, w = self.shape
        r = self.cfg.resolution
        xs = self.origin[0] + (jnp.arange(w, dtype=jnp.float32) + 0.5) * r
        ys = self.origin[1] + (jnp.arange(h, dtype=jnp.float32) + 0.5) * r
        return jnp.meshgrid(xs, ys)

    def cell(self, xy: jax.Array) -> jax.Array:
        """(row, col) int32 of the cell containing ``xy`` (2,) m, clipped into the grid."""
        h, w = self.shape
        r = self.cfg.resolution
        ix = jnp.clip(jnp.floor((xy[0] - self.origin[0]) / r), 0, w - 1)
        iy = jnp.clip(jnp.floor((xy[1] - self.origin[1]) / r), 0, h - 1)
        return jnp.stack([iy, ix]).astype(jnp.int32)

    def centre(self, rc: jax.Array) -> jax.Array:
        """World (x, y) m of cell ``rc`` (row, col)."""
        r = self.cfg.resolution
        return jnp.stack([self.origin[0] + (rc[1] + 0.5) * r, self.origin[1] + (rc[0] + 0.5) * r])

    def sdf(self, obstacles: jax.Array) -> jax.Array:
        """(H, W) m: signed distance from each cell centre to the nearest wall or obstacle (negative inside;
        cells past the arena's far bounds count as inside). ``obstacles`` (M, 3) poses of the env's slots."""
        px, py = self._centres()
        x0, x1, y0, y1 = self.env.layout.bounds
        d = jnp.where((px > x1) | (py > y1), -1.0, jnp.inf)
        # One obstacle at a time keeps the intermediate (H, W), not (H, W, obstacles), under vmap.
        for b in self.env.layout.static_boxes():
            d = jnp.minimum(d, box_sdf(jnp, px, py, b.x, b.y, b.hx, b.hy, b.yaw))
        for i, slot in enumerate(self.env.slots):
            x, y, yaw = obstacles[i, 0], obstacles[i, 1], obstacles[i, 2]
            if isinstance(slot, Box):
                d = jnp.minimum(d, box_sdf(jnp, px, py, x, y, slot.hx, slot.hy, yaw))
            else:
                d = jnp.minimum(d, disc_sdf(jnp, px, py, x, y, slot.radius))
        return d.astype(jnp.float32)

    def cell_cost(self, obstacles: jax.Array) -> jax.Array:
        """(H, W) cost map: inf within ``lethal_clearance`` of a surface; ``1 + inflation_cost * ramp^2``
        with ramp = (R - s) / (R - d_n) inside the inflation radius R; 1 elsewhere."""
        c, ec = self.cfg, self.env.config
        s = self.sdf(obstacles)
        radius = self.env.robot.radius + c.inflation_margin
        ramp = jnp.clip((radius - s) / max(radius - ec.collision_distance, 1e-3), 0.0, None)
        return jnp.where(s < c.lethal_clearance, jnp.inf, 1.0 + c.inflation_cost * ramp**2).astype(
            jnp.float32
        )

    # ---- policy
    def begin(self, state: Any) -> PlannerState:
        """Plan one environment's episode from its ``EnvState`` (goal, obstacles, pose)."""
        field = cost_field(
            self.cell_cost(state.obstacles), self.cell(state.goal), self.cfg.resolution, self.cfg.max_sweeps
        )
        here = self.cell(state.data.qpos[:2])
        return PlannerState(
            field=field,
            best=field[here[0], here[1]],
            since_best=jnp.int32(0),
            recovery=jnp.int32(0),
        )

    def _descend(self, field: jax.Array, rc: jax.Array, steps: jax.Array | int) -> jax.Array:
        """The cell ``steps`` steepest-descent moves (8 neighbours) from ``rc``; stops at a minimum."""
        h, w = self.shape
        offs = jnp.array(_NEIGHBOURS, jnp.int32)

        def move(_: int, cur: jax.Array) -> jax.Array:
            nb = cur[None] + offs
            inside = (nb[:, 0] >= 0) & (nb[:, 0] < h) & (nb[:, 1] >= 0) & (nb[:, 1] < w)
            vals = jnp.where(
                inside, field[jnp.clip(nb[:, 0], 0, h - 1), jnp.clip(nb[:, 1], 0, w - 1)], jnp.inf
            )
            j = jnp.argmin(vals)
            return jnp.where(vals[j] < field[cur[0], cur[1]], nb[j], cur)

        return jax.lax.fori_loop(0, steps, move, rc)

    def _aim(self, field: jax.Array, xy: jax.Array, goal: jax.Array, steps: jax.Array | int) -> jax.Array:
        """Heading (rad) toward the point ``steps`` cells down the field, or straight at the goal when the
        robot's cell is unreachable or the descent does not move."""
        here = self.cell(xy)
        there = self._descend(field, here, steps)
        target = self.centre(there)
        follow = jnp.isfinite(field[here[0], here[1]]) & jnp.any(there != here)
        target = jnp.where(follow, target, goal)
        delta = target - xy
        return jnp.arctan2(delta[1], delta[0])

    def act(self, ps: PlannerState, state: Any) -> tuple[jax.Array, PlannerState]:
        """The action (2,) in [-1, 1] for ``state`` (one environment) and the updated planner memory."""
        c, env = self.cfg, self.env
        ec, rc, prof = env.config, env.reward_config, env.robot
        v_max = prof.max_linear_velocity
        w_range = robot_lib.angular_range(prof, ec)
        w_cap = min(w_range, c.turn_margin * rc.turn_sharp_from)
        pose = state.data.qpos[:3]
        xy, yaw = pose[:2], pose[2]
        here = self.cell(xy)
        value = ps.field[here[0], here[1]]

        # Progress bookkeeping and recovery.
        improved = value < ps.best - c.stuck_progress
        best = jnp.where(improved, value, ps.best)
        since = jnp.where(improved, 0, ps.since_best + 1)
        stuck = since >= c.stuck_steps
        recovery = jnp.where(stuck, c.recovery_steps, jnp.maximum(ps.recovery - 1, 0))
        since = jnp.where(stuck, 0, since)
        recovering = recovery > 0

        clear = env.clearance(xy, state.obstacles)
        dn = ec.collision_distance
        ramp = jnp.clip((clear - dn) / max(c.slow_clearance - dn, 1e-3), 0.0, 1.0)
        look_m = c.min_lookahead + (c.lookahead - c.min_lookahead) * ramp
        look = jnp.where(recovering, 1, jnp.maximum(1, jnp.round(look_m / c.resolution))).astype(jnp.int32)
        heading = self._aim(ps.field, xy, state.goal, look)
        err = (heading - yaw + jnp.pi) % (2 * jnp.pi) - jnp.pi
        w = jnp.clip(c.heading_gain * err, -w_cap, w_cap)
        w = jnp.where(recovering, jnp.sign(err) * jnp.minimum(jnp.abs(w) + 0.5 * w_cap, w_cap), w)

        v_turn = v_max * jnp.clip(1.0 - jnp.abs(err) / c.turn_in_place_angle, 0.0, 1.0)
        v_clear = v_max * (c.min_speed_fraction + (1.0 - c.min_speed_fraction) * ramp)
        # Inside the wheel envelope |v| + |w| L / 2 <= v_max, so the env keeps the command as asked.
        v_wheel = v_max - jnp.abs(w) * 0.5 * prof.wheel_separation
        v = jnp.maximum(jnp.minimum(jnp.minimum(v_turn, v_clear), v_wheel), 0.0)
        v = jnp.where(recovering, 0.0, v)

        # Safety: predict the pose after safety_horizon at constant (v, w); stop if that gets too close.
        t = c.safety_horizon
        mid = yaw + 0.5 * w * t
        ahead = xy + v * t * jnp.stack([jnp.cos(mid), jnp.sin(mid)])
        clear_ahead = env.clearance(ahead, state.obstacles)
        # A small tolerance lets the robot slide along an obstacle at constant clearance (a chord of a
        # circle around a corner loses a little) instead of freezing at the margin.
        unsafe = (clear_ahead < dn + c.safety_margin) & (clear_ahead < clear - 2e-3)
        v = jnp.where(unsafe, 0.0, v)

        action = command_to_action(jnp.stack([v, w]), v_max, w_range)
        return action, PlannerState(field=ps.field, best=best, since_best=since, recovery=recovery)


def make_planner(env: Any, cfg: PlannerConfig | None = None) -> Planner:
    """The expert for ``env`` (a :class:`~darcjax.env.navigation.NavEnv`), on a grid over its layout's
    bounds at ``cfg.resolution``."""
    cfg = PlannerConfig() if cfg is None else cfg
    x0, x1, y0, y1 = env.layout.bounds
    w = int(math.ceil((x1 - x0) / cfg.resolution - 1e-9))
    h = int(math.ceil((y1 - y0) / cfg.resolution - 1e-9))
    return Planner(env=env, cfg=cfg, shape=(h, w), origin=(float(x0), float(y0)))


# --- episode-synchronous rollout --------------------------------------------------------------------------


@struct.dataclass
class Recording:
    """What the learner would have stored at each step, leading axes (max_steps, num_envs).

    ``transitions`` = (obs acted on, action, reward, final_obs, terminated, truncated) exactly as the trainer
    builds them from ``NavEnv.step``; ``valid`` marks the steps of each environment's first episode (its
    last step included); rows after it (the auto-reset episode) and after the loop stopped are zeros.
    """

    transitions: Transition
    valid: jax.Array
    clearance: jax.Array
    """(max_steps, num_envs) m: the robot's exact clearance after each step."""


def make_planner_rollout(
    env: Any, planner: Planner, num_envs: int, record: bool = False, num_traces: int = 8
) -> Callable[..., tuple[Outcomes, Recording | None]]:
    """``rollout(reset_keys, variants=None) -> (Outcomes, Recording | None)``: reset ``num_envs`` environments
    from ``reset_keys`` (num_envs,) keys (on bank variants ``variants`` (num_envs,) int where given, else
    random ones), plan each episode once, then step (vmapped, inside one ``lax.while_loop``) until every
    environment's first episode has ended (at most ``env.config.max_steps`` steps). Outcomes follow
    :func:`darcjax.evaluation.make_rollout`; with ``record`` the transitions too."""
    max_steps = env.config.max_steps
    num_traces = min(num_traces, num_envs)
    step = jax.vmap(env.step)
    begin = jax.vmap(planner.begin)
    act = jax.vmap(planner.act)
    obs_size, act_size = env.observation_size, env.action_size

    def rollout(
        reset_keys: jax.Array, variants: jax.Array | None = None
    ) -> tuple[Outcomes, Recording | None]:
        if variants is None:
            state = jax.vmap(env.reset)(reset_keys)
        else:
            state = jax.vmap(env.reset_to)(reset_keys, variants)
        ps = begin(state)
        rec = empty_record(num_envs)
        traj = jnp.full((max_steps + 1, num_traces, 2), jnp.nan).at[0].set(state.data.qpos[:num_traces, :2])
        buf = None
        if record:
            T, B = max_steps, num_envs
            buf = Recording(
                transitions=Transition(
                    obs=jnp.zeros((T, B, obs_size), jnp.float32),
                    action=jnp.zeros((T, B, act_size), jnp.float32),
                    reward=jnp.zeros((T, B), jnp.float32),
                    next_obs=jnp.zeros((T, B, obs_size), jnp.float32),
                    terminal=jnp.zeros((T, B), bool),
                    truncated=jnp.zeros((T, B), bool),
                ),
                valid=jnp.zeros((T, B), bool),
                clearance=jnp.zeros((T, B), jnp.float32),
            )

        def cond(carry: tuple) -> jax.Array:
            t, _, _, r, _, _ = carry
            return (t < max_steps) & ~jnp.all(r["done"])

        def body(carry: tuple) -> tuple:
            t, state, ps, r, traj, buf = carry
            action, ps = act(ps, state)
            nxt = step(state, action)
            live = ~r["done"]
            r, _ = update_record(r, nxt.metrics)
            pos = jnp.where(r["done"][:num_traces, None], jnp.nan, nxt.data.qpos[:num_traces, :2])
            traj = traj.at[t + 1].set(pos)
            if buf is not None:
                tr = Transition(
                    obs=state.obs,
                    action=action,
                    reward=nxt.reward,
                    next_obs=nxt.final_obs,
                    terminal=nxt.terminated,
                    truncated=nxt.truncated,
                )
                put = lambda b, x: b.at[t].set(jnp.where(_bcast(live, x), x, jnp.zeros_like(x)))  # noqa: E731
                buf = Recording(
                    transitions=jax.tree.map(put, buf.transitions, tr),
                    valid=buf.valid.at[t].set(live),
                    clearance=buf.clearance.at[t].set(jnp.where(live, nxt.clearance, 0.0)),
                )
            return t + 1, nxt, ps, r, traj, buf

        _, _, _, r, traj, buf = jax.lax.while_loop(cond, body, (jnp.int32(0), state, ps, rec, traj, buf))
        r.pop("done")
        out = Outcomes(**r, trajectory=traj, goal=state.goal[:num_traces], variant=state.variant[:num_traces])
        return out, buf

    return rollout


def _bcast(mask: jax.Array, x: jax.Array) -> jax.Array:
    return mask.reshape(mask.shape + (1,) * (x.ndim - mask.ndim))


__all__ = [
    "Planner",
    "PlannerConfig",
    "PlannerState",
    "Recording",
    "command_to_action",
    "cost_field",
    "make_planner",
    "make_planner_rollout",
]
