"""End-to-end learning check: DARC with the dual pools solves a 1-D point-mass reaching task.

Task: position x, goal g, obs (x, g); x0, g ~ U[-1, 1]; action a in [-1, 1] moves x by STEP * a (clipped to
[-2, 2]); reward -|g - x'| after each step; episodes are truncated (not terminal) after T steps.

Optimum: after t steps x can be anywhere within STEP * t of x0, so the distance after step t is at least
max(d0 - STEP t, 0), and "move straight at full speed, then stop on the goal" attains this bound at every t at
once. The optimal return is therefore exactly R*(d0) = -sum_{t=1..T} max(d0 - STEP t, 0), and since it is
reached greedily, it is also optimal for the discounted, bootstrapped objective the agent trains on.

Pass mark: the greedy policy's mean return falls short of R* by at most TOLERANCE per step, i.e. on average
it ends each step no more than 0.05 (a fifth of a full step) further from the goal than the optimum does.
The untrained agent misses it (checked), and so does standing still.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from darcjax.algo import Transition, make_agent, pools
from darcjax.config import AgentConfig, PoolsConfig

STEP, T, TOLERANCE = 0.25, 10, 0.05
NUM_ENVS, ITERATIONS, WARMUP, REPARTITION_EVERY = 16, 3000, 100, 50


@struct.dataclass
class Env:
    x: jax.Array
    g: jax.Array
    t: jax.Array
    key: jax.Array


def observe(x, g):
    return jnp.stack([x, g], axis=-1)


def reset(key, n):
    kx, kg, key = jax.random.split(key, 3)
    return Env(
        x=jax.random.uniform(kx, (n,), minval=-1, maxval=1),
        g=jax.random.uniform(kg, (n,), minval=-1, maxval=1),
        t=jnp.zeros((n,), jnp.int32),
        key=key,
    )


def step(env: Env, action):
    x = jnp.clip(env.x + STEP * action[:, 0], -2.0, 2.0)
    reward = -jnp.abs(env.g - x)
    t = env.t + 1
    truncated = t >= T
    key, k = jax.random.split(env.key)
    fresh = reset(k, env.x.shape[0])
    nxt = Env(
        x=jnp.where(truncated, fresh.x, x),
        g=jnp.where(truncated, fresh.g, env.g),
        t=jnp.where(truncated, 0, t),
        key=key,
    )
    transition = Transition(
        obs=observe(env.x, env.g),
        action=action,
        reward=reward,
        next_obs=observe(x, env.g),
        terminal=jnp.zeros_like(truncated),
        truncated=truncated,
    )
    return nxt, transition


def optimal_return(x0, g):
    d0 = np.abs(np.asarray(g) - np.asarray(x0))
    t = np.arange(1, T + 1)
    return -np.maximum(d0[:, None] - STEP * t[None, :], 0.0).sum(1)


def greedy_return(policy, x0, g):
    def body(x, _):
        x = jnp.clip(x + STEP * policy(observe(x, g))[:, 0], -2.0, 2.0)
        return x, -jnp.abs(g - x)

    _, rewards = jax.lax.scan(body, x0, None, length=T)
    return np.asarray(rewards.sum(0))


def shortfall_per_step(policy, x0, g):
    return float(np.mean(optimal_return(x0, g) - greedy_return(policy, x0, g))) / T


@pytest.mark.slow
def test_darc_learns_point_mass_reaching():
    agent_cfg = AgentConfig(
        algo="darc",
        actor_hidden=(64, 64),
        critic_hidden=(64, 64, 64),
        actor_lr=1e-3,
        critic_lr=1e-3,
        tau=0.005,
        gamma=0.9,
        exploration_noise=0.2,
        batch_size=128,
    )
    pool_cfg = PoolsConfig(
        ordinary_capacity=50_000,
        excellent_capacity=20_000,
        excellent_quantile=0.1,
        mix_ratio=0.3,
        repartition_every=REPARTITION_EVERY,
    )
    agent = make_agent(agent_cfg, 2, 1)
    key = jax.random.key(0)
    k_init, k_env, k_loop, k_eval = jax.random.split(key, 4)
    agent_state = agent.init(k_init)
    pool_state = pools.init(pool_cfg, 2, 1)
    env = reset(k_env, NUM_ENVS)

    ke1, ke2 = jax.random.split(k_eval)
    x0 = jax.random.uniform(ke1, (1024,), minval=-1, maxval=1)
    g = jax.random.uniform(ke2, (1024,), minval=-1, maxval=1)

    def policy_of(state):
        return lambda obs: agent.act(state, obs, jax.random.key(0), False)

    # The criterion can fail: standing still and the untrained agent both miss it by far.
    assert shortfall_per_step(lambda obs: jnp.zeros((obs.shape[0], 1)), x0, g) > 5 * TOLERANCE
    assert shortfall_per_step(policy_of(agent_state), x0, g) > TOLERANCE

    def iteration(carry, inputs):
        agent_state, pool_state, env = carry
        i, k = inputs
        k_act, k_rand, k_sample, k_update = jax.random.split(k, 4)
        explore = agent.act(agent_state, observe(env.x, env.g), k_act, True)
        random = jax.random.uniform(k_rand, (NUM_ENVS, 1), minval=-1, maxval=1)
        action = jnp.where(i < WARMUP, random, explore)
        env, transition = step(env, action)
        pool_state = pools.insert(pool_state, transition)
        pool_state = jax.lax.cond(i % REPARTITION_EVERY == 0, pools.repartition, lambda p: p, pool_state)
        batch = pools.sample_minibatches(pool_state, k_sample, agent.minibatches, agent_cfg.batch_size)
        agent_state, metrics = jax.lax.cond(
            i >= WARMUP,
            lambda s: agent.update(s, batch, k_update),
            lambda s: (s, jax.tree.map(jnp.zeros_like, jax.eval_shape(agent.update, s, batch, k_update)[1])),
            agent_state,
        )
        return (agent_state, pool_state, env), metrics

    @jax.jit
    def train(agent_state, pool_state, env, key):
        inputs = (jnp.arange(ITERATIONS), jax.random.split(key, ITERATIONS))
        return jax.lax.scan(iteration, (agent_state, pool_state, env), inputs)

    start = time.perf_counter()
    (agent_state, pool_state, env), metrics = train(agent_state, pool_state, env, k_loop)
    jax.block_until_ready(agent_state)
    elapsed = time.perf_counter() - start

    policy = policy_of(agent_state)
    shortfall = shortfall_per_step(policy, x0, g)
    best, got = optimal_return(x0, g).mean(), greedy_return(policy, x0, g).mean()
    excellent, threshold = int(pool_state.excellent.size), float(pool_state.threshold)
    print(
        f"trained {ITERATIONS} iterations in {elapsed:.1f}s; mean optimal return {best:.3f}, "
        f"greedy {got:.3f}, shortfall {shortfall:.4f}/step; excellent pool {excellent} rows, "
        f"threshold {threshold:.3f}; final critic loss {float(metrics['critic_loss'][-1]):.4f}"
    )
    assert np.all(np.isfinite(np.asarray(metrics["critic_loss"])))
    assert int(pool_state.excellent.size) > 0  # the excellent pool took part
    assert shortfall <= TOLERANCE
