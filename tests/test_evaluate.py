"""``python -m darcjax.evaluate`` on hand-made run folders (a config, run.json and orbax checkpoints of
freshly initialised agents, no training): other beam counts load, a ``best`` that falls back to ``last`` says
so, and ``--plot`` draws each trace over the layout its episode ran in."""

import contextlib
import io
import json
from pathlib import Path

import jax
import numpy as np
import pytest
from _tiny import TINY

from darcjax import config as cfglib
from darcjax import evaluate as evaluate_cli
from darcjax import plotting
from darcjax.algo import make_agent
from darcjax.checkpoints import Checkpoints
from darcjax.env.layouts import Disc
from darcjax.evaluate import load_agent, load_checkpoint

ROOT = Path(__file__).parent.parent
BEAMS = 12  # not the default 24: the observation has 12 + 4 values
LAST, BEST = 80, 40  # env steps of the saved checkpoints


def _agent_state(cfg, seed):
    agent = make_agent(cfg.agent, cfg.env.lidar_beams + 4, 2)
    return jax.vmap(agent.init)(jax.random.split(jax.random.PRNGKey(seed), 1))


def _make_run(d, with_best):
    """A one-seed run folder of a 12-beam config: a last checkpoint at env step 80 (agent of key 1) and,
    if ``with_best``, a best one at 40 (agent of key 2)."""
    cfg = cfglib.load(
        ROOT / "configs" / "quick.yaml",
        [*TINY, f"env.lidar_beams={BEAMS}", "env.random_layouts=4", "train.eval_envs=8"],
    )
    d.mkdir(parents=True)
    cfglib.dump(cfg, d / "config.yaml")
    (d / "run.json").write_text(json.dumps({"seeds": 1}))
    ck = Checkpoints(d, cfg.train.keep_checkpoints)
    ck.save(LAST, {"agent": _agent_state(cfg, 1)}, {"env_steps": LAST})
    if with_best:
        ck.save_best(BEST, _agent_state(cfg, 2), {"env_steps": BEST, "success_rate": 0.5})
    ck.close()
    return d, cfg


def _same_tree(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_a_run_of_another_beam_count_loads_its_best_and_last_checkpoints(tmp_path):
    d, cfg = _make_run(tmp_path / "run", with_best=True)
    notes = []
    cfg_b, seeds, best, step_b, source_b = load_checkpoint(d, "best", log=notes.append)
    assert (seeds, step_b, source_b) == (1, BEST, "best") and notes == []
    _same_tree(best, _agent_state(cfg, 2))
    _, _, last, step_l = load_agent(d, "last")
    assert step_l == LAST
    _same_tree(last, _agent_state(cfg, 1))
    # the loaded actor takes the 12-beam observation
    agent = make_agent(cfg_b.agent, BEAMS + 4, 2)
    one = jax.tree.map(lambda x: x[0], best)
    action = agent.act(one, np.zeros(BEAMS + 4, np.float32), jax.random.PRNGKey(0), False)
    assert np.asarray(action).shape == (2,)


@pytest.fixture(scope="module")
def no_best_evaluation(tmp_path_factory):
    """``--checkpoint best`` on a run without best/, evaluated on the random arena (4 layouts) with a plot;
    captures what the CLI hands to plot_trajectories."""
    base = tmp_path_factory.mktemp("eval")
    d, _ = _make_run(base / "run", with_best=False)
    drawn = {}
    real = plotting.plot_trajectories

    def capture(env, outcomes, path=None, **kw):
        drawn.update(env=env, outcomes=outcomes)
        return real(env, outcomes, path, **kw)

    mp = pytest.MonkeyPatch()
    mp.setattr(plotting, "plot_trajectories", capture)
    out_json, png = base / "e.json", base / "t.png"
    args = ["--run", str(d), "--arena", "random", "--episodes", "8", "--checkpoint", "best"]
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            rc = evaluate_cli.main([*args, "--json", str(out_json), "--plot", str(png)])
    finally:
        mp.undo()
    return rc, buf.getvalue(), json.loads(out_json.read_text()), png, drawn


def test_best_falling_back_to_last_is_logged_and_recorded_as_last(tmp_path, no_best_evaluation):
    d, _ = _make_run(tmp_path / "run", with_best=False)
    notes = []
    *_, step, source = load_checkpoint(d, "best", log=notes.append)
    assert (step, source) == (LAST, "last")
    assert (
        len(notes) == 1
        and "no best checkpoint" in notes[0]
        and f"last checkpoint instead, at env step {LAST}" in notes[0]
    )
    rc, stdout, summary, _, _ = no_best_evaluation
    assert rc == 0
    assert summary["checkpoint"] == "last" and summary["checkpoint_requested"] == "best"
    assert summary["env_steps"] == LAST
    assert "no best checkpoint" in stdout and f"checkpoint last at {LAST} env steps" in stdout
    assert "checkpoint best" not in stdout
    # one line when the episodes start, with its seconds, before the results
    start = [line for line in stdout.splitlines() if line.startswith("episodes started ")]
    assert len(start) == 1 and float(start[0].split()[2]) > 0
    assert stdout.index("episodes started ") < stdout.index("checkpoint last at")


def test_plot_draws_each_trace_over_the_layout_it_ran_in(no_best_evaluation):
    rc, _, _, png, drawn = no_best_evaluation
    assert rc == 0 and png.stat().st_size > 5000
    env, out = drawn["env"], drawn["outcomes"]
    # the env the episodes ran in: the evaluation's (no noise, no jitter), not a rebuilt one
    assert (
        env.config.arena == "random" and env.config.lidar_noise == 0.0 and env.config.obstacle_jitter == 0.0
    )
    variant = np.asarray(out.variant)
    assert variant.shape == (8,) and len(set(variant.tolist())) > 1  # 8 traces over several layouts
    goals = np.asarray(env.bank.goals)
    for i, v in enumerate(variant):
        # each episode's goal is one of its variant's own candidates: it ran in env.variants[v]
        assert np.isclose(goals[v], out.goal[i]).all(axis=1).any()
    groups = plotting.trajectory_layouts(env, out)
    assert sorted(i for _, traces in groups for i in traces) == list(range(8))
    for layout, traces in groups:
        assert all(env.variants[variant[i]] is layout for i in traces)
    fig = plotting.plot_trajectories(env, out)
    assert len(fig.axes) == len(groups) == len(set(variant.tolist()))
    for ax, (layout, _) in zip(fig.axes, groups, strict=True):
        # walls and obstacles of that layout (its patches before the goal markers of its traces)
        n = len(layout.static_boxes()) + len(layout.obstacles)
        centres = [p.center for p in ax.patches[:n] if hasattr(p, "center")]
        discs = [(o.x, o.y) for o in layout.obstacles if isinstance(o, Disc)]
        np.testing.assert_allclose(sorted(centres), sorted(discs))


def test_a_run_of_another_beam_count_exports_and_acts_as_in_jax(tmp_path):
    from darcjax.deploy import load_policy
    from darcjax.export import export_run

    d, cfg = _make_run(tmp_path / "run", with_best=True)
    spec = export_run(d, tmp_path / "out")
    assert spec.network.obs_size == BEAMS + 4 and spec.observation.beams == BEAMS
    assert spec.source["checkpoint"] == "best" and spec.source["env_steps"] == BEST
    policy = load_policy(tmp_path / "out")
    obs = np.random.default_rng(0).uniform(-1, 1, (5, BEAMS + 4)).astype(np.float32)
    agent = make_agent(cfg.agent, BEAMS + 4, 2)
    one = jax.tree.map(lambda x: x[0], _agent_state(cfg, 2))
    want = np.stack([np.asarray(agent.act(one, o, jax.random.PRNGKey(0), False)) for o in obs])
    np.testing.assert_allclose(policy.infer(obs)[0], want, atol=1e-5)  # the action, before the mapping


def test_exporting_a_run_without_best_records_the_last_checkpoint(tmp_path):
    from darcjax.export import export_run

    d, _ = _make_run(tmp_path / "run", with_best=False)
    spec = export_run(d, tmp_path / "out")
    assert spec.source["checkpoint"] == "last" and spec.source["env_steps"] == LAST


def test_evaluating_again_in_one_process_reuses_the_evaluation_and_gives_the_same_results(
    tiny_finished, tmp_path, monkeypatch
):
    built = []
    real = evaluate_cli.make_evaluator
    monkeypatch.setattr(evaluate_cli, "make_evaluator", lambda *a: built.append(a) or real(*a))
    evaluate_cli.EVALUATORS.clear()
    outs = []
    for i, extra in enumerate(([], [], ["--perturb", "lidar_noise=0.03"])):
        out = tmp_path / f"{i}.json"
        args = ["--run", str(tiny_finished), "--episodes", "8", "--checkpoint", "last", "--json", str(out)]
        assert evaluate_cli.main([*args, *extra]) == 0
        outs.append(json.loads(out.read_text()))
    assert len(built) == 2  # the repeat built nothing; the perturbed evaluation its own env
    assert outs[1] == outs[0] and outs[2]["perturb"] == {"lidar_noise": 0.03}
