"""darcjax arenas in other ecosystems' interfaces, each behind an optional extra:

- :mod:`darcjax.env.adapters.gymnasium` (extra ``gymnasium``): one arena as a ``gymnasium.Env``, a batch as a
  ``gymnasium.vector.VectorEnv`` stepped by the jitted, vmapped :class:`~darcjax.env.NavEnv`, and the
  registered ids ``darcjax/<Arena>-v0``.
- :mod:`darcjax.env.adapters.brax` (extra ``brax``): one arena as a ``brax.envs.Env`` for Brax's trainers
  (``brax.training.agents.ppo.train``, ``sac.train``).

Both step the native env: observations, rewards, termination and truncation are its own.
"""

from __future__ import annotations

from typing import Any

from darcjax.config import EnvConfig, RewardConfig
from darcjax.env import NavEnv, make


def native_env(
    arena: str,
    env: EnvConfig | None,
    reward: RewardConfig | None,
    nav_env: NavEnv | None,
    overrides: dict[str, Any],
) -> NavEnv:
    """The :class:`NavEnv` an adapter wraps: ``nav_env`` as built, or ``make(arena, env, reward,
    **overrides)``. ValueError when both ways are given."""
    if nav_env is not None:
        if env is not None or reward is not None or overrides:
            raise ValueError("pass either nav_env or arena with env / reward / field overrides, not both")
        return nav_env
    return make(arena, env, reward, **overrides)
