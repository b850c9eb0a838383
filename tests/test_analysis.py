"""Seed aggregates and time to threshold, against hand-computed answers."""

import math

import numpy as np
import pytest

from darcjax.analysis import format_threshold_table, seed_curves, threshold_table, time_to_threshold, wall_at
from darcjax.runlog import RunLog, read_metrics

NAN = math.nan


def rows_of(values, walls=None, key="eval_success_rate"):
    """metrics rows from {seed: [value at step 100, 200, ...]}; wall_s per step (seeds differ by 0.5 s)."""
    out = []
    for seed, vals in values.items():
        for i, v in enumerate(vals):
            wall = (walls[i] if walls else 10.0 * (i + 1)) + 0.5 * seed
            out.append({"env_steps": 100.0 * (i + 1), "seed": float(seed), "wall_s": wall, key: v})
    return out


# seed 0: -, 0.25, 0.5, 1.0; seed 1: -, 0.75, 1.0, 0.5 -> means -, 0.5, 0.75, 0.75
TWO = rows_of({0: [NAN, 0.25, 0.5, 1.0], 1: [NAN, 0.75, 1.0, 0.5]})


def test_mean_and_min_max_over_seeds_skip_steps_without_values():
    x, mean, lo, hi = seed_curves(TWO, "eval_success_rate")
    np.testing.assert_array_equal(x, [200.0, 300.0, 400.0])
    np.testing.assert_array_equal(mean, [0.5, 0.75, 0.75])
    np.testing.assert_array_equal(lo, [0.25, 0.5, 0.5])
    np.testing.assert_array_equal(hi, [0.75, 1.0, 1.0])


def test_std_band_is_the_population_std_around_the_mean():
    rows = rows_of({0: [0.0], 1: [0.3], 2: [0.6]})
    _, mean, lo, hi = seed_curves(rows, "eval_success_rate", spread="std")
    sd = math.sqrt((0.09 + 0.0 + 0.09) / 3)
    np.testing.assert_allclose(mean, [0.3])
    np.testing.assert_allclose(lo, [0.3 - sd])
    np.testing.assert_allclose(hi, [0.3 + sd])
    with pytest.raises(ValueError, match="spread"):
        seed_curves(rows, "eval_success_rate", spread="iqr")


def test_a_seed_missing_a_value_leaves_the_mean_to_the_others_and_order_does_not_matter():
    rows = rows_of({0: [5.0, 2.0], 1: [NAN, 4.0]}, key="episode_return")
    rows[0]["episode_return"] = None  # seed 0, step 100: None and "" count as missing too
    rows.append({"env_steps": 100.0, "seed": 2.0, "wall_s": 1.0, "episode_return": ""})
    rows.append({"env_steps": 100.0, "seed": 3.0, "wall_s": 1.0, "episode_return": 7.0})
    rows.append({"env_steps": 300.0, "seed": 0.0, "wall_s": 1.0})  # no such column at all
    x, mean, lo, hi = seed_curves(list(reversed(rows)), "episode_return")
    np.testing.assert_array_equal(x, [100.0, 200.0])
    np.testing.assert_array_equal(mean, [7.0, 3.0])
    np.testing.assert_array_equal(lo, [7.0, 2.0])
    np.testing.assert_array_equal(hi, [7.0, 4.0])
    assert [a.size for a in seed_curves(rows, "no_such_key")] == [0, 0, 0, 0]


def test_time_to_threshold_first_mean_at_or_above_and_the_wall_of_that_step():
    t = time_to_threshold(TWO, "eval_success_rate", 0.75)  # reached exactly (>=) at step 300
    assert t == {
        "env_steps": 300,
        "wall_s": 30.5,
        "value": 0.75,
        "threshold": 0.75,
        "final": 0.75,
        "best": 0.75,
    }
    t = time_to_threshold(TWO, "eval_success_rate", 0.5)
    assert (t["env_steps"], t["wall_s"], t["value"]) == (200, 20.5, 0.5)
    assert wall_at(TWO, 400.0) == 40.5 and wall_at(TWO, 123.0) is None


def test_threshold_never_reached_is_none_but_final_and_best_are_kept():
    rows = rows_of({0: [0.25, 0.5, 0.25], 1: [0.25, 0.75, 0.25]})
    t = time_to_threshold(rows, "eval_success_rate", 0.9)
    assert t["env_steps"] is None and t["wall_s"] is None and t["value"] is None
    assert t["final"] == 0.25 and t["best"] == 0.625
    empty = time_to_threshold(rows_of({0: [NAN, NAN]}), "eval_success_rate", 0.5)
    assert empty["env_steps"] is None and empty["final"] is None and empty["best"] is None


def test_table_keeps_the_run_order_and_says_not_reached():
    slow = rows_of({0: [0.0, 0.25], 1: [0.0, 0.25]})
    table = threshold_table({"fast": TWO, "slow": slow}, "eval_success_rate", 0.5)
    assert [r["run"] for r in table] == ["fast", "slow"]
    assert table[0]["env_steps"] == 200 and table[1]["env_steps"] is None
    text = format_threshold_table(table).splitlines()
    assert len(text) == 4 and ">= 0.5" in text[0]
    assert text[2] == "| fast | 200 | 20.5 | 0.750 | 0.750 |"
    assert text[3] == "| slow | not reached | not reached | 0.250 | 0.250 |"
    big = threshold_table({"big": [{"env_steps": 1234567.0, "wall_s": 3.0, "eval_success_rate": 1.0}]})
    assert "| big | 1,234,567 | 3.0 | 1.000 | 1.000 |" in format_threshold_table(big)


def test_metrics_csv_round_trip_keeps_the_nan_between_evaluations(tmp_path):
    log = RunLog(tmp_path, tensorboard=False)
    log.write(rows_of({0: [NAN, 0.25, 0.5], 1: [NAN, 0.75, 1.0]}))
    log.close()
    rows = read_metrics(tmp_path)
    assert len(rows) == 6 and math.isnan(rows[0]["eval_success_rate"])
    x, mean, _, _ = seed_curves(rows, "eval_success_rate")
    np.testing.assert_array_equal(x, [200.0, 300.0])
    np.testing.assert_array_equal(mean, [0.5, 0.75])
    assert time_to_threshold(rows, "eval_success_rate", 0.6)["env_steps"] == 300
