"""The compiled training loop: warm-up, then chunks of act -> step -> store -> mix -> learn.

:func:`make_trainer` builds, from one :class:`~darcjax.config.Config`, a :class:`Trainer` of pure functions:

- ``init(key) -> TrainState``: agent, pools (with any demonstrations), environments;
- ``warmup(state) -> TrainState``: random actions into the pools, then the first re-partition;
- ``chunk(state, iteration) -> (TrainState, ChunkStats)``: ``train.chunk_iterations`` iterations as one
  ``lax.scan``; ``iteration`` (an unbatched int) is the global iteration the chunk starts at, so the
  every-K re-partition is a real branch even when seeds are vmapped;
- ``evaluate(agent_state, key, first) -> Outcomes``: greedy episodes on the evaluation arena (on a procedural
  bank, environment i starts on layout ``first + i``: rounds sweep the bank in order).

:func:`make_train` composes them into one function ``train(key) -> (TrainState, ChunkStats)`` compiling a
whole run (the PureJaxRL shape), used by tests and notebooks. ``python -m darcjax.train`` drives the same
pieces chunk by chunk so the host can log, evaluate and checkpoint between chunks.

Several seeds: ``jax.vmap`` over ``init``, ``warmup``, ``chunk`` (in_axes ``(0, None)``) and ``evaluate``.

Data-parallel (``train.data_parallel`` = D > 1, see :mod:`darcjax.parallel`): ``warmup`` and ``chunk`` run
their per-device program under ``jax.shard_map`` over D local devices: each device steps num_envs / D
environments, stores into its shard of the pools, samples batch_size / D rows of every minibatch from it,
and the agent's gradient steps average over the devices; the re-partition threshold is the global one. The
chunk's statistics are summed or averaged over the devices, so they read as a one-device run's. ``init``
returns the whole state (the environments start as a one-device run's do); ``Trainer.specs`` says which
leaves are sharded.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from darcjax import env as envlib
from darcjax import parallel
from darcjax.algo import Transition, common, make_agent, pools
from darcjax.config import Config
from darcjax.evaluation import (  # noqa: F401 - the evaluation env's names, importable from here as before
    PERTURBATIONS,
    RANDOMISATION,
    Evaluator,
    Outcomes,
    evaluation_env_fields,
    make_eval_env,
    make_evaluator,
)


@struct.dataclass
class TrainState:
    """Everything a run needs to continue: with the config, a checkpoint of this resumes a run exactly."""

    agent: Any
    pools: Any
    """PoolState; data-parallel: every leaf with a leading shard axis D (each shard capacity / D rows)."""
    env: Any
    """EnvState with a leading (num_envs,) axis."""
    key: jax.Array
    """PRNG key (2,); data-parallel: one per device, (D, 2)."""
    env_steps: jax.Array
    """int32, environment steps taken so far over all environments (warm-up included)."""


@struct.dataclass
class ChunkStats:
    """Sums and means over one chunk; episode sums count training episodes that ended inside the chunk."""

    episodes: jax.Array
    successes: jax.Array
    collisions: jax.Array
    timeouts: jax.Array
    return_sum: jax.Array
    length_sum: jax.Array
    reward_mean: jax.Array
    """Mean per-step reward over all environments and iterations."""
    reward_terms: dict
    """Mean per-step value of each reward term."""
    action_saturation: jax.Array
    """Share of action components with |a| > 0.99 (a saturated tanh actor)."""
    critic_loss: jax.Array
    actor_loss: jax.Array
    q_value: jax.Array
    critic_disagreement: jax.Array
    excellent_fraction: jax.Array
    """Excellent pool size / ordinary pool size at the chunk's end."""
    threshold: jax.Array


@dataclass(frozen=True)
class Trainer:
    config: Config
    env: Any
    eval_env: Any
    agent: Any
    init: Callable[[jax.Array], TrainState]
    warmup: Callable[[TrainState], TrainState]
    chunk: Callable[[TrainState, Any], tuple[TrainState, ChunkStats]]
    evaluate: Callable[[Any, jax.Array], Outcomes]
    warmup_iterations: int
    steps_per_chunk: int
    mesh: Any = None
    """Data-parallel: the ``jax.sharding.Mesh`` of ``train.data_parallel`` devices; None on one device."""
    specs: Any = None
    """Data-parallel: a :class:`TrainState` of ``PartitionSpec`` (replicated agent and counter; sharded
    environments, pools and keys), a prefix of the state's pytree; None on one device."""


def make_trainer(
    config: Config,
    demonstrations: Transition | None = None,
    eval_perturb: Mapping[str, object] | None = None,
) -> Trainer:
    """Build the pure pieces of a run from ``config`` (see the module docstring). The evaluation env is the
    training env without noise, jitter or randomisation, plus ``eval_perturb`` (see
    :func:`evaluation_env_fields`). With ``train.data_parallel`` D > 1 the host must have D local devices
    (:class:`ConfigError` otherwise) and D must divide the number of demonstrations."""
    ec, tc, pc = config.env, config.train, config.pools
    shards = tc.data_parallel
    mesh = parallel.data_mesh(shards) if shards > 1 else None
    axis = parallel.DATA_AXIS if shards > 1 else None
    env = envlib.make(ec.arena, ec, config.reward)
    ev = make_evaluator(config, eval_perturb)
    eval_env = ev.eval_env
    agent = make_agent(config.agent_config(), env.observation_size, env.action_size, axis)
    pools.check_memory(pc, env.observation_size, env.action_size)
    n_envs = ec.num_envs
    warmup_iterations = math.ceil(tc.warmup_transitions / n_envs)
    # What one device steps and samples (all of it on one device).
    n_local = n_envs // shards
    batch = config.agent.batch_size // shards
    shard_pools = pc.model_copy(
        update={
            "ordinary_capacity": pc.ordinary_capacity // shards,
            "excellent_capacity": pc.excellent_capacity // shards,
        }
    )
    step_batch = jax.vmap(env.step)

    repartition = functools.partial(pools.repartition, axis_name=axis)

    def psum(x: Any) -> Any:
        return x if axis is None else jax.lax.psum(x, axis)

    def pmean(x: Any) -> Any:
        return x if axis is None else jax.lax.pmean(x, axis)

    def init_pools() -> Any:
        obs, act = env.observation_size, env.action_size
        if shards == 1:
            return pools.init(pc, obs, act, demonstrations)
        parts = (
            [None] * shards
            if demonstrations is None
            else parallel.split_rows(demonstrations, shards, "demonstrations")
        )
        return parallel.stack([pools.init(shard_pools, obs, act, d) for d in parts])

    def init(key: jax.Array) -> TrainState:
        k_agent, k_env, k_run = jax.random.split(key, 3)
        return TrainState(
            agent=agent.init(k_agent),
            pools=init_pools(),
            # On a procedural bank (the mix) every environment starts on its own layout.
            env=env.reset_batch(k_env, n_envs),
            key=k_run if shards == 1 else jax.random.split(k_run, shards),
            env_steps=jnp.int32(0),
        )

    def env_step(state: TrainState, action: jax.Array) -> tuple[TrainState, Any]:
        nxt = step_batch(state.env, action)
        transitions = Transition(
            obs=state.env.obs,
            action=action,
            reward=nxt.reward,
            next_obs=nxt.final_obs,
            terminal=nxt.terminated,
            truncated=nxt.truncated,
        )
        p = pools.insert(state.pools, transitions)
        # Every device counts the steps of all of them.
        return state.replace(env=nxt, pools=p, env_steps=state.env_steps + n_envs), nxt

    def warmup(state: TrainState) -> TrainState:
        def body(s: TrainState, _: Any) -> tuple[TrainState, None]:
            key, k = jax.random.split(s.key)
            action = jax.random.uniform(k, (n_local, env.action_size), minval=-1.0, maxval=1.0)
            s, _ = env_step(s.replace(key=key), action)
            return s, None

        state, _ = jax.lax.scan(body, state, None, length=warmup_iterations)
        return state.replace(pools=repartition(state.pools))

    def learn(state: TrainState, key: jax.Array) -> tuple[Any, dict]:
        # This device's share of each minibatch's excellent rows (None: round(B * M) of the whole batch).
        share = (
            None
            if axis is None
            else parallel.excellent_share(config.agent.batch_size, pc.mix_ratio, shards, axis)
        )

        def one(agent_state: Any, k: jax.Array) -> tuple[Any, dict]:
            k_sample, k_update = jax.random.split(k)
            mb = pools.sample_minibatches(state.pools, k_sample, agent.minibatches, batch, share)
            return agent.update(agent_state, mb, k_update)

        agent_state, metrics = jax.lax.scan(one, state.agent, jax.random.split(key, tc.updates_per_iteration))
        return agent_state, jax.tree.map(jnp.mean, metrics)

    def explore(agent_state: Any, obs: jax.Array, key: jax.Array) -> jax.Array:
        """The training actions: the acting rule with exploration noise, one standard deviation per
        environment of this device when ``agent.exploration_noise_max`` is set."""
        noise = common.exploration_scales(config.agent, parallel.row_index(n_local, axis), n_envs)
        if noise is None:
            return agent.act(agent_state, obs, key, True)
        return agent.act(agent_state, obs, key, True, noise)

    def iteration(state: TrainState, it: Any) -> tuple[TrainState, dict]:
        key, k_act, k_learn = jax.random.split(state.key, 3)
        action = explore(state.agent, state.env.obs, k_act)  # act
        state, nxt = env_step(state.replace(key=key), action)  # step, store
        p = jax.lax.cond(it % pc.repartition_every == 0, repartition, lambda q: q, state.pools)  # mix
        state = state.replace(pools=p)
        if tc.updates_per_iteration > 0:  # learn
            agent_state, metrics = learn(state, k_learn)
            state = state.replace(agent=agent_state)
        else:
            metrics = {
                k: jnp.float32(0) for k in ("critic_loss", "actor_loss", "q_value", "critic_disagreement")
            }
        m = nxt.metrics
        fin = m.finished
        out = {
            "episodes": fin.sum(),
            "successes": (fin & m.success).sum(),
            "collisions": (fin & m.collision).sum(),
            "timeouts": (fin & m.timeout).sum(),
            "return_sum": jnp.where(fin, m.episode_return, 0.0).sum(),
            "length_sum": jnp.where(fin, m.episode_length, 0).sum(),
            "reward_mean": nxt.reward.mean(),
            "reward_terms": jax.tree.map(jnp.mean, nxt.reward_terms),
            "action_saturation": (jnp.abs(action) > 0.99).mean(),
            **metrics,
        }
        return state, out

    sums = ("episodes", "successes", "collisions", "timeouts", "return_sum", "length_sum")
    # Means over each device's equal share of the environments; the learner's metrics are the agent's,
    # already averaged over the devices.
    env_means = ("reward_mean", "reward_terms", "action_saturation")

    def chunk(state: TrainState, start_iteration: Any) -> tuple[TrainState, ChunkStats]:
        its = start_iteration + jnp.arange(tc.chunk_iterations)
        state, per_it = jax.lax.scan(iteration, state, its)
        stats = {k: (v.sum() if k in sums else jax.tree.map(jnp.mean, v)) for k, v in per_it.items()}
        if axis is not None:
            stats.update({k: psum(stats[k]) for k in sums})
            stats.update({k: pmean(stats[k]) for k in env_means})
        p = state.pools
        stats["excellent_fraction"] = psum(p.excellent.size) / jnp.maximum(psum(p.ordinary.size), 1)
        # The global threshold, computed alike on every device.
        stats["threshold"] = p.threshold
        return state, ChunkStats(**stats)

    specs = None
    if shards > 1:
        specs = TrainState(
            agent=parallel.REPLICATED,
            pools=parallel.SHARDED,
            env=parallel.SHARDED,
            key=parallel.SHARDED,
            env_steps=parallel.REPLICATED,
        )
        warmup, chunk = _data_parallel(warmup, chunk, mesh, specs)

    return Trainer(
        config=config,
        env=env,
        eval_env=eval_env,
        agent=agent,
        init=init,
        warmup=warmup,
        chunk=chunk,
        evaluate=ev.evaluate,
        warmup_iterations=warmup_iterations,
        steps_per_chunk=tc.chunk_iterations * n_envs,
        mesh=mesh,
        specs=specs,
    )


def _data_parallel(
    warmup: Callable[[TrainState], TrainState],
    chunk: Callable[[TrainState, Any], tuple[TrainState, ChunkStats]],
    mesh: Any,
    specs: TrainState,
) -> tuple[Callable, Callable]:
    """The per-device ``warmup`` and ``chunk`` as functions of the whole state, under ``shard_map``."""

    def to_local(s: TrainState) -> TrainState:
        return s.replace(pools=parallel.local(s.pools), key=parallel.local(s.key))

    def to_global(s: TrainState) -> TrainState:
        return s.replace(pools=parallel.unlocal(s.pools), key=parallel.unlocal(s.key))

    warm = parallel.shard_map(lambda s: to_global(warmup(to_local(s))), mesh, (specs,), specs)

    def chunk_body(s: TrainState, it: jax.Array) -> tuple[TrainState, ChunkStats]:
        s, stats = chunk(to_local(s), it)
        return to_global(s), stats

    run_chunk = parallel.shard_map(
        chunk_body, mesh, (specs, parallel.REPLICATED), (specs, parallel.REPLICATED)
    )

    def sharded_chunk(state: TrainState, start_iteration: Any) -> tuple[TrainState, ChunkStats]:
        return run_chunk(state, jnp.asarray(start_iteration, jnp.int32))

    return warm, sharded_chunk


def num_chunks(config: Config) -> int:
    """Chunks needed to reach ``train.total_env_steps`` (warm-up steps are not counted)."""
    return config.num_chunks()


def stored_transitions(config: Config) -> int:
    """Transitions one seed's run writes into its pools: the warm-up and every chunk (steps)."""
    tc, n_envs = config.train, config.env.num_envs
    return (math.ceil(tc.warmup_transitions / n_envs) + num_chunks(config) * tc.chunk_iterations) * n_envs


def agent_updates(config: Config) -> int:
    """Updates one seed's run makes (cross updates for DARC): ``updates_per_iteration`` in every iteration of
    every chunk; the warm-up makes none. Each DARC and DDPG network takes one optimiser step per update
    (``AgentConfig.lr_decay_updates`` gives TD3's and DA-DDPG's)."""
    return config.agent_updates()


def make_train(
    config: Config, seeds: int = 1, demonstrations: Transition | None = None
) -> Callable[[jax.Array], tuple[TrainState, ChunkStats]]:
    """One pure function for a whole run: ``train(keys) -> (final state, per-chunk stats)``.

    ``keys`` has shape (seeds, 2) (see :func:`seed_keys`); the run is vmapped over them, so every output has a
    leading seed axis and seed i equals a one-seed run from ``keys[i]``. No evaluation or checkpointing happens
    inside; jit the result to compile the whole run as one program.
    """
    tr = make_trainer(config, demonstrations)
    n = num_chunks(config)
    iters = config.train.chunk_iterations

    def one(key: jax.Array) -> tuple[TrainState, ChunkStats]:
        state = tr.warmup(tr.init(key))

        def body(s: TrainState, c: jax.Array) -> tuple[TrainState, ChunkStats]:
            return tr.chunk(s, c * iters)

        return jax.lax.scan(body, state, jnp.arange(n))

    def train(keys: jax.Array) -> tuple[TrainState, ChunkStats]:
        if keys.shape[0] != seeds:
            raise ValueError(f"train() got {keys.shape[0]} keys for {seeds} seeds")
        return jax.vmap(one)(keys)

    return train


def seed_keys(seed: int, seeds: int) -> jax.Array:
    """(seeds, 2) PRNG keys for seeds ``seed, seed + 1, ...``: seed i of a multi-seed run is the one-seed run
    with ``train.seed = seed + i``."""
    return jax.vmap(jax.random.PRNGKey)(seed + jnp.arange(seeds))


def finite(tree: Any) -> jax.Array:
    """True where every float leaf of ``tree`` is finite (one bool)."""
    leaves = [
        jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.floating)
    ]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.bool_(True)


def stats_to_rows(stats: ChunkStats) -> list[dict[str, float]]:
    """Host-side per-seed rows from (possibly seed-batched) chunk stats."""
    s = jax.tree.map(np.asarray, stats)
    seeds = s.episodes.shape[0] if s.episodes.ndim else None
    rows = []
    for i in range(seeds or 1):
        g = (lambda x, i=i: x[i]) if seeds else (lambda x: x)
        eps = float(g(s.episodes))
        row = {
            "episodes": eps,
            "episode_return": float(g(s.return_sum)) / eps if eps else float("nan"),
            "episode_length": float(g(s.length_sum)) / eps if eps else float("nan"),
            "success_rate": float(g(s.successes)) / eps if eps else float("nan"),
            "collision_rate": float(g(s.collisions)) / eps if eps else float("nan"),
            "timeout_rate": float(g(s.timeouts)) / eps if eps else float("nan"),
            "reward_mean": float(g(s.reward_mean)),
            "q_value": float(g(s.q_value)),
            "critic_loss": float(g(s.critic_loss)),
            "actor_loss": float(g(s.actor_loss)),
            "critic_disagreement": float(g(s.critic_disagreement)),
            "action_saturation": float(g(s.action_saturation)),
            "excellent_fraction": float(g(s.excellent_fraction)),
            "threshold": float(g(s.threshold)),
        }
        for name, v in s.reward_terms.items():
            row[f"reward_{name}"] = float(g(v))
        rows.append(row)
    return rows
