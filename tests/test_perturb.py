"""Evaluation under perturbation: the evaluation env drops the training noise and randomisation, and
``python -m darcjax.evaluate --perturb NAME=VALUE`` puts one back on purpose (checked on a hand-made run
folder of a freshly initialised agent, no training)."""

import contextlib
import io
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _tiny import TINY

from darcjax import config as cfglib
from darcjax import evaluate as evaluate_cli
from darcjax.algo import make_agent
from darcjax.checkpoints import Checkpoints
from darcjax.config import ConfigError
from darcjax.env import robot as rb
from darcjax.evaluate import parse_perturb
from darcjax.trainer import PERTURBATIONS, evaluation_env_fields, make_trainer

ROOT = Path(__file__).parent.parent
# a corridor (its walls within range of most beams, so dropped beams show) with a small bank
RUN = [*TINY, "env.arena=corridor_3m", "env.start_variants=4", "env.goal_candidates=8", "train.eval_envs=8"]
TRAINING = [
    "env.lidar_noise=0.02",
    "env.beam_dropout=0.2",
    "env.control_latency=1",
    "env.wheel_speed_scale=0.5",
]


def _make_run(d):
    """A one-seed run folder trained (nominally) with noise, dropped beams, latency and slow wheels, holding
    a last checkpoint of a fresh agent."""
    cfg = cfglib.load(ROOT / "configs" / "quick.yaml", [*RUN, *TRAINING])
    d.mkdir(parents=True)
    cfglib.dump(cfg, d / "config.yaml")
    (d / "run.json").write_text(json.dumps({"seeds": 1}))
    agent = make_agent(cfg.agent, 28, 2)
    ck = Checkpoints(d, cfg.train.keep_checkpoints)
    ck.save(
        80, {"agent": jax.vmap(agent.init)(jax.random.split(jax.random.PRNGKey(1), 1))}, {"env_steps": 80}
    )
    ck.close()
    return d


def test_the_evaluation_env_turns_every_randomisation_off_unless_perturbed():
    off = evaluation_env_fields()
    assert off == {
        "lidar_noise": 0.0,
        "obstacle_jitter": 0.0,
        "beam_dropout": 0.0,
        "wheel_speed_scale": (1.0, 1.0),
        "acceleration_scale": (1.0, 1.0),
        "control_latency": 0,
    }
    on = evaluation_env_fields({"latency": 1, "lidar_noise": 0.03, "robot": "burger"})
    assert on == {**off, "control_latency": 1, "lidar_noise": 0.03, "robot": "burger"}
    assert set(PERTURBATIONS.values()) <= set(cfglib.EnvConfig.model_fields)
    with pytest.raises(ConfigError, match="unknown perturbation 'arena'"):
        evaluation_env_fields({"arena": "maze"})
    assert parse_perturb(["beam_dropout=0.1", "wheel_speed_scale=[0.7, 1.0]", "robot=burger"]) == {
        "beam_dropout": 0.1,
        "wheel_speed_scale": [0.7, 1.0],
        "robot": "burger",
    }
    with pytest.raises(ValueError, match="NAME=VALUE"):
        parse_perturb(["latency"])


def test_robot_burger_drives_the_evaluation_env_at_burger_limits():
    cfg = cfglib.load(ROOT / "configs" / "quick.yaml", RUN)
    tr = make_trainer(cfg, eval_perturb={"robot": "burger"})
    assert tr.env.robot is rb.PROFILES["waffle"] and tr.eval_env.robot is rb.PROFILES["burger"]
    speeds = {}
    for name, env in (("train", tr.env), ("eval", tr.eval_env)):
        step = jax.jit(env.step)
        s = jax.jit(env.reset)(jax.random.key(0))
        s = s.replace(data=s.data.replace(qpos=jnp.array([0.0, 0.0, 0.0])), goal=jnp.array([9.0, 0.0]))
        for _ in range(3):  # full forward, then full left turn
            s = step(s, jnp.array([1.0, 0.0]))
        x = float(s.data.qpos[0])
        s = step(s, jnp.array([-1.0, 1.0]))  # v -> 0 (within 0.25 m/s of the last), w -> +w_max (within 0.32)
        speeds[name] = (x, float(s.obs[26]), float(s.obs[27]))
    # 0.25 m/s after one step (the acceleration limit), then each robot's own top speed
    np.testing.assert_allclose(speeds["train"][0], 0.1 * (0.25 + 0.26 + 0.26), rtol=1e-5)
    np.testing.assert_allclose(speeds["eval"][0], 0.1 * (0.22 + 0.22 + 0.22), rtol=1e-5)
    np.testing.assert_allclose(speeds["train"][1:], [0.01, 0.32], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(speeds["eval"][1:], [0.0, 0.32], rtol=1e-5, atol=1e-6)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return _make_run(tmp_path_factory.mktemp("perturb") / "run")


def test_a_perturbed_evaluation_differs_from_the_unperturbed_one_on_the_same_keys(run_dir, tmp_path):
    quiet = lambda *_: None  # noqa: E731
    base, base_out, cfg, base_env = evaluate_cli._evaluate(run_dir, None, 8, "last", quiet)
    # the run trained with noise, dropped beams, latency and slow wheels; its evaluation has none of them
    assert (cfg.env.beam_dropout, cfg.env.control_latency, cfg.env.wheel_speed_scale) == (0.2, 1, (0.5, 0.5))
    c = base_env.config
    assert (c.lidar_noise, c.beam_dropout, c.control_latency, c.wheel_speed_scale) == (
        0.0,
        0.0,
        0,
        (1.0, 1.0),
    )
    assert base["perturb"] == {}
    out_json = tmp_path / "e.json"
    args = ["--run", str(run_dir), "--episodes", "8", "--checkpoint", "last", "--json", str(out_json)]
    perturb = ["--perturb", "lidar_noise=0.03", "--perturb", "beam_dropout=0.1", "--perturb", "latency=1"]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert evaluate_cli.main([*args, *perturb]) == 0
    assert "perturbed: lidar_noise=0.03, beam_dropout=0.1, latency=1" in buf.getvalue()
    summary = json.loads(out_json.read_text())
    assert summary["perturb"] == {"lidar_noise": 0.03, "beam_dropout": 0.1, "latency": 1}
    assert summary["episodes"] == base["episodes"] == 8
    assert summary["mean_return"] != base["mean_return"]
    pert, pert_out, _, pert_env = evaluate_cli._evaluate(run_dir, None, 8, "last", quiet, summary["perturb"])
    c = pert_env.config
    assert (c.lidar_noise, c.beam_dropout, c.control_latency, c.wheel_speed_scale) == (
        0.03,
        0.1,
        1,
        (1.0, 1.0),
    )
    assert pert["mean_return"] == pytest.approx(summary["mean_return"])  # what the CLI ran
    traj_b, traj_p = (
        np.asarray(base_out.trajectory)[0],
        np.asarray(pert_out.trajectory)[0],
    )  # (steps, traces, 2)
    np.testing.assert_array_equal(traj_b[0], traj_p[0])  # the same starts (the same keys)
    moved = np.linalg.norm(traj_p[1] - traj_p[0], axis=-1)
    np.testing.assert_array_equal(moved, 0.0)  # latency: the first step executes the queued stop
    assert (np.linalg.norm(traj_b[1] - traj_b[0], axis=-1) > 0).all()  # where the unperturbed robots move


def test_an_unknown_perturbation_is_a_one_line_error(run_dir, capsys):
    with pytest.raises(SystemExit) as e:
        evaluate_cli.main(["--run", str(run_dir), "--checkpoint", "last", "--perturb", "arena=maze"])
    assert e.value.code == 2
    assert "unknown perturbation 'arena'" in capsys.readouterr().err


def test_a_range_of_wheel_speeds_evaluates_from_the_command_line(run_dir, tmp_path):
    # the docstring's own example: a list value (unhashable) in the perturbation
    out_json = tmp_path / "w.json"
    args = ["--run", str(run_dir), "--episodes", "4", "--checkpoint", "last", "--json", str(out_json)]
    with contextlib.redirect_stdout(io.StringIO()):
        assert evaluate_cli.main([*args, "--perturb", "wheel_speed_scale=[0.7, 1.0]"]) == 0
    assert json.loads(out_json.read_text())["perturb"] == {"wheel_speed_scale": [0.7, 1.0]}
