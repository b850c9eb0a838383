"""The reference pipeline (benchmarks/reference): the torch DARC update against test_algo_reference's NumPy
float64 computation of algorithm.md section 3, the NumPy dual pool against hand-computed answers and
against darcjax's JAX pools, the torch <-> darcjax weight copy, and the loop's schedule on a tiny config."""

from __future__ import annotations

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _tiny import TINY
from test_algo_reference import (
    ACT,
    ATOL,
    OBS,
    RTOL,
    NpState,
    close,
    np_batch,
    np_darc,
    perturbed_start,
    random_batch,
)

torch = pytest.importorskip("torch")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/ sits beside darcjax/, not in it

from benchmarks.reference import bridge  # noqa: E402
from benchmarks.reference import train as reftrain  # noqa: E402
from benchmarks.reference.darc import Darc  # noqa: E402
from benchmarks.reference.pools import DualPool, quantile_rank  # noqa: E402
from darcjax import config as cfglib  # noqa: E402
from darcjax.algo import Transition, make_agent  # noqa: E402
from darcjax.algo import pools as jpools  # noqa: E402
from darcjax.config import AgentConfig, PoolsConfig  # noqa: E402

# ---------------------------------------------------------------- the torch DARC update


def torch_minibatches(darc: Darc, batch: Transition) -> tuple[dict, dict]:
    return tuple(
        darc.to_tensors(
            {k: np.array(getattr(batch, k)[i]) for k in ("obs", "action", "reward", "next_obs", "terminal")}
        )
        for i in (0, 1)
    )


@pytest.mark.parametrize("activation", ["relu", "tanh"])
def test_torch_darc_update_matches_numpy(activation):
    """Two cross updates from the same start: targets y, losses, and every network (online and target) after
    each update equal the NumPy float64 computation of test_algo_reference."""
    cfg, agent, state = perturbed_start("darc", activation)
    st = NpState(state, cfg)
    darc = Darc(cfg, OBS, ACT)
    bridge.load_agent_state(darc, state)
    for u in range(2):
        batch = random_batch(jax.random.key(100 + u), 2)
        noise = np.asarray(agent.sample_noise(jax.random.key(200 + u), batch))
        expected = np_darc(st, np_batch(batch), noise.astype(np.float64), cfg)
        out = darc.update(torch_minibatches(darc, batch), torch.tensor(noise))
        for i in (0, 1):
            np.testing.assert_allclose(out["y"][i].numpy(), expected[i]["y"], rtol=RTOL, atol=ATOL)
        for k in ("critic_loss", "actor_loss"):
            want = 0.5 * (expected[0][k] + expected[1][k])
            np.testing.assert_allclose(float(out[k]), want, rtol=RTOL, atol=ATOL, err_msg=f"update {u} {k}")
        got = bridge.agent_state(darc)
        for kind, trees, layers in (
            ("actor", got.actors, st.actors),
            ("critic", got.critics, st.critics),
            ("target actor", got.target_actors, st.t_actors),
            ("target critic", got.target_critics, st.t_critics),
        ):
            for i in (0, 1):
                close(trees[i], layers[i], f"update {u}: {kind} {i}")
    assert darc.updates == 2


def test_target_noise_is_clipped_gaussian():
    cfg = AgentConfig(target_noise=0.2, target_noise_clip=0.3, actor_hidden=(4,), critic_hidden=(4, 4))
    eps = Darc(cfg, OBS, ACT).sample_noise(20000).numpy()
    assert eps.shape == (2, 20000, ACT)
    assert np.abs(eps).max() <= 0.3 + 1e-7
    # Clipping N(0, 0.2) at 1.5 sigma puts P(|z| >= 1.5) = 13.4% of the mass on the bounds.
    np.testing.assert_allclose(np.mean(np.abs(eps) >= 0.3 - 1e-7), 0.1336, atol=0.01)


def test_init_is_flax_dense_default():
    """LeCun-normal kernels truncated at 2 sigma (std 1/sqrt(fan_in) after flax's rescaling), zero biases."""
    darc = Darc(AgentConfig(), 28, 2)
    layer = darc.critics[0].hidden[1]  # 302 -> 400: the action joins here
    w = layer.weight.detach().numpy()
    assert w.shape == (400, 302)
    np.testing.assert_allclose(w.std(), 1 / np.sqrt(302), rtol=0.02)
    assert np.abs(w).max() <= 2 / np.sqrt(302) / 0.87962566103423978 + 1e-6
    assert all(
        float(b.detach().abs().max()) == 0.0
        for n, b in darc.actors[1].named_parameters()
        if n.endswith("bias")
    )
    # Each network draws its own weights.
    assert not np.allclose(
        darc.actors[0].out.weight.detach().numpy(), darc.actors[1].out.weight.detach().numpy()
    )


# ---------------------------------------------------------------- weight copy


def test_weight_copy_round_trip():
    """torch -> darcjax AgentState: darcjax's networks and acting rule give the torch outputs; and back to
    torch, the state dicts are the same numbers."""
    cfg = AgentConfig(actor_hidden=(32, 24), critic_hidden=(32, 24, 16), activation="tanh")
    darc = Darc(cfg, OBS, ACT, seed=3)
    st = bridge.agent_state(darc)
    agent = make_agent(cfg, OBS, ACT)
    nets = agent.networks
    obs = np.random.default_rng(0).standard_normal((64, OBS)).astype(np.float32)
    act = np.random.default_rng(1).uniform(-1, 1, (64, ACT)).astype(np.float32)
    with torch.no_grad():
        t_obs, t_act = torch.from_numpy(obs), torch.from_numpy(act)
        for i in (0, 1):
            np.testing.assert_allclose(
                np.asarray(nets.pi(st.actors[i], obs)), darc.actors[i](t_obs).numpy(), rtol=1e-5, atol=1e-6
            )
            np.testing.assert_allclose(
                np.asarray(nets.q(st.critics[i], obs, act)),
                darc.critics[i](t_obs, t_act).numpy(),
                rtol=1e-5,
                atol=1e-5,
            )
            np.testing.assert_allclose(
                np.asarray(nets.pi(st.target_actors[i], obs)),
                darc.target_actors[i](t_obs).numpy(),
                rtol=1e-5,
                atol=1e-6,
            )
    greedy_jax = np.asarray(agent.act(st, jnp.asarray(obs), jax.random.key(0), False))
    np.testing.assert_allclose(greedy_jax, darc.act(obs), rtol=1e-5, atol=1e-6)
    other = Darc(cfg, OBS, ACT, seed=4)
    bridge.load_agent_state(other, st)
    for mods_a, mods_b in (
        (darc.actors, other.actors),
        (darc.critics, other.critics),
        (darc.target_actors, other.target_actors),
        (darc.target_critics, other.target_critics),
    ):
        for a, b in zip(mods_a, mods_b, strict=True):
            for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
                assert ka == kb
                np.testing.assert_array_equal(va.numpy(), vb.numpy())


# ---------------------------------------------------------------- the NumPy dual pool


def pools_cfg(**kw) -> PoolsConfig:
    base = {"ordinary_capacity": 8, "excellent_capacity": 4, "excellent_quantile": 0.25, "mix_ratio": 0.5}
    return PoolsConfig(**{**base, **kw})


def row(reward: float, marker: float = 0.0) -> dict:
    """A transition whose obs carries ``marker`` and whose next_obs carries its reward (to find it again)."""
    return {
        "obs": np.full(3, marker, np.float32),
        "action": np.zeros(2, np.float32),
        "reward": np.float32(reward),
        "next_obs": np.full(3, reward, np.float32),
        "terminal": False,
        "truncated": False,
    }


def test_threshold_hand_computed():
    pool = DualPool(pools_cfg(ordinary_capacity=16, excellent_capacity=16, excellent_quantile=0.3), 3, 2)
    assert pool.threshold == np.inf
    for r in (3, 0, 9, 5, 1, 7, 2, 8, 6, 4):
        pool.add(row(r))
    assert pool.excellent.size == 0  # nothing admitted before the first re-partition
    pool.repartition()
    # N = 10, k = floor(10 * 0.3) = 3: the threshold is the 4th largest reward, 6; 9, 8, 7 are excellent.
    assert pool.threshold == 6.0
    assert pool.excellent.size == 3
    np.testing.assert_array_equal(pool.excellent.data["reward"][:3], [9, 8, 7])  # best first
    # New transitions strictly above the threshold also go to the excellent pool; a tie does not.
    pool.add(row(6.5))
    pool.add(row(6.0))
    pool.add(row(-1.0))
    assert pool.ordinary.size == 13
    assert pool.excellent.size == 4
    assert pool.excellent.data["reward"][3] == 6.5


@pytest.mark.parametrize(
    "rewards, quantile, threshold, admitted",
    [
        ([1, 1, 1, 0], 0.5, 1.0, 0),  # k = 2: the 3rd largest is a tie at 1, left out
        ([4, 2, 3], 0.0, 4.0, 0),  # k = 0: the threshold is the maximum
        ([4, 2, 3], 1.0, -np.inf, 3),  # k = N: everything is excellent
        ([4, 2, 3], 0.9, 2.0, 2),  # k = floor(2.7) = 2
        ([], 0.5, np.inf, 0),  # an empty pool admits nothing
    ],
)
def test_threshold_edges(rewards, quantile, threshold, admitted):
    pool = DualPool(pools_cfg(excellent_quantile=quantile), 3, 2)
    for r in rewards:
        pool.add(row(r))
    pool.repartition()
    assert pool.threshold == threshold
    assert pool.excellent.size == admitted


def test_quantile_rank_is_exact():
    # floor(100 * 0.29) in floats is 28 (0.29 * 100 = 28.999999999999996); P to 4 places gives 29.
    assert quantile_rank(100, 0.29) == 29
    assert quantile_rank(3, 1 / 3) == 0
    assert quantile_rank(30000, 1 / 3) == 9999  # P taken as 0.3333
    assert quantile_rank(7, 1.0) == 7


def test_ring_wraps_and_keeps_pinned_demonstrations():
    demos = {k: np.stack([row(r, marker=1)[k] for r in (100, 101)]) for k in row(0)}
    pool = DualPool(pools_cfg(ordinary_capacity=4, excellent_capacity=4, excellent_quantile=0.5), 3, 2, demos)
    assert pool.excellent.size == 2 and pool.excellent.pinned == 2
    for r in range(6):  # 0..5 into a 4-row ordinary ring: 4 and 5 overwrite 0 and 1
        pool.add(row(r))
    np.testing.assert_array_equal(pool.ordinary.data["reward"], [4, 5, 2, 3])
    assert pool.ordinary.size == 4 and pool.ordinary.ptr == 2
    pool.repartition()  # threshold: k = 2, the 3rd largest of {2, 3, 4, 5} = 3; 5 and 4 go in after the demos
    assert pool.threshold == 3.0
    np.testing.assert_array_equal(pool.excellent.data["reward"], [100, 101, 5, 4])
    pool.add(row(9))  # the unpinned part [2, 4) wraps: 9 replaces the oldest unpinned row
    np.testing.assert_array_equal(pool.excellent.data["reward"], [100, 101, 9, 4])
    assert pool.excellent.size == 4


def test_batch_mix_hand_computed():
    pool = DualPool(pools_cfg(ordinary_capacity=64, excellent_capacity=64, mix_ratio=0.7), 3, 2)
    for r in range(20):
        pool.ordinary.add(row(r, marker=0))
    for r in range(8):
        pool.excellent.add(row(100 + r, marker=1))
    rng = np.random.default_rng(0)
    seen_positions = np.zeros(10)
    for _ in range(200):
        b = pool.sample(rng, 10)
        exc = b["obs"][:, 0] == 1
        assert exc.sum() == 7  # round(10 * 0.7)
        np.testing.assert_array_equal(b["next_obs"][:, 0], b["reward"])  # rows are whole transitions
        assert set(b["reward"][exc]) <= set(range(100, 108)) and set(b["reward"][~exc]) <= set(range(20))
        seen_positions += exc
    assert (seen_positions > 100).all() and (seen_positions < 180).all()  # shuffled: each slot ~ 0.7 * 200
    # round half up: 10 * 0.25 = 2.5 -> 3.
    pool.mix_ratio = 0.25
    assert (pool.sample(rng, 10)["obs"][:, 0] == 1).sum() == 3
    # Fewer valid excellent rows than the share: the whole batch is ordinary.
    pool.mix_ratio = 0.7
    assert (pool.sample(rng, 16)["obs"][:, 0] == 1).sum() == 0  # wants 11, holds 8
    # An empty ordinary pool: all from the excellent one, unless M = 0 (then it is never read).
    empty = DualPool(pools_cfg(mix_ratio=0.5), 3, 2)
    empty.excellent.add(row(7, marker=1))
    assert (empty.sample(rng, 6)["obs"][:, 0] == 1).all()
    empty.mix_ratio = 0.0
    assert (empty.sample(rng, 6)["obs"][:, 0] == 0).all()


def test_pool_contents_match_darcjax_pools():
    """The same stream of transitions and re-partitions: the same threshold and the same valid rows as
    darcjax.algo.pools (whose own tests check it)."""
    cfg = PoolsConfig(ordinary_capacity=40, excellent_capacity=9, excellent_quantile=0.2, mix_ratio=0.7)
    rng = np.random.default_rng(5)
    n, obs_size = 130, 3
    stream = Transition(
        obs=rng.standard_normal((n, obs_size)).astype(np.float32),
        action=rng.uniform(-1, 1, (n, 2)).astype(np.float32),
        reward=np.round(rng.standard_normal(n), 1).astype(np.float32),  # rounded: ties occur
        next_obs=rng.standard_normal((n, obs_size)).astype(np.float32),
        terminal=rng.random(n) < 0.2,
        truncated=rng.random(n) < 0.1,
    )
    ours = DualPool(cfg, obs_size, 2)
    theirs = jpools.init(cfg, obs_size, 2)
    insert = jax.jit(jpools.insert)
    wrapped = 0
    for start in range(0, n, 10):
        chunk = jax.tree.map(lambda x, s=start: x[s : s + 10], stream)
        for i in range(10):
            before = ours.excellent.ptr
            ours.add(
                {
                    k: getattr(chunk, k)[i]
                    for k in ("obs", "action", "reward", "next_obs", "terminal", "truncated")
                }
            )
            wrapped += ours.excellent.ptr < before  # a write at the last row wrapped the excellent ring
        theirs = insert(theirs, chunk)
        if (start // 10) % 3 == 0:
            ours.repartition()
            theirs = jpools.repartition(theirs)
        assert float(ours.threshold) == float(theirs.threshold)
        for mine, ring in ((ours.ordinary, theirs.ordinary), (ours.excellent, theirs.excellent)):
            valid = jpools.valid_rows(ring)
            assert mine.size == int(ring.size) and mine.ptr == int(ring.ptr)
            for k in ("obs", "action", "reward", "next_obs", "terminal", "truncated"):
                np.testing.assert_array_equal(mine.data[k][: mine.size], getattr(valid, k), err_msg=k)
    assert wrapped > 0 and n > cfg.ordinary_capacity  # both rings wrapped along the way


# ---------------------------------------------------------------- the loop


def test_loop_follows_darcjax_schedule():
    """A tiny config: warm-up as darcjax's, U updates per num_envs steps, evaluations every eval_every
    trained steps and at the end, each row's env steps counted with the warm-up."""
    cfg = cfglib.load(cfglib.builtin_config_path("quick"), [*TINY, "train.total_env_steps=60"])
    rows = []
    final = reftrain.run(cfg, evaluate=True, emit=rows.append, torch_threads=1)
    warm = 64  # ceil(64 / 4) * 4
    trained = 60  # three darcjax chunks of 5 iterations of 4 envs
    assert final["warmup_steps"] == warm and final["trained_steps"] == trained
    assert final["env_steps"] == warm + trained
    assert final["updates"] == trained // 4 * 1
    evals = [r for r in rows if "eval_success_rate" in r]
    assert [r["trained_steps"] for r in evals] == [40, 60]  # eval_every 40, and the last step
    assert [r["trained_steps"] for r in rows] == [20, 40, 60]  # one row per darcjax chunk of 20 steps
    assert all(r["env_steps"] == warm + r["trained_steps"] for r in rows)
    assert all(r["eval_episodes"] == 4 for r in evals)
    assert 0.0 <= evals[-1]["eval_success_rate"] <= 1.0
    assert final["best_eval"] is not None
    assert final["stopped"] == "steps"


def test_cli_refuses_other_algorithms(capsys):
    with pytest.raises(SystemExit) as e:
        reftrain.parse_args(["--set", "agent.algo=td3"])
    assert e.value.code == 2
    assert "DARC only" in capsys.readouterr().err


@pytest.mark.parametrize(
    "field", ["agent.exploration_noise_max=0.4", "agent.lr_decay_updates=100", "agent.action_penalty=0.5"]
)
def test_cli_refuses_what_it_does_not_implement(capsys, field):
    with pytest.raises(SystemExit) as e:
        reftrain.parse_args(["--set", field])
    assert e.value.code == 2
    assert field.split("=")[0] in capsys.readouterr().err
    reftrain.parse_args([])  # the shipped quick.yaml has none of them


def test_darc_refuses_what_it_does_not_implement_outside_the_cli():
    """reference_vs_darcjax and other callers of run() build Darc without the CLI's check."""
    with pytest.raises(ValueError, match="agent.action_penalty"):
        Darc(AgentConfig(action_penalty=0.5), 28, 2)
    with pytest.raises(ValueError, match="agent.compute_dtype"):
        Darc(AgentConfig(compute_dtype="bfloat16"), 28, 2)
    Darc(AgentConfig(actor_hidden=(4,), critic_hidden=(4, 4)), 28, 2)  # the paper's fields: built
