"""DARC: double actors, regularised critics (algorithm.md section 3; Lyu et al., AAAI 2022).

One update is the cross update of both pairs: (critic 1, actor 1) on minibatch 0, soft update of pair 1's
targets, then (critic 2, actor 2) on minibatch 1 with targets as they are after pair 1's soft update, soft
update of pair 2's targets. No policy delay.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from darcjax.algo import common
from darcjax.algo.common import Agent, AgentState, Metrics, Networks
from darcjax.config import AgentConfig
from darcjax.types import Transition

MINIBATCHES = 2


def soft_value(
    nets: Networks, state: AgentState, next_obs: jax.Array, eps: jax.Array, nu: float
) -> jax.Array:
    """V(s') = nu * min(m_1, m_2) + (1 - nu) * max(m_1, m_2), m_i = min_k Q'_k(s', a'_i).

    a'_i = clip(pi'_i(s') + eps, -1, 1) with the SAME eps (batch, action_size) for both target actors.
    """
    # Both target actors in one batched pass, then both target critics on both actions in another: two
    # programs of batched matrix products instead of six of plain ones (fewer kernels, a smaller program).
    actors, critics = _stacked(state.target_actors), _stacked(state.target_critics)
    a = jax.vmap(lambda p: common.smoothed_target_action(nets, p, next_obs, eps))(actors)
    # q[k, i] = Q'_k(s', a'_i); the critics' state layer sees s' alone, so vmap computes it once per critic.
    q = jax.vmap(lambda c: jax.vmap(lambda ai: nets.q(c, next_obs, ai))(a))(critics)
    m = jnp.min(q, axis=0)
    return nu * jnp.min(m, axis=0) + (1.0 - nu) * jnp.max(m, axis=0)


def _stacked(params: tuple) -> common.Params:
    """The networks of a tuple as one pytree with a leading axis of their count."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *params)


def make(cfg: AgentConfig, obs_size: int, action_size: int, axis_name: str | None = None) -> Agent:
    """DARC agent; ``minibatches == 2``."""
    nets = Networks.build(cfg, obs_size, action_size)
    actor_opt, critic_opt = common.optimisers(cfg)

    def init(key: jax.Array) -> AgentState:
        return common.init_state(nets, cfg, key, n_actors=2, n_critics=2)

    def half(state: AgentState, mb: Transition, eps: jax.Array, i: int) -> tuple[AgentState, Metrics, dict]:
        j = 1 - i
        y = common.td_target(mb, cfg.gamma, soft_value(nets, state, mb.next_obs, eps, cfg.q_weight))
        # Q_j enters the regulariser with its current params; only Q_i's params are differentiated.
        q_j = nets.q(state.critics[j], mb.obs, mb.action)

        def critic_loss(params: common.Params) -> tuple[jax.Array, jax.Array]:
            q_i = nets.q(params, mb.obs, mb.action)
            loss = jnp.mean((q_i - y) ** 2) + cfg.critic_regularization * jnp.mean((q_i - q_j) ** 2)
            return loss, q_i

        critic, c_opt, c_loss, c_grads, q_i = common.gradient_step(
            critic_opt, state.critics[i], state.critic_opt[i], critic_loss, axis_name
        )
        # Actor i follows the critic it was just paired with, after that critic's step.
        actor, a_opt, a_loss, a_grads, _ = common.gradient_step(
            actor_opt,
            state.actors[i],
            state.actor_opt[i],
            common.actor_loss_fn(nets, critic, mb.obs, cfg.action_penalty),
            axis_name,
        )
        state = state.replace(
            actors=common.replace_at(state.actors, i, actor),
            critics=common.replace_at(state.critics, i, critic),
            actor_opt=common.replace_at(state.actor_opt, i, a_opt),
            critic_opt=common.replace_at(state.critic_opt, i, c_opt),
            target_actors=common.replace_at(
                state.target_actors, i, common.soft_update(state.target_actors[i], actor, cfg.tau)
            ),
            target_critics=common.replace_at(
                state.target_critics, i, common.soft_update(state.target_critics[i], critic, cfg.tau)
            ),
        )
        metrics = {
            "critic_loss": c_loss,
            "actor_loss": a_loss,
            "q_value": jnp.mean(q_i),
            "critic_disagreement": jnp.mean(jnp.abs(q_i - q_j)),
        }
        trace = common.update_trace(y, c_loss, a_loss, c_grads, a_grads)
        return state, metrics, trace

    def update_with_noise(
        state: AgentState, batch: Transition, noise: jax.Array
    ) -> tuple[AgentState, Metrics, dict]:
        """Cross update. noise: (2, batch_size, action_size), row i smooths the target of half i.

        Metrics are means over the two halves, each measured on its own minibatch before its critic's step
        (``critic_disagreement`` = mean |Q_1(s,a) - Q_2(s,a)|).
        """
        return common.two_halves(half, state, batch, noise)

    def sample_noise(key: jax.Array, batch: Transition) -> jax.Array:
        return common.smoothing_noise(key, batch.action.shape, cfg)

    return common.finish_agent(
        nets, cfg, init, (0, 1), update_with_noise, MINIBATCHES, sample_noise, axis_name
    )
