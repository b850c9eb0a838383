"""benchmarks/actor_saturation.py: the saturation summary against hand-counted actions, and the script on a
tiny run whose first actor is set by hand to the corner of the action square."""

import json
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/ sits beside darcjax/, not in it

from benchmarks import actor_saturation  # noqa: E402
from darcjax.run_folder import load_checkpoint  # noqa: E402


def test_saturation_hand_counted():
    actions = np.array([[1.0, -1.0], [0.995, 0.2], [0.5, -0.999], [-1.0, 0.0]], np.float32)
    got = actor_saturation.saturation(actions)
    assert got["saturated"] == [0.75, 0.5]  # |a| > 0.99: 3 of 4 in v, 2 of 4 in w
    np.testing.assert_allclose(got["mean_action"], [0.37375, -0.44975], atol=1e-4)


def test_script_reads_each_seed_and_actor_of_the_checkpoint(tiny_finished, capsys, monkeypatch):
    """Actor 0 of the last seed pushed to the corner (+1, -1) by its output bias: the script's row for it
    (and only it) reads saturated on both components."""
    cfg, seeds, state, step, source = load_checkpoint(tiny_finished, "last", log=lambda _: None)

    def corner(actor):
        out = actor["params"]["out"]
        out = {
            "kernel": out["kernel"].at[-1].set(0.0),
            "bias": out["bias"].at[-1].set(jnp.array([50.0, -50.0])),
        }
        return {"params": {**actor["params"], "out": out}}

    cornered = state.replace(actors=(corner(state.actors[0]), *state.actors[1:]))
    monkeypatch.setattr(
        actor_saturation, "load_checkpoint", lambda *a, **k: (cfg, seeds, cornered, step, source)
    )
    actor_saturation.main(["--run", str(tiny_finished), "--observations", "16"])
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(r["seed"], r["actor"]) for r in rows] == [(s, i) for s in range(seeds) for i in range(2)]
    assert all(r["env_steps"] == step for r in rows)
    for r in rows:
        at_corner = r["seed"] == seeds - 1 and r["actor"] == 0
        assert (r == {**r, "mean_action": [1.0, -1.0], "saturated": [1.0, 1.0]}) == at_corner, r
