"""Typed, frozen, validated configuration.

A run is described by one :class:`Config` with six sections (``env``, ``reward``, ``agent``, ``pools``,
``train``, and ``planner`` for the demonstration expert). Config files under ``configs/`` are YAML mappings
of the same shape. Every field is checked on load; an error names the field, the bad value and what is
allowed. Unknown keys are errors.

Units: metres, seconds, radians, rad/s, environment steps.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

import yaml
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_serializer,
    field_validator,
    model_validator,
)

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
PositiveInt = Annotated[int, Field(gt=0)]
Fraction = Annotated[float, Field(ge=0, le=1)]

ARENAS = (
    "open",
    "corridor_3m",
    "corridor_2m",
    "corridor_3m_test",
    "corridor_2m_test",
    "maze",
    "random",
    "mix",
    "heldout",
    "validation",
)
"""Names accepted by ``env.arena`` and ``train.eval_arena``: the named layouts, ``random`` (procedural rooms),
``mix`` (a bank drawn from the :data:`MIX_FAMILIES` in ``env.mix``'s proportions), ``heldout`` (the
procedural held-out set: layouts from generator seeds reserved for the benchmark) and ``validation`` (the
same families from seeds reserved for choosing checkpoints during training, apart from both)."""
HELDOUT_SETS = ("corridor_3m_test", "corridor_2m_test", "heldout", "maze")
"""The held-out benchmark (``python -m darcjax.evaluate --suite heldout``): evaluation only, refused as a
training arena (``env.arena``) and as a family of the mix."""
EVALUATION_ONLY = (*HELDOUT_SETS, "validation")
"""Arenas no training config may draw from: the held-out benchmark, and the validation set that a run's
evaluations can choose its best checkpoint on without looking at the benchmark."""
MIX_FAMILIES = ("corridor", "rooms", "corridor_3m", "corridor_2m")
"""Layout families a ``mix`` bank may draw from: procedural corridors, procedural rooms (the ``random``
arena's generator), and the named training corridors with their obstacles jittered (``env.mix_jitter``)."""
PROCEDURAL_ARENAS = ("mix", "heldout", "validation")
"""Arenas whose bank holds one procedural layout per variant, each from its own generator seed."""
ALGOS = ("darc", "td3", "ddpg", "da_ddpg", "ppo")
"""``ppo`` is Brax's PPO through :mod:`darcjax.env.adapters.brax` (the ``ppo`` section; extra ``brax``)."""
ONE_STEP_PER_UPDATE = ("darc", "ddpg")
"""The algorithms whose every network takes one optimiser step per update, so that a learning-rate decay
counted in optimiser steps is counted in the run's updates (TD3's actor and DA-DDPG's critic do not)."""

Range = tuple[float, float]
"""(low, high), low <= high."""


INT32_MAX = 2**31 - 1
"""The largest env-step count a run can reach: ``TrainState.env_steps`` is an int32 on the device."""


class ConfigError(ValueError):
    """A config that cannot be used; the message names the field, the value and what is allowed."""


def _takes_bool(annotation: Any) -> bool:
    """Whether a field's type admits ``bool`` anywhere (``bool | None`` does; ``int`` and ``tuple[int, ...]``
    do not)."""
    return annotation is bool or any(_takes_bool(a) for a in get_args(annotation))


DEFAULT_MIX = (("corridor", 0.4), ("rooms", 0.3), ("corridor_3m", 0.15), ("corridor_2m", 0.15))


def _mix_pairs(value: Any) -> Any:
    """``env.mix`` from a mapping family -> weight (YAML) or from (family, weight) pairs, as sorted-by-family
    pairs in :data:`MIX_FAMILIES` order (so two spellings of one mix compare equal)."""
    if isinstance(value, Mapping):
        items = list(value.items())
    elif isinstance(value, list | tuple):
        items = [tuple(p) if isinstance(p, list | tuple) else p for p in value]
        if not all(isinstance(p, tuple) and len(p) == 2 for p in items):
            raise ValueError("must be a mapping of family names to weights")
    else:
        raise ValueError("must be a mapping of family names to weights")
    names = [str(k) for k, _ in items]
    held = [n for n in names if n in EVALUATION_ONLY]
    if held:
        raise ValueError(
            f"{', '.join(held)} is held out (evaluation only: python -m darcjax.evaluate, or train.eval_arena) "
            f"and cannot be trained on; families: {', '.join(MIX_FAMILIES)}"
        )
    unknown = [n for n in names if n not in MIX_FAMILIES]
    if unknown:
        raise ValueError(f"unknown family {unknown[0]!r}; allowed: {', '.join(MIX_FAMILIES)}")
    if len(set(names)) != len(names):
        raise ValueError("a family is listed twice")
    order = {n: i for i, n in enumerate(MIX_FAMILIES)}
    return tuple(sorted(((str(k), w) for k, w in items), key=lambda p: order[p[0]]))


class _Section(BaseModel):
    # Every float is finite: NaN or inf in a reward, a rate or a length makes a run that learns nothing or
    # never ends, and fails nowhere near the field that caused it.
    model_config = ConfigDict(
        frozen=True, extra="forbid", strict=False, validate_default=True, allow_inf_nan=False
    )

    @field_validator("*", mode="before")
    @classmethod
    def _no_bool_for_numbers(cls, v: Any, info: ValidationInfo) -> Any:
        # Lax parsing reads true as 1 and false as 0: `env.num_envs=true` would train one environment.
        items = v if isinstance(v, list | tuple) else (v,)
        if any(isinstance(x, bool) for x in items) and not _takes_bool(
            cls.model_fields[info.field_name].annotation
        ):
            raise ValueError("needs a number, not true or false")
        return v


class EnvConfig(_Section):
    """The navigation task (algorithm.md section 1, platform.md)."""

    arena: Literal[ARENAS] = "open"
    """The layouts episodes run in (see :data:`ARENAS`); a training config refuses the :data:`EVALUATION_ONLY` ones."""
    robot: Literal["waffle", "burger"] = "waffle"
    num_envs: PositiveInt = 64
    control_dt: Positive = 0.1
    """Seconds per environment step (the policy's control period)."""
    substeps: PositiveInt = 1
    """Physics steps per control step; the MJX timestep is control_dt / substeps. One is enough for the
    planar base: its velocity servo reaches the command within one Euler step, so a substep only refines
    the heading within the 0.1 s period (under 1 mm of lateral drift per step at 0.26 m/s and 0.6 rad/s)."""
    max_steps: PositiveInt = 1000
    """Episode length limit in steps; reaching it truncates (bootstrap), it is not terminal."""
    lidar_beams: PositiveInt = 24
    lidar_fov: Annotated[float, Field(gt=0, le=2 * math.pi)] = math.pi
    lidar_min_range: Positive = 0.12
    lidar_max_range: Positive = 3.5
    lidar_backend: Literal["mjx", "planar"] = "mjx"
    """How the beams are cast. ``mjx`` (default): ``mjx.ray`` against every geom of the model (parked obstacle
    slots included). ``planar``: :mod:`darcjax.env.planar`, the same beams solved in the horizontal lidar
    plane (every surface is vertical: box faces, capsule sides, planes) without forward kinematics; equal to
    ``mjx.ray``'s ranges to float32 rounding (tests/test_env_planar.py) and several times faster on the layout
    mix. Episodes then differ from ``mjx``'s by that rounding: a run is reproduced only with the backend it
    was trained with."""
    lidar_noise: NonNegative = 0.01
    """Standard deviation of Gaussian range noise in metres, added to every clipped reading (each beam, each
    step and each episode's first observation), then clipped again. The evaluation env sets it to 0 unless
    ``python -m darcjax.evaluate --perturb lidar_noise=SIGMA`` asks for it."""
    beam_dropout: Fraction = 0.0
    """Probability that a beam returns nothing, drawn for each beam independently at each step and at each
    episode's first observation (after the noise). A dropped beam reads ``lidar_max_range`` (normalised 1):
    what the deploy runtime (``darcjax.deploy.scan_to_observation``) makes of a ROS ``inf`` or ``nan`` and of
    the exact 0 the LDS-01 driver publishes for no return on dark or glancing surfaces. Collisions do not see it (the ``beams`` rule takes the
    readings before the drop). 0 (default): off. The evaluation env sets it to 0 unless ``--perturb``."""
    wheel_speed_scale: tuple[Positive, Positive] = (1.0, 1.0)
    """(low, high): each episode multiplies the robot's maximum wheel speed, so the wheel envelope
    ``|v| + |w| L / 2 <= r * max_wheel_speed``, by a factor drawn uniformly from [low, high] (a real robot's
    motors, battery and load). The action mapping keeps the nominal range, as the exported policy does. One
    number means that factor every episode; (1, 1) (default): off. The evaluation env turns it off unless
    ``--perturb``."""
    acceleration_scale: tuple[Positive, Positive] = (1.0, 1.0)
    """(low, high): each episode multiplies ``linear_acceleration`` and ``angular_acceleration`` by one factor
    drawn uniformly from [low, high]. One number: that factor; (1, 1) (default): off, also in evaluation
    unless ``--perturb``."""
    control_latency: Annotated[int, Field(ge=0)] = 0
    """Control steps between a command's computation and its execution: the command executed at a step is the
    one computed (action mapping, wheel envelope, acceleration limit relative to the last computed command)
    that many steps earlier; an episode starts with that many stop commands queued. The observation's v, w
    and the reward are the executed command's. 0 (default): off, also in evaluation unless ``--perturb``."""
    goal_radius: Positive = 0.5
    """Arrival when the distance to the goal is below this (metres)."""
    collision_distance: Positive = 0.2
    """d_n: collision when the clearance from the robot's centre to the nearest obstacle is below this."""
    collision_rule: Literal["clearance", "beams"] = "clearance"
    """``clearance``: true distance to every obstacle; ``beams``: the paper's rule, min of the beams."""
    max_angular_velocity: Positive | None = None
    """Angular range of the action in rad/s; None means the robot's own limit."""
    fixed_linear_velocity: Positive | None = None
    """If set, the linear action is ignored and the robot drives at this speed (m/s)."""
    linear_acceleration: Positive = 2.5
    angular_acceleration: Positive = 3.2
    contacts: bool | None = None
    """Robot-obstacle contacts in the physics. None (default) turns them on only for the ``beams`` collision
    rule: under the ``clearance`` rule an episode ends at d_n, before the hull (the robot's radius, smaller
    than d_n) can touch anything, so contacts would cost time and never act. With contacts on, use several
    substeps: at one 0.1 s physics step the soft contact lets the hull sink about 2 cm into a wall."""
    base_dynamics: Literal["mjx", "unicycle"] | None = None
    """How a physics step moves the base. ``mjx``: ``mjx.step`` (actuators, Euler integrator, contacts).
    ``unicycle``: the same Euler update written out (velocity = the world-frame target, position += h
    velocity), which is what ``mjx.step`` computes for this base when nothing touches it, without MJX's
    dynamics pipeline. None (default): ``unicycle`` when contacts are off, else ``mjx``. The two agree to
    float rounding (about 1e-7 m a step), but a training run is chaotic: resuming or re-running a run saved
    before this field existed (it then used ``mjx``) reproduces it only with ``base_dynamics: mjx``."""
    obstacle_jitter: NonNegative = 0.0
    """Per-episode uniform displacement (metres) of each movable obstacle of the corridors."""
    random_layouts: PositiveInt = 1024
    """Size of the bank of procedural layouts the ``random`` arena draws from at each reset."""
    mix: Annotated[tuple[tuple[str, NonNegative], ...], BeforeValidator(_mix_pairs)] = DEFAULT_MIX
    """The ``mix`` arena's families and their weights (a mapping family -> weight >= 0, at least one
    positive; see :data:`MIX_FAMILIES`): the bank holds each family's share of ``mix_layouts`` layouts.
    Held-out sets are refused."""
    mix_layouts: PositiveInt = 4096
    """Size of the ``mix`` arena's bank: distinct layouts, each from its own generator seed; a batch of
    resets of up to this many environments starts every one on a different layout."""
    mix_jitter: NonNegative = 0.3
    """Uniform displacement (metres, per axis) of each obstacle of the named corridors (``corridor_3m``,
    ``corridor_2m``) in the mix, drawn once per bank layout."""
    heldout_layouts: PositiveInt = 1000
    """Size of the ``heldout`` arena's bank: its first layouts (the benchmark is 1000; fewer evaluate on a
    prefix of the same layouts, for quick checks). Evaluation runs one episode on each, in order."""
    validation_layouts: PositiveInt = 1000
    """Size of the ``validation`` arena's bank (its first layouts; the procedural families in the held-out
    set's shares, from seeds of their own). Evaluation runs one episode on each, in order."""
    bank_cache: bool = True
    """Keep built start banks in ``$DARCJAX_CACHE_DIR`` (default ``~/.cache/darcjax``) keyed by everything
    that determines them (the bank's config fields, darcjax's bank code, library versions), and load them
    from there instead of building again; false builds every time and writes nothing."""
    grid_resolution: Positive | None = None
    """Occupancy-grid cell size (metres) for goal reachability and shortest paths. None (default): 0.05 m on
    the named arenas and ``random``, 0.1 m on the procedural banks (``mix``, ``heldout``, ``validation``: a 4 times smaller
    grid per layout to build, thousands of layouts)."""
    goal_clearance: Positive = 0.35
    """Minimum distance from a goal (and the start) to any obstacle surface (metres)."""
    start_variants: PositiveInt = 256
    """Size of the start bank of the fixed arenas: each variant has its own start yaw, obstacle jitter and
    precomputed start scan; a reset draws one (the ``random`` arena uses ``random_layouts`` instead)."""
    goal_candidates: PositiveInt = 256
    """Reachable goal cells stored per start variant (with their grid shortest-path lengths); a reset
    draws one."""
    layout_seed: int = 0
    """Seed of the host-side generator that builds the bank (start yaws, jitter, goals, random layouts);
    for ``mix``, the entropy of every layout's own seed (the ``heldout`` and ``validation`` arenas ignore it:
    their seeds are reserved, see :mod:`darcjax.env.families`)."""
    start_yaw: Range | None = None
    """Range (rad) the start heading is drawn from, per bank variant. None (default): each layout's own
    (every direction, (-pi, pi), on all shipped layouts)."""
    start_offset: tuple[NonNegative, NonNegative] = (0.0, 0.0)
    """Largest displacement (m) along x and y of the start from each layout's start, drawn uniformly per
    bank variant; a start closer than ``goal_clearance`` to a surface is drawn again. (0, 0) (default):
    the layout's start (the origin on the named arenas and ``random``)."""
    goal_distance: Range | None = None
    """Range (m) of the straight-line start-goal distance of the goal candidates, within each layout's goal
    regions. None (default): each layout's own (corridors 9-13 m, ``open`` 3-9 m, ``random`` and the
    procedural families from 2 m)."""

    @field_validator("wheel_speed_scale", "acceleration_scale", mode="before")
    @classmethod
    def _one_factor(cls, v: Any) -> Any:
        # One number is a range of one value: the same factor every episode.
        return (v, v) if isinstance(v, int | float) and not isinstance(v, bool) else v

    @field_validator("wheel_speed_scale", "acceleration_scale")
    @classmethod
    def _ordered(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[0] > v[1]:
            raise ValueError(f"needs low <= high, got [{v[0]}, {v[1]}]")
        return v

    @property
    def randomised_limits(self) -> bool:
        """Whether episodes draw their own wheel-speed or acceleration factors."""
        return self.wheel_speed_scale != (1.0, 1.0) or self.acceleration_scale != (1.0, 1.0)

    @model_validator(mode="after")
    def _check(self) -> EnvConfig:
        if self.lidar_min_range >= self.lidar_max_range:
            raise ValueError(
                f"env.lidar_min_range ({self.lidar_min_range}) must be below env.lidar_max_range "
                f"({self.lidar_max_range})"
            )
        if self.base_dynamics == "unicycle" and self.resolved().contacts:
            raise ValueError(
                "env.base_dynamics 'unicycle' has no contacts, but env.contacts is on (set, or by default "
                "under the 'beams' collision rule); use env.base_dynamics 'mjx' or env.contacts false"
            )
        if self.goal_clearance < self.collision_distance:
            raise ValueError(
                f"env.goal_clearance ({self.goal_clearance}) must be at least env.collision_distance "
                f"({self.collision_distance})"
            )
        if not any(w > 0 for _, w in self.mix):
            raise ValueError(f"env.mix {dict(self.mix)} needs at least one family with a positive weight")
        for name in ("start_yaw", "goal_distance"):
            r = getattr(self, name)
            if r is not None and not r[0] <= r[1]:
                raise ValueError(f"env.{name} {list(r)} must be (low, high) with low <= high")
        if self.goal_distance is not None and self.goal_distance[0] < 0:
            raise ValueError(f"env.goal_distance {list(self.goal_distance)} must not be negative")
        return self

    @field_serializer("mix")
    def _mix_mapping(self, mix: tuple[tuple[str, float], ...]) -> dict[str, float]:
        return dict(mix)

    def mix_weights(self) -> dict[str, float]:
        """``env.mix`` as a mapping family -> weight (families of weight 0 included)."""
        return dict(self.mix)

    def resolved(self) -> EnvConfig:
        """This config with its automatic fields decided: contacts only where a collision can go unseen (the
        beams rule), the written-out base update wherever there are no contacts, and the grid resolution
        by the kind of bank."""
        cfg = self
        if cfg.contacts is None:
            cfg = cfg.model_copy(update={"contacts": cfg.collision_rule == "beams"})
        if cfg.base_dynamics is None:
            cfg = cfg.model_copy(update={"base_dynamics": "mjx" if cfg.contacts else "unicycle"})
        if cfg.grid_resolution is None:
            res = 0.1 if cfg.arena in PROCEDURAL_ARENAS else 0.05
            cfg = cfg.model_copy(update={"grid_resolution": res})
        return cfg


class RewardConfig(_Section):
    """Reward r = r_g + r_w + r_c + r_o + r_v (algorithm.md section 2, signs restored)."""

    goal_reward: float = 400.0
    progress_gain: float = 420.0
    """C_g, reward per metre of progress toward the goal."""
    turn_straight_below: Positive = 0.1
    turn_sharp_from: Positive = 0.6
    turn_straight_penalty: float = -0.5
    turn_mild_penalty: float = -2.0
    turn_sharp_penalty: float = -100.0
    collision_penalty: float = -200.0
    clearance_gain: NonNegative = 20.0
    """C_c: penalty slope inside the band d_n <= d_min < 2 d_n."""
    oscillation_gain: NonNegative = 5.0
    oscillation_threshold: NonNegative = 0.6
    speed_gain: float = 10.0
    speed_threshold: NonNegative = 0.2
    slow_penalty: float = -2.0

    @model_validator(mode="after")
    def _check(self) -> RewardConfig:
        if self.turn_straight_below > self.turn_sharp_from:
            raise ValueError(
                f"reward.turn_straight_below ({self.turn_straight_below}) must not exceed "
                f"reward.turn_sharp_from ({self.turn_sharp_from})"
            )
        return self


class AgentConfig(_Section):
    """The learner (algorithm.md section 3)."""

    algo: Literal[ALGOS] = "darc"
    actor_hidden: tuple[PositiveInt, ...] = (300, 400, 400)
    critic_hidden: tuple[PositiveInt, ...] = (300, 400, 400, 400)
    """First entry sees the state alone; the action joins before the second."""
    activation: Literal["relu", "tanh", "elu", "gelu", "silu"] = "relu"
    actor_lr: Positive = 1e-4
    critic_lr: Positive = 1e-3
    lr_decay_updates: Annotated[int, Field(ge=0)] | Literal["run"] = 0
    """0 (default, the paper's): constant learning rates. ``run`` (DARC and DDPG): a decay over the run's own
    updates, whatever its length (:meth:`Config.agent_config` gives the count). N > 0: each network's learning
    rate falls linearly
    from ``actor_lr`` / ``critic_lr`` to ``lr_final_fraction`` of it over that network's own first N optimiser
    steps, and stays there: a run's last evaluations then come from a policy that has stopped moving. A run
    makes ``ceil(total_env_steps / (chunk_iterations * env.num_envs)) * chunk_iterations *
    updates_per_iteration`` updates (whole chunks; ``darcjax.trainer.agent_updates``); in one update each DARC
    and DDPG network steps once, TD3's actor once every ``policy_delay`` updates (its critics once), and
    DA-DDPG's one critic twice (its actors once), which is why ``run`` is refused for them. PPO (the ``ppo``
    section) does not read it. For DARC and DDPG, ``python -m darcjax.train`` notes when N differs from the
    run's updates."""
    lr_final_fraction: Fraction = 0.0
    """The learning rates after ``lr_decay_updates`` steps, as a fraction of their start (only read when
    ``lr_decay_updates`` > 0)."""
    tau: Annotated[float, Field(gt=0, le=1)] = 0.001
    gamma: Annotated[float, Field(ge=0, lt=1)] = 0.99
    critic_regularization: NonNegative = 0.01
    """lambda: weight of the penalty on the two critics' disagreement (DARC)."""
    q_weight: Fraction = 0.1
    """nu: weight of the min in the soft target (DARC)."""
    target_noise: NonNegative = 0.2
    target_noise_clip: NonNegative = 0.5
    exploration_noise: NonNegative = 0.1
    exploration_noise_max: NonNegative | None = None
    """None (default, the paper's): every training environment explores with ``exploration_noise``. A value:
    the noise's standard deviation differs per environment, spread evenly over the environments from
    ``exploration_noise`` (the first) to this (the last), fixed for the run, so some environments explore
    widely while others act close to the policy (off-policy agents; PPO does not read it)."""
    action_penalty: NonNegative = 0.0
    """c: the actor's loss becomes -mean Q(s, pi(s)) + c * mean(|pi(s)|^2), the squared action in [-1, 1]^2
    (off-policy agents). 0 (default, the paper's): none. With 1,024 and more environments the actors of
    ``corridor_3m`` were measured to run into a corner of the action square early and stay there (tanh
    saturated, so the policy gradient vanishes: the robot circles); a penalty keeps the tanh
    head off its bounds while Q is still small next to it (docs/results.md). The logged ``actor_loss`` then
    includes the term."""
    policy_delay: PositiveInt = 2
    """TD3 only: critic updates per actor update."""
    batch_size: PositiveInt = 256
    compute_dtype: Literal["float32", "bfloat16"] = "float32"
    """What the networks' layers compute in (parameters, optimiser state, losses and targets stay float32):
    ``bfloat16`` runs the matrix products on a GPU's bf16 tensor cores."""

    @field_validator("actor_hidden", "critic_hidden")
    @classmethod
    def _nonempty(cls, v: tuple[int, ...]) -> tuple[int, ...]:
        if len(v) == 0:
            raise ValueError("needs at least one hidden layer")
        return v

    @model_validator(mode="after")
    def _check(self) -> AgentConfig:
        if self.exploration_noise_max is not None and self.exploration_noise_max < self.exploration_noise:
            raise ValueError(
                f"agent.exploration_noise_max {self.exploration_noise_max} is below agent.exploration_noise "
                f"{self.exploration_noise}; it must be at least that (the first environment's noise)"
            )
        if self.lr_decay_updates == "run" and self.algo not in (*ONE_STEP_PER_UPDATE, "ppo"):
            raise ValueError(
                f"agent.lr_decay_updates 'run' counts the run's updates, but {self.algo}'s networks do not all "
                "step once per update; give it a number of optimiser steps (see its docstring)"
            )
        if self.algo == "ppo":  # Brax's PPO trains with its own loss and noise: a set field would do nothing
            unread = {
                "exploration_noise_max": self.exploration_noise_max is not None,
                "lr_decay_updates": self.lr_decay_updates != 0,
                "action_penalty": self.action_penalty != 0.0,
            }
            if off := [f"agent.{k}" for k, on in unread.items() if on]:
                raise ValueError(f"agent.algo ppo does not read {', '.join(off)}; leave it at its default")
        if len(self.critic_hidden) < 2:
            raise ValueError(
                f"agent.critic_hidden {list(self.critic_hidden)} needs at least two layers: the state "
                "layer and one after the action joins"
            )
        return self


class PoolsConfig(_Section):
    """The ordinary and excellent replay pools (algorithm.md section 4)."""

    ordinary_capacity: PositiveInt = 1_000_000
    excellent_capacity: PositiveInt = 1_000_000
    excellent_quantile: Fraction = 0.1
    """P: the share of stored experience, by reward, that counts as excellent."""
    mix_ratio: Fraction = 0.7
    """M: the share of each batch drawn from the excellent pool."""
    repartition_every: PositiveInt = 100
    """K: iterations between re-partitions of the pools."""
    demonstrations: str | None = None
    """Path of a recorded demonstration file loaded into a pool at init (see ``demonstrations_into``);
    a relative path not found from the working directory is looked up under the shipped ``darcjax/configs/``."""
    demonstrations_into: Literal["excellent", "ordinary"] = "excellent"
    """Pool the demonstrations seed: ``excellent`` (PEEMEF-DARC: batches draw them through the M mix) or
    ``ordinary`` (DARC + PEE: they seed the uniform replay; with mix_ratio 0 the excellent pool is never read)."""
    pin_demonstrations: bool = True
    max_memory_gb: Positive = 16.0
    """Refuse pools that would take more than this much memory."""


class TrainConfig(_Section):
    """The compiled loop and what the host does between chunks."""

    seed: int = 0
    total_env_steps: PositiveInt = 1_000_000
    warmup_transitions: Annotated[int, Field(ge=0)] = 10_000
    updates_per_iteration: Annotated[int, Field(ge=0)] = 1
    """U: DARC cross updates (or one update of another algorithm) after each step of all environments."""
    chunk_iterations: PositiveInt = 100
    """Iterations per compiled lax.scan chunk; the host logs between chunks."""
    eval_every: Annotated[int, Field(ge=0)] = 100_000
    """Environment steps between evaluations (0: only at the end)."""
    eval_arena: Literal[ARENAS] | None = None
    """Arena of the evaluations during training, which choose the best checkpoint (``validation``, say: one
    episode on each of its layouts, none of them the benchmark's); None means the training arena."""
    eval_envs: PositiveInt = 256
    eval_episodes: PositiveInt = 256
    checkpoint_every: Annotated[int, Field(ge=0)] = 200_000
    keep_checkpoints: PositiveInt = 3
    checkpoint_pools_max_mb: NonNegative = 2048.0
    """Pools bigger than this are left out of checkpoints and refilled on resume."""
    data_parallel: PositiveInt = 1
    """D: local devices one seed trains on (1: one device, today's program). With D > 1 each device steps
    ``env.num_envs / D`` environments, holds a 1/D shard of both pools (``pools.*_capacity / D`` rows),
    samples ``agent.batch_size / D`` rows from it, and the gradients are averaged over the devices before
    every optimiser step, so the parameters stay replicated; the excellent-pool threshold is the one of all
    shards together. Every one of those four sizes must divide by D; several seeds are then vmapped on each
    device instead of spread over the devices (see docs/design.md, "Data-parallel training")."""


class PPOConfig(_Section):
    """Brax's PPO (``agent.algo: ppo``, :mod:`darcjax.ppo_train`): the ``brax.training.agents.ppo.train``
    arguments darcjax does not take from other sections. From the others: ``env.num_envs``, ``env.max_steps``
    (its ``episode_length``), ``agent.gamma`` (``discounting``), ``agent.actor_hidden`` / ``critic_hidden`` /
    ``activation`` (the networks), ``train.total_env_steps``, ``train.eval_every`` (one Brax epoch),
    ``train.seed``. Other algorithms ignore this section."""

    learning_rate: Positive = 3e-4
    """Adam step size."""
    entropy_cost: NonNegative = 1e-2
    """Weight of the entropy bonus."""
    unroll_length: PositiveInt = 20
    """Steps per environment in one unroll (steps)."""
    batch_size: PositiveInt = 256
    """Unrolls per minibatch (a minibatch is batch_size * unroll_length transitions)."""
    num_minibatches: PositiveInt = 8
    """Minibatches per update; batch_size * num_minibatches must be a multiple of env.num_envs."""
    num_updates_per_batch: PositiveInt = 4
    """Passes over the collected batch per update."""
    reward_scaling: Positive = 0.01
    """Factor on rewards before the loss (darcjax's rewards reach +-400 a step)."""
    clipping_epsilon: Positive = 0.2
    """PPO ratio clip."""
    gae_lambda: Fraction = 0.95
    """GAE lambda."""
    max_grad_norm: Positive | None = 1.0
    """Global gradient-norm clip; None: no clip."""


class PlannerConfig(_Section):
    """The demonstration expert (:mod:`darcjax.planner`, ``python -m darcjax.collect``): metres, seconds,
    radians. The defaults are the setting ``benchmarks/planner_quality.py`` reports; none depends on the
    arena. The learner never reads this section."""

    resolution: Positive = 0.1
    """Planner grid cell size (m)."""
    lethal_clearance: NonNegative = 0.1
    """Cells whose centre is closer than this to a surface are walls for the planner (m)."""
    inflation_margin: NonNegative = 0.25
    """Inflation radius = robot hull radius + this (m); cells inside it cost more."""
    inflation_cost: NonNegative = 10.0
    """Extra cost factor of a cell at the env's collision distance (quadratic ramp from the inflation radius)."""
    max_sweeps: PositiveInt = 64
    """Cap on rounds of the four sweeping passes (each round settles paths with a few direction changes)."""
    lookahead: Positive = 0.8
    """Distance (m) down the field of the point the controller steers at, in the open; it shrinks linearly
    with the clearance below ``slow_clearance`` (to ``min_lookahead`` at the collision distance), so the
    chord to the point does not cut corners where the field bends around an obstacle."""
    min_lookahead: Positive = 0.2
    """Look-ahead distance (m) at the collision distance."""
    heading_gain: Positive = 1.5
    """Turn rate (rad/s) per radian of heading error."""
    turn_margin: Annotated[float, Field(gt=0, le=1)] = 0.95
    """The turn rate stays below ``turn_margin * reward.turn_sharp_from`` (and the action's angular range)."""
    turn_in_place_angle: Positive = 0.9
    """Heading error (rad) at and above which the robot turns in place; speed ramps down linearly to it."""
    slow_clearance: Positive = 0.4
    """Full speed at or beyond this clearance (m); below it speed ramps down toward ``min_speed_fraction``."""
    min_speed_fraction: Annotated[float, Field(gt=0, le=1)] = 0.3
    """Speed fraction at the collision distance."""
    safety_margin: NonNegative = 0.03
    """Forward motion stops if the predicted clearance after ``safety_horizon`` falls below
    collision distance + this (m) and is shrinking."""
    safety_horizon: NonNegative = 0.2
    """Seconds of constant-command motion the safety check predicts."""
    stuck_steps: PositiveInt = 30
    """Steps without ``stuck_progress`` of field decrease that trigger recovery."""
    stuck_progress: NonNegative = 0.05
    """Decrease (m of field) that counts as progress."""
    recovery_steps: Annotated[int, Field(ge=0)] = 15
    """Steps of turning in place toward the descent direction once stuck."""

    @model_validator(mode="after")
    def _lookahead_order(self) -> PlannerConfig:
        if self.min_lookahead > self.lookahead:
            raise ValueError(
                f"planner.min_lookahead ({self.min_lookahead}) must not exceed planner.lookahead "
                f"({self.lookahead}) (m)"
            )
        return self

    def to_dict(self) -> dict[str, float | int]:
        """The constants by name (what a demonstration file records as its expert)."""
        return self.model_dump()


def excellent_count(n: int, mix_ratio: float) -> int:
    """round(n * M), halves rounded up: the excellent rows of a batch of n."""
    return int(math.floor(n * mix_ratio + 0.5))


class Config(_Section):
    env: EnvConfig = EnvConfig()
    reward: RewardConfig = RewardConfig()
    agent: AgentConfig = AgentConfig()
    pools: PoolsConfig = PoolsConfig()
    train: TrainConfig = TrainConfig()
    planner: PlannerConfig = PlannerConfig()
    ppo: PPOConfig = PPOConfig()

    @model_validator(mode="after")
    def _ppo_batches_fit(self) -> Config:
        # Brax's PPO collects batch_size * num_minibatches unrolls per update, spread evenly over the envs.
        p, n = self.ppo, self.env.num_envs
        if self.agent.algo == "ppo" and (p.batch_size * p.num_minibatches) % n:
            raise ValueError(
                f"ppo.batch_size ({p.batch_size}) x ppo.num_minibatches ({p.num_minibatches}) must be a "
                f"multiple of env.num_envs ({n}) for agent.algo ppo"
            )
        return self

    @model_validator(mode="after")
    def _trains_on_training_layouts(self) -> Config:
        if self.env.arena in EVALUATION_ONLY:
            raise ValueError(
                f"env.arena {self.env.arena!r} is a held-out set or the validation set (evaluation only: "
                "train.eval_arena, or python -m darcjax.evaluate) and cannot be trained on; train on "
                f"{', '.join(a for a in ARENAS if a not in EVALUATION_ONLY)}"
            )
        return self

    @model_validator(mode="after")
    def _mix_fits(self) -> Config:
        # The mix draws only from an excellent pool holding a batch's share; a smaller capacity would
        # silently leave every batch uniform.
        pc, batch = self.pools, self.agent.batch_size
        need = excellent_count(batch, pc.mix_ratio)
        if pc.mix_ratio > 0 and pc.excellent_capacity < need:
            raise ValueError(
                f"pools.excellent_capacity ({pc.excellent_capacity}) is below the excellent rows of one batch "
                f"(agent.batch_size {batch} x pools.mix_ratio {pc.mix_ratio} = {need}), so batches would never "
                "draw from it; raise pools.excellent_capacity or set pools.mix_ratio 0"
            )
        return self

    @model_validator(mode="after")
    def _data_parallel_divides(self) -> Config:
        d = self.train.data_parallel
        sizes = {
            "env.num_envs": self.env.num_envs,
            "agent.batch_size": self.agent.batch_size,
            "pools.ordinary_capacity": self.pools.ordinary_capacity,
            "pools.excellent_capacity": self.pools.excellent_capacity,
        }
        bad = [f"{name} {v}" for name, v in sizes.items() if v % d]
        if bad:
            raise ValueError(
                f"train.data_parallel {d} must divide {', '.join(bad)} (each device takes an equal share)"
            )
        return self

    @model_validator(mode="after")
    def _steps_fit_int32(self) -> Config:
        # The counter ends at the warm-up's whole iterations plus whole chunks.
        n, tc = self.env.num_envs, self.train
        last = (math.ceil(tc.warmup_transitions / n) + self.num_chunks() * tc.chunk_iterations) * n
        if last > INT32_MAX:
            raise ValueError(
                f"train.total_env_steps ({tc.total_env_steps:,}) with train.warmup_transitions "
                f"({tc.warmup_transitions:,}) ends at {last:,} env steps, past the {INT32_MAX:,} an int32 step "
                "counter holds; split the run or lower train.total_env_steps"
            )
        return self

    def num_chunks(self) -> int:
        """Chunks needed to reach ``train.total_env_steps``: ``ceil(total_env_steps / (chunk_iterations *
        env.num_envs))`` (warm-up steps are not counted)."""
        return math.ceil(self.train.total_env_steps / (self.train.chunk_iterations * self.env.num_envs))

    def agent_updates(self) -> int:
        """Updates one seed's run makes (cross updates for DARC): ``train.updates_per_iteration`` in every
        iteration of its whole chunks (:meth:`num_chunks`); the warm-up makes none."""
        return self.num_chunks() * self.train.chunk_iterations * self.train.updates_per_iteration

    def agent_config(self) -> AgentConfig:
        """The agent section as the agent is built from it: ``lr_decay_updates: run`` replaced by
        :meth:`agent_updates` (the rest as given)."""
        if self.agent.lr_decay_updates != "run":
            return self.agent
        return self.agent.model_copy(update={"lr_decay_updates": self.agent_updates()})

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (tuples as lists) suitable for YAML."""
        return _plain(self.model_dump())

    def replace(self, **sections: Mapping[str, Any]) -> Config:
        """Copy with some fields of some sections changed, validated: ``cfg.replace(env={"num_envs": 8})``."""
        data = self.to_dict()
        for name, fields in sections.items():
            if name not in data:
                raise ConfigError(f"unknown config section {name!r}; allowed: {', '.join(data)}")
            data[name] = {**data[name], **dict(fields)}
        return from_dict(data)


def _plain(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, tuple | list):
        return [_plain(v) for v in x]
    return x


def _format(err: ValidationError, source: str) -> str:
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"])
        where = f"{loc}: " if loc else ""
        if e["type"] == "extra_forbidden":
            lines.append(f"{where}unknown key (value {e['input']!r})")
        elif e["type"] == "value_error" and isinstance(e["input"], dict):
            # A check across fields: its message names them and their values.
            lines.append(e["msg"].removeprefix("Value error, "))
        else:
            lines.append(f"{where}{e['msg'].removeprefix('Value error, ')} (got {e['input']!r})")
    return f"invalid config{' ' + source if source else ''}: " + "; ".join(lines)


def from_dict(data: Mapping[str, Any] | None, source: str = "") -> Config:
    """Validate a nested mapping into a :class:`Config`; raises :class:`ConfigError`."""
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"invalid config {source}: the top level must be a mapping of sections")
    try:
        return Config.model_validate(dict(data))
    except ValidationError as err:
        raise ConfigError(_format(err, source)) from None


class _EnvSections(_Section):
    env: EnvConfig = EnvConfig()
    reward: RewardConfig = RewardConfig()


def env_sections(data: Mapping[str, Any], source: str = "") -> tuple[EnvConfig, RewardConfig]:
    """Validate the ``env`` and ``reward`` sections of a nested mapping on their own (an environment to
    evaluate on may be a held-out set, which a training :class:`Config` refuses); raises :class:`ConfigError`."""
    try:
        out = _EnvSections.model_validate(dict(data))
    except ValidationError as err:
        raise ConfigError(_format(err, source)) from None
    return out.env, out.reward


def load(path: str | Path, overrides: Sequence[str] = ()) -> Config:
    """Read a YAML config file and apply ``section.field=value`` overrides (values parsed as YAML).

    A file may start from another with a top-level ``base: other.yaml`` (relative to the file); its sections
    are merged field by field over the base's.
    """
    return from_dict(apply_overrides(_read(Path(path), ()), overrides), source=str(path))


def _read(path: Path, seen: tuple[Path, ...]) -> dict[str, Any]:
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    if path.resolve() in seen:
        raise ConfigError(f"config file {path} includes itself through 'base'")
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise ConfigError(f"config file {path} is not a text file (binary?)") from None
    except OSError as err:
        raise ConfigError(f"config file {path} cannot be read: {err.strerror or err}") from None
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"config file {path} is not valid YAML: {_yaml_message(err, text)}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"invalid config {path}: the top level must be a mapping of sections")
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ConfigError(f"invalid config {path}: base must be a file name (got {base!r})")
    merged = _read(path.parent / base, (*seen, path.resolve()))
    for name, fields in data.items():
        if isinstance(fields, dict) and isinstance(merged.get(name), dict):
            merged[name] = {**merged[name], **fields}
        else:
            merged[name] = fields
    return merged


def _yaml_message(err: yaml.YAMLError, text: str) -> str:
    """One line for a YAML error in ``text``: line and column (1-based) and the problem, not YAML's caret
    diagram."""
    if isinstance(err, yaml.reader.ReaderError):  # a character YAML refuses (a NUL, say)
        before = text[: err.position]
        line, column = before.count("\n") + 1, err.position - (before.rfind("\n") + 1) + 1
        return f"line {line}, column {column}: character {err.character:#04x} is not allowed in YAML"
    mark = getattr(err, "problem_mark", None) or getattr(err, "context_mark", None)
    problem = getattr(err, "problem", None) or str(err).splitlines()[0]
    if mark is None:
        return problem
    context = getattr(err, "context", None)
    return f"line {mark.line + 1}, column {mark.column + 1}: {problem}" + (f" ({context})" if context else "")


def apply_overrides(data: Mapping[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Return ``data`` with each ``section.field=value`` applied; the value is parsed as YAML."""
    out = {k: dict(v) if isinstance(v, Mapping) else v for k, v in dict(data).items()}
    for item in overrides:
        key, sep, raw = item.partition("=")
        parts = key.strip().split(".")
        if not sep or len(parts) != 2 or not all(parts):
            raise ConfigError(f"override {item!r} must look like section.field=value")
        section, name = parts
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            value = raw
        sec = out.setdefault(section, {})
        if not isinstance(sec, dict):
            raise ConfigError(f"override {item!r}: {section!r} is not a section")
        sec[name] = value
    return out


def builtin_config_path(name: str) -> Path:
    """Path of a config shipped inside the package (``quick`` is the default run)."""
    return Path(str(resources.files("darcjax") / "configs" / f"{name}.yaml"))


def dump(config: Config, path: str | Path) -> None:
    Path(path).write_text(yaml.safe_dump(config.to_dict(), sort_keys=False))
