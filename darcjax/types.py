"""The data the packages hand each other: one environment step as stored and learned from.

:class:`Transition` is what the trainer writes into the pools, the agents update on, and the expert records
as demonstrations; it lives here, apart from any of them, so that the expert (:mod:`darcjax.planner`,
:mod:`darcjax.demonstrations`) does not import the learner's pool module. ``darcjax.algo.Transition`` and
``darcjax.algo.pools.Transition`` are this class.
"""

from __future__ import annotations

import jax
from flax import struct


@struct.dataclass
class Transition:
    """One environment step (leading axes are batch axes): obs (..., obs_size), action (..., action_size),
    reward (...,) float32, next_obs (..., obs_size) (the observation before any auto-reset),
    terminal (...,) bool (goal or collision: no bootstrap), truncated (...,) bool (step limit: bootstraps)."""

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminal: jax.Array
    truncated: jax.Array
