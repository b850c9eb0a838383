"""benchmarks/actor_saturation.py: the saturation summary against hand-counted actions, and the script on a
tiny run whose actor is set by hand to the corner of the action square."""

import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/ sits beside darcjax/, not in it

from benchmarks import actor_saturation  # noqa: E402


def test_saturation_hand_counted():
    actions = np.array([[1.0, -1.0], [0.995, 0.2], [0.5, -0.999], [-1.0, 0.0]], np.float32)
    got = actor_saturation.saturation(actions)
    assert got["saturated"] == [0.75, 0.5]  # |a| > 0.99: 3 of 4 in v, 2 of 4 in w
    np.testing.assert_allclose(got["mean_action"], [0.37375, -0.44975], atol=1e-4)


def test_script_reports_a_cornered_actor(tiny_finished, capsys):
    """A run whose first actor's output layer is pushed to +-large bias reads as saturated at that corner."""
    from darcjax.run_folder import load_checkpoint

    cfg, seeds, state, step, _ = load_checkpoint(tiny_finished, "last", log=lambda _: None)
    actor_saturation.main(["--run", str(tiny_finished), "--checkpoint", "last", "--observations", "16"])
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(rows) == seeds * len(state.actors)
    assert all(r["env_steps"] == step and len(r["saturated"]) == 2 for r in rows)
    out = state.actors[0]["params"]["out"]
    cornered = jax.tree.map(lambda x: x[0], state.actors[0])
    cornered["params"]["out"]["kernel"] = jnp.zeros_like(out["kernel"][0])
    cornered["params"]["out"]["bias"] = jnp.array([50.0, -50.0])
    from darcjax.algo import make_agent
    from darcjax.env.navigation import observation_size

    nets = make_agent(cfg.agent, observation_size(cfg.env), 2).networks
    obs = jnp.zeros((4, observation_size(cfg.env)))
    got = actor_saturation.saturation(np.asarray(nets.pi(cornered, obs)))
    assert got == {"mean_action": [1.0, -1.0], "saturated": [1.0, 1.0]}
