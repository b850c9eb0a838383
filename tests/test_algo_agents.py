"""Agent interface: acting rule, exploration, vmap over seeds, jit, shapes, metrics."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from darcjax.algo import Agent, Transition, make_agent
from darcjax.config import AgentConfig

OBS, ACT = 6, 2
ALGOS = ["darc", "td3", "ddpg", "da_ddpg"]
SMALL = {"actor_hidden": (16, 16), "critic_hidden": (16, 16, 16), "batch_size": 8}


def agent_for(algo, **kw) -> Agent:
    return make_agent(AgentConfig(algo=algo, **{**SMALL, **kw}), OBS, ACT)


def batch_for(agent: Agent, key, batch_size=8):
    k = jax.random.split(key, 4)
    shape = (agent.minibatches, batch_size)
    return Transition(
        obs=jax.random.normal(k[0], (*shape, OBS)),
        action=jax.random.uniform(k[1], (*shape, ACT), minval=-1, maxval=1),
        reward=jax.random.normal(k[2], shape),
        next_obs=jax.random.normal(k[3], (*shape, OBS)),
        terminal=jnp.zeros(shape, bool),
        truncated=jnp.zeros(shape, bool),
    )


def with_output_bias(params, bias):
    """Critic params whose output layer is 0 * x + bias: Q(s, a) == bias everywhere."""
    out = params["params"]["out"]
    new_out = {"kernel": jnp.zeros_like(out["kernel"]), "bias": jnp.full_like(out["bias"], bias)}
    return {"params": {**params["params"], "out": new_out}}


def test_minibatches_and_default_networks():
    assert [agent_for(a).minibatches for a in ALGOS] == [2, 1, 1, 2]
    agent = make_agent(AgentConfig(), 28, 2)
    state = agent.init(jax.random.key(0))
    actor, critic = state.actors[0]["params"], state.critics[0]["params"]
    assert [actor[n]["kernel"].shape for n in ("hidden_0", "hidden_1", "hidden_2", "out")] == [
        (28, 300),
        (300, 400),
        (400, 400),
        (400, 2),
    ]
    # The action joins after the first critic layer.
    assert [critic[n]["kernel"].shape for n in ("hidden_0", "hidden_1", "hidden_2", "hidden_3", "out")] == [
        (28, 300),
        (302, 400),
        (400, 400),
        (400, 400),
        (400, 1),
    ]
    assert (len(state.actors), len(state.critics)) == (2, 2)
    # Targets start as copies.
    jax.tree.map(np.testing.assert_array_equal, state.actors, state.target_actors)


@pytest.mark.parametrize("winner", [0, 1])
def test_darc_acts_with_the_actor_whose_critic_wins(winner):
    agent = agent_for("darc")
    state = agent.init(jax.random.key(0))
    high, low = (5.0, -5.0) if winner == 0 else (-5.0, 5.0)
    state = state.replace(
        critics=(with_output_bias(state.critics[0], high), with_output_bias(state.critics[1], low))
    )
    obs = jax.random.normal(jax.random.key(1), (32, OBS))
    a = agent.act(state, obs, jax.random.key(2), False)
    expected = agent.networks.pi(state.actors[winner], obs)
    other = agent.networks.pi(state.actors[1 - winner], obs)
    assert np.abs(np.asarray(expected - other)).min() > 0  # the two actors really differ
    np.testing.assert_array_equal(a, expected)


def test_darc_acting_rule_per_observation():
    """Random networks: each row takes a_1 iff Q_1(s, a_1) >= Q_2(s, a_2); both actors get picked."""
    agent = agent_for("darc")
    state = agent.init(jax.random.key(3))
    obs = 3 * jax.random.normal(jax.random.key(4), (512, OBS))
    nets = agent.networks
    a1, a2 = nets.pi(state.actors[0], obs), nets.pi(state.actors[1], obs)
    q1, q2 = np.asarray(nets.q(state.critics[0], obs, a1)), np.asarray(nets.q(state.critics[1], obs, a2))
    pick1 = q1 >= q2
    assert 0 < pick1.sum() < len(pick1)
    expected = np.where(pick1[:, None], np.asarray(a1), np.asarray(a2))
    np.testing.assert_array_equal(agent.act(state, obs, jax.random.key(0), False), expected)


def test_da_ddpg_acts_with_the_action_its_critic_prefers():
    agent = agent_for("da_ddpg")
    state = agent.init(jax.random.key(5))
    obs = 3 * jax.random.normal(jax.random.key(6), (512, OBS))
    nets = agent.networks
    a = [np.asarray(nets.pi(p, obs)) for p in state.actors]
    q = [np.asarray(nets.q(state.critics[0], obs, x)) for x in a]
    pick1 = q[0] >= q[1]
    assert 0 < pick1.sum() < len(pick1)
    np.testing.assert_array_equal(
        agent.act(state, obs, jax.random.key(0), False), np.where(pick1[:, None], a[0], a[1])
    )


@pytest.mark.parametrize("algo", ["td3", "ddpg"])
def test_single_actor_acts_with_its_actor(algo):
    agent = agent_for(algo)
    state = agent.init(jax.random.key(0))
    obs = jax.random.normal(jax.random.key(1), (7, OBS))
    np.testing.assert_array_equal(
        agent.act(state, obs, jax.random.key(0), False), agent.networks.pi(state.actors[0], obs)
    )


@pytest.mark.parametrize("algo", ALGOS)
def test_exploration_noise_and_batched_obs(algo):
    sigma = 0.05
    agent = agent_for(algo, exploration_noise=sigma)
    state = agent.init(jax.random.key(0))
    obs = jax.random.normal(jax.random.key(1), (4, 5000, OBS))  # any leading axes
    act = jax.jit(agent.act, static_argnames="explore")
    greedy = np.asarray(act(state, obs, jax.random.key(2), explore=False))
    noisy = np.asarray(act(state, obs, jax.random.key(2), explore=True))
    assert greedy.shape == noisy.shape == (4, 5000, ACT)
    assert np.all(np.abs(noisy) <= 1.0)
    inside = np.abs(greedy) < 1 - 5 * sigma  # away from the clip, the noise is N(0, sigma)
    diff = (noisy - greedy)[inside]
    assert diff.size > 10000
    np.testing.assert_allclose(diff.std(), sigma, rtol=0.03)
    assert abs(diff.mean()) < 0.003
    # A traced flag gives the same as the static one.
    traced = jax.jit(agent.act)(state, obs, jax.random.key(2), jnp.asarray(True))
    np.testing.assert_allclose(traced, noisy, atol=1e-6)


def test_per_environment_exploration_noise_is_spread_evenly_and_each_row_explores_with_its_own():
    from darcjax.algo import common

    cfg = AgentConfig(**SMALL, exploration_noise=0.1, exploration_noise_max=0.5)
    scales = common.exploration_scales(cfg, jnp.arange(5), 5)
    assert scales.shape == (5, 1)
    np.testing.assert_allclose(np.asarray(scales)[:, 0], [0.1, 0.2, 0.3, 0.4, 0.5], rtol=1e-6)
    np.testing.assert_allclose(
        common.exploration_scales(cfg, jnp.arange(1), 1), [[0.1]]
    )  # one env: the first
    assert common.exploration_scales(AgentConfig(**SMALL), jnp.arange(5), 5) is None  # off by default
    agent = make_agent(cfg, OBS, ACT)
    state = agent.init(jax.random.key(0))
    # one observation in 6,000 rows: rows 0-1999 without noise, 2000-3999 at 0.02, 4000-5999 at 0.04
    obs = jnp.tile(jax.random.normal(jax.random.key(1), (1, OBS)), (6000, 1))
    sigma = jnp.repeat(jnp.asarray([0.0, 0.02, 0.04]), 2000)[:, None]
    act = jax.jit(agent.act, static_argnums=3)
    greedy = np.asarray(act(state, obs, jax.random.key(2), False))
    assert np.all(np.abs(greedy) < 0.8)  # far from the clip: the noise is N(0, sigma) as drawn
    noisy = np.asarray(act(state, obs, jax.random.key(2), True, sigma))
    diff = noisy - greedy
    assert np.array_equal(noisy[:2000], greedy[:2000])
    np.testing.assert_allclose(diff[2000:4000].std(), 0.02, rtol=0.05)
    np.testing.assert_allclose(diff[4000:].std(), 0.04, rtol=0.05)
    # an array equal to exploration_noise everywhere is the scalar default, bit for bit
    full = jnp.full((6000, 1), cfg.exploration_noise)
    assert np.array_equal(
        act(state, obs, jax.random.key(3), True, full), act(state, obs, jax.random.key(3), True)
    )


@pytest.mark.parametrize("algo", ALGOS)
def test_vmap_over_seeds_equals_separate_runs(algo):
    agent = agent_for(algo)
    keys = jax.random.split(jax.random.key(7), 3)
    states = jax.vmap(agent.init)(keys)
    batches = jax.vmap(lambda k: batch_for(agent, k))(jax.random.split(jax.random.key(8), 3))
    ukeys = jax.random.split(jax.random.key(9), 3)
    upd = jax.jit(jax.vmap(agent.update))
    obs = jax.random.normal(jax.random.key(10), (3, 5, OBS))
    v_states, v_metrics = states, None
    for _ in range(3):  # three updates cover TD3's delayed and non-delayed branches under vmap
        v_states, v_metrics = upd(v_states, batches, ukeys)
    v_act = jax.vmap(functools.partial(agent.act, explore=True))(v_states, obs, ukeys)
    one = jax.jit(agent.update)
    for i in range(3):
        s = agent.init(keys[i])
        b = jax.tree.map(lambda x, i=i: x[i], batches)
        for _ in range(3):
            s, m = one(s, b, ukeys[i])
        jax.tree.map(
            lambda x, y, i=i: np.testing.assert_allclose(x[i], y, rtol=1e-5, atol=1e-6),
            (v_states, v_metrics),
            (s, m),
        )
        np.testing.assert_allclose(v_act[i], agent.act(s, obs[i], ukeys[i], True), rtol=1e-5, atol=1e-6)
    assert np.all(np.asarray(v_states.step) == 3)


@pytest.mark.parametrize("algo", ALGOS)
def test_metrics_are_finite_scalars(algo):
    agent = agent_for(algo)
    state, metrics = jax.jit(agent.update)(
        agent.init(jax.random.key(0)), batch_for(agent, jax.random.key(1)), jax.random.key(2)
    )
    assert set(metrics) == {"critic_loss", "actor_loss", "q_value", "critic_disagreement"}
    for k, v in metrics.items():
        assert v.shape == () and np.isfinite(v), k
    assert (float(metrics["critic_disagreement"]) > 0) == (algo in ("darc", "td3"))


def test_wrong_batch_shape_is_rejected():
    agent = agent_for("darc")
    state = agent.init(jax.random.key(0))
    one_minibatch = jax.tree.map(lambda x: x[:1], batch_for(agent, jax.random.key(1)))
    with pytest.raises(ValueError, match="minibatches=2"):
        agent.update(state, one_minibatch, jax.random.key(2))


def test_td3_policy_delay_holds_actor_and_targets():
    agent = agent_for("td3", policy_delay=3)
    state = agent.init(jax.random.key(0))
    batch = batch_for(agent, jax.random.key(1))
    upd = jax.jit(agent.update)
    changed = []
    for u in range(6):
        new, _ = upd(state, batch, jax.random.key(u))
        moved = lambda a, b: any(jax.tree.leaves(jax.tree.map(lambda x, y: bool(jnp.any(x != y)), a, b)))  # noqa: E731
        changed.append(
            (
                moved(new.actors, state.actors),
                moved(new.target_critics, state.target_critics),
                moved(new.critics, state.critics),
            )
        )
        state = new
    assert [c[0] for c in changed] == [False, False, True, False, False, True]
    assert [c[1] for c in changed] == [False, False, True, False, False, True]
    assert all(c[2] for c in changed)  # critics every update


@pytest.mark.parametrize("algo", ALGOS)
def test_bfloat16_compute_follows_float32_and_keeps_float32_state(algo):
    """agent.compute_dtype bfloat16: the same parameters (float32) give the float32 networks' outputs to
    bf16 rounding (8 mantissa bits: a few 1e-2 relative), outputs, losses and the updated state stay float32."""
    f32, b16 = agent_for(algo), agent_for(algo, compute_dtype="bfloat16")
    state = f32.init(jax.random.key(0))
    assert jax.tree.structure(state) == jax.tree.structure(b16.init(jax.random.key(0)))
    obs = jax.random.normal(jax.random.key(1), (64, OBS))
    a32, a16 = f32.act(state, obs, jax.random.key(2)), b16.act(state, obs, jax.random.key(2))
    assert a16.dtype == jnp.float32
    # Where the two actors' critics score the proposals nearly alike, bf16 may pick the other actor: compare
    # each network on its own.
    nets32, nets16 = f32.networks, b16.networks
    for p in state.actors:
        x, y = nets32.pi(p, obs), nets16.pi(p, obs)
        assert y.dtype == jnp.float32
        np.testing.assert_allclose(y, x, atol=3e-2)
        assert not np.array_equal(np.asarray(x), np.asarray(y))  # it did compute in bf16
    for p in state.critics:
        x, y = nets32.q(p, obs, a32), nets16.q(p, obs, a32)
        assert y.dtype == jnp.float32
        np.testing.assert_allclose(y, x, atol=3e-2 * (1 + float(jnp.max(jnp.abs(x)))))
    new, metrics = jax.jit(b16.update)(state, batch_for(b16, jax.random.key(3)), jax.random.key(4))
    assert all(x.dtype == jnp.float32 for x in jax.tree.leaves(new.actors + new.critics))
    assert all(bool(jnp.isfinite(v)) for v in metrics.values())


@pytest.mark.parametrize("final", [0.0, 0.25])
def test_a_decaying_learning_rate_moves_adam_by_the_linear_schedule(final):
    # Constant gradients: Adam's bias-corrected step is lr_k * g / (|g| + eps), so after k steps a parameter
    # has moved by -sum(lr_j) * g / (|g| + eps), with lr_j = lr * (1 - (1 - final) * j / N) for j < N and
    # lr * final after.
    from darcjax.algo.common import optimisers

    n, lr, g = 4, 0.1, np.array([0.5, -2.0], np.float32)
    cfg = AgentConfig(**SMALL, actor_lr=lr, critic_lr=10 * lr, lr_decay_updates=n, lr_final_fraction=final)
    for opt, base in zip(optimisers(cfg), (lr, 10 * lr), strict=True):
        params = {"w": jnp.zeros(2)}
        state = opt.init(params)
        for _ in range(7):
            updates, state = opt.update({"w": jnp.asarray(g)}, state, params)
            params = {"w": params["w"] + updates["w"]}
        rates = [base * (1 - (1 - final) * j / n) if j < n else base * final for j in range(7)]
        np.testing.assert_allclose(params["w"], -sum(rates) * g / (np.abs(g) + 1e-8), rtol=1e-5)


def test_the_constant_learning_rate_keeps_the_optimiser_state_of_earlier_runs():
    import optax

    from darcjax.algo.common import optimisers

    params = {"w": jnp.zeros(2)}
    actor, _ = optimisers(AgentConfig(**SMALL))
    assert jax.tree.structure(actor.init(params)) == jax.tree.structure(optax.adam(1e-4).init(params))
    decaying, _ = optimisers(AgentConfig(**SMALL, lr_decay_updates=10))
    assert jax.tree.structure(decaying.init(params)) != jax.tree.structure(optax.adam(1e-4).init(params))
