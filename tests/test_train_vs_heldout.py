"""benchmarks/train_vs_heldout.py: one episode per layout of each bank, in the bank's order, its families
counted from the bank's plan, checked with a robot that stands still (every episode times out)."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from types import SimpleNamespace

import jax.numpy as jnp
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from benchmarks import train_vs_heldout  # noqa: E402
from darcjax.deploy.shipped import resolve  # noqa: E402
from darcjax.export import jax_policy  # noqa: E402

# The first 6 layouts of each bank by the largest-remainder interleave of darcjax.env.families.assign,
# worked by hand: the mix's weights 0.4 / 0.3 / 0.15 / 0.15 give corridor, rooms, corridor_3m, corridor,
# corridor_2m, rooms; the held-out set's 0.5 / 0.5 gives corridor, rooms, corridor, rooms, ...
FAMILIES = {
    "mix": {"corridor": 2, "rooms": 2, "corridor_3m": 1, "corridor_2m": 1},
    "heldout": {"corridor": 3, "rooms": 3},
}


@pytest.mark.parametrize("bank", train_vs_heldout.BANKS)
def test_a_robot_that_stands_still_times_out_on_every_layout(bank):
    spec, _, params = jax_policy(resolve("general"))
    assert dict(spec.training["env"]["mix"]) == {
        "corridor": 0.4,
        "rooms": 0.3,
        "corridor_3m": 0.15,
        "corridor_2m": 0.15,
    }
    # Linear action -1 is 0 m/s (the range starts at 0), angular 0: the robot never moves.
    still = SimpleNamespace(act=lambda p, obs, k, e: jnp.tile(jnp.array([-1.0, 0.0]), (obs.shape[0], 1)))
    row = train_vs_heldout.bank_summary(spec, still, params, bank, 6, 0, max_steps=15, mix_layouts=8)
    assert row["bank"] == bank and row["episodes"] == 6
    assert row["success_rate"] == 0.0 and row["collision_rate"] == 0.0 and row["timeout_rate"] == 1.0
    assert row["spl"] == 0.0 and math.isnan(row["mean_path_length_m"])  # the mean is over successes
    assert row["first_variants"] == [0, 1, 2, 3, 4, 5]  # episode i on layout i
    assert {f: v["episodes"] for f, v in row["families"].items()} == FAMILIES[bank]
    assert all(v["timeout_rate"] == 1.0 and v["success_rate"] == 0.0 for v in row["families"].values())
