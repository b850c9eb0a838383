"""One update of each agent against an independent NumPy float64 implementation of algorithm.md section 3.

The NumPy side writes the MLP forward and backward passes and Adam by hand and follows the formulas, not
darcjax's code. Both sides get the same initial parameters (copied out of flax), the same batch and the same
target-smoothing noise (``Agent.update_with_noise`` takes it explicitly). Non-default lr, tau, nu, lambda and
gamma make every term move the result well beyond the tolerances; two or three consecutive updates exercise
Adam's moment estimates and TD3's delay.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from darcjax.algo import Transition, make_agent
from darcjax.config import AgentConfig

OBS, ACT, B = 5, 2, 16
RTOL, ATOL = 1e-4, 1e-5
B1, B2, ADAM_EPS = 0.9, 0.999, 1e-8

FN = {
    "relu": (lambda z: np.maximum(z, 0.0), lambda z: (z > 0).astype(np.float64)),
    "tanh": (np.tanh, lambda z: 1.0 - np.tanh(z) ** 2),
}


# ---------------------------------------------------------------- NumPy networks: params are lists of (W, b)


def to_np(params) -> list[tuple[np.ndarray, np.ndarray]]:
    layers = params["params"]
    names = sorted((n for n in layers if n.startswith("hidden_")), key=lambda n: int(n.split("_")[1]))
    return [
        (np.asarray(layers[n]["kernel"], np.float64), np.asarray(layers[n]["bias"], np.float64))
        for n in [*names, "out"]
    ]


def actor_fwd(p, s, act):
    f = FN[act][0]
    cache, h = [], s
    for k, (W, b) in enumerate(p):
        z = h @ W + b
        cache.append((h, z))
        h = np.tanh(z) if k == len(p) - 1 else f(z)
    return h, cache


def actor_bwd(p, cache, d_out, act):
    df = FN[act][1]
    grads, dh = [None] * len(p), d_out
    for k in reversed(range(len(p))):
        h, z = cache[k]
        dz = dh * ((1.0 - np.tanh(z) ** 2) if k == len(p) - 1 else df(z))
        grads[k] = (h.T @ dz, dz.sum(0))
        dh = dz @ p[k][0].T
    return grads, dh


def critic_fwd(p, s, a, act):
    f = FN[act][0]
    z0 = s @ p[0][0] + p[0][1]
    h = np.concatenate([f(z0), a], axis=1)
    cache = [(s, z0)]
    for k in range(1, len(p)):
        z = h @ p[k][0] + p[k][1]
        cache.append((h, z))
        h = z if k == len(p) - 1 else f(z)
    return h[:, 0], cache


def critic_bwd(p, cache, d_q, act):
    """Gradients w.r.t. the critic's layers and w.r.t. the action input."""
    df = FN[act][1]
    grads = [None] * len(p)
    dh = d_q[:, None]
    for k in reversed(range(1, len(p))):
        h, z = cache[k]
        dz = dh if k == len(p) - 1 else dh * df(z)
        grads[k] = (h.T @ dz, dz.sum(0))
        dh = dz @ p[k][0].T
    width = p[0][0].shape[1]
    d_h0, d_a = dh[:, :width], dh[:, width:]
    s, z0 = cache[0]
    dz0 = d_h0 * df(z0)
    grads[0] = (s.T @ dz0, dz0.sum(0))
    return grads, d_a


class Adam:
    def __init__(self, params, lr):
        self.lr, self.t = lr, 0
        self.m = [tuple(np.zeros_like(x) for x in layer) for layer in params]
        self.v = [tuple(np.zeros_like(x) for x in layer) for layer in params]

    def step(self, params, grads):
        self.t += 1
        out = []
        for i, (layer, g_layer) in enumerate(zip(params, grads, strict=True)):
            m = tuple(B1 * m + (1 - B1) * g for m, g in zip(self.m[i], g_layer, strict=True))
            v = tuple(B2 * v + (1 - B2) * g * g for v, g in zip(self.v[i], g_layer, strict=True))
            self.m[i], self.v[i] = m, v
            out.append(
                tuple(
                    x - self.lr * (mi / (1 - B1**self.t)) / (np.sqrt(vi / (1 - B2**self.t)) + ADAM_EPS)
                    for x, mi, vi in zip(layer, m, v, strict=True)
                )
            )
        return out


def polyak(target, online, tau):
    return [
        tuple(tau * o + (1 - tau) * t for t, o in zip(tl, ol, strict=True))
        for tl, ol in zip(target, online, strict=True)
    ]


def actor_loss(actor, critic, s, act, c=0.0):
    """-mean Q(s, pi(s)) + c * mean(|pi(s)|^2), without a step."""
    a = actor_fwd(actor, s, act)[0]
    return -critic_fwd(critic, s, a, act)[0].mean() + c * np.mean(np.sum(a**2, axis=1))


def actor_update(actor, critic, s, act, opt, c=0.0):
    """-mean Q(s, pi(s)) + c * mean(|pi(s)|^2): gradient through the critic into the action, plus the
    penalty's own 2 c a / batch, then into the actor."""
    a, a_cache = actor_fwd(actor, s, act)
    q, c_cache = critic_fwd(critic, s, a, act)
    _, d_a = critic_bwd(critic, c_cache, -np.ones_like(q) / len(q), act)
    d_a = d_a + 2.0 * c * a / len(q)
    grads, _ = actor_bwd(actor, a_cache, d_a, act)
    return opt.step(actor, grads), actor_loss(actor, critic, s, act, c), grads


def mse_critic_update(critic, s, a, y, act, opt, other=None, lam=0.0):
    """mean((Q - y)^2) [+ lam * mean((Q - Q_other)^2)], Q_other a constant."""
    q, cache = critic_fwd(critic, s, a, act)
    loss = np.mean((q - y) ** 2)
    d_q = 2 * (q - y) / len(q)
    if other is not None:
        loss += lam * np.mean((q - other) ** 2)
        d_q += 2 * lam * (q - other) / len(q)
    grads, _ = critic_bwd(critic, cache, d_q, act)
    return opt.step(critic, grads), loss, grads


# ---------------------------------------------------------------- NumPy algorithms


class NpState:
    def __init__(self, jstate, cfg):
        self.actors = [to_np(p) for p in jstate.actors]
        self.critics = [to_np(p) for p in jstate.critics]
        self.t_actors = [to_np(p) for p in jstate.target_actors]
        self.t_critics = [to_np(p) for p in jstate.target_critics]
        self.a_opt = [Adam(p, cfg.actor_lr) for p in self.actors]
        self.c_opt = [Adam(p, cfg.critic_lr) for p in self.critics]
        self.step = 0


def target_action(actor, s2, eps, act):
    return np.clip(actor_fwd(actor, s2, act)[0] + eps, -1.0, 1.0)


def np_darc(st: NpState, mb, noise, cfg):
    act, out = cfg.activation, []
    for i in (0, 1):
        s, a, r, s2, d = mb[i]
        j = 1 - i
        m = []
        for ta in st.t_actors:
            ap = target_action(ta, s2, noise[i], act)
            m.append(
                np.minimum(
                    critic_fwd(st.t_critics[0], s2, ap, act)[0], critic_fwd(st.t_critics[1], s2, ap, act)[0]
                )
            )
        v = cfg.q_weight * np.minimum(m[0], m[1]) + (1 - cfg.q_weight) * np.maximum(m[0], m[1])
        y = r + cfg.gamma * (1 - d) * v
        q_j = critic_fwd(st.critics[j], s, a, act)[0]
        st.critics[i], c_loss, c_grads = mse_critic_update(
            st.critics[i], s, a, y, act, st.c_opt[i], other=q_j, lam=cfg.critic_regularization
        )
        st.actors[i], a_loss, a_grads = actor_update(
            st.actors[i], st.critics[i], s, act, st.a_opt[i], cfg.action_penalty
        )
        st.t_actors[i] = polyak(st.t_actors[i], st.actors[i], cfg.tau)
        st.t_critics[i] = polyak(st.t_critics[i], st.critics[i], cfg.tau)
        out.append(
            {
                "y": y,
                "critic_loss": c_loss,
                "actor_loss": a_loss,
                "critic_grads": c_grads,
                "actor_grads": a_grads,
            }
        )
    st.step += 1
    return out


def np_td3(st: NpState, mb, noise, cfg):
    act = cfg.activation
    s, a, r, s2, d = mb[0]
    st.step += 1
    ap = target_action(st.t_actors[0], s2, noise[0], act)
    v = np.minimum(*(critic_fwd(c, s2, ap, act)[0] for c in st.t_critics))
    y = r + cfg.gamma * (1 - d) * v
    losses, c_grads = [], []
    for k in (0, 1):
        st.critics[k], loss, g = mse_critic_update(st.critics[k], s, a, y, act, st.c_opt[k])
        losses.append(loss)
        c_grads.append(g)
    stepped = st.step % cfg.policy_delay == 0
    if stepped:
        st.actors[0], a_loss, a_grads = actor_update(
            st.actors[0], st.critics[0], s, act, st.a_opt[0], cfg.action_penalty
        )
        st.t_actors[0] = polyak(st.t_actors[0], st.actors[0], cfg.tau)
        st.t_critics = [polyak(t, c, cfg.tau) for t, c in zip(st.t_critics, st.critics, strict=True)]
    else:
        a_loss, a_grads = actor_loss(st.actors[0], st.critics[0], s, act, cfg.action_penalty), None
    return {
        "y": y,
        "critic_loss": losses,
        "actor_loss": a_loss,
        "critic_grads": c_grads,
        "actor_grads": a_grads,
        "stepped": stepped,
    }


def np_ddpg(st: NpState, mb, noise, cfg):
    act = cfg.activation
    s, a, r, s2, d = mb[0]
    y = (
        r
        + cfg.gamma * (1 - d) * critic_fwd(st.t_critics[0], s2, actor_fwd(st.t_actors[0], s2, act)[0], act)[0]
    )
    st.critics[0], c_loss, c_grads = mse_critic_update(st.critics[0], s, a, y, act, st.c_opt[0])
    st.actors[0], a_loss, a_grads = actor_update(
        st.actors[0], st.critics[0], s, act, st.a_opt[0], cfg.action_penalty
    )
    st.t_actors[0] = polyak(st.t_actors[0], st.actors[0], cfg.tau)
    st.t_critics[0] = polyak(st.t_critics[0], st.critics[0], cfg.tau)
    st.step += 1
    return {
        "y": y,
        "critic_loss": c_loss,
        "actor_loss": a_loss,
        "critic_grads": c_grads,
        "actor_grads": a_grads,
    }


def np_da_ddpg(st: NpState, mb, noise, cfg):
    act, out = cfg.activation, []
    for i in (0, 1):
        s, a, r, s2, d = mb[i]
        qs = [
            critic_fwd(st.t_critics[0], s2, target_action(ta, s2, noise[i], act), act)[0]
            for ta in st.t_actors
        ]
        y = r + cfg.gamma * (1 - d) * np.minimum(*qs)
        st.critics[0], c_loss, c_grads = mse_critic_update(st.critics[0], s, a, y, act, st.c_opt[0])
        st.actors[i], a_loss, a_grads = actor_update(
            st.actors[i], st.critics[0], s, act, st.a_opt[i], cfg.action_penalty
        )
        st.t_actors[i] = polyak(st.t_actors[i], st.actors[i], cfg.tau)
        st.t_critics[0] = polyak(st.t_critics[0], st.critics[0], cfg.tau)
        out.append(
            {
                "y": y,
                "critic_loss": c_loss,
                "actor_loss": a_loss,
                "critic_grads": c_grads,
                "actor_grads": a_grads,
            }
        )
    st.step += 1
    return out


NP_UPDATE = {"darc": np_darc, "td3": np_td3, "ddpg": np_ddpg, "da_ddpg": np_da_ddpg}


# ---------------------------------------------------------------- helpers


def make_cfg(algo, activation, action_penalty=0.0):
    return AgentConfig(
        action_penalty=action_penalty,
        algo=algo,
        actor_hidden=(8, 6),
        critic_hidden=(8, 6, 5),
        activation=activation,
        actor_lr=3e-3,
        critic_lr=1e-2,
        tau=0.3,
        gamma=0.9,
        critic_regularization=0.5,
        q_weight=0.3,
        policy_delay=2,
        batch_size=B,
    )


def random_batch(key, minibatches):
    k = jax.random.split(key, 5)
    shape = (minibatches, B)
    return Transition(
        obs=jax.random.normal(k[0], (*shape, OBS)),
        action=jax.random.uniform(k[1], (*shape, ACT), minval=-1, maxval=1),
        reward=jax.random.normal(k[2], shape),
        next_obs=jax.random.normal(k[3], (*shape, OBS)),
        terminal=jax.random.bernoulli(k[4], 0.3, shape),
        truncated=jnp.zeros(shape, bool),
    )


def np_batch(batch):
    f = lambda x: np.asarray(x, np.float64)  # noqa: E731
    return [
        (f(batch.obs[i]), f(batch.action[i]), f(batch.reward[i]), f(batch.next_obs[i]), f(batch.terminal[i]))
        for i in range(batch.reward.shape[0])
    ]


def close(jax_params, np_layers, what):
    got = to_np(jax_params)
    for k, ((gw, gb), (ew, eb)) in enumerate(zip(got, np_layers, strict=True)):
        np.testing.assert_allclose(gw, ew, rtol=RTOL, atol=ATOL, err_msg=f"{what} layer {k} kernel")
        np.testing.assert_allclose(gb, eb, rtol=RTOL, atol=ATOL, err_msg=f"{what} layer {k} bias")


def close_delta(new, old, np_new, np_old, what):
    """Parameter changes agree (changes are small next to the parameters, so compare them directly)."""
    for k, (gn, go, en, eo) in enumerate(zip(to_np(new), to_np(old), np_new, np_old, strict=True)):
        for part, g_n, g_o, e_n, e_o in (
            ("kernel", gn[0], go[0], en[0], eo[0]),
            ("bias", gn[1], go[1], en[1], eo[1]),
        ):
            np.testing.assert_allclose(
                g_n - g_o, e_n - e_o, rtol=1e-3, atol=ATOL, err_msg=f"{what} layer {k} {part}"
            )


def compare_half(jt, nt, what):
    np.testing.assert_allclose(jt["y"], nt["y"], rtol=RTOL, atol=ATOL, err_msg=f"{what} y")
    np.testing.assert_allclose(
        jt["critic_loss"], nt["critic_loss"], rtol=RTOL, atol=ATOL, err_msg=f"{what} critic loss"
    )
    np.testing.assert_allclose(
        jt["actor_loss"], nt["actor_loss"], rtol=RTOL, atol=ATOL, err_msg=f"{what} actor loss"
    )
    close(jt["critic_grads"], nt["critic_grads"], f"{what} critic grads")
    close(jt["actor_grads"], nt["actor_grads"], f"{what} actor grads")


def check_state(jstate, st: NpState, prev, prev_np, what):
    for kind, jp, npp, jprev, npprev in (
        ("actor", jstate.actors, st.actors, prev.actors, prev_np["actors"]),
        ("critic", jstate.critics, st.critics, prev.critics, prev_np["critics"]),
        ("target actor", jstate.target_actors, st.t_actors, prev.target_actors, prev_np["t_actors"]),
        ("target critic", jstate.target_critics, st.t_critics, prev.target_critics, prev_np["t_critics"]),
    ):
        for i, (a, b, pa, pb) in enumerate(zip(jp, npp, jprev, npprev, strict=True)):
            close(a, b, f"{what}: {kind} {i}")
            close_delta(a, pa, b, pb, f"{what}: {kind} {i} change")
    assert int(jstate.step) == st.step


def snapshot(st: NpState):
    copy = lambda ps: [[tuple(x.copy() for x in layer) for layer in p] for p in ps]  # noqa: E731
    return {
        "actors": copy(st.actors),
        "critics": copy(st.critics),
        "t_actors": copy(st.t_actors),
        "t_critics": copy(st.t_critics),
    }


def perturbed_start(algo, activation, action_penalty=0.0):
    """(config, agent, initial state) with the targets moved off the online networks (they start equal), so
    that the soft update is visible and a target/online mix-up would show."""
    cfg = make_cfg(algo, activation, action_penalty)
    agent = make_agent(cfg, OBS, ACT)
    state = agent.init(jax.random.key(0))
    state = state.replace(
        target_actors=jax.tree.map(lambda x: x * 0.9 + 0.05, state.target_actors),
        target_critics=jax.tree.map(lambda x: x * 1.1 - 0.05, state.target_critics),
    )
    return cfg, agent, state


def run_both(algo, activation, updates, action_penalty=0.0):
    cfg, agent, state = perturbed_start(algo, activation, action_penalty)
    st = NpState(state, cfg)
    step = jax.jit(agent.update_with_noise)
    traces = []
    for u in range(updates):
        batch = random_batch(jax.random.key(100 + u), agent.minibatches)
        noise = agent.sample_noise(jax.random.key(200 + u), batch)
        prev, prev_np = state, snapshot(st)
        state, metrics, jt = step(state, batch, noise)
        nt = NP_UPDATE[algo](st, np_batch(batch), np.asarray(noise, np.float64), cfg)
        check_state(state, st, prev, prev_np, f"{algo}/{activation} update {u}")
        traces.append((jt, nt, metrics))
    return traces


# ---------------------------------------------------------------- tests


@pytest.mark.parametrize("activation", ["relu", "tanh"])
def test_darc_matches_numpy(activation):
    for u, (jt, nt, metrics) in enumerate(run_both("darc", activation, updates=2)):
        for i in (0, 1):
            compare_half({k: v[i] for k, v in jt.items()}, nt[i], f"darc update {u} half {i}")
        np.testing.assert_allclose(
            metrics["critic_loss"], (nt[0]["critic_loss"] + nt[1]["critic_loss"]) / 2, rtol=RTOL, atol=ATOL
        )
        np.testing.assert_allclose(
            metrics["actor_loss"], (nt[0]["actor_loss"] + nt[1]["actor_loss"]) / 2, rtol=RTOL, atol=ATOL
        )


@pytest.mark.parametrize("activation", ["relu", "tanh"])
def test_td3_matches_numpy_with_delay(activation):
    traces = run_both("td3", activation, updates=3)
    assert [bool(jt["actor_stepped"]) for jt, _, _ in traces] == [False, True, False]
    for u, (jt, nt, _) in enumerate(traces):
        assert bool(jt["actor_stepped"]) == nt["stepped"]
        np.testing.assert_allclose(jt["y"], nt["y"], rtol=RTOL, atol=ATOL)
        np.testing.assert_allclose(jt["actor_loss"], nt["actor_loss"], rtol=RTOL, atol=ATOL)
        for k in (0, 1):
            np.testing.assert_allclose(jt["critic_loss"][k], nt["critic_loss"][k], rtol=RTOL, atol=ATOL)
            close(jt["critic_grads"][k], nt["critic_grads"][k], f"td3 update {u} critic {k} grads")
        if nt["stepped"]:
            close(jt["actor_grads"], nt["actor_grads"], f"td3 update {u} actor grads")


@pytest.mark.parametrize("activation", ["relu", "tanh"])
def test_ddpg_matches_numpy(activation):
    for u, (jt, nt, _) in enumerate(run_both("ddpg", activation, updates=2)):
        compare_half(jt, nt, f"ddpg update {u}")


def test_da_ddpg_matches_numpy():
    for u, (jt, nt, _) in enumerate(run_both("da_ddpg", "relu", updates=2)):
        for i in (0, 1):
            compare_half({k: v[i] for k, v in jt.items()}, nt[i], f"da_ddpg update {u} half {i}")


@pytest.mark.parametrize("algo", ["darc", "td3", "ddpg", "da_ddpg"])
def test_action_penalty_matches_numpy(algo):
    """agent.action_penalty adds c * mean(|pi(s)|^2) to every actor's loss; large enough here (against Q's
    scale in these random batches) that a missing or misplaced term moves the actor steps past tolerance."""
    traces = run_both(algo, "tanh", updates=3 if algo == "td3" else 2, action_penalty=0.7)
    for u, (jt, nt, _) in enumerate(traces):
        halves = (
            [({k: v[i] for k, v in jt.items()}, nt[i]) for i in (0, 1)]
            if isinstance(nt, list)
            else [(jt, nt)]
        )
        for h, (j, n) in enumerate(halves):
            np.testing.assert_allclose(
                j["actor_loss"], n["actor_loss"], rtol=RTOL, atol=ATOL, err_msg=f"{algo} {u}/{h}"
            )
            if n.get("stepped", True):
                close(j["actor_grads"], n["actor_grads"], f"{algo} update {u} half {h} actor grads")


def test_action_penalty_changes_the_actor_step():
    """The penalty is not a no-op: the same update with and without it moves the actor differently."""
    outs = []
    for c in (0.0, 0.7):
        cfg, agent, state = perturbed_start("ddpg", "tanh", c)
        batch = random_batch(jax.random.key(7), agent.minibatches)
        new, _, _ = agent.update_with_noise(state, batch, agent.sample_noise(jax.random.key(8), batch))
        outs.append(to_np(new.actors[0]))
    assert max(np.abs(a[0] - b[0]).max() for a, b in zip(*outs, strict=True)) > 1e-3


@pytest.mark.parametrize("algo", ["darc", "td3", "ddpg", "da_ddpg"])
def test_update_is_update_with_sampled_noise(algo):
    """``update(key)`` uses exactly ``sample_noise(key)``, so the reference tests cover ``update`` itself."""
    cfg = make_cfg(algo, "relu")
    agent = make_agent(cfg, OBS, ACT)
    state = agent.init(jax.random.key(1))
    batch = random_batch(jax.random.key(2), agent.minibatches)
    key = jax.random.key(3)
    s1, m1 = agent.update(state, batch, key)
    s2, m2, _ = agent.update_with_noise(state, batch, agent.sample_noise(key, batch))
    jax.tree.map(np.testing.assert_array_equal, (s1, m1), (s2, m2))


def test_smoothing_noise_distribution():
    cfg = AgentConfig(target_noise=0.2, target_noise_clip=0.3)
    agent = make_agent(cfg, OBS, ACT)
    shape = (2, 20000)
    batch = Transition(
        obs=jnp.zeros((*shape, OBS)),
        action=jnp.zeros((*shape, ACT)),
        reward=jnp.zeros(shape),
        next_obs=jnp.zeros((*shape, OBS)),
        terminal=jnp.zeros(shape, bool),
        truncated=jnp.zeros(shape, bool),
    )
    eps = np.asarray(agent.sample_noise(jax.random.key(4), batch))
    assert eps.shape == (2, 20000, ACT)
    assert np.abs(eps).max() <= 0.3 + 1e-7
    # Clipping N(0, 0.2) at 1.5 sigma puts P(|z| >= 1.5) = 13.4% of the mass exactly on the bounds.
    np.testing.assert_allclose(np.mean(np.abs(eps) >= 0.3 - 1e-7), 0.1336, atol=0.01)
    assert abs(eps.mean()) < 0.005
