"""``NavEnv``: the pure functional navigation task (reset / step with auto-reset), and ``make``.

The start bank
--------------
Under ``vmap`` an auto-reset evaluates the reset branch for every environment at every step, so a reset
must be cheap. ``make`` therefore precomputes on the host a bank of N start variants:

- fixed arenas: N = ``env.start_variants``; each variant has its own start yaw and, if
  ``env.obstacle_jitter`` > 0, its own jittered obstacle positions (so jitter takes N distinct values,
  not a fresh continuous draw per episode);
- ``random``: N = ``env.random_layouts`` procedural layouts, one start yaw each.

Per variant the bank stores the obstacle (mocap) poses, the start pose, the noise-free lidar scan at the
start (cast once with mjx at build time), and ``env.goal_candidates`` goals drawn from the reachable free
cells of the variant's own occupancy grid (inflated by ``env.goal_clearance``) together with their grid
shortest-path lengths from the start (one distance field per variant). Goals are cell centres, so they
lie on a ``grid_resolution`` lattice. A reset gathers a random variant and a random goal and adds fresh
lidar noise: no second scan, no physics.

Obstacles that no variant moves (a corridor without jitter) are world geoms of the model, not mocap bodies:
the bank's mocap arrays are then empty, (N, 0, 3) and (N, 0, 4), and ``EnvState.obstacles`` still holds
their poses for the clearance.

The env reads ``data.qpos``, the mocap poses and the obstacles' ``geom_xpos`` / ``geom_xmat`` (for the
beams), and those are always current: after a reset the new episode's, and the bank's scan serves its first
observation. Other fields may be stale: under ``mjx`` dynamics the kinematic fields (xpos, geom_xpos of the
robot, ...) describe the pose before the last physics step; under ``unicycle`` only ``qpos``, ``qvel``,
``ctrl``, ``time`` and (with mocap obstacles) the kinematics are ever updated.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from darcjax import config as config_lib
from darcjax.config import EnvConfig, RewardConfig
from darcjax.env import grid as grid_lib
from darcjax.env import layouts, lidar, mjcf, reward
from darcjax.env import robot as robot_lib
from darcjax.env.layouts import Box, Layout, LayoutError, Obstacle

OBS_EXTRA = 4  # distance to goal, heading error, v, w


def observation_size(cfg: EnvConfig) -> int:
    """Length of the observation of an env built from ``cfg``: its beams, then the OBS_EXTRA values."""
    return cfg.lidar_beams + OBS_EXTRA


PARK = 1000.0  # metres: where unused obstacle slots wait, far beyond any beam


@struct.dataclass
class EpisodeMetrics:
    """Running totals of the current episode, and the outcome of the last finished one.

    ``finished`` is True on the step an episode ended; the ``episode_*`` / outcome fields keep the last
    finished episode's values until the next one ends. Lengths in steps, path lengths in metres.
    """

    running_return: jax.Array
    running_length: jax.Array
    running_path_length: jax.Array
    shortest_path: jax.Array
    """Shortest path of the current episode to the goal disc (m): the grid path start -> goal centre less
    ``env.goal_radius``."""
    finished: jax.Array
    success: jax.Array
    collision: jax.Array
    timeout: jax.Array
    episode_return: jax.Array
    episode_length: jax.Array
    episode_path_length: jax.Array
    episode_shortest_path: jax.Array

    @classmethod
    def start(cls, shortest_path: jax.Array) -> EpisodeMetrics:
        f0, i0, b0 = jnp.float32(0), jnp.int32(0), jnp.array(False)
        return cls(f0, i0, f0, jnp.float32(shortest_path), b0, b0, b0, b0, f0, i0, f0, f0)


@struct.dataclass
class EnvState:
    """One environment (add leading axes with vmap). Shapes for B beams, M obstacle slots (mocap bodies, or
    world geoms where no variant moves them)."""

    data: mjx.Data
    goal: jax.Array
    """(2,) m."""
    step: jax.Array
    """int32 steps taken in the current episode."""
    prev_command: jax.Array
    """(2,) (v m/s, w rad/s) applied last step (zeros after a reset)."""
    obs: jax.Array
    """(B + 4,) the observation to act on (the new episode's after an auto-reset)."""
    final_obs: jax.Array
    """(B + 4,) the observation at the end of this step before any reset (next_obs for replay)."""
    reward: jax.Array
    terminated: jax.Array
    """Goal reached or collision this step."""
    truncated: jax.Array
    """Step limit reached without terminating."""
    key: jax.Array
    metrics: EpisodeMetrics
    obstacles: jax.Array
    """(M, 3) x, y, yaw of the movable obstacles (parked slots far away)."""
    variant: jax.Array
    """int32 index of the bank variant the current episode started from."""
    clearance: jax.Array
    """() m, exact distance from the robot centre to the nearest surface at the end of this step."""
    reward_terms: dict[str, jax.Array]
    """This step's reward terms, keyed by :data:`darcjax.env.reward.TERMS`."""
    limit_scale: jax.Array | None = None
    """(2,) this episode's (wheel-speed factor, acceleration factor), drawn at each reset from
    ``env.wheel_speed_scale`` and ``env.acceleration_scale``; None when neither is randomised."""
    command_queue: jax.Array | None = None
    """(env.control_latency, 2) commands (v m/s, w rad/s) computed but not yet executed, oldest first (stop
    commands after a reset); None without latency."""


@struct.dataclass
class StartBank:
    """Precomputed starts: N variants, M slots, B beams, G goals per variant."""

    qpos: jax.Array  # (N, 3) x, y, yaw
    obstacles: jax.Array  # (N, M, 3) x, y, yaw
    mocap_pos: jax.Array  # (N, M, 3); (N, 0, 3) when the obstacles never move (world geoms)
    mocap_quat: jax.Array  # (N, M, 4); (N, 0, 4) likewise
    scan: jax.Array  # (N, B) noise-free ranges (m)
    goals: jax.Array  # (N, G, 2) m
    goal_path: jax.Array  # (N, G) grid shortest path start -> goal (m)


@struct.dataclass
class _Start:
    variant: jax.Array
    qpos: jax.Array
    obstacles: jax.Array
    mocap_pos: jax.Array
    mocap_quat: jax.Array
    goal: jax.Array
    shortest: jax.Array
    obs: jax.Array


def _wrap(a: jax.Array) -> jax.Array:
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


def _yaw_quat(yaw: np.ndarray) -> np.ndarray:
    z = np.zeros_like(yaw)
    return np.stack([np.cos(yaw / 2), z, z, np.sin(yaw / 2)], axis=-1)


# --- bank construction (host) ----------------------------------------------------------------------------


def _slots(arena: str, base: Layout) -> tuple[Obstacle, ...]:
    """Movable obstacle slots (shape + initial pose): the layout's obstacles, or the random catalogue."""
    if arena != "random":
        return tuple(base.obstacles)
    out: list[Obstacle] = []
    for shape, count in layouts.RANDOM_SHAPES:
        out += [shape] * count
    return tuple(out)


def _slot_poses(variant: Layout, slots: tuple[Obstacle, ...]) -> np.ndarray:
    """(M, 3) poses: each variant obstacle fills the next free slot of the same shape; the rest park."""
    queues: dict[tuple[str, float, float], list[Obstacle]] = {}
    for ob in variant.obstacles:
        queues.setdefault(ob.shape, []).append(ob)
    poses = np.zeros((len(slots), 3))
    for i, slot in enumerate(slots):
        q = queues.get(slot.shape, [])
        poses[i] = (q[0].x, q[0].y, q[0].yaw) if q else (PARK + 10.0 * i, PARK, 0.0)
        if q:
            q.pop(0)
    left = sum(len(q) for q in queues.values())
    if left:
        raise LayoutError(f"layout {variant.name!r}: {left} obstacles have no slot of their shape")
    return poses


def _goal_candidates(
    variant: Layout, cfg: EnvConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """(G, 2) goals and (G,) shortest paths (m) among reachable free cells; LayoutError if there are none."""
    grid = grid_lib.rasterise(variant, cfg.grid_resolution, cfg.goal_clearance)
    dist = grid_lib.distance_field(grid, grid.cell(*variant.start))
    px, py = grid.centres()
    ok = np.isfinite(dist)
    if variant.goal_regions:
        inside = np.zeros_like(ok)
        for x0, x1, y0, y1 in variant.goal_regions:
            inside |= (px >= x0) & (px <= x1) & (py >= y0) & (py <= y1)
        ok &= inside
    euclid = np.hypot(px - variant.start[0], py - variant.start[1])
    lo, hi = variant.goal_distance
    ok &= (euclid >= max(lo, cfg.goal_radius + cfg.grid_resolution)) & (euclid <= hi)
    cells = np.flatnonzero(ok)
    if cells.size == 0:
        raise LayoutError(
            f"layout {variant.name!r}: no goal reachable from the start {variant.start} with clearance "
            f"{cfg.goal_clearance} m (goal regions {variant.goal_regions}, distance "
            f"{variant.goal_distance} m)"
        )
    pick = rng.choice(cells, size=cfg.goal_candidates, replace=cells.size < cfg.goal_candidates)
    goals = np.stack([px.ravel()[pick], py.ravel()[pick]], axis=-1)
    return goals, dist.ravel()[pick]


Goals = dict[int, tuple[np.ndarray, np.ndarray]]
"""id(layout) -> (goals (G, 2), shortest paths (G,)), filled while the variants are drawn."""


def _variants(base: Layout, cfg: EnvConfig, rng: np.random.Generator, goals: Goals) -> list[Layout]:
    """The bank's layouts: random ones (each with a reachable goal; their candidates go into ``goals``),
    or jittered copies of ``base`` (``base`` itself, N times, when there is no jitter)."""
    tries = 100
    if cfg.arena == "random":
        out = []
        while len(out) < cfg.random_layouts:
            for _ in range(tries):
                lay = layouts.random_layout(rng, cfg.goal_clearance)
                try:
                    layouts.validate(lay, cfg.goal_clearance)
                    goals[id(lay)] = _goal_candidates(lay, cfg, rng)
                except LayoutError:
                    continue
                out.append(lay)
                break
            else:
                raise LayoutError("random: could not generate a valid layout in 100 tries")
        return out
    layouts.validate(base, cfg.goal_clearance)
    if cfg.obstacle_jitter == 0 or not base.jitter_obstacles or not base.obstacles:
        return [base] * cfg.start_variants
    out = []
    for _ in range(cfg.start_variants):
        for _ in range(tries):
            lay = layouts.jitter(base, rng, cfg.obstacle_jitter)
            try:
                layouts.validate(lay, cfg.goal_clearance)
            except LayoutError:
                continue
            out.append(lay)
            break
        else:
            raise LayoutError(
                f"layout {base.name!r}: obstacle_jitter {cfg.obstacle_jitter} m keeps blocking the start"
            )
    return out


def build_bank_arrays(
    variants: list[Layout],
    slots: tuple[Obstacle, ...],
    cfg: EnvConfig,
    rng: np.random.Generator,
    goals_of: Goals | None = None,
) -> dict[str, np.ndarray]:
    """Host arrays of the bank except the scans (see :class:`StartBank`). ``goals_of`` holds goal
    candidates already drawn. Raises LayoutError when a variant has no reachable goal."""
    n = len(variants)
    goals_of = {} if goals_of is None else goals_of
    goals = np.zeros((n, cfg.goal_candidates, 2), np.float32)
    paths = np.zeros((n, cfg.goal_candidates), np.float32)
    poses = np.zeros((n, len(slots), 3), np.float32)
    qpos = np.zeros((n, 3), np.float32)
    shared = len({id(lay) for lay in variants}) == 1
    for i, lay in enumerate(variants):
        if id(lay) not in goals_of:
            goals_of[id(lay)] = _goal_candidates(lay, cfg, rng)
        g, p = goals_of[id(lay)]
        slot_pose = _slot_poses(lay, slots)
        if shared and n > 1:
            # One shared layout: still draw each variant's goals afresh from the candidates.
            k = rng.integers(0, cfg.goal_candidates, size=cfg.goal_candidates)
            g, p = g[k], p[k]
        goals[i], paths[i], poses[i] = g, p, slot_pose
        qpos[i] = (*lay.start, rng.uniform(*lay.start_yaw))
    mocap_pos = np.concatenate([poses[..., :2], np.zeros_like(poses[..., :1])], axis=-1)
    return {
        "qpos": qpos,
        "obstacles": poses,
        "mocap_pos": mocap_pos.astype(np.float32),
        "mocap_quat": _yaw_quat(poses[..., 2]).astype(np.float32),
        "goals": goals,
        "goal_path": paths,
    }


# --- the environment --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class NavEnv:
    """Navigation env; build with :func:`make`. Methods are pure and jit/vmap-able over states."""

    config: EnvConfig
    reward_config: RewardConfig
    robot: robot_lib.RobotProfile
    layout: Layout
    """The arena's base layout (for ``random``: the empty room)."""
    variants: tuple[Layout, ...]
    """The bank's layouts, one per variant (indexed by ``EnvState.variant``)."""
    slots: tuple[Obstacle, ...]
    mj_model: mujoco.MjModel
    model: mjx.Model
    data0: mjx.Data
    bank: StartBank
    xml: str

    observation_size: int = 28
    action_size: int = 2

    # ---- static helpers
    @property
    def num_variants(self) -> int:
        return len(self.variants)

    @property
    def beam_angles(self) -> np.ndarray:
        return lidar.beam_angles(self.config.lidar_beams, self.config.lidar_fov)

    @property
    def robot_body(self) -> int:
        return mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, mjcf.ROBOT_BODY)

    def grid(self, variant: int = 0, inflate: float | None = None) -> grid_lib.OccupancyGrid:
        """Occupancy grid of bank variant ``variant`` at ``env.grid_resolution``, inflated by ``inflate``
        (default ``env.goal_clearance``): the grid the goals were checked on."""
        c = self.config
        return grid_lib.rasterise(
            self.variants[variant], c.grid_resolution, c.goal_clearance if inflate is None else inflate
        )

    def _static_boxes(self) -> jax.Array:
        boxes = [(b.x, b.y, b.hx, b.hy, b.yaw) for b in self.layout.static_boxes()]
        return jnp.asarray(np.array(boxes, np.float32).reshape(-1, 5))

    def _slot_shape(self) -> tuple[jax.Array, jax.Array]:
        half = np.array([(s.shape[1], s.shape[2]) for s in self.slots], np.float32).reshape(-1, 2)
        is_box = np.array([isinstance(s, Box) for s in self.slots], bool)
        return jnp.asarray(half), jnp.asarray(is_box)

    # ---- pure pieces
    def scan(self, data: mjx.Data, pose: jax.Array) -> jax.Array:
        """Noise-free ranges (B,) m from ``pose`` (x, y, yaw) against the obstacles in ``data``."""
        c = self.config
        return lidar.scan(
            self.model,
            data,
            pose,
            jnp.asarray(self.beam_angles),
            self.robot.radius,
            self.robot_body,
            c.lidar_min_range,
            c.lidar_max_range,
        )

    def clearance(self, xy: jax.Array, obstacles: jax.Array) -> jax.Array:
        """Exact distance () m from ``xy`` (2,) to the nearest wall/obstacle, obstacles (M, 3) poses."""
        half, is_box = self._slot_shape()
        return lidar.clearance(xy, self._static_boxes(), obstacles, half, is_box)

    def observe(self, ranges: jax.Array, pose: jax.Array, goal: jax.Array, command: jax.Array) -> jax.Array:
        """(B + 4,) observation: ranges / max_range, distance to goal (m), heading error (rad), v, w."""
        delta = goal - pose[:2]
        heading = _wrap(jnp.arctan2(delta[1], delta[0]) - pose[2])
        extra = jnp.stack([jnp.linalg.norm(delta), heading, command[0], command[1]])
        return jnp.concatenate([ranges / self.config.lidar_max_range, extra]).astype(jnp.float32)

    @property
    def _randomised(self) -> bool:
        """Whether reset and step draw random numbers beyond the paper's (dropped beams, episode limits)."""
        return self.config.beam_dropout > 0 or self.config.randomised_limits

    def _randomise_start(self, obs: jax.Array, key: jax.Array | None) -> tuple[jax.Array, jax.Array | None]:
        """A new episode's first observation (B + 4,) with its dropped beams, and the episode's limit factors
        (2,) (None when not randomised). ``key`` None: nothing is randomised, ``obs`` comes back as it is."""
        c = self.config
        if key is None:
            return obs, None
        k_drop, k_limits = jax.random.split(key)
        # A dropped beam reads max_range, which the observation divides by max_range.
        no_return = jnp.float32(c.lidar_max_range) / jnp.float32(c.lidar_max_range)
        beams = lidar.drop_beams(obs[: c.lidar_beams], k_drop, c.beam_dropout, no_return)
        obs = jnp.concatenate([beams, obs[c.lidar_beams :]])
        if not c.randomised_limits:
            return obs, None
        lo = jnp.array([c.wheel_speed_scale[0], c.acceleration_scale[0]], jnp.float32)
        hi = jnp.array([c.wheel_speed_scale[1], c.acceleration_scale[1]], jnp.float32)
        scale = jnp.clip(lo + (hi - lo) * jax.random.uniform(k_limits, (2,)), lo, hi)  # clip: rounding
        return obs, scale

    def _empty_queue(self) -> jax.Array | None:
        """(env.control_latency, 2) stop commands, or None without latency."""
        n = self.config.control_latency
        return jnp.zeros((n, 2), jnp.float32) if n else None

    def _execute(self, state: EnvState, action: jax.Array) -> tuple[jax.Array, jax.Array | None]:
        """(the command (2,) executed this step, the queue after it). Without latency the action's command
        is executed at once; with it, the oldest queued one, while the action's command (limited relative to
        the last one computed, as a host-side limiter would) joins the queue."""
        c = self.config
        if not c.control_latency:
            return robot_lib.command(action, state.prev_command, self.robot, c, state.limit_scale), None
        queue = state.command_queue
        computed = robot_lib.command(action, queue[-1], self.robot, c, state.limit_scale)
        return queue[0], jnp.concatenate([queue[1:], computed[None]])

    def _sample_start(self, key: jax.Array) -> _Start:
        c, b = self.config, self.bank
        kv, kg, kn = jax.random.split(key, 3)
        v = jax.random.randint(kv, (), 0, b.qpos.shape[0])
        g = jax.random.randint(kg, (), 0, b.goals.shape[1])
        ranges = lidar.add_noise(b.scan[v], kn, c.lidar_noise, c.lidar_min_range, c.lidar_max_range)
        goal = b.goals[v, g]
        obs = self.observe(ranges, b.qpos[v], goal, jnp.zeros(2, jnp.float32))
        # An episode succeeds on entering the goal disc, so its shortest path (for SPL) ends at the disc:
        # the grid path to the goal's centre less the arrival radius.
        shortest = jnp.maximum(b.goal_path[v, g] - c.goal_radius, 0.0)
        return _Start(v, b.qpos[v], b.obstacles[v], b.mocap_pos[v], b.mocap_quat[v], goal, shortest, obs)

    @staticmethod
    def _place(data: mjx.Data, s: _Start, done: jax.Array) -> mjx.Data:
        """``data`` with the robot and obstacles moved to start ``s`` where ``done`` (only the fields a
        physics step reads; the obstacles' geoms follow in the next physics step's kinematics)."""

        def pick(new: jax.Array, old: jax.Array) -> jax.Array:
            return jnp.where(done, new.astype(old.dtype), old)

        return data.replace(
            qpos=pick(s.qpos, data.qpos),
            qvel=pick(jnp.zeros_like(data.qvel), data.qvel),
            mocap_pos=pick(s.mocap_pos, data.mocap_pos),
            mocap_quat=pick(s.mocap_quat, data.mocap_quat),
            ctrl=pick(jnp.zeros_like(data.ctrl), data.ctrl),
            qacc_warmstart=pick(jnp.zeros_like(data.qacc_warmstart), data.qacc_warmstart),
            time=pick(jnp.zeros_like(data.time), data.time),
        )

    def physics(self, data: mjx.Data, command: jax.Array) -> mjx.Data:
        """One control period of physics: ``env.substeps`` steps driving the base at ``command`` =
        (v m/s, w rad/s), shape (2,); the world-frame velocity targets follow the current yaw at each
        substep. No lidar, reward or reset (``step`` adds those).

        ``env.base_dynamics`` ``mjx`` runs ``mjx.step``; ``unicycle`` writes out the update ``mjx.step``
        makes for this base when nothing touches it (the dead-beat servo of mjcf.py: velocity = target,
        then semi-implicit Euler, position += h velocity). Only ``qpos``, ``qvel``, ``ctrl`` and ``time``
        change then, plus forward kinematics where mocap obstacles exist (the beams read their geoms)."""
        h = self.config.control_dt / self.config.substeps
        unicycle = self.config.base_dynamics == "unicycle"

        def substep(_: int, d: mjx.Data) -> mjx.Data:
            yaw = d.qpos[2]
            ctrl = jnp.stack([command[0] * jnp.cos(yaw), command[0] * jnp.sin(yaw), command[1]])
            ctrl = ctrl.astype(d.ctrl.dtype)
            if unicycle:
                return d.replace(ctrl=ctrl, qvel=ctrl, qpos=d.qpos + h * ctrl, time=d.time + h)
            return mjx.step(self.model, d.replace(ctrl=ctrl))

        data = jax.lax.fori_loop(0, self.config.substeps, substep, data)
        if unicycle and self.model.nmocap:
            data = mjx.kinematics(self.model, data)
        return data

    # ---- API
    def reset(self, key: jax.Array) -> EnvState:
        """A fresh episode from a random bank variant and goal."""
        if self._randomised:
            key, k, k_start = jax.random.split(key, 3)
        else:
            key, k = jax.random.split(key)
            k_start = None
        s = self._sample_start(k)
        obs, limit_scale = self._randomise_start(s.obs, k_start)
        data = self._place(self.data0, s, jnp.array(True))
        zero_terms = {t: jnp.float32(0) for t in reward.TERMS}
        return EnvState(
            data=data,
            goal=s.goal,
            step=jnp.int32(0),
            prev_command=jnp.zeros(2, jnp.float32),
            obs=obs,
            final_obs=obs,
            reward=jnp.float32(0),
            terminated=jnp.array(False),
            truncated=jnp.array(False),
            key=key,
            metrics=EpisodeMetrics.start(s.shortest),
            obstacles=s.obstacles,
            variant=s.variant,
            clearance=self.clearance(s.qpos[:2], s.obstacles),
            reward_terms=zero_terms,
            limit_scale=limit_scale,
            command_queue=self._empty_queue(),
        )

    def reset_batch(self, key: jax.Array, n: int) -> EnvState:
        """``n`` independent resets, leading axis n."""
        return jax.vmap(self.reset)(jax.random.split(key, n))

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        """Apply ``action`` (2,) in [-1, 1] for one control period; finished episodes restart inside."""
        c, rc = self.config, self.reward_config
        if self._randomised:
            key, k_noise, k_reset, k_rand = jax.random.split(state.key, 4)
            k_drop, k_start = jax.random.split(k_rand)
        else:  # the paper's draws alone, so episodes without randomisation stay as they were
            key, k_noise, k_reset = jax.random.split(state.key, 3)
            k_drop = k_start = None
        cmd, queue = self._execute(state, action)
        data = self.physics(state.data, cmd)
        pose = data.qpos[:3]
        ranges = lidar.add_noise(
            self.scan(data, pose), k_noise, c.lidar_noise, c.lidar_min_range, c.lidar_max_range
        )
        clear = self.clearance(pose[:2], state.obstacles)
        d_min = clear if c.collision_rule == "clearance" else jnp.min(ranges)
        # After d_min: a beam that returns nothing blinds the policy, not the collision.
        ranges = lidar.drop_beams(ranges, k_drop, c.beam_dropout, c.lidar_max_range)
        d_prev = jnp.linalg.norm(state.goal - state.data.qpos[:2])
        d_next = jnp.linalg.norm(state.goal - pose[:2])
        final_obs = self.observe(ranges, pose, state.goal, cmd)
        terms = reward.terms(
            d_prev, d_next, d_min, cmd, state.prev_command, c.goal_radius, c.collision_distance, rc
        )
        r = reward.total(terms)
        arrived = d_next < c.goal_radius
        collided = d_min < c.collision_distance
        terminated = arrived | collided
        steps = state.step + 1
        truncated = (steps >= c.max_steps) & ~terminated
        done = terminated | truncated

        s = self._sample_start(k_reset)
        start_obs, start_scale = self._randomise_start(s.obs, k_start)
        m = state.metrics
        ret = m.running_return + r
        path = m.running_path_length + jnp.linalg.norm(pose[:2] - state.data.qpos[:2])

        def keep(new: jax.Array, old: jax.Array) -> jax.Array:
            return jnp.where(done, new, old)

        metrics = EpisodeMetrics(
            running_return=jnp.where(done, 0.0, ret),
            running_length=jnp.where(done, 0, steps),
            running_path_length=jnp.where(done, 0.0, path),
            shortest_path=keep(s.shortest, m.shortest_path),
            finished=done,
            success=keep(arrived, m.success),
            collision=keep(collided & ~arrived, m.collision),
            timeout=keep(truncated, m.timeout),
            episode_return=keep(ret, m.episode_return),
            episode_length=keep(steps, m.episode_length),
            episode_path_length=keep(path, m.episode_path_length),
            episode_shortest_path=keep(m.shortest_path, m.episode_shortest_path),
        )
        return EnvState(
            data=self._place(data, s, done),
            goal=keep(s.goal, state.goal),
            step=jnp.where(done, 0, steps).astype(jnp.int32),
            prev_command=jnp.where(done, 0.0, cmd),
            obs=keep(start_obs, final_obs),
            final_obs=final_obs,
            reward=r,
            terminated=terminated,
            truncated=truncated,
            key=key,
            metrics=metrics,
            obstacles=keep(s.obstacles, state.obstacles),
            variant=keep(s.variant, state.variant),
            clearance=clear,
            reward_terms=terms,
            limit_scale=None if start_scale is None else keep(start_scale, state.limit_scale),
            command_queue=None if queue is None else jnp.where(done, 0.0, queue),
        )


def _validated(
    arena: str, env: EnvConfig | None, reward_cfg: RewardConfig | None, overrides: dict
) -> tuple[EnvConfig, RewardConfig]:
    fields = (env or EnvConfig()).model_dump()
    fields.update(overrides)
    fields["arena"] = arena
    cfg = config_lib.from_dict(
        {"env": fields, "reward": (reward_cfg or RewardConfig()).model_dump()}, source="for darcjax.env.make"
    )
    return cfg.env.resolved(), cfg.reward


def make(
    arena: str, env: EnvConfig | None = None, reward: RewardConfig | None = None, **env_overrides: object
) -> NavEnv:
    """Build the env for arena ``arena`` (one of :data:`darcjax.config.ARENAS`). ``env_overrides`` are
    :class:`EnvConfig` fields applied on top of ``env``; everything is validated (ConfigError on a bad
    field, LayoutError on a layout that cannot be used). Host work: the start bank (see module doc)."""
    cfg, rc = _validated(arena, env, reward, env_overrides)
    return build(layouts.arena(cfg.arena), cfg, rc)


def build(base: Layout, cfg: EnvConfig, rc: RewardConfig) -> NavEnv:
    """Build a :class:`NavEnv` on layout ``base`` (for ``cfg.arena == 'random'`` the bank draws
    procedural layouts instead). ``cfg`` and ``rc`` are taken as validated (its automatic fields are
    decided here, :meth:`EnvConfig.resolved`). Raises LayoutError."""
    cfg = cfg.resolved()
    prof = robot_lib.profile(cfg.robot)
    rng = np.random.default_rng(cfg.layout_seed)
    goals: Goals = {}
    variants = _variants(base, cfg, rng, goals)
    slots = _slots(cfg.arena, base)
    arrays = build_bank_arrays(variants, slots, cfg, rng, goals)
    first = tuple(
        replace(ob, x=float(p[0]), y=float(p[1]), yaw=float(p[2]))
        for ob, p in zip(slots, arrays["obstacles"][0], strict=True)
    )
    # Obstacles that are the same in every variant never move: world geoms, no mocap bodies (cheaper).
    poses = arrays["obstacles"]
    fixed = cfg.arena != "random" and (poses.shape[1] == 0 or float(np.ptp(poses, axis=0).max()) == 0.0)
    if fixed:
        for k in ("mocap_pos", "mocap_quat"):
            arrays[k] = arrays[k][:, :0]
    xml = mjcf.build(
        base.bounds,
        tuple(base.walls),
        () if fixed else first,
        prof,
        cfg.control_dt / cfg.substeps,
        cfg.contacts,
        base.height,
        fixed=first if fixed else (),
    )
    mj_model = mujoco.MjModel.from_xml_string(xml)
    mj_data = mujoco.MjData(mj_model)
    mujoco.mj_forward(mj_model, mj_data)
    model = mjx.put_model(mj_model)
    data0 = mjx.put_data(mj_model, mj_data)

    env_obj = NavEnv(
        config=cfg,
        reward_config=rc,
        robot=prof,
        layout=base,
        variants=tuple(variants),
        slots=slots,
        mj_model=mj_model,
        model=model,
        data0=data0,
        bank=StartBank(scan=jnp.zeros((0,)), **{k: jnp.asarray(v) for k, v in arrays.items()}),
        xml=xml,
        observation_size=observation_size(cfg),
    )
    scans = _start_scans(env_obj, arrays)
    bank = env_obj.bank.replace(scan=scans)
    return replace(env_obj, bank=bank)


def _start_scans(env: NavEnv, arrays: dict[str, np.ndarray], chunk: int = 256) -> jax.Array:
    """Noise-free start scans (N, B) m, cast with mjx after forward kinematics of each variant."""

    def one(qpos: jax.Array, mocap_pos: jax.Array, mocap_quat: jax.Array) -> jax.Array:
        d = env.data0.replace(qpos=qpos, mocap_pos=mocap_pos, mocap_quat=mocap_quat)
        d = mjx.kinematics(env.model, d)
        return env.scan(d, qpos)

    fn = jax.jit(jax.vmap(one))
    n = arrays["qpos"].shape[0]
    out = []
    for i in range(0, n, chunk):
        sl = slice(i, min(n, i + chunk))
        q, mp, mq = arrays["qpos"][sl], arrays["mocap_pos"][sl], arrays["mocap_quat"][sl]
        pad = chunk - q.shape[0]  # pad to one shape so the scan compiles once
        if pad and n > chunk:
            q, mp, mq = (np.concatenate([a, np.repeat(a[-1:], pad, 0)]) for a in (q, mp, mq))
        out.append(np.asarray(fn(q, mp, mq))[: sl.stop - sl.start])
    return jnp.asarray(np.concatenate(out), jnp.float32)


__all__ = ["EnvState", "EpisodeMetrics", "LayoutError", "NavEnv", "StartBank", "make"]
