"""Learning: the agents (DARC and its baselines) and the dual replay pools.

``make_agent(cfg.agent_config(), obs_size, action_size)`` is the only place that looks at ``agent.algo``.
"""

from __future__ import annotations

from darcjax.algo import da_ddpg, darc, ddpg, pools, td3
from darcjax.algo.common import Agent, AgentState
from darcjax.algo.pools import PoolState
from darcjax.config import AgentConfig
from darcjax.types import Transition


def _ppo(agent: AgentConfig, obs_size: int, action_size: int, axis_name: str | None = None) -> Agent:
    # Brax's PPO trains itself (darcjax.ppo_train); this acting agent never updates, so it needs no axis.
    from darcjax.algo import ppo  # brax is an optional extra: imported only for a PPO run

    return ppo.make(agent, obs_size, action_size)


_MAKERS = {"darc": darc.make, "td3": td3.make, "ddpg": ddpg.make, "da_ddpg": da_ddpg.make, "ppo": _ppo}


def make_agent(agent: AgentConfig, obs_size: int, action_size: int, axis_name: str | None = None) -> Agent:
    """The agent named by ``agent.algo``; see :class:`Agent` for its functions. With ``axis_name`` its
    ``update`` averages gradients, losses and metrics over that (data-parallel) axis, so it must run inside
    ``shard_map`` or a ``vmap`` naming the axis (see :func:`darcjax.algo.common.gradient_step`)."""
    try:
        maker = _MAKERS[agent.algo]
    except KeyError:
        raise ValueError(f"agent.algo {agent.algo!r} unknown; allowed: {', '.join(_MAKERS)}") from None
    return maker(agent, obs_size, action_size, axis_name)


__all__ = ["Agent", "AgentState", "PoolState", "Transition", "make_agent", "pools"]
