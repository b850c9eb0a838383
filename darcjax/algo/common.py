"""What the four agents share: the state pytree, the ``Agent`` record, networks, noise, soft updates, acting.

Every agent keeps the same :class:`AgentState` layout (tuples of parameter pytrees, one entry per actor or
critic), so the training loop, checkpoints and ``vmap`` over seeds never depend on the algorithm.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import jax
import jax.numpy as jnp
import optax
from flax import struct

from darcjax.algo.networks import Actor, Critic
from darcjax.config import AgentConfig
from darcjax.types import Transition

Params = Any  # a flax parameter pytree {"params": {...}}
Metrics = dict[str, jax.Array]


@struct.dataclass
class AgentState:
    """Learner state; every field is a tuple with one entry per network of that kind.

    DARC: 2 actors, 2 critics; TD3: 1 actor, 2 critics; DDPG: 1 and 1; DA-DDPG: 2 actors, 1 critic.
    """

    actors: tuple[Params, ...]
    critics: tuple[Params, ...]
    target_actors: tuple[Params, ...]
    target_critics: tuple[Params, ...]
    actor_opt: tuple[optax.OptState, ...]
    """One Adam state per actor (lr ``agent.actor_lr``)."""
    critic_opt: tuple[optax.OptState, ...]
    """One Adam state per critic (lr ``agent.critic_lr``)."""
    step: jax.Array
    """int32 (): updates done so far (TD3's policy delay reads it)."""


class ActFn(Protocol):
    """An agent's acting rule: (state, obs (..., obs_size), key, explore, noise) -> action (..., action_size)
    in [-1, 1]. ``noise``: per-row exploration standard deviations (off-policy agents; None: the config's)."""

    def __call__(
        self,
        state: Any,
        obs: jax.Array,
        key: jax.Array,
        explore: bool | jax.Array = False,
        noise: jax.Array | None = None,
    ) -> jax.Array: ...


@dataclass(frozen=True)
class Agent:
    """An algorithm as pure functions; see docs/design.md for the contract.

    ``batch`` arguments are :class:`Transition` with leading axes ``(minibatches, batch_size)``.
    ``noise`` is the target-smoothing noise, shape ``(minibatches, batch_size, action_size)``:
    ``update(s, b, k) == update_with_noise(s, b, sample_noise(k, b))[:2]``; the third output of
    ``update_with_noise`` (``trace``: targets ``y``, losses and gradients) exists for tests and debugging and
    costs nothing under ``jit`` when dropped.
    """

    init: Callable[[jax.Array], AgentState]
    act: ActFn
    """``act(state, obs, key, explore=False, noise=None)`` (:func:`make_act` for the off-policy agents; PPO's
    explores with its own policy's spread and refuses a ``noise``)."""
    update: Callable[[AgentState, Transition, jax.Array], tuple[AgentState, Metrics]]
    minibatches: int
    sample_noise: Callable[[jax.Array, Transition], jax.Array]
    update_with_noise: Callable[[AgentState, Transition, jax.Array], tuple[AgentState, Metrics, dict]]
    networks: Networks
    judges: tuple[int, ...]
    """The critic that scores each actor's action in the acting rule (see :func:`make_act`)."""


@dataclass(frozen=True)
class Networks:
    """The actor and critic modules of one agent, with shape-aware init and apply helpers."""

    actor: Actor
    critic: Critic
    obs_size: int
    action_size: int

    @classmethod
    def build(cls, cfg: AgentConfig, obs_size: int, action_size: int) -> Networks:
        return cls(
            actor=Actor(tuple(cfg.actor_hidden), action_size, cfg.activation, cfg.compute_dtype),
            critic=Critic(tuple(cfg.critic_hidden), cfg.activation, cfg.compute_dtype),
            obs_size=obs_size,
            action_size=action_size,
        )

    def init_actor(self, key: jax.Array) -> Params:
        return self.actor.init(key, jnp.zeros((1, self.obs_size)))

    def init_critic(self, key: jax.Array) -> Params:
        return self.critic.init(key, jnp.zeros((1, self.obs_size)), jnp.zeros((1, self.action_size)))

    def pi(self, params: Params, obs: jax.Array) -> jax.Array:
        """(..., obs_size) -> (..., action_size)."""
        return self.actor.apply(params, obs)

    def q(self, params: Params, obs: jax.Array, action: jax.Array) -> jax.Array:
        """(..., obs_size), (..., action_size) -> (...,)."""
        return self.critic.apply(params, obs, action)


def optimisers(cfg: AgentConfig) -> tuple[optax.GradientTransformation, optax.GradientTransformation]:
    """(actor, critic) Adam optimisers; each network gets its own state of the matching one. With
    ``cfg.lr_decay_updates`` > 0 the step size follows a linear schedule (its state then counts the steps)."""

    if cfg.lr_decay_updates == "run":
        raise ValueError(
            "agent.lr_decay_updates 'run' needs the run's length: build the agent from "
            "Config.agent_config(), which counts it"
        )

    def rate(lr: float) -> float | optax.Schedule:
        if cfg.lr_decay_updates == 0:
            return lr  # a float keeps the optimiser state of runs saved before the schedule existed
        return optax.linear_schedule(lr, lr * cfg.lr_final_fraction, cfg.lr_decay_updates)

    return optax.adam(rate(cfg.actor_lr)), optax.adam(rate(cfg.critic_lr))


def init_state(nets: Networks, cfg: AgentConfig, key: jax.Array, n_actors: int, n_critics: int) -> AgentState:
    """Fresh online networks, targets equal to them, fresh Adam states, step 0."""
    actor_opt, critic_opt = optimisers(cfg)
    keys = jax.random.split(key, n_actors + n_critics)
    actors = tuple(nets.init_actor(k) for k in keys[:n_actors])
    critics = tuple(nets.init_critic(k) for k in keys[n_actors:])
    return AgentState(
        actors=actors,
        critics=critics,
        target_actors=jax.tree.map(jnp.copy, actors),
        target_critics=jax.tree.map(jnp.copy, critics),
        actor_opt=tuple(actor_opt.init(p) for p in actors),
        critic_opt=tuple(critic_opt.init(p) for p in critics),
        step=jnp.zeros((), jnp.int32),
    )


def replace_at(items: tuple, i: int, value: Any) -> tuple:
    """``items`` with entry ``i`` replaced (states hold tuples, indices are static)."""
    return items[:i] + (value,) + items[i + 1 :]


def minibatch(batch: Transition, i: int) -> Transition:
    """Minibatch ``i`` of a ``(minibatches, batch_size)`` batch."""
    return jax.tree.map(lambda x: x[i], batch)


def soft_update(target: Params, online: Params, tau: float) -> Params:
    """Polyak averaging: target <- tau * online + (1 - tau) * target."""
    return jax.tree.map(lambda t, o: tau * o + (1.0 - tau) * t, target, online)


def smoothing_noise(key: jax.Array, shape: Sequence[int], cfg: AgentConfig) -> jax.Array:
    """Target-policy smoothing noise clip(N(0, target_noise), -target_noise_clip, target_noise_clip)."""
    eps = cfg.target_noise * jax.random.normal(key, tuple(shape))
    return jnp.clip(eps, -cfg.target_noise_clip, cfg.target_noise_clip)


def smoothed_target_action(nets: Networks, params: Params, next_obs: jax.Array, eps: jax.Array) -> jax.Array:
    """a' = clip(pi'(s') + eps, -1, 1)."""
    return jnp.clip(nets.pi(params, next_obs) + eps, -1.0, 1.0)


def td_target(batch: Transition, gamma: float, value: jax.Array) -> jax.Array:
    """y = r + gamma * (1 - terminal) * V(s'), no gradient. Truncation is not terminal: it bootstraps."""
    y = batch.reward + gamma * (1.0 - batch.terminal.astype(value.dtype)) * value
    return jax.lax.stop_gradient(y)


def gradient_step(
    opt: optax.GradientTransformation,
    params: Params,
    opt_state: optax.OptState,
    loss_fn: Callable[[Params], tuple[jax.Array, Any]],
    axis_name: str | None = None,
) -> tuple[Params, optax.OptState, jax.Array, Params, Any]:
    """One optimiser step on ``loss_fn(params) -> (loss, aux)``; returns params, opt state, loss, grads,
    aux.

    With ``axis_name`` (data-parallel training, inside ``shard_map`` or a named ``vmap``) the loss and the
    gradients are averaged over that axis before the step: every shard's loss is a mean over its equal share
    of the batch, so these are the loss and gradients of the whole batch, and every shard takes the same
    step. ``aux`` stays the shard's own.
    """
    (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(params)
    if axis_name is not None:
        loss, grads = jax.lax.pmean((loss, grads), axis_name)
    updates, opt_state = opt.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state, loss, grads, aux


def update_trace(
    y: jax.Array, critic_loss: Any, actor_loss: Any, critic_grads: Any, actor_grads: Any
) -> dict:
    """The ``trace`` an update returns beside its metrics (targets, losses, gradients; for tests)."""
    return {
        "y": y,
        "critic_loss": critic_loss,
        "actor_loss": actor_loss,
        "critic_grads": critic_grads,
        "actor_grads": actor_grads,
    }


def two_halves(
    half: Callable[[AgentState, Transition, jax.Array, int], tuple[AgentState, Metrics, dict]],
    state: AgentState,
    batch: Transition,
    noise: jax.Array,
) -> tuple[AgentState, Metrics, dict]:
    """The cross update of the two-actor agents: ``half`` i on minibatch i with noise row i, pair 0 then
    pair 1 (pair 1 sees pair 0's updated state); metrics are the halves' means, the trace their pairs, and
    the update counter moves by one."""
    check_batch(batch, 2)
    state, m1, t1 = half(state, minibatch(batch, 0), noise[0], 0)
    state, m2, t2 = half(state, minibatch(batch, 1), noise[1], 1)
    metrics = {k: 0.5 * (m1[k] + m2[k]) for k in m1}
    trace = {k: (t1[k], t2[k]) for k in t1}
    return state.replace(step=state.step + 1), metrics, trace


def actor_loss_fn(
    nets: Networks, critic_params: Params, obs: jax.Array, action_penalty: float = 0.0
) -> Callable[[Params], tuple]:
    """Deterministic policy gradient loss -mean(Q(s, pi(s))) [+ ``action_penalty`` * mean(|pi(s)|^2)] as a
    function of the actor's params; ``obs`` (batch, obs_size)."""

    def loss(actor_params: Params) -> tuple[jax.Array, None]:
        action = nets.pi(actor_params, obs)
        value = -jnp.mean(nets.q(critic_params, obs, action))
        if action_penalty == 0.0:  # the paper's loss, exactly as before the field existed
            return value, None
        return value + action_penalty * jnp.mean(jnp.sum(action**2, axis=-1)), None

    return loss


def make_act(nets: Networks, cfg: AgentConfig, judges: tuple[int, ...]) -> ActFn:
    """Acting rule shared by all agents.

    Actor ``i`` proposes a_i = pi_i(s) and critic ``judges[i]`` scores it; the highest score wins, ties go to
    the lower index (DARC: a_1 if Q_1(s, a_1) >= Q_2(s, a_2)). One actor: its action. ``explore`` adds
    N(0, sigma) and clips to [-1, 1], sigma = ``noise`` (an array broadcast against the action, e.g. one per
    environment from :func:`exploration_scales`) or, when None, ``exploration_noise``; a Python bool is
    resolved at trace time, a traced bool works too (both branches are then computed). ``obs`` may have any
    leading axes: (..., obs_size).
    """

    def act(
        state: AgentState,
        obs: jax.Array,
        key: jax.Array,
        explore: bool = False,
        noise: jax.Array | None = None,
    ) -> jax.Array:
        actions = [nets.pi(p, obs) for p in state.actors]
        action = actions[0]
        if len(actions) > 1:
            best = nets.q(state.critics[judges[0]], obs, actions[0])
            for i in range(1, len(actions)):
                score = nets.q(state.critics[judges[i]], obs, actions[i])
                better = score > best
                action = jnp.where(better[..., None], actions[i], action)
                best = jnp.where(better, score, best)
        if isinstance(explore, bool) and not explore:
            return action
        sigma = cfg.exploration_noise if noise is None else noise
        noisy = jnp.clip(action + sigma * jax.random.normal(key, action.shape), -1.0, 1.0)
        return noisy if isinstance(explore, bool) else jnp.where(explore, noisy, action)

    return act


def exploration_scales(cfg: AgentConfig, index: jax.Array, count: int) -> jax.Array | None:
    """Per-environment exploration noise (``agent.exploration_noise_max``): environment ``index`` (int array,
    0 .. count - 1) of ``count`` explores with a standard deviation spread evenly from ``exploration_noise``
    (index 0) to ``exploration_noise_max`` (the last); shape ``index.shape + (1,)``, to broadcast against the
    action. None when the field is off: every environment uses ``exploration_noise``."""
    if cfg.exploration_noise_max is None:
        return None
    lo, hi = cfg.exploration_noise, cfg.exploration_noise_max
    frac = index.astype(jnp.float32) / max(count - 1, 1)
    return (lo + (hi - lo) * frac)[..., None]


def finish_agent(
    nets: Networks,
    cfg: AgentConfig,
    init: Callable[[jax.Array], AgentState],
    judges: tuple[int, ...],
    update_with_noise: Callable,
    minibatches: int,
    sample_noise: Callable[[jax.Array, Transition], jax.Array],
    axis_name: str | None = None,
) -> Agent:
    """Assemble an :class:`Agent`: the acting rule from ``judges`` (:func:`make_act`), ``update`` from
    ``update_with_noise`` and ``sample_noise``.

    ``axis_name``: the data-parallel axis the agent's ``gradient_step`` calls average over (None: one
    device); the metrics, each a mean over the shard's equal share of the batch, are averaged over it too,
    so they are the whole batch's."""
    if axis_name is not None:
        local = update_with_noise

        def update_with_noise(
            state: AgentState, batch: Transition, noise: jax.Array
        ) -> tuple[AgentState, Metrics, dict]:
            state, metrics, trace = local(state, batch, noise)
            return state, jax.lax.pmean(metrics, axis_name), trace

    def update(state: AgentState, batch: Transition, key: jax.Array) -> tuple[AgentState, Metrics]:
        state, metrics, _ = update_with_noise(state, batch, sample_noise(key, batch))
        return state, metrics

    return Agent(
        init=init,
        act=make_act(nets, cfg, judges),
        update=update,
        minibatches=minibatches,
        sample_noise=sample_noise,
        update_with_noise=update_with_noise,
        networks=nets,
        judges=judges,
    )


def check_batch(batch: Transition, minibatches: int) -> None:
    """Shape check at trace time: the batch must have leading axes (minibatches, batch_size)."""
    if batch.reward.ndim != 2 or batch.reward.shape[0] != minibatches:
        raise ValueError(
            f"batch must have leading axes (minibatches={minibatches}, batch_size); "
            f"got reward shape {batch.reward.shape}"
        )
