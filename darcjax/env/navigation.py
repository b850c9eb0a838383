"""``NavEnv``: the pure functional navigation task (reset / step with auto-reset), and ``make``.

A reset draws a random variant of the start bank (:mod:`darcjax.env.bank`: obstacle poses, start pose,
start scan, goal candidates with their shortest paths, all precomputed on the host) and a random goal of
it, and adds fresh lidar noise: no second scan, no physics.

The env reads ``data.qpos``, the mocap poses and (for ``env.lidar_backend: mjx`` beams) the obstacles'
``geom_xpos`` / ``geom_xmat``, and those are always current: after a reset the new episode's, and the bank's
scan serves its first observation. Other fields may be stale: under ``mjx`` dynamics the kinematic fields
(xpos, geom_xpos of the robot, ...) describe the pose before the last physics step; under ``unicycle`` only
``qpos``, ``qvel``, ``ctrl`` and ``time`` change in a step, and a reset sets ``geom_xpos`` / ``geom_xmat`` of
every geom (the robot's at the start pose) from the bank where the ``mjx`` beams read mocap obstacles
(obstacles move only at a reset, so no step runs forward kinematics); the bodies' kinematic fields (xpos,
xmat, ...) are never updated. The ``planar`` backend reads the mocap poses alone.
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
from darcjax.config import PROCEDURAL_ARENAS, EnvConfig, RewardConfig
from darcjax.env import bank as bank_lib
from darcjax.env import grid as grid_lib
from darcjax.env import layouts, lidar, mjcf, planar, reward
from darcjax.env import robot as robot_lib
from darcjax.env.bank import PARK, StartBank, build_bank_arrays  # noqa: F401  (public names, kept here too)
from darcjax.env.layouts import Box, Layout, LayoutError, Obstacle

OBS_EXTRA = 4  # distance to goal, heading error, v, w


def observation_size(cfg: EnvConfig) -> int:
    """Length of the observation of an env built from ``cfg``: its beams, then the OBS_EXTRA values."""
    return cfg.lidar_beams + OBS_EXTRA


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
class _Start:
    variant: jax.Array
    qpos: jax.Array
    obstacles: jax.Array
    mocap_pos: jax.Array
    mocap_quat: jax.Array
    geom_xpos: jax.Array
    geom_xmat: jax.Array
    goal: jax.Array
    shortest: jax.Array
    obs: jax.Array


def _wrap(a: jax.Array) -> jax.Array:
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


# --- the environment --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class NavEnv:
    """Navigation env; build with :func:`make`. Methods are pure and jit/vmap-able over states."""

    config: EnvConfig
    reward_config: RewardConfig
    robot: robot_lib.RobotProfile
    layout: Layout
    """The model's layout: the arena's (for ``random``: the empty room; for ``mix`` and ``heldout``: the
    empty canvas enclosing every variant)."""
    variants: tuple[Layout, ...]
    """The bank's layouts, one per variant (indexed by ``EnvState.variant``)."""
    slots: tuple[Obstacle, ...]
    mj_model: mujoco.MjModel
    model: mjx.Model
    data0: mjx.Data
    bank: StartBank
    xml: str
    scene: planar.Scene
    """What the ``planar`` beams see (:func:`darcjax.env.planar.scene_of` of the model)."""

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
        """Noise-free ranges (B,) m from ``pose`` (x, y, yaw) against the obstacles in ``data`` (``mjx``: their
        ``geom_xpos`` / ``geom_xmat``; ``planar``: the mocap poses), by ``env.lidar_backend``."""
        c = self.config
        if c.lidar_backend == "planar":
            return planar.scan(
                self.scene,
                data.mocap_pos,
                data.mocap_quat,
                pose,
                jnp.asarray(self.beam_angles),
                self.robot.radius,
                c.lidar_min_range,
                c.lidar_max_range,
            )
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
        kv, kg, kn = jax.random.split(key, 3)
        v = jax.random.randint(kv, (), 0, self.bank.qpos.shape[0])
        return self._start_of(v, kg, kn)

    def _start_of(self, v: jax.Array, kg: jax.Array, kn: jax.Array) -> _Start:
        """The start of bank variant ``v`` with a goal drawn by ``kg`` and lidar noise by ``kn``."""
        c, b = self.config, self.bank
        g = jax.random.randint(kg, (), 0, b.goals.shape[1])
        ranges = lidar.add_noise(b.scan[v], kn, c.lidar_noise, c.lidar_min_range, c.lidar_max_range)
        goal = b.goals[v, g]
        obs = self.observe(ranges, b.qpos[v], goal, jnp.zeros(2, jnp.float32))
        # An episode succeeds on entering the goal disc, so its shortest path (for SPL) ends at the disc:
        # the grid path to the goal's centre less the arrival radius.
        shortest = jnp.maximum(b.goal_path[v, g] - c.goal_radius, 0.0)
        return _Start(
            v,
            b.qpos[v],
            b.obstacles[v],
            b.mocap_pos[v],
            b.mocap_quat[v],
            b.geom_xpos[v],
            b.geom_xmat[v],
            goal,
            shortest,
            obs,
        )

    @staticmethod
    def _place(data: mjx.Data, s: _Start, done: jax.Array) -> mjx.Data:
        """``data`` with the robot and obstacles moved to start ``s`` where ``done``: the fields a physics step
        reads, and the geoms' poses where the bank holds them (else the obstacles' geoms follow in the next
        ``mjx.step``'s kinematics, or are not read)."""

        def pick(new: jax.Array, old: jax.Array) -> jax.Array:
            return jnp.where(done, new.astype(old.dtype), old)

        if s.geom_xpos.shape[0]:
            data = data.replace(
                geom_xpos=pick(s.geom_xpos, data.geom_xpos), geom_xmat=pick(s.geom_xmat, data.geom_xmat)
            )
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
        change then: the obstacles move only at a reset, which sets their geoms' poses from the bank."""
        h = self.config.control_dt / self.config.substeps
        unicycle = self.config.base_dynamics == "unicycle"

        def substep(_: int, d: mjx.Data) -> mjx.Data:
            yaw = d.qpos[2]
            ctrl = jnp.stack([command[0] * jnp.cos(yaw), command[0] * jnp.sin(yaw), command[1]])
            ctrl = ctrl.astype(d.ctrl.dtype)
            if unicycle:
                return d.replace(ctrl=ctrl, qvel=ctrl, qpos=d.qpos + h * ctrl, time=d.time + h)
            return mjx.step(self.model, d.replace(ctrl=ctrl))

        return jax.lax.fori_loop(0, self.config.substeps, substep, data)

    # ---- API
    def reset(self, key: jax.Array) -> EnvState:
        """A fresh episode from a random bank variant and goal."""
        key, k, k_start = self._reset_keys(key)
        return self._fresh(key, self._sample_start(k), k_start)

    def reset_to(self, key: jax.Array, variant: jax.Array) -> EnvState:
        """A fresh episode from bank variant ``variant`` (int, taken modulo the bank size) and a random goal
        of it."""
        key, k, k_start = self._reset_keys(key)
        _, kg, kn = jax.random.split(k, 3)
        v = jnp.asarray(variant, jnp.int32) % self.num_variants
        return self._fresh(key, self._start_of(v, kg, kn), k_start)

    def _reset_keys(self, key: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array | None]:
        """(the episode's key, the start's key, the randomisation's key or None): the paper's two draws alone
        when nothing is randomised, so such episodes stay as they were."""
        if self._randomised:
            return tuple(jax.random.split(key, 3))
        key, k = jax.random.split(key)
        return key, k, None

    def _fresh(self, key: jax.Array, s: _Start, k_start: jax.Array | None) -> EnvState:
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

    @property
    def procedural(self) -> bool:
        """Whether the bank holds one procedural layout per variant (``mix``, ``heldout``)."""
        return self.config.arena in PROCEDURAL_ARENAS

    def reset_batch(self, key: jax.Array, n: int) -> EnvState:
        """``n`` independent resets, leading axis n. On a procedural bank they start on distinct layouts
        (a random permutation of the bank, repeated when ``n`` exceeds it); elsewhere each draws its variant."""
        keys = jax.random.split(key, n)
        if not self.procedural:
            return jax.vmap(self.reset)(keys)
        n_var = self.num_variants
        perms = [jax.random.permutation(jax.random.fold_in(key, r), n_var) for r in range(-(-n // n_var))]
        return jax.vmap(self.reset_to)(keys, jnp.concatenate(perms)[:n])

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
    ec, rc = config_lib.env_sections(
        {"env": fields, "reward": (reward_cfg or RewardConfig()).model_dump()}, source="for darcjax.env.make"
    )
    return ec.resolved(), rc


def make(
    arena: str, env: EnvConfig | None = None, reward: RewardConfig | None = None, **env_overrides: object
) -> NavEnv:
    """Build the env for arena ``arena`` (one of :data:`darcjax.config.ARENAS`). ``env_overrides`` are
    :class:`EnvConfig` fields applied on top of ``env``; everything is validated (ConfigError on a bad
    field, LayoutError on a layout that cannot be used). Host work: the start bank (see module doc)."""
    cfg, rc = _validated(arena, env, reward, env_overrides)
    return build(None if cfg.arena in PROCEDURAL_ARENAS else layouts.arena(cfg.arena), cfg, rc)


def build(base: Layout | None, cfg: EnvConfig, rc: RewardConfig) -> NavEnv:
    """Build a :class:`NavEnv` on layout ``base`` (for ``random`` the bank draws its layouts instead; the
    procedural banks take None: their model's layout is the canvas of their variants). ``cfg`` and ``rc`` are taken as validated (its automatic fields are decided here,
    :meth:`EnvConfig.resolved`). The bank comes from the cache when ``env.bank_cache`` holds it (see
    :mod:`darcjax.env.bank`). Raises LayoutError."""
    cfg = cfg.resolved()
    prof = robot_lib.profile(cfg.robot)
    path = bank_lib.cache_path(base, cfg) if cfg.bank_cache else None
    key = path.stem if path is not None else ""
    host = bank_lib.load(path, key) if path is not None else None
    cached = host is not None
    if host is None:
        host = bank_lib.host_bank(base, cfg)
    arrays = dict(host.arrays)
    first = tuple(
        replace(ob, x=float(p[0]), y=float(p[1]), yaw=float(p[2]))
        for ob, p in zip(host.slots, arrays["obstacles"][0], strict=True)
    )
    model_base = host.base
    xml = mjcf.build(
        model_base.bounds,
        tuple(model_base.walls),
        () if host.fixed else first,
        prof,
        cfg.control_dt / cfg.substeps,
        cfg.contacts,
        model_base.height,
        fixed=first if host.fixed else (),
        # A procedural bank's wall slots enclose each of its layouts: no planes at the canvas.
        planes=cfg.arena not in PROCEDURAL_ARENAS,
    )
    mj_model = mujoco.MjModel.from_xml_string(xml)
    mj_data = mujoco.MjData(mj_model)
    mujoco.mj_forward(mj_model, mj_data)
    model = mjx.put_model(mj_model)
    data0 = mjx.put_data(mj_model, mj_data)

    # The unicycle base runs no kinematics, so the mjx beams read mocap obstacles' geoms as a reset set them.
    geoms_in_bank = cfg.base_dynamics == "unicycle" and cfg.lidar_backend == "mjx" and mj_model.nmocap > 0
    n = arrays["qpos"].shape[0]
    empty = {"geom_xpos": np.zeros((n, 0, 3), np.float32), "geom_xmat": np.zeros((n, 0, 3, 3), np.float32)}

    def bank_of(arrs: dict[str, np.ndarray]) -> StartBank:
        arrs = {**empty, **arrs}
        return StartBank(**{k: jnp.asarray(arrs.get(k, np.zeros((0,), np.float32))) for k in bank_lib.ARRAYS})

    env_obj = NavEnv(
        config=cfg,
        reward_config=rc,
        robot=prof,
        layout=model_base,
        variants=host.variants,
        slots=host.slots,
        mj_model=mj_model,
        model=model,
        data0=data0,
        bank=bank_of(arrays),
        xml=xml,
        scene=planar.scene_of(
            mj_model, mj_data, mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, mjcf.ROBOT_BODY)
        ),
        observation_size=observation_size(cfg),
    )
    if not cached:

        def scan_at(qpos: jax.Array, mocap_pos: jax.Array, mocap_quat: jax.Array) -> tuple[jax.Array, ...]:
            d = env_obj.data0.replace(qpos=qpos, mocap_pos=mocap_pos, mocap_quat=mocap_quat)
            d = mjx.kinematics(env_obj.model, d)
            return (
                (env_obj.scan(d, qpos), d.geom_xpos, d.geom_xmat)
                if geoms_in_bank
                else (env_obj.scan(d, qpos),)
            )

        arrays.update(
            zip(("scan", "geom_xpos", "geom_xmat"), bank_lib.start_scans(scan_at, arrays), strict=False)
        )
        if path is not None:
            bank_lib.save(path, key, replace(host, arrays=arrays))
    return replace(env_obj, bank=bank_of(arrays))


__all__ = ["EnvState", "EpisodeMetrics", "LayoutError", "NavEnv", "StartBank", "make"]
