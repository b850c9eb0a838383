"""A darcjax arena as a Brax ``Env`` (optional extra ``brax``), for ``brax.training.agents.ppo.train`` and
``sac.train`` with their default wrapping.

Why ``brax.envs.Env`` and not MuJoCo Playground's ``MjxEnv``: Brax's trainers take a Brax ``Env`` as it is
and wrap it with their own ``brax.envs.training.wrap``; Playground trains with the same
``brax.training`` functions through its own wrapper, so a Brax ``Env`` reaches both groups of users, with
one dependency instead of two.

Who owns what, under Brax's ``wrap`` (``VmapWrapper`` -> ``EpisodeWrapper`` -> ``AutoResetWrapper``):

- Termination is the env's: ``state.done`` is 1.0 on goal or collision (``EnvState.terminated``) only.
- Truncation is Brax's ``EpisodeWrapper``'s, at ``episode_length`` steps: train with
  ``episode_length=env.episode_length`` (``env.max_steps``), where the native env truncates too, so
  ``state.info["truncation"]`` is 1.0 exactly where ``EnvState.truncated`` is and Brax's PPO and SAC mask
  the step instead of treating it as terminal. (Unwrapped, the adapter reports the native truncation in
  ``info["truncation"]`` itself.)
- What a reset draws is darcjax's: the native ``step`` auto-resets to a fresh bank variant and goal
  (``EnvState.obs`` is then the new episode's first observation). Brax's ``AutoResetWrapper`` restores the
  state it keeps in ``info["first_pipeline_state"]`` / ``info["first_obs"]`` where ``done``, so the
  adapter's ``step`` writes the native state it just stepped to there: the restore is a no-op, and every
  episode starts on its own draw (not on the environment's first start again), as in darcjax's own loop.

JAX 0.10 removed the public ``jax.device_put_replicated`` that brax 0.14's trainers call (its implementation
stays in ``jax._src.api``): run them inside :func:`jax_compat`, which puts the name back for the duration.

So the wrapped env's ``obs``, ``reward``, ``done`` (termination or truncation) and ``info["truncation"]``
equal the native env's ``obs``, ``reward``, ``terminated | truncated`` and ``truncated`` on the same keys
and actions. ``state.pipeline_state`` is the native ``EnvState``. ``state.metrics`` holds per-step values
whose sum over an episode (what Brax's ``EpisodeWrapper`` and evaluator add up) is the episode's figure:
:data:`METRICS`.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

from darcjax.config import EnvConfig, RewardConfig
from darcjax.env import NavEnv
from darcjax.env import reward as reward_lib
from darcjax.env.adapters import native_env

METRICS = (
    "success",
    "collision",
    "timeout",
    "path_length",
    "shortest_path",
    *(f"reward_{t}" for t in reward_lib.TERMS),
)
"""``state.metrics`` keys. ``success``, ``collision``, ``timeout``: 1.0 on the step an episode ends that
way; ``path_length``: metres driven this step; ``shortest_path``: the episode's grid shortest path (m) on
its last step; ``reward_<term>``: this step's reward term. Each sums over an episode to its outcome,
path length, shortest path and term totals."""

_AUTO_RESET_KEYS = ("first_pipeline_state", "first_obs")
"""What ``brax.envs.wrappers.training.AutoResetWrapper`` restores where ``done`` (brax 0.14)."""


class NavBraxEnv(Env):
    """A darcjax arena as a Brax ``Env``; see the module docstring for resets and truncation.

    Build from an arena name with optional :class:`EnvConfig` / :class:`RewardConfig` and field overrides,
    or from a built ``nav_env``."""

    def __init__(
        self,
        arena: str = "open",
        env: EnvConfig | None = None,
        reward: RewardConfig | None = None,
        nav_env: NavEnv | None = None,
        **overrides: Any,
    ) -> None:
        self.nav = native_env(arena, env, reward, nav_env, overrides)

    @property
    def episode_length(self) -> int:
        """Steps after which an episode is truncated (``env.max_steps``): Brax's ``episode_length``."""
        return self.nav.config.max_steps

    @property
    def observation_size(self) -> int:
        return self.nav.observation_size

    @property
    def action_size(self) -> int:
        return self.nav.action_size

    @property
    def backend(self) -> str:
        return "mjx"

    def reset(self, rng: jax.Array) -> State:
        """A fresh episode: ``NavEnv.reset(rng)``."""
        s = self.nav.reset(rng)
        zero = jnp.float32(0)
        return State(
            pipeline_state=s,
            obs=s.obs,
            reward=zero,
            done=zero,
            metrics={k: zero for k in METRICS},
            info={"truncation": zero},
        )

    def step(self, state: State, action: jax.Array) -> State:
        """One native step (``action`` (2,) in [-1, 1]); see the module docstring for ``done`` and resets."""
        prev = state.pipeline_state
        s = self.nav.step(prev, action)
        m = s.metrics
        fin = m.finished
        moved = (
            jnp.where(fin, m.episode_path_length, m.running_path_length) - prev.metrics.running_path_length
        )
        # Keys a wrapper added (Brax's EvalWrapper adds "reward") stay: a scan's carry keeps its structure.
        metrics = {
            **state.metrics,
            "success": (fin & m.success).astype(jnp.float32),
            "collision": (fin & m.collision).astype(jnp.float32),
            "timeout": s.truncated.astype(jnp.float32),
            "path_length": moved.astype(jnp.float32),
            "shortest_path": jnp.where(fin, m.episode_shortest_path, 0.0).astype(jnp.float32),
            **{f"reward_{k}": v.astype(jnp.float32) for k, v in s.reward_terms.items()},
        }
        info = dict(state.info)
        info["truncation"] = s.truncated.astype(jnp.float32)  # EpisodeWrapper sets its own on top
        # Brax's AutoResetWrapper restores these where done: hand it the native env's own fresh start.
        if all(k in info for k in _AUTO_RESET_KEYS):
            info["first_pipeline_state"] = s
            info["first_obs"] = s.obs
        return state.replace(
            pipeline_state=s,
            obs=s.obs,
            reward=s.reward,
            done=s.terminated.astype(jnp.float32),
            metrics=metrics,
            info=info,
        )


@contextlib.contextmanager
def jax_compat() -> Iterator[None]:
    """Run brax 0.14's trainers on JAX 0.10: ``jax.device_put_replicated`` (removed from JAX's public names in
    0.10, still called by ``brax.training``) is JAX's own implementation inside the block, and gone again
    after it. Does nothing where the name exists."""
    from jax._src import api

    added = "device_put_replicated" not in vars(jax)
    if added:
        jax.device_put_replicated = api.device_put_replicated
    try:
        yield
    finally:
        if added:
            del jax.device_put_replicated


def make_brax_env(
    arena: str = "open", env: EnvConfig | None = None, reward: RewardConfig | None = None, **overrides: Any
) -> NavBraxEnv:
    """:class:`NavBraxEnv` of ``darcjax.env.make(arena, env, reward, **overrides)``."""
    return NavBraxEnv(arena, env, reward, **overrides)


__all__ = ["METRICS", "NavBraxEnv", "jax_compat", "make_brax_env"]
