"""The policy shipped in ``darcjax/policies/general``: its files load in both runtimes and agree with each
other and with darcjax's own acting rule, its config is the one ``configs/general.yaml`` gives with the run's
host-memory and pool overrides, and its README's table is its held-out JSON, of the checkpoint it was
exported from."""

import json
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from darcjax import config as cfglib
from darcjax.deploy import load_policy, shipped
from darcjax.evaluate import SUITES
from darcjax.export import jax_policy

ROOT = Path(__file__).resolve().parents[1]
FOLDER = shipped.SHIPPED_DIR / "general"


def _observations(n: int) -> np.ndarray:
    """(n, 28) observations spread over the ranges the env produces (normalised beams in [0.03, 1], goal
    distance, heading, v, w), and the edge cases of an empty and a blocked scan."""
    rng = np.random.default_rng(0)
    obs = rng.uniform(0.0, 1.0, (n, 28)).astype(np.float32)
    obs[:, 25] = rng.uniform(-np.pi, np.pi, n)  # goal heading (rad)
    obs[0, :24], obs[1, :24] = 1.0, 0.12 / 3.5
    return obs


def test_general_ships_and_loads_by_name_in_torch_and_onnx():
    assert "general" in shipped.shipped_names()
    pytest.importorskip("onnxruntime")
    torch_policy, onnx_policy = load_policy("general"), load_policy("general", backend="onnx")
    assert torch_policy.folder == FOLDER
    obs = _observations(256)
    t, o = torch_policy.infer(obs), onnx_policy.infer(obs)
    np.testing.assert_allclose(o[1], t[1], atol=1e-5)  # the (v, w) command
    np.testing.assert_array_equal(o[2], t[2])  # which actor acted
    assert set(np.unique(t[2])) == {0, 1}, "both actors act somewhere: a DARC export with its critics"
    a = torch_policy.spec.action  # the command is the mapped action: v = (a0 + 1) / 2 v_max, w = a1 w_max
    np.testing.assert_allclose(
        t[1], np.stack([(t[0][:, 0] + 1) / 2 * a.v_max, t[0][:, 1] * a.w_max], 1), atol=1e-6
    )


def test_the_shipped_weights_act_as_darcjax_acts():
    spec, agent, state = jax_policy(FOLDER)
    obs = _observations(256)
    want = np.asarray(agent.act(state, jnp.asarray(obs), jax.random.PRNGKey(0), False))
    got = load_policy(FOLDER).infer(obs)[0]
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_its_config_is_what_configs_general_gives_with_the_runs_overrides():
    shipped_cfg = cfglib.load(FOLDER / "config.yaml")
    # The run's overrides: the host-memory guard for its three seeds' pools, which changes no learning, and
    # its evaluations on the held-out set (general.yaml's validation set did not exist then).
    want = cfglib.load(
        ROOT / "configs" / "general.yaml", ["pools.max_memory_gb=40", "train.eval_arena=heldout"]
    )
    # The run's config.yaml gives the decay as the count that `run` stood for in it.
    assert want.agent.lr_decay_updates == "run" and shipped_cfg.agent.lr_decay_updates == 117_200
    assert shipped_cfg.agent == want.agent_config()
    assert shipped_cfg.replace(agent={"lr_decay_updates": "run"}) == want
    spec_steps = json.loads((FOLDER / "policy.json").read_text())["source"]["env_steps"]
    assert spec_steps <= shipped_cfg.pools.ordinary_capacity
    spec = load_policy(FOLDER).spec
    assert spec.training["env"]["arena"] == "mix" and spec.training["env"]["lidar_beams"] == 24
    assert cfglib.from_dict(spec.training, source="policy.json").env == shipped_cfg.env


def test_its_readme_table_is_its_heldout_json():
    table = json.loads((FOLDER / "heldout.json").read_text())
    assert table["suite"] == "heldout" and set(table["sets"]) == set(SUITES["heldout"])
    readme = (FOLDER / "README.md").read_text()
    for name, row in table["sets"].items():
        assert row["episodes"] == 1000 and row["env_steps"] == table["env_steps"]
        line = re.search(rf"^\| `{name}`[^|]*\|(.*)\|$", readme, re.M)
        assert line is not None, name
        cells = [float(c) for c in line.group(1).split("|")]
        want = [
            row[k] for k in ("success_rate", "collision_rate", "timeout_rate", "spl", "mean_path_length_m")
        ]
        np.testing.assert_allclose(cells, want, atol=0.0051)
    # The table is of the checkpoint exported (the run's best: mid-run, not its last step), and that
    # checkpoint is one of the evaluations of the training curve shipped beside it.
    source = json.loads((FOLDER / "policy.json").read_text())["source"]
    assert source["env_steps"] == table["env_steps"] and source["checkpoint"] == table["checkpoint"] == "best"
    metrics = (FOLDER / "metrics.csv").read_text().splitlines()
    rows = [dict(zip(metrics[0].split(","), m.split(","), strict=True)) for m in metrics[1:]]
    assert {r["seed"] for r in rows} == {str(source["seed"])}
    evaluated = {int(float(r["env_steps"])) for r in rows if np.isfinite(float(r["eval_success_rate"]))}
    assert table["env_steps"] in evaluated
