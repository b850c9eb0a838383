"""benchmarks/train_vs_heldout.py: one episode per layout of each bank, and its summary, checked with a
robot that stands still (every episode times out having driven nothing)."""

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


@pytest.mark.parametrize("bank", train_vs_heldout.BANKS)
def test_a_robot_that_stands_still_times_out_on_every_layout(bank):
    spec, _, params = jax_policy(resolve("general"))
    # Linear action -1 is 0 m/s (the range starts at 0), angular 0: the robot never moves.
    still = SimpleNamespace(act=lambda p, obs, k, e: jnp.tile(jnp.array([-1.0, 0.0]), (obs.shape[0], 1)))
    row = train_vs_heldout.bank_summary(spec, still, params, bank, 6, 0, max_steps=15, mix_layouts=8)
    assert row["bank"] == bank and row["episodes"] == 6
    assert row["success_rate"] == 0.0 and row["collision_rate"] == 0.0 and row["timeout_rate"] == 1.0
    assert row["spl"] == 0.0 and math.isnan(row["mean_path_length_m"])  # the mean is over successes
