"""Export: parity of the torch and ONNX runtime with the JAX acting rule, the CLI on a tiny trained run,
refusal of broken exports, and the sim-to-sim check."""

import json
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest
from _scripts import run_script
from _tiny import TINY as TINY_RUN

from darcjax import __version__
from darcjax import config as cfglib
from darcjax.algo import make_agent
from darcjax.config import Config
from darcjax.deploy import ExportError, load_policy, read_spec
from darcjax.export import export_agent, main, policy_tensors, sim_to_sim

ROOT = Path(__file__).parent.parent
N_OBS = 4096
SMALL = {"actor_hidden": [32, 32], "critic_hidden": [32, 32, 32]}
TINY = [*TINY_RUN, "train.total_env_steps=40"]  # half the run of tests/test_train.py


def random_obs(n=N_OBS, seed=0):
    """(n, 28) observations in the simulator's ranges: beams, goal distance, heading, v, w."""
    rng = np.random.default_rng(seed)
    beams = rng.uniform(0.12 / 3.5, 1.0, (n, 24))
    extra = np.stack(
        [
            rng.uniform(0, 15, n),
            rng.uniform(-np.pi, np.pi, n),
            rng.uniform(0, 0.26, n),
            rng.uniform(-1.82, 1.82, n),
        ],
        1,
    )
    return np.concatenate([beams, extra], 1).astype(np.float32)


def jax_rule(agent, state, obs, algo):
    """(action, chosen actor, |score margin|) of darcjax.algo's acting rule."""
    action = np.asarray(agent.act(state, obs, jax.random.PRNGKey(0), False))
    nets = agent.networks
    if len(state.actors) == 1:
        return action, np.zeros(len(obs), int), np.full(len(obs), np.inf)
    judges = {"darc": (0, 1), "da_ddpg": (0, 0)}[algo]
    scores = [
        nets.q(state.critics[j], obs, nets.pi(a, obs)) for a, j in zip(state.actors, judges, strict=True)
    ]
    s1, s2 = (np.asarray(s) for s in scores)
    return action, (s2 > s1).astype(int), np.abs(s2 - s1)


def check_parity(policy, agent, state, obs, algo):
    want, choice, margin = jax_rule(agent, state, obs, algo)
    action, command, actor = policy.infer(obs)
    # Float-level ties (|Q_1 - Q_2| below float32 noise) may go either way; there are next to none.
    clear = margin > 1e-5
    assert clear.mean() > 0.999
    np.testing.assert_allclose(action[clear], want[clear], atol=1e-5, rtol=0)
    np.testing.assert_array_equal(actor[clear], choice[clear])
    v = 0.5 * (np.clip(action[:, 0], -1, 1) + 1) * policy.spec.action.v_max
    np.testing.assert_allclose(command, np.stack([v, action[:, 1] * policy.spec.action.w_max], 1), atol=1e-6)
    return np.abs(action[clear] - want[clear]).max()


def _agent(algo, **agent_fields):
    cfg = Config().replace(agent={"algo": algo, **agent_fields})
    agent = make_agent(cfg.agent, 28, 2)
    return cfg, agent, agent.init(jax.random.PRNGKey(7))


@pytest.mark.parametrize("algo", ["darc", "da_ddpg", "td3", "ddpg"])
def test_torch_and_onnx_match_the_jax_acting_rule(tmp_path, algo):
    cfg, agent, state = _agent(algo, **SMALL)
    spec = export_agent(state, cfg, tmp_path, onnx=True)
    assert (spec.network.actors, spec.network.critics) == {
        "darc": (2, 2),
        "da_ddpg": (2, 1),
        "td3": (1, 0),
        "ddpg": (1, 0),
    }[algo]
    obs = random_obs()
    for backend in ("torch", "onnx"):
        check_parity(load_policy(tmp_path, backend=backend), agent, state, obs, algo)
    if spec.network.actors == 2:  # both actors are really used
        assert 0.01 < load_policy(tmp_path).infer(obs)[2].mean() < 0.99


def test_parity_with_the_papers_network_sizes(tmp_path):
    cfg, agent, state = _agent("darc")
    assert cfg.agent.actor_hidden == (300, 400, 400) and cfg.agent.critic_hidden == (300, 400, 400, 400)
    export_agent(state, cfg, tmp_path, onnx=True)
    obs = random_obs(seed=1)
    for backend in ("torch", "onnx"):
        check_parity(
            load_policy(tmp_path / "policy.onnx" if backend == "onnx" else tmp_path),
            agent,
            state,
            obs,
            "darc",
        )


@pytest.mark.parametrize("actor", [1, 2])
def test_one_darc_actor_alone(tmp_path, actor):
    cfg, agent, state = _agent("darc", **SMALL)
    spec = export_agent(state, cfg, tmp_path, actor=actor, onnx=True)
    assert (spec.network.actors, spec.network.critics, spec.source["actor"]) == (1, 0, actor)
    obs = random_obs(512)
    want = np.asarray(agent.networks.pi(state.actors[actor - 1], obs))
    for backend in ("torch", "onnx"):
        action, _, chosen = load_policy(tmp_path, backend=backend).infer(obs)
        np.testing.assert_allclose(action, want, atol=1e-5)
        assert not chosen.any()


def test_single_actor_algorithms_have_no_second_actor():
    _, _, state = _agent("ddpg", **SMALL)
    with pytest.raises(ValueError, match="1 actor"):
        policy_tensors(state, "ddpg", actor=2)


# --- the CLI on a tiny trained run -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_run(tiny_finished):
    return tiny_finished


@pytest.fixture(scope="module")
def exported(tiny_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("exported") / "tiny"
    r = subprocess.run(
        [sys.executable, "-m", "darcjax.export", "--run", str(tiny_run), "--out", str(out), "--onnx"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 0, r.stderr
    assert "exported darc (2 actor(s), 2 critic(s))" in r.stdout
    return out


def test_cli_writes_weights_json_and_onnx(exported, tiny_run):
    assert sorted(p.name for p in exported.iterdir()) == ["policy.json", "policy.onnx", "policy.safetensors"]
    assert b"pickle" not in (exported / "policy.safetensors").read_bytes()[:200]
    d = json.loads((exported / "policy.json").read_text())
    assert d["format_version"] == 1 and d["darcjax_version"] == __version__ and d["algorithm"] == "darc"
    assert d["network"] == {
        "obs_size": 28,
        "action_size": 2,
        "activation": "relu",
        "actor_hidden": [16, 16],
        "critic_hidden": [16, 16],
        "actors": 2,
        "critics": 2,
        "judges": [0, 1],
    }
    o = d["observation"]
    assert (o["beams"], o["min_range"], o["max_range"], o["range_scale"]) == (24, 0.12, 3.5, 3.5)
    assert o["fov"] == pytest.approx(np.pi) and len(o["beam_angles"]) == 24
    assert o["beam_angles"][0] == pytest.approx(-np.pi / 2) and o["beam_angles"][-1] == pytest.approx(
        np.pi / 2
    )
    assert o["extra"] == [
        "goal_distance_m",
        "goal_heading_rad",
        "linear_velocity_m_s",
        "angular_velocity_rad_s",
    ]
    cfg = cfglib.load(tiny_run / "config.yaml")
    assert d["action"] == {
        "v_max": 0.26,
        "w_max": cfg.env.max_angular_velocity or 1.82,
        "fixed_linear_velocity": None,
    }
    assert d["robot"]["name"] == cfg.env.robot
    assert d["limits"]["linear_acceleration"] == cfg.env.linear_acceleration
    assert d["limits"]["control_dt"] == cfg.env.control_dt
    assert d["limits"]["wheel_separation"] == 0.287 and d["limits"]["wheel_radius"] == 0.033
    assert d["source"]["run"] == str(tiny_run.absolute()) and d["source"]["env_steps"] > 0
    assert d["source"]["checkpoint"] == "best" and d["source"]["seed"] == 0
    assert d["onnx"]["opset"] == 17


def test_cli_export_matches_the_runs_agent(exported, tiny_run):
    from darcjax.evaluate import load_agent

    cfg, _, state, _ = load_agent(tiny_run, "best")
    one = jax.tree.map(lambda x: x[0], state)
    agent = make_agent(cfg.agent, 28, 2)
    obs = random_obs(1024, seed=3)
    for backend in ("torch", "onnx"):
        check_parity(load_policy(exported, backend=backend), agent, one, obs, "darc")


def test_cli_actor_and_checkpoint_choice(tiny_run, tmp_path):
    assert (
        main(["--run", str(tiny_run), "--out", str(tmp_path / "a2"), "--actor", "2", "--checkpoint", "last"])
        == 0
    )
    spec = read_spec(tmp_path / "a2")
    assert (spec.network.actors, spec.network.critics, spec.source["checkpoint"]) == (1, 0, "last")
    assert not (tmp_path / "a2" / "policy.onnx").exists()
    with pytest.raises(ExportError, match="lists no policy.onnx"):
        load_policy(tmp_path / "a2", backend="onnx")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--seed", "3"], "the run has 1 seed"),
        (["--checkpoint", "12345"], "no checkpoint at env step 12345"),
        (["--checkpoint", "soon"], "--checkpoint must be"),
        (["--actor", "3"], "invalid choice"),
    ],
)
def test_cli_refuses_bad_arguments(tiny_run, tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as e:
        main(["--run", str(tiny_run), "--out", str(tmp_path / "x"), *args])
    assert e.value.code == 2 and message in capsys.readouterr().err


def test_cli_refuses_a_missing_run_and_an_existing_export(tmp_path, exported, tiny_run, capsys):
    with pytest.raises(SystemExit):
        main(["--run", str(tmp_path / "nope"), "--out", str(tmp_path / "x")])
    assert "not a run folder" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--run", str(tiny_run), "--out", str(exported)])
    assert "--force" in capsys.readouterr().err


# --- broken exports are refused ------------------------------------------------------------------------------


@pytest.fixture
def copy(exported, tmp_path):
    import shutil

    return Path(shutil.copytree(exported, tmp_path / "copy"))


def test_missing_files_are_refused(copy, tmp_path):
    with pytest.raises(ExportError, match="no such export folder"):
        load_policy(tmp_path / "nothing")
    (copy / "policy.onnx").unlink()
    with pytest.raises(ExportError, match="policy.onnx: missing"):
        load_policy(copy, backend="onnx")
    (copy / "policy.safetensors").unlink()
    with pytest.raises(ExportError, match="policy.safetensors: missing"):
        load_policy(copy)
    (copy / "policy.json").unlink()
    with pytest.raises(ExportError, match="policy.json: no such file"):
        load_policy(copy)


def test_truncated_files_are_refused(copy):
    w = copy / "policy.safetensors"
    w.write_bytes(w.read_bytes()[:-100])
    with pytest.raises(ExportError, match="truncated"):
        load_policy(copy)
    w.write_bytes(b"")
    with pytest.raises(ExportError, match="truncated"):
        load_policy(copy)
    j = copy / "policy.json"
    j.write_text(j.read_text()[:-50])
    with pytest.raises(ExportError, match="truncated"):
        load_policy(copy)
    o = copy / "policy.onnx"
    o.write_bytes(o.read_bytes()[:-10])
    with pytest.raises(ExportError):
        load_policy(copy, backend="onnx")


def _edit_json(folder, fn):
    d = json.loads((folder / "policy.json").read_text())
    fn(d)
    (folder / "policy.json").write_text(json.dumps(d))


def test_mismatched_exports_are_refused(copy):
    _edit_json(copy, lambda d: d.update(format_version=2))
    with pytest.raises(ExportError, match="format_version 2, this runtime reads 1"):
        load_policy(copy)
    _edit_json(copy, lambda d: d.update(format_version=1))
    _edit_json(copy, lambda d: d["network"].update(actor_hidden=[16, 17]))
    with pytest.raises(
        ExportError, match=r"does not match the network in policy.json.*actors.0.hidden.1.weight"
    ):
        load_policy(copy)
    _edit_json(copy, lambda d: d["network"].update(actor_hidden=[16, 16], obs_size=30))
    with pytest.raises(ExportError, match="obs_size 30"):
        load_policy(copy)
    _edit_json(copy, lambda d: d["network"].update(obs_size=28, judges=[0]))
    with pytest.raises(ExportError, match="one judge each"):
        load_policy(copy)
    _edit_json(copy, lambda d: d["network"].update(judges=[0, 1]))
    load_policy(copy)  # restored: loads again
    # Same shapes, other values: the recorded SHA-256 catches a weights file from elsewhere.
    w = copy / "policy.safetensors"
    raw = bytearray(w.read_bytes())
    raw[-1] ^= 0xFF
    w.write_bytes(bytes(raw))
    with pytest.raises(ExportError, match="SHA-256"):
        load_policy(copy)
    _edit_json(copy, lambda d: d.update(format="something-else"))
    with pytest.raises(ExportError, match="not a darcjax policy"):
        load_policy(copy)


# --- sim to sim ------------------------------------------------------------------------------------------------


def test_sim_to_sim_torch_loop_reproduces_the_jax_rollout(exported):
    out = sim_to_sim(exported, episodes=4, max_steps=25)
    assert out["episodes"] == 4 and out["arena"] == "open"
    assert out["outcome_agreement"] == 1.0
    assert out["torch_success_rate"] == out["jax_success_rate"]
    assert out["max_return_diff"] < 1e-3
    assert out["torch"]["length"] == out["jax"]["length"]
    assert all(0 < n <= 25 for n in out["torch"]["length"])


def test_sim_to_sim_script(exported):
    lines = run_script(
        "sim_to_sim.py", "--export", str(exported), "--arena", "open", "--episodes", "2", "--max-steps", "10"
    )
    assert len(lines) == 1, "stdout holds only the JSON line (no library notices)"
    out = json.loads(lines[0])
    assert set(out) >= {"torch_success_rate", "jax_success_rate", "episodes"} and out["episodes"] == 2
    assert out["outcome_agreement"] == 1.0


def goal_seeking(state, gains=(3.0, 1.0)):
    """``state`` with actor i replaced by a proportional controller: full speed, w = tanh(gain_i * heading)
    (obs[25] is the heading error), so episodes end in successes as well as collisions and timeouts."""
    actors = []
    for p, gain in zip(state.actors, gains, strict=False):
        q = jax.tree.map(lambda x: np.zeros_like(np.asarray(x)), p)["params"]
        q["hidden_0"]["kernel"][25, 0], q["hidden_0"]["kernel"][25, 1] = 1.0, -1.0
        q["hidden_1"]["kernel"][0, 0] = q["hidden_1"]["kernel"][1, 1] = 1.0
        q["out"]["kernel"][0, 1], q["out"]["kernel"][1, 1] = gain, -gain
        q["out"]["bias"][0] = 3.0
        actors.append({"params": q})
    return state.replace(actors=tuple(actors))


@pytest.mark.parametrize("algo", ["darc", "td3"])
def test_sim_to_sim_with_a_goal_seeking_policy(tmp_path, algo):
    cfg = cfglib.load(ROOT / "configs" / "quick.yaml", [*TINY, f"agent.algo={algo}"])
    state = goal_seeking(make_agent(cfg.agent, 28, 2).init(jax.random.PRNGKey(0)))
    export_agent(state, cfg, tmp_path)
    out = sim_to_sim(tmp_path, "open", episodes=4, max_steps=400)
    assert out["outcome_agreement"] == 1.0 and out["max_return_diff"] < 1e-2
    assert out["torch_success_rate"] == out["jax_success_rate"] > 0


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_every_export_file_gets_the_mode_of_a_new_file(tmp_path, umask):
    import os
    import stat

    cfg, _, state = _agent("darc", **SMALL)
    old = os.umask(umask)
    try:
        export_agent(state, cfg, tmp_path / "e", onnx=True)
    finally:
        os.umask(old)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in (tmp_path / "e").iterdir()}
    assert modes == dict.fromkeys(["policy.json", "policy.onnx", "policy.safetensors"], 0o666 & ~umask)
