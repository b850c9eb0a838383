"""darcjax arenas in other ecosystems' interfaces, each behind an optional extra:

- :mod:`darcjax.env.adapters.gymnasium` (extra ``gymnasium``): one arena as a ``gymnasium.Env``, a batch as a
  ``gymnasium.vector.VectorEnv`` stepped by the jitted, vmapped :class:`~darcjax.env.NavEnv`, and the
  registered ids ``darcjax/<Arena>-v0``.
- :mod:`darcjax.env.adapters.brax` (extra ``brax``): one arena as a ``brax.envs.Env`` for Brax's trainers
  (``brax.training.agents.ppo.train``, ``sac.train``).

Both step the native env: observations, rewards, termination and truncation are its own.
"""
