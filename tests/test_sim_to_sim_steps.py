"""benchmarks/sim_to_sim_steps.py: the per-step comparison of two acting rules on the shipped policy, with one
rule's turn flipped so that their steps differ, against the reward's turn prices recomputed from the recorded
turn rates; its summary against hand-built episodes."""

from __future__ import annotations

import sys
from pathlib import Path

import jax
import numpy as np
import pytest
from _scripts import run_script

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from benchmarks import sim_to_sim_steps as sss  # noqa: E402
from darcjax.deploy.shipped import resolve  # noqa: E402
from darcjax.export import jax_policy, sim_env  # noqa: E402


@pytest.fixture(scope="module")
def setup():
    spec, agent, params = jax_policy(resolve("general"))
    env = sim_env(spec, "open", max_steps=30)
    key = jax.random.PRNGKey(0)
    act = jax.jit(lambda obs: agent.act(params, obs[None], key, False)[0])
    return env, act, jax.random.split(jax.random.PRNGKey(3), 2)


def test_the_same_rule_on_both_sides_differs_nowhere(setup):
    env, act, keys = setup
    per_episode, rows = sss.compare_steps(env, lambda obs: act(obs), act, keys)
    assert rows == []
    assert per_episode["max_action_diff"] == 0.0
    assert np.all(per_episode["step_diff_sum"] == 0.0)
    assert np.all((per_episode["length"] > 0) & (per_episode["length"] <= 30))


def _turn_price(w: float, rc) -> float:
    aw = abs(w)
    if aw < rc.turn_straight_below:
        return rc.turn_straight_penalty
    return rc.turn_mild_penalty if aw < rc.turn_sharp_from else rc.turn_sharp_penalty


def test_a_flipped_turn_is_found_and_priced(setup):
    env, act, keys = setup
    rc = env.reward_config

    def flipped(obs):
        a = np.asarray(act(obs)).copy()
        a[1] = -1.0 if a[1] >= 0 else 1.0  # the opposite full turn
        return a

    per_episode, rows = sss.compare_steps(env, flipped, act, keys)
    assert rows, "a full turn against the policy's own must change some step's reward"
    assert per_episode["max_action_diff"] >= 1.0
    assert any("turn" in r["terms"] for r in rows), "opposite full turns must change some step's turn price"
    for r in rows:
        assert r["action_torch"][1] in (-1.0, 1.0)
        # The row's reward difference is the sum of the terms that differ.
        assert r["reward_diff"] == pytest.approx(sum(t - j for t, j in r["terms"].values()), abs=1e-2)
        if "turn" in r["terms"]:
            t, j = r["terms"]["turn"]
            assert t == pytest.approx(_turn_price(r["w_torch"], rc))
            assert j == pytest.approx(_turn_price(r["w_jax"], rc))
    # The torch side drives: its return is that of an episode driven by the flipped rule alone.
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    for e, key in enumerate(keys):
        state = reset(key)
        for _ in range(env.config.max_steps):
            state = step(state, jax.numpy.asarray(flipped(state.obs)))
            if bool(state.metrics.finished):
                break
        assert float(state.metrics.episode_return) == pytest.approx(per_episode["torch_return"][e], abs=1e-3)
        assert int(state.metrics.episode_length) == per_episode["length"][e]
    for e in range(len(keys)):
        mine = [r["reward_diff"] for r in rows if r["episode"] == e]
        # Steps under the tolerance add at most TOL each.
        n = int(per_episode["length"][e])
        assert per_episode["step_diff_sum"][e] == pytest.approx(sum(mine), abs=sss.TOL * n)


def test_summary_against_hand_built_episodes():
    per_episode = {
        "torch_return": np.array([10.0, 5.0, -3.0, 2.0]),
        "step_diff_sum": np.array([98.0, 0.0, -1.5, 0.0]),
        "length": np.array([40, 12, 7, 20]),
        "max_action_diff": 3e-7,
    }
    rows = [
        {"episode": 0, "terms": {"turn": (-2.0, -100.0)}, "at_sharp_turn": True},
        {"episode": 2, "terms": {"turn": (-2.0, -0.5), "oscillation": (0.0, 0.0)}, "at_sharp_turn": False},
    ]
    # JAX returns: episode 0 differs by 98 (its step explains it), 1 agrees, 2 differs by 4 (its step: -1.5),
    # 3 by 0.01 (rounding, under RETURN_TOL).
    out = sss.summarize(per_episode, rows, np.array([-88.0, 5.0, -7.0, 1.99]))
    assert out["episodes"] == 4 and out["steps"] == 79
    assert out["differing_steps"] == 2
    assert out["differing_steps_by_term"] == {"turn": 2, "oscillation": 1}
    assert out["differing_steps_at_sharp_turn"] == 1
    assert out["episodes_with_return_diff"] == 2
    assert out["return_diffs"] == [98.0, 4.0]
    assert out["differing_episodes"] == [0, 2] and out["differing_steps_per_episode"] == [1, 1]
    assert out["return_diffs_explained_by_steps"] == 1
    assert out["max_abs_return_diff"] == 98.0
    # No differing step and equal returns: nothing to report.
    same = sss.summarize(per_episode, [], per_episode["torch_return"])
    assert same["differing_steps"] == 0 and same["episodes_with_return_diff"] == 0


def test_the_script_uses_sim_to_sims_tasks():
    """The script's JAX rollout and torch episodes are sim_to_sim's (same reset keys): its largest return
    difference is the one sim_to_sim reports on the same tasks."""
    import json

    from darcjax.export import sim_to_sim

    out = json.loads(
        run_script("sim_to_sim_steps.py", "--arena", "open", "--episodes", "3", "--max-steps", "40")[-1]
    )
    assert out["export"] == "general" and out["arena"] == "open" and out["episodes"] == 3
    ref = sim_to_sim(resolve("general"), "open", 3, 0, max_steps=40)
    assert out["steps"] == sum(ref["torch"]["length"])
    assert out["max_abs_return_diff"] == pytest.approx(ref["max_return_diff"], abs=1e-3)
    assert out["max_action_diff"] < 1e-4
