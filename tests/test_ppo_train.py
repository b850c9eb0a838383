"""agent.algo ppo: a tiny Brax PPO run through python -m darcjax.train writes the run folder that evaluate and
compare read (greedy success in metrics.csv and eval.json agree with a re-evaluation), and export refuses it
in one line."""

import json

import pytest

pytest.importorskip("brax")

import jax  # noqa: E402

from darcjax import compare, evaluate, export, train  # noqa: E402
from darcjax.config import ConfigError, builtin_config_path, load  # noqa: E402
from darcjax.ppo_train import COMPILE_EVENTS, CompileClock  # noqa: E402
from darcjax.runlog import read_metrics  # noqa: E402

TINY_PPO = [
    "agent.algo=ppo",
    "env.num_envs=16",
    "env.max_steps=50",
    "agent.actor_hidden=[32, 32]",
    "agent.critic_hidden=[32, 32]",
    "ppo.batch_size=16",
    "ppo.num_minibatches=4",
    "ppo.unroll_length=10",
    "train.total_env_steps=4000",
    "train.eval_every=2000",
    "train.eval_envs=8",
    "train.eval_episodes=8",
]


@pytest.mark.slow
def test_ppo_run_folder(tmp_path, capsys):
    run = tmp_path / "ppo"
    args = ["--config", str(builtin_config_path("quick"))] + [x for s in TINY_PPO for x in ("--set", s)]
    assert train.main([*args, "--out", str(run)]) == 0
    for name in ("config.yaml", "run.json", "metrics.csv", "eval.json", "tb", "checkpoints", "best"):
        assert (run / name).exists(), name
    rows = read_metrics(run)
    # brax rounds the epochs to whole updates (16 envs x 10 steps x 4 minibatches x 16 / 16 = 2,560 steps)
    assert [r["env_steps"] for r in rows] == [2560, 5120]
    assert all(0.0 <= r["eval_success_rate"] <= 1.0 for r in rows)
    # Brax compiles its training step in the first epoch: compile_s is measured, cumulative, and kept out
    # of wall_s, from which env_steps_per_s is computed.
    assert 0 < rows[0]["compile_s"] <= rows[1]["compile_s"] and rows[0]["wall_s"] > 0
    assert rows[1]["env_steps_per_s"] == pytest.approx(5120 / rows[1]["wall_s"], rel=1e-3)
    final = json.loads((run / "eval.json").read_text())["final"]
    assert final["env_steps"] == 5120 and final["episodes"] == 8
    # the final row's greedy evaluation and eval.json's ran the same episodes (same keys, same policy)
    assert final["success_rate"] == rows[-1]["eval_success_rate"]
    assert final["mean_return"] == pytest.approx(rows[-1]["eval_mean_return"], rel=1e-5)
    summary, _, _ = evaluate.evaluate_run(run, episodes=8, which="last", log=lambda *_: None)
    assert summary["episodes"] == 8 and summary["env_steps"] == 5120
    assert compare.main([str(run)]) == 0
    with pytest.raises(SystemExit) as e:
        export.main(["--run", str(run), "--out", str(tmp_path / "exported")])
    assert e.value.code == 2
    assert "agent.algo ppo is not exported" in capsys.readouterr().err
    assert not (tmp_path / "exported").exists()


def test_ppo_batches_must_fit_the_envs():
    with pytest.raises(ConfigError, match="multiple of env.num_envs"):
        load(builtin_config_path("quick"), ["agent.algo=ppo", "env.num_envs=48"])
    assert load(builtin_config_path("ppo")).agent.algo == "ppo"


def test_compile_clock_counts_overlapping_spans_once():
    trace, lower, xla = COMPILE_EVENTS
    with CompileClock() as clock:
        # spans (s): [0, 2] and a nested [0.5, 1], [1.5, 3] overlapping the first, [5, 6] apart: union 4 s
        jax.monitoring.record_event_time_span(trace, 100.0, 102.0)
        jax.monitoring.record_event_time_span(trace, 100.5, 101.0)
        jax.monitoring.record_event_time_span(lower, 101.5, 103.0)
        jax.monitoring.record_event_time_span(xla, 105.0, 106.0)
        jax.monitoring.record_event_time_span("/jax/some/other_event", 110.0, 120.0)  # not a compile
        assert clock.seconds() == pytest.approx(4.0)
    jax.monitoring.record_event_time_span(xla, 200.0, 210.0)  # after the block: not counted
    assert clock.seconds() == pytest.approx(4.0)


def test_compile_clock_sees_a_real_compile():
    import jax.numpy as jnp

    with CompileClock() as clock:
        f = jax.jit(lambda x: jnp.sin(x) @ x.T)
        f(jnp.ones((8, 8))).block_until_ready()
        first = clock.seconds()
        f(jnp.ones((8, 8))).block_until_ready()  # cached: no new compile
    assert first > 0 and clock.seconds() == first


def test_ppo_act_refuses_exploration_noise_and_acts_without_it():
    """PPO's acting rule shares the off-policy agents' signature but explores with its own spread."""
    import jax.numpy as jnp

    from darcjax.algo import make_agent

    cfg = load(builtin_config_path("ppo"))
    agent = make_agent(cfg.agent, 28, 2)
    state = agent.init(jax.random.PRNGKey(0))
    obs = jnp.zeros((3, 28))
    greedy = agent.act(state, obs, jax.random.PRNGKey(1))
    assert greedy.shape == (3, 2)
    with pytest.raises(ValueError, match="no exploration noise"):
        agent.act(state, obs, jax.random.PRNGKey(1), True, jnp.full((3, 1), 0.2))
