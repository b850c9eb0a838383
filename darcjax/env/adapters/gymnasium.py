"""darcjax arenas as Gymnasium environments (optional extra ``gymnasium``).

- :class:`NavGymEnv`: one environment, a ``gymnasium.Env`` (passes ``gymnasium.utils.env_checker.check_env``).
  ``reset(seed=s)`` starts the episode ``NavEnv.reset(jax.random.PRNGKey(s))`` starts, and each ``step``
  returns that env's observation at the end of the step (``EnvState.final_obs``), reward, ``terminated``
  (goal or collision) and ``truncated`` (``env.max_steps`` reached): the native values, as NumPy. After
  either, call ``reset``, as Gymnasium asks (the native auto-reset inside ``step`` is not shown: ``render()``
  after an episode's last step draws that step's end, not the next episode's start).
- :class:`NavVectorEnv`: ``num_envs`` environments as one ``gymnasium.vector.VectorEnv``, stepped by the
  jitted, vmapped ``NavEnv.step``. It resets finished environments in the same step (Gymnasium's
  ``AutoresetMode.SAME_STEP``, which is the native env's own rule): ``obs`` is the next episode's first
  observation there, ``info["final_obs"]`` the one at the end of the step.
- ids ``darcjax/Open-v0``, ``darcjax/Corridor3m-v0``, ``darcjax/Corridor2m-v0``, ``darcjax/Random-v0``,
  ``darcjax/Mix-v0`` (:data:`IDS`), registered at import: ``gymnasium.make(id)`` and
  ``gymnasium.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")``.

``info`` holds ``reward_terms`` (this step's reward terms) and ``clearance`` (m) every step, and on the
step an episode ends ``episode_metrics`` (:data:`EPISODE_METRICS`: success, collision, timeout, return,
length in steps, path length and grid shortest path in m). ``render()`` (``render_mode="rgb_array"``) is
:func:`darcjax.plotting.draw_state`'s top-down drawing as an (H, W, 3) uint8 frame.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from darcjax.config import EnvConfig, RewardConfig
from darcjax.env import NavEnv
from darcjax.env.adapters import native_env

IDS = {
    "open": "darcjax/Open-v0",
    "corridor_3m": "darcjax/Corridor3m-v0",
    "corridor_2m": "darcjax/Corridor2m-v0",
    "random": "darcjax/Random-v0",
    "mix": "darcjax/Mix-v0",
}
"""Training arena -> its registered Gymnasium id (the held-out and validation sets stay evaluation only)."""

EPISODE_METRICS = {
    "success": "success",
    "collision": "collision",
    "timeout": "timeout",
    "return": "episode_return",
    "length": "episode_length",
    "path_length": "episode_path_length",
    "shortest_path": "episode_shortest_path",
}
"""``info["episode_metrics"]`` key -> the :class:`~darcjax.env.EpisodeMetrics` field it reports."""

RENDER_SIZE = (480, 480)
"""Default frame size of ``render()``, (width, height) in pixels."""


def observation_space(env: NavEnv) -> spaces.Box:
    """The observation's Box (float32, ``env.observation_size``): ranges / max range in [0, 1], distance to
    the goal >= 0 m, heading error in [-pi, pi] rad, then v (m/s) and w (rad/s), unbounded (their bounds move
    with the episode's randomised limits)."""
    b = env.config.lidar_beams
    low = np.full(env.observation_size, -np.inf, np.float32)
    high = np.full(env.observation_size, np.inf, np.float32)
    low[:b], high[:b] = 0.0, 1.0
    low[b] = 0.0
    low[b + 1], high[b + 1] = -np.float32(np.pi), np.float32(np.pi)
    return spaces.Box(low, high, dtype=np.float32)


def action_space(env: NavEnv) -> spaces.Box:
    """The policy's raw action: (linear, angular) in [-1, 1]^2, float32 (:func:`darcjax.env.robot.command`
    maps it to (v, w))."""
    return spaces.Box(-1.0, 1.0, (env.action_size,), dtype=np.float32)


def _check_render_mode(render_mode: str | None, metadata: dict) -> None:
    if render_mode is not None and render_mode not in metadata["render_modes"]:
        raise ValueError(f"render_mode {render_mode!r}: allowed {metadata['render_modes']} or None")


def _key(seed: int | None, rng: np.random.Generator) -> jax.Array:
    """The episode key: ``PRNGKey(seed)`` for a given seed (the native env's own start), else drawn from the
    environment's seeded generator."""
    if seed is None:
        seed = int(rng.integers(0, 2**31 - 1))
    return jax.random.PRNGKey(seed)


def _episode_metrics(m: Any) -> dict[str, Any]:
    """``info["episode_metrics"]`` from host-side ``EpisodeMetrics`` leaves (scalars or (n,) arrays)."""
    return {k: np.asarray(getattr(m, f)) for k, f in EPISODE_METRICS.items()}


def render_state(env: NavEnv, state: Any, size: tuple[int, int] = RENDER_SIZE) -> np.ndarray:
    """(H, W, 3) uint8 top-down frame of one (unbatched) ``EnvState``: :func:`darcjax.plotting.draw_state`."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from darcjax.plotting import draw_state

    dpi = 100
    fig = Figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    draw_state(ax, env, jax.device_get(state))
    fig.tight_layout()
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


class NavGymEnv(gymnasium.Env):
    """One darcjax environment as a ``gymnasium.Env`` (see the module docstring).

    Build from an arena name with optional :class:`EnvConfig` / :class:`RewardConfig` and field overrides
    (``NavGymEnv("corridor_3m", max_angular_velocity=0.6)``), or from a built ``nav_env``. ``reset(options=
    {"variant": i})`` starts on bank variant ``i`` (``NavEnv.reset_to``). ``render_size``: (width, height)
    pixels of ``render()``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        arena: str = "open",
        render_mode: str | None = None,
        env: EnvConfig | None = None,
        reward: RewardConfig | None = None,
        nav_env: NavEnv | None = None,
        render_size: tuple[int, int] = RENDER_SIZE,
        **overrides: Any,
    ) -> None:
        _check_render_mode(render_mode, self.metadata)
        self.nav = native_env(arena, env, reward, nav_env, overrides)
        self.render_mode = render_mode
        self.render_size = tuple(render_size)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.nav.config.control_dt)}
        self.observation_space = observation_space(self.nav)
        self.action_space = action_space(self.nav)
        self._reset = jax.jit(self.nav.reset)
        self._reset_to = jax.jit(self.nav.reset_to)
        self._step = jax.jit(self.nav.step)
        self._end_state = jax.jit(self._episode_end)
        self.state: Any = None
        """The native ``EnvState`` (None before the first reset); after an episode's last step, the next
        episode's start (the native env resets inside ``step``)."""
        self._ended: tuple[Any, Any] | None = None
        """(state before the last step, its action) while the episode has ended and ``reset`` has not run."""

    def _episode_end(self, prev: Any, action: jax.Array) -> Any:
        """The state at the end of the step from ``prev`` with ``action`` before the native auto-reset: the
        same command and physics ``NavEnv.step`` runs (so the same pose), with that step's observation."""
        nxt = self.nav.step(prev, action)
        cmd, _ = self.nav._execute(prev, action)
        return nxt.replace(
            data=self.nav.physics(prev.data, cmd),
            obs=nxt.final_obs,
            goal=prev.goal,
            obstacles=prev.obstacles,
            variant=prev.variant,
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        key = _key(seed, self.np_random)
        variant = (options or {}).get("variant")
        self.state = self._reset(key) if variant is None else self._reset_to(key, jnp.int32(variant))
        self._ended = None
        obs, clearance = jax.device_get((self.state.obs, self.state.clearance))
        return np.asarray(obs), {"clearance": float(clearance)}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        prev, action = self.state, jnp.asarray(action, jnp.float32)
        self.state = self._step(prev, action)
        s = jax.device_get(
            (
                self.state.final_obs,
                self.state.reward,
                self.state.terminated,
                self.state.truncated,
                self.state.clearance,
                self.state.reward_terms,
                self.state.metrics,
            )
        )
        obs, reward, terminated, truncated, clearance, terms, metrics = s
        info: dict[str, Any] = {
            "reward_terms": {k: float(v) for k, v in terms.items()},
            "clearance": float(clearance),
        }
        self._ended = (prev, action) if terminated or truncated else None
        if self._ended is not None:
            info["episode_metrics"] = {k: v.item() for k, v in _episode_metrics(metrics).items()}
        return np.asarray(obs), float(reward), bool(terminated), bool(truncated), info

    def render(self) -> np.ndarray | None:
        """The current state drawn top-down; after an episode's last step (terminated or truncated, before
        ``reset``), that step's end: the robot where the episode ended, its goal and its last scan."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: pass render_mode='rgb_array'")
            return None
        if self.state is None:
            raise RuntimeError("call reset() before render()")
        state = self.state if self._ended is None else self._end_state(*self._ended)
        return render_state(self.nav, state, self.render_size)


class NavVectorEnv(VectorEnv):
    """``num_envs`` darcjax environments as one ``gymnasium.vector.VectorEnv`` on the jitted, vmapped native
    env (see the module docstring). ``reset(seed=s)`` is ``NavEnv.reset_batch(PRNGKey(s), num_envs)``;
    ``step`` returns the native ``obs`` (after the same-step reset), reward, terminated and truncated, and in
    ``info`` ``final_obs`` (num_envs, obs) with the mask ``_final_obs`` (the environments that ended), and
    ``episode_metrics`` with ``_episode_metrics``. ``render()`` draws environment 0."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int,
        arena: str = "open",
        render_mode: str | None = None,
        env: EnvConfig | None = None,
        reward: RewardConfig | None = None,
        nav_env: NavEnv | None = None,
        render_size: tuple[int, int] = RENDER_SIZE,
        **overrides: Any,
    ) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1 (got {num_envs})")
        _check_render_mode(render_mode, self.metadata)
        self.nav = native_env(arena, env, reward, nav_env, overrides)
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.render_size = tuple(render_size)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.nav.config.control_dt)}
        self.single_observation_space = observation_space(self.nav)
        self.single_action_space = action_space(self.nav)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        nav = self.nav
        self._reset = jax.jit(lambda key: nav.reset_batch(key, num_envs))
        self._step = jax.jit(jax.vmap(nav.step))
        self.state: Any = None
        """The native batched ``EnvState`` (None before the first reset)."""

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None and not isinstance(seed, int | np.integer):
            raise ValueError(f"seed must be one int for the whole batch (got {seed!r})")
        super().reset(seed=seed)
        self.state = self._reset(_key(seed, self.np_random))
        return np.asarray(jax.device_get(self.state.obs)), {}

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        self.state = self._step(self.state, jnp.asarray(actions, jnp.float32))
        s = self.state
        obs, final_obs, reward, terminated, truncated, clearance, metrics = jax.device_get(
            (s.obs, s.final_obs, s.reward, s.terminated, s.truncated, s.clearance, s.metrics)
        )
        done = terminated | truncated
        info: dict[str, Any] = {"clearance": clearance}
        if done.any():
            info.update(
                final_obs=final_obs,
                _final_obs=done,
                episode_metrics=_episode_metrics(metrics),
                _episode_metrics=done,
            )
        return obs, reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: pass render_mode='rgb_array'")
            return None
        if self.state is None:
            raise RuntimeError("call reset() before render()")
        return render_state(self.nav, jax.tree.map(lambda x: x[0], self.state), self.render_size)


def register_envs() -> None:
    """Register :data:`IDS` with Gymnasium (idempotent); done at import of this module."""
    for arena, env_id in IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                env_id,
                entry_point=f"{__name__}:NavGymEnv",
                vector_entry_point=f"{__name__}:NavVectorEnv",
                kwargs={"arena": arena},
            )


register_envs()

__all__ = [
    "EPISODE_METRICS",
    "IDS",
    "NavGymEnv",
    "NavVectorEnv",
    "action_space",
    "observation_space",
    "register_envs",
    "render_state",
]
