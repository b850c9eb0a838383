"""Training on the layout mix and the held-out benchmark end to end: the expert planner reaches the goal on
a sample of every family's layouts (training and held-out), configs/general_cpu.yaml trains a few chunks
through darcjax.train.run, and ``python -m darcjax.evaluate --suite heldout`` reports every held-out set."""

import json
from pathlib import Path

import jax
import numpy as np
import pytest

from darcjax import config as cfglib
from darcjax.env import make
from darcjax.env.families import HELDOUT_SUITE
from darcjax.planner import make_planner, make_planner_rollout

ROOT = Path(__file__).parent.parent
GENERAL = cfglib.load(ROOT / "configs" / "general.yaml")

BANKS = {
    # every training family, two layouts each; and the held-out and validation sets' first eight layouts
    "mix": {"mix": {f: 1.0 for f in cfglib.MIX_FAMILIES}, "mix_layouts": 8},
    "heldout": {"heldout_layouts": 8},
    "validation": {"validation_layouts": 8},
}


@pytest.mark.slow
@pytest.mark.parametrize("arena", list(BANKS))
def test_the_planner_reaches_the_goal_in_every_sampled_layout(arena):
    env = make(arena, GENERAL.env, GENERAL.reward, goal_candidates=16, **BANKS[arena])
    names = {v.name for v in env.variants}
    assert names == ({*cfglib.MIX_FAMILIES} if arena == "mix" else {"corridor", "rooms"})
    n = 2 * env.num_variants  # two goals in each layout
    rollout = jax.jit(make_planner_rollout(env, make_planner(env, GENERAL.planner), n))
    out, _ = jax.device_get(
        rollout(jax.random.split(jax.random.PRNGKey(0), n), np.arange(n) % env.num_variants)
    )
    assert out.success.all(), [
        (env.variants[i % env.num_variants].name, bool(c), bool(t))
        for i, (s, c, t) in enumerate(zip(out.success, out.collision, out.timeout, strict=True))
        if not s
    ]
    # they drove there: at least the grid's straight-line share of the shortest path, at most a detour
    assert (out.path_length >= 0.9 * out.shortest_path).all()


@pytest.fixture(scope="module")
def general_run(tmp_path_factory):
    from darcjax.train import run

    cfg = cfglib.load(ROOT / "configs" / "general_cpu.yaml")
    d = tmp_path_factory.mktemp("general") / "run"
    return d, cfg, run(cfg, d, progress=False, log=lambda *_: None)


@pytest.mark.slow
def test_the_mix_trains_end_to_end_on_a_cpu(general_run):
    from darcjax.runlog import read_metrics
    from darcjax.trainer import make_trainer

    d, cfg, result = general_run
    assert cfg.env.arena == "mix" and cfg.train.eval_arena == "validation"
    rows = read_metrics(d)
    assert len(rows) == 4  # 160 env steps in chunks of 5 iterations x 8 environments
    assert all(np.isfinite(r["critic_loss"]) for r in rows)
    # evaluated on the validation set, one episode on each of its 8 layouts
    assert result.final["episodes"] == 8
    evaluated = [r for r in rows if not np.isnan(r["eval_success_rate"])]
    assert len(evaluated) == 2
    ev = json.loads((d / "eval.json").read_text())["final"]
    assert ev["success_rate"] + ev["collision_rate"] + ev["timeout_rate"] == pytest.approx(1.0)
    # the training environments started on distinct layouts of the mix
    tr = make_trainer(cfg)
    state = jax.jit(tr.init)(jax.random.PRNGKey(0))
    assert len(set(np.asarray(state.env.variant).tolist())) == cfg.env.num_envs
    assert tr.eval_env.config.arena == "validation" and tr.eval_env.num_variants == 8


@pytest.mark.slow
def test_evaluate_suite_heldout_prints_and_writes_every_set(general_run, tmp_path, capsys):
    from darcjax.evaluate import main as evaluate_main

    d, _, _ = general_run
    out = tmp_path / "suite.json"
    assert evaluate_main(["--run", str(d), "--suite", "heldout", "--episodes", "3", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["suite"] == "heldout" and list(res["sets"]) == list(HELDOUT_SUITE)
    for name, s in res["sets"].items():
        assert s["arena"] == name and s["episodes"] == 3
        assert s["success_rate"] + s["collision_rate"] + s["timeout_rate"] == pytest.approx(1.0)
        assert {"spl", "mean_path_length_m", "per_seed"} <= set(s)
    printed = capsys.readouterr().out
    for name in HELDOUT_SUITE:
        assert any(line.startswith(name) for line in printed.splitlines())
    with pytest.raises(SystemExit) as e:
        evaluate_main(["--run", str(d), "--suite", "heldout", "--arena", "maze"])
    assert e.value.code == 2
