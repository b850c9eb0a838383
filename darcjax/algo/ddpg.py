"""DDPG (Lillicrap 2016): one actor, one critic and target copies; y = r + gamma (1 - d) Q'(s', pi'(s'))."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from darcjax.algo import common
from darcjax.algo.common import Agent, AgentState, Metrics, Networks
from darcjax.config import AgentConfig
from darcjax.types import Transition

MINIBATCHES = 1


def make(cfg: AgentConfig, obs_size: int, action_size: int, axis_name: str | None = None) -> Agent:
    """DDPG agent; ``minibatches == 1``; no target smoothing (``noise`` is accepted and ignored)."""
    nets = Networks.build(cfg, obs_size, action_size)
    actor_opt, critic_opt = common.optimisers(cfg)

    def init(key: jax.Array) -> AgentState:
        return common.init_state(nets, cfg, key, n_actors=1, n_critics=1)

    def update_with_noise(
        state: AgentState, batch: Transition, noise: jax.Array
    ) -> tuple[AgentState, Metrics, dict]:
        """Critic step, actor step on the updated critic, soft update of both targets.
        ``critic_disagreement`` is 0 (one critic)."""
        del noise
        common.check_batch(batch, MINIBATCHES)
        mb = common.minibatch(batch, 0)
        a_next = nets.pi(state.target_actors[0], mb.next_obs)
        y = common.td_target(mb, cfg.gamma, nets.q(state.target_critics[0], mb.next_obs, a_next))

        def critic_loss(params: common.Params) -> tuple[jax.Array, jax.Array]:
            q = nets.q(params, mb.obs, mb.action)
            return jnp.mean((q - y) ** 2), q

        critic, c_opt, c_loss, c_grads, q = common.gradient_step(
            critic_opt, state.critics[0], state.critic_opt[0], critic_loss, axis_name
        )
        actor, a_opt, a_loss, a_grads, _ = common.gradient_step(
            actor_opt,
            state.actors[0],
            state.actor_opt[0],
            common.actor_loss_fn(nets, critic, mb.obs, cfg.action_penalty),
            axis_name,
        )
        state = state.replace(
            actors=(actor,),
            critics=(critic,),
            actor_opt=(a_opt,),
            critic_opt=(c_opt,),
            target_actors=(common.soft_update(state.target_actors[0], actor, cfg.tau),),
            target_critics=(common.soft_update(state.target_critics[0], critic, cfg.tau),),
            step=state.step + 1,
        )
        metrics = {
            "critic_loss": c_loss,
            "actor_loss": a_loss,
            "q_value": jnp.mean(q),
            "critic_disagreement": jnp.zeros((), q.dtype),
        }
        trace = common.update_trace(y, c_loss, a_loss, c_grads, a_grads)
        return state, metrics, trace

    def sample_noise(key: jax.Array, batch: Transition) -> jax.Array:
        return jnp.zeros(batch.action.shape, batch.action.dtype)

    return common.finish_agent(nets, cfg, init, (0,), update_with_noise, MINIBATCHES, sample_noise, axis_name)
