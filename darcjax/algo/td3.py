"""TD3 (Fujimoto et al., 2018): twin critics, clipped double-Q target with target smoothing, delayed actor.

The step counter in the state makes the delay jittable: update number n (1-based) steps the actor and
soft-updates all targets when n % policy_delay == 0, as the reference code does (first actor step on the
second update with policy_delay = 2).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from darcjax.algo import common
from darcjax.algo.common import Agent, AgentState, Metrics, Networks
from darcjax.config import AgentConfig
from darcjax.types import Transition

MINIBATCHES = 1


def make(cfg: AgentConfig, obs_size: int, action_size: int, axis_name: str | None = None) -> Agent:
    """TD3 agent; ``minibatches == 1``; the actor is trained on critic 1, as in the reference code."""
    nets = Networks.build(cfg, obs_size, action_size)
    actor_opt, critic_opt = common.optimisers(cfg)

    def init(key: jax.Array) -> AgentState:
        return common.init_state(nets, cfg, key, n_actors=1, n_critics=2)

    def update_with_noise(
        state: AgentState, batch: Transition, noise: jax.Array
    ) -> tuple[AgentState, Metrics, dict]:
        """noise: (1, batch_size, action_size). ``critic_loss`` is the mean of the two critics' MSEs;
        ``actor_loss`` is -mean Q_1(s, pi(s)) (plus the action penalty), evaluated (not stepped) on updates
        without an actor step."""
        common.check_batch(batch, MINIBATCHES)
        mb = common.minibatch(batch, 0)
        step = state.step + 1
        a_next = common.smoothed_target_action(nets, state.target_actors[0], mb.next_obs, noise[0])
        v = jnp.minimum(*(nets.q(c, mb.next_obs, a_next) for c in state.target_critics))
        y = common.td_target(mb, cfg.gamma, v)

        def critic_loss(params: common.Params) -> tuple[jax.Array, jax.Array]:
            q = nets.q(params, mb.obs, mb.action)
            return jnp.mean((q - y) ** 2), q

        # The reference code sums both MSEs under one Adam; Adam is elementwise, so separate states are
        # the same.
        critics, c_opts, c_losses, c_grads, qs = zip(
            *(
                common.gradient_step(critic_opt, p, o, critic_loss, axis_name)
                for p, o in zip(state.critics, state.critic_opt, strict=True)
            ),
            strict=True,
        )
        state = state.replace(critics=tuple(critics), critic_opt=tuple(c_opts), step=step)
        actor_loss = common.actor_loss_fn(nets, state.critics[0], mb.obs, cfg.action_penalty)

        def delayed(state: AgentState) -> tuple[AgentState, jax.Array, common.Params]:
            actor, a_opt, a_loss, a_grads, _ = common.gradient_step(
                actor_opt, state.actors[0], state.actor_opt[0], actor_loss, axis_name
            )
            state = state.replace(
                actors=(actor,),
                actor_opt=(a_opt,),
                target_actors=(common.soft_update(state.target_actors[0], actor, cfg.tau),),
                target_critics=tuple(
                    common.soft_update(t, c, cfg.tau)
                    for t, c in zip(state.target_critics, state.critics, strict=True)
                ),
            )
            return state, a_loss, a_grads

        def skip(state: AgentState) -> tuple[AgentState, jax.Array, common.Params]:
            a_loss = actor_loss(state.actors[0])[0]
            if axis_name is not None:  # as the stepping branch's: the whole batch's loss
                a_loss = jax.lax.pmean(a_loss, axis_name)
            return state, a_loss, jax.tree.map(jnp.zeros_like, state.actors[0])

        state, a_loss, a_grads = jax.lax.cond(step % cfg.policy_delay == 0, delayed, skip, state)
        metrics = {
            "critic_loss": 0.5 * (c_losses[0] + c_losses[1]),
            "actor_loss": a_loss,
            "q_value": 0.5 * (jnp.mean(qs[0]) + jnp.mean(qs[1])),
            "critic_disagreement": jnp.mean(jnp.abs(qs[0] - qs[1])),
        }
        trace = common.update_trace(y, c_losses, a_loss, c_grads, a_grads)
        trace["actor_stepped"] = step % cfg.policy_delay == 0
        return state, metrics, trace

    def sample_noise(key: jax.Array, batch: Transition) -> jax.Array:
        return common.smoothing_noise(key, batch.action.shape, cfg)

    return common.finish_agent(nets, cfg, init, (0,), update_with_noise, MINIBATCHES, sample_noise, axis_name)
