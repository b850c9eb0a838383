"""DA-DDPG: double actors sharing one critic (the paper's baseline).

Half i of an update uses minibatch i: the critic steps on y = r + gamma (1 - d) min_k Q'(s', a'_k),
a'_k = clip(pi'_k(s') + eps, -1, 1) with one eps shared by both target actors; then actor i steps on the
updated critic; then the critic's target and actor i's target are soft-updated.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from darcjax.algo import common
from darcjax.algo.common import Agent, AgentState, Metrics, Networks
from darcjax.config import AgentConfig
from darcjax.types import Transition

MINIBATCHES = 2


def make(cfg: AgentConfig, obs_size: int, action_size: int, axis_name: str | None = None) -> Agent:
    """DA-DDPG agent; ``minibatches == 2``; acts with the actor whose action the critic values more."""
    nets = Networks.build(cfg, obs_size, action_size)
    actor_opt, critic_opt = common.optimisers(cfg)

    def init(key: jax.Array) -> AgentState:
        return common.init_state(nets, cfg, key, n_actors=2, n_critics=1)

    def half(state: AgentState, mb: Transition, eps: jax.Array, i: int) -> tuple[AgentState, Metrics, dict]:
        target_q = [
            nets.q(
                state.target_critics[0], mb.next_obs, common.smoothed_target_action(nets, a, mb.next_obs, eps)
            )
            for a in state.target_actors
        ]
        y = common.td_target(mb, cfg.gamma, jnp.minimum(*target_q))

        def critic_loss(params: common.Params) -> tuple[jax.Array, jax.Array]:
            q = nets.q(params, mb.obs, mb.action)
            return jnp.mean((q - y) ** 2), q

        critic, c_opt, c_loss, c_grads, q = common.gradient_step(
            critic_opt, state.critics[0], state.critic_opt[0], critic_loss, axis_name
        )
        actor, a_opt, a_loss, a_grads, _ = common.gradient_step(
            actor_opt,
            state.actors[i],
            state.actor_opt[i],
            common.actor_loss_fn(nets, critic, mb.obs, cfg.action_penalty),
            axis_name,
        )
        state = state.replace(
            actors=common.replace_at(state.actors, i, actor),
            critics=(critic,),
            actor_opt=common.replace_at(state.actor_opt, i, a_opt),
            critic_opt=(c_opt,),
            target_actors=common.replace_at(
                state.target_actors, i, common.soft_update(state.target_actors[i], actor, cfg.tau)
            ),
            target_critics=(common.soft_update(state.target_critics[0], critic, cfg.tau),),
        )
        metrics = {"critic_loss": c_loss, "actor_loss": a_loss, "q_value": jnp.mean(q)}
        trace = common.update_trace(y, c_loss, a_loss, c_grads, a_grads)
        return state, metrics, trace

    def update_with_noise(
        state: AgentState, batch: Transition, noise: jax.Array
    ) -> tuple[AgentState, Metrics, dict]:
        """noise: (2, batch_size, action_size). Metrics average the two halves;
        ``critic_disagreement`` is 0 (one critic)."""
        state, metrics, trace = common.two_halves(half, state, batch, noise)
        return state, {**metrics, "critic_disagreement": jnp.zeros_like(metrics["q_value"])}, trace

    def sample_noise(key: jax.Array, batch: Transition) -> jax.Array:
        return common.smoothing_noise(key, batch.action.shape, cfg)

    return common.finish_agent(
        nets, cfg, init, (0, 0), update_with_noise, MINIBATCHES, sample_noise, axis_name
    )
