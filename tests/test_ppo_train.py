"""agent.algo ppo: a tiny Brax PPO run through python -m darcjax.train writes the run folder that evaluate and
compare read (greedy success in metrics.csv and eval.json agree with a re-evaluation), and export refuses it
in one line."""

import json

import pytest

pytest.importorskip("brax")

from darcjax import compare, evaluate, export, train  # noqa: E402
from darcjax.config import ConfigError, builtin_config_path, load  # noqa: E402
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
