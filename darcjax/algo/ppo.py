"""``agent.algo: ppo``: Brax's PPO networks (``brax.training.agents.ppo``) as a darcjax :class:`Agent` that acts.

Brax trains them (:mod:`darcjax.ppo_train`); darcjax needs only to act with them, so that the run's greedy
evaluations, ``python -m darcjax.evaluate`` and the checkpoints treat PPO as any other algorithm. The state is
Brax's parameter tuple ``(normalizer_params, policy_params, value_params)``: observations normalised by
running statistics (always on), a policy MLP of ``agent.actor_hidden`` with ``agent.activation`` giving a
tanh-squashed Gaussian over the two actions, a value MLP of ``agent.critic_hidden``. ``act(..., explore=False)``
is the distribution's mode, tanh of the mean; ``explore=True`` samples it. ``update`` is Brax's, not here.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp

from darcjax.algo.common import Agent
from darcjax.algo.networks import ACTIVATIONS
from darcjax.config import AgentConfig

try:
    from brax.training.acme import running_statistics, specs
    from brax.training.agents.ppo import networks as ppo_networks
except ImportError as e:  # pragma: no cover - the extra is missing
    raise ImportError(f"agent.algo ppo needs the brax extra: pip install 'darcjax[brax]' ({e})") from None


def network_factory(agent: AgentConfig) -> Any:
    """Brax ``network_factory`` of ``agent``'s sizes and activation (``ppo.train(network_factory=...)``)."""
    return functools.partial(
        ppo_networks.make_ppo_networks,
        policy_hidden_layer_sizes=tuple(agent.actor_hidden),
        value_hidden_layer_sizes=tuple(agent.critic_hidden),
        activation=ACTIVATIONS[agent.activation],
    )


def make_networks(agent: AgentConfig, obs_size: int, action_size: int) -> Any:
    """The ``PPONetworks`` ``ppo.train`` builds from :func:`network_factory` with observation normalisation."""
    return network_factory(agent)(
        (obs_size,), action_size, preprocess_observations_fn=running_statistics.normalize
    )


def init_params(networks: Any, key: jax.Array, obs_size: int) -> tuple[Any, Any, Any]:
    """``(normalizer_params, policy_params, value_params)`` shaped as ``ppo.train`` returns them."""
    k_policy, k_value = jax.random.split(key)
    normalizer = running_statistics.init_state(specs.Array((obs_size,), jnp.dtype("float32")))
    return normalizer, networks.policy_network.init(k_policy), networks.value_network.init(k_value)


def make(agent: AgentConfig, obs_size: int, action_size: int) -> Agent:
    nets = make_networks(agent, obs_size, action_size)
    make_policy = ppo_networks.make_inference_fn(nets)

    def init(key: jax.Array) -> tuple[Any, Any, Any]:
        return init_params(nets, key, obs_size)

    def act(
        state: Any, obs: jax.Array, key: jax.Array, explore: bool = False, noise: jax.Array | None = None
    ) -> jax.Array:
        # explore must be a Python bool here (it picks Brax's deterministic policy at trace time).
        if noise is not None:
            raise ValueError("PPO explores with its policy's own spread; it takes no exploration noise")
        return make_policy(state, deterministic=not explore)(obs, key)[0]

    def brax_trains(*_: Any) -> Any:
        raise NotImplementedError("agent.algo ppo is trained by Brax's ppo.train (darcjax.ppo_train)")

    return Agent(
        init=init,
        act=act,
        update=brax_trains,
        minibatches=0,
        sample_noise=brax_trains,
        update_with_noise=brax_trains,
        networks=None,
        judges=(),
    )
