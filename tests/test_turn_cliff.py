"""benchmarks/turn_cliff.py: the sharp-turn count of a robot that only spins, against the steps its turn rate
needs to reach the full rate under the angular acceleration limit (hand-computed from the config)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from types import SimpleNamespace

import jax.numpy as jnp
from _scripts import run_script

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from benchmarks import turn_cliff  # noqa: E402
from darcjax.deploy.shipped import resolve  # noqa: E402
from darcjax.env import robot as robot_lib  # noqa: E402
from darcjax.export import jax_policy, sim_env  # noqa: E402


def test_a_spinning_robot_pays_the_sharp_price_once_at_full_rate():
    spec, _, _ = jax_policy(resolve("general"))
    env = sim_env(spec, "open", max_steps=20)
    w_max = robot_lib.angular_range(env.robot, env.config)
    assert w_max == env.reward_config.turn_sharp_from  # the shipped setting the script is about
    # Standing still (v action -1 -> 0 m/s) and turning left at full action: the turn rate grows by
    # angular_acceleration * control_dt a step until it reaches w_max, then holds; nothing is hit or reached.
    spin = SimpleNamespace(act=lambda p, obs, k, e: jnp.tile(jnp.array([-1.0, 1.0]), (obs.shape[0], 1)))
    ramp = math.ceil(w_max / (env.config.angular_acceleration * env.config.control_dt))
    out = turn_cliff.count_steps(env, spin, None, episodes=3, seed=0)
    assert out["steps"] == 3 * 20
    assert out["full_action_steps"] == 3 * 20
    assert out["full_rate_steps"] == 3 * (20 - ramp + 1)
    assert out["sharp_steps"] == 3 * (20 - ramp + 1)


def test_the_script_prints_its_counts():
    out = json.loads(
        run_script("turn_cliff.py", "--arena", "open", "--episodes", "3", "--max-steps", "30")[-1]
    )
    assert out["export"] == "general" and out["arena"] == "open" and out["episodes"] == 3
    assert 0 < out["steps"] <= 3 * 30
    assert out["sharp_steps"] <= out["full_rate_steps"] <= out["steps"]
    assert out["sharp_share"] == round(out["sharp_steps"] / out["steps"], 6)
