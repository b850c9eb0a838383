"""The checks :mod:`darcjax.checkpoints` makes from a checkpoint's metadata before it reads an array: every
leaf of the template stored with its shape and dtype, nothing stored that the template lacks."""

import jax.numpy as jnp
import numpy as np
import pytest

from darcjax.checkpoints import CheckpointError, Checkpoints, _to_saved, fit

STATE = {
    "agent": {"w": jnp.arange(6, dtype=jnp.float32).reshape(2, 3), "step": jnp.int32(7)},
    "env": {"pos": jnp.ones((4, 2), jnp.float32), "empty": jnp.zeros((4, 0))},  # size 0: not stored
}


@pytest.fixture
def saved(tmp_path):
    ck = Checkpoints(tmp_path / "run", keep=2)
    ck.save(10, STATE, {"env_steps": 10})
    return ck


def _template(**changes):
    t = {"agent": dict(STATE["agent"]), "env": dict(STATE["env"])}
    for path, value in changes.items():
        part, name = path.split("/")
        if value is None:
            del t[part][name]
        else:
            t[part][name] = value
    return t


def test_the_state_it_was_saved_from_fits_and_restores(saved):
    fit(saved.folder(10) / "state", _to_saved(STATE))
    saved.check_fits(STATE, 10)
    tree, meta = saved.restore(STATE, 10)
    assert meta == {"env_steps": 10}
    np.testing.assert_array_equal(tree["agent"]["w"], STATE["agent"]["w"])
    assert tree["agent"]["w"].dtype == jnp.float32 and int(tree["agent"]["step"]) == 7


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (
            {"agent/w": jnp.zeros((2, 4))},
            r"\['agent'\]\['w'\] is stored as float32\[2, 3\], this config's is float32\[2, 4\]$",
        ),
        ({"agent/step": jnp.int16(7)}, r"stored as int32\[\], this config's is int16\[\] \(JAX_ENABLE_X64"),
        ({"env/vel": jnp.zeros(3)}, r"\['env'\]\['vel'\] is not in the checkpoint"),
        ({"env/pos": None}, r"the checkpoint holds \['env'\]\['pos'\], which this config's state has not"),
    ],
)
def test_a_template_that_differs_is_refused_naming_the_leaf(saved, changes, message):
    template = _template(**changes)
    with pytest.raises(ValueError, match=message):
        saved.check_fits(template, 10)
    with pytest.raises(ValueError, match=message):  # a restore (what evaluate and export call) as well
        saved.restore(template, 10)


def test_unreadable_metadata_is_damage_not_a_mismatch(saved):
    meta = saved.folder(10) / "state" / "_METADATA"
    meta.write_text("{not json")
    with pytest.raises(CheckpointError, match="sha256|SHA-256"):
        saved.check_fits(STATE, 10)
