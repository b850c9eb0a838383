"""python -m darcjax.compare on hand-made run folders: thresholds crossed per seed and by the seed mean."""

import csv
import json

import pytest

from darcjax import compare

NAN = float("nan")


def _write(folder, rows):
    folder.mkdir()
    with (folder / "metrics.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["env_steps", "seed", "wall_s", "eval_success_rate"])
        w.writeheader()
        w.writerows(rows)


def _rows(curves, wall_per_step=0.01):
    """curves: seed -> [(env_steps, success or NaN)]."""
    return [
        {"env_steps": s, "seed": seed, "wall_s": s * wall_per_step, "eval_success_rate": v}
        for seed, pts in curves.items()
        for s, v in pts
    ]


def test_mean_and_per_seed_crossings(tmp_path, capsys):
    # seed 0 crosses 0.9 at 200, seed 1 at 300; the mean (0.5, 0.7, 0.95) crosses at 300.
    a = _rows({0: [(100, 0.4), (150, NAN), (200, 0.9), (300, 1.0)], 1: [(100, 0.6), (200, 0.5), (300, 0.9)]})
    # never reaches 0.9: best mean 0.6 at 200, final 0.3
    b = _rows({0: [(100, 0.2), (200, 0.6), (300, 0.3)]})
    _write(tmp_path / "a", a)
    _write(tmp_path / "b", b)
    out = tmp_path / "t.json"
    plot = tmp_path / "c.png"
    rc = compare.main([str(tmp_path / "a"), str(tmp_path / "b"), "--json", str(out), "--plot", str(plot)])
    assert rc == 0
    table = json.loads(out.read_text())
    ta, tb = table
    assert ta["run"] == "a" and ta["seeds"] == 2
    assert ta["env_steps"] == 300 and ta["wall_s"] == pytest.approx(3.0)
    assert ta["value"] == pytest.approx(0.95) and ta["final"] == pytest.approx(0.95)
    assert ta["per_seed_env_steps"] == [200, 300]
    assert tb["env_steps"] is None and tb["per_seed_env_steps"] == [None]
    assert tb["best"] == pytest.approx(0.6) and tb["final"] == pytest.approx(0.3)
    text = capsys.readouterr().out
    assert "not reached" in text and "200, 300" in text
    assert plot.stat().st_size > 1000
    # the ends per seed: a's finals 1.0 and 0.9 (std 0.0707), last-3 means (0.4+0.9+1.0)/3 and
    # (0.6+0.5+0.9)/3; one seed has no std
    assert ta["seeds_reached"] == 2 and tb["seeds_reached"] == 0
    assert ta["per_seed_final"] == pytest.approx([1.0, 0.9])
    assert ta["final_std"] == pytest.approx(0.1 / 2**0.5)
    assert ta["per_seed_last_mean"] == pytest.approx([2.3 / 3, 2.0 / 3])
    assert ta["last_mean"] == pytest.approx(4.3 / 6)
    assert ta["last_std"] == pytest.approx(0.1 / 2**0.5)
    assert tb["final_std"] is None and tb["last_mean"] == pytest.approx(1.1 / 3)
    # each seed's best, the range of its last three (a: 1.0 - 0.4 and 0.9 - 0.5; b: 0.6 - 0.2) and its wall
    # seconds at its own crossing (0.01 s a step: 200 and 300 steps)
    assert ta["per_seed_best"] == pytest.approx([1.0, 0.9]) and tb["per_seed_best"] == pytest.approx([0.6])
    assert ta["per_seed_last_range"] == pytest.approx([0.6, 0.4])
    assert tb["per_seed_last_range"] == pytest.approx([0.4])
    assert ta["per_seed_wall_s"] == pytest.approx([2.0, 3.0]) and tb["per_seed_wall_s"] == [None]
    assert "| 2.0, 3.0 | 1.000, 0.900 | 0.600, 0.400 |" in text


def test_last_averages_that_many_evaluations_per_seed(tmp_path):
    # --last 2: seed 0 (0.9 + 1.0) / 2, seed 1 (0.5 + 0.9) / 2; NaN rows between evaluations are skipped
    a = _rows({0: [(100, 0.4), (150, NAN), (200, 0.9), (300, 1.0)], 1: [(100, 0.6), (200, 0.5), (300, 0.9)]})
    _write(tmp_path / "a", a)
    out = tmp_path / "t.json"
    assert compare.main([str(tmp_path / "a"), "--last", "2", "--json", str(out)]) == 0
    (t,) = json.loads(out.read_text())
    assert t["last"] == 2 and t["per_seed_last_mean"] == pytest.approx([0.95, 0.7])
    assert t["per_seed_last_range"] == pytest.approx([0.1, 0.4])
    with pytest.raises(SystemExit) as e:
        compare.main([str(tmp_path / "a"), "--last", "0"])
    assert e.value.code == 2


def test_a_seed_without_values_and_a_last_longer_than_the_run(tmp_path, capsys):
    # seed 1 never logs the key: its best, range and crossing are missing ("-" in the table); --last 5 over
    # seed 0's three evaluations takes all three (range 0.9 - 0.2)
    a = _rows({0: [(100, 0.2), (200, 0.9), (300, 0.5)], 1: [(100, NAN), (200, NAN), (300, NAN)]})
    _write(tmp_path / "a", a)
    out = tmp_path / "t.json"
    assert compare.main([str(tmp_path / "a"), "--last", "5", "--json", str(out)]) == 0
    (t,) = json.loads(out.read_text())
    assert t["per_seed_last_range"][0] == pytest.approx(0.7) and t["per_seed_best"][0] == pytest.approx(0.9)
    assert t["per_seed_env_steps"] == [200, None] and t["per_seed_wall_s"] == [pytest.approx(2.0), None]
    assert t["per_seed_best"][1] != t["per_seed_best"][1]  # NaN
    assert "| 200, - | 2.0, - | 0.900, - | 0.700, - |" in capsys.readouterr().out


def test_bad_folder_and_labels(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        compare.main([str(tmp_path / "missing")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("python -m darcjax.compare: error: ") and err.count("\n") == 1, err
    _write(tmp_path / "a", _rows({0: [(100, 0.5)]}))
    with pytest.raises(SystemExit) as e:
        compare.main([str(tmp_path / "a"), "--labels", "x", "y"])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        compare.main([str(tmp_path / "a"), "--key", "no_such_column"])
    assert e.value.code == 2
    (tmp_path / "b").mkdir()
    _write(tmp_path / "b" / "a", _rows({0: [(100, 0.9)]}))
    with pytest.raises(SystemExit) as e:  # runs/x/a and runs/y/a would share the label "a"
        compare.main([str(tmp_path / "a"), str(tmp_path / "b" / "a")])
    assert e.value.code == 2
    assert compare.main([str(tmp_path / "a"), str(tmp_path / "b" / "a"), "--labels", "x", "y"]) == 0


def test_runs_with_one_label_pool_their_seeds(tmp_path, capsys):
    # seeds 0-1 in one program, seed 2 in another (train.seed=2): pooled, the mean (0.5, 0.8) first
    # reaches 0.75 at 200; the wall there is the slower program's.
    _write(tmp_path / "s0", _rows({0: [(100, 0.4), (200, 0.9)], 1: [(100, 0.6), (200, 0.6)]}))
    _write(tmp_path / "s2", _rows({2: [(100, 0.5), (200, 0.9)]}, wall_per_step=0.02))
    _write(tmp_path / "dup", _rows({1: [(100, 0.5)]}))
    out = tmp_path / "t.json"
    rc = compare.main(
        [str(tmp_path / "s0"), str(tmp_path / "s2"), "--labels", "arm", "arm", "--threshold", "0.75"]
        + ["--json", str(out)]
    )
    assert rc == 0
    (t,) = json.loads(out.read_text())
    assert t["run"] == "arm" and t["seeds"] == 3 and t["per_seed_env_steps"] == [200, None, 200]
    assert t["env_steps"] == 200 and t["value"] == pytest.approx(0.8) and t["wall_s"] == pytest.approx(4.0)
    with pytest.raises(SystemExit) as e:  # seed 1 in both folders
        compare.main([str(tmp_path / "s0"), str(tmp_path / "dup"), "--labels", "arm", "arm"])
    assert e.value.code == 2
    # a run still going (only step 100 logged) would drop out of the mean at 200: refused
    _write(tmp_path / "short", _rows({5: [(100, 0.0), (150, NAN)]}))
    with pytest.raises(SystemExit) as e:
        compare.main([str(tmp_path / "s0"), str(tmp_path / "short"), "--labels", "arm", "arm"])
    assert e.value.code == 2
    assert "different env steps" in capsys.readouterr().err


def test_bootstrap_intervals_and_the_ratio_to_a_baseline(tmp_path, capsys):
    # fast: seed 0 holds 1.0 from step 200, seed 1 from step 400. Its seed draws (with replacement) are
    # {0, 0} (p 1/4: the mean reaches 0.9 at 200), {0, 1} or {1, 0} (p 1/2: at 400), {1, 1} (p 1/4: at 400),
    # so the 95% interval of the steps is [200, 400] and 1/4 of the draws reach it at 200.
    # slow: both seeds reach 1.0 at step 500 only; never: no seed reaches 0.9.
    fast = _rows(
        {0: [(100, 0.0), (200, 1.0), (300, 1.0), (400, 1.0), (500, 1.0)]}
        | {1: [(100, 0.0), (200, 0.0), (300, 0.0), (400, 1.0), (500, 1.0)]}
    )
    slow = _rows({s: [(100, 0.0), (200, 0.0), (300, 0.0), (400, 0.0), (500, 1.0)] for s in (0, 1)})
    never = _rows({s: [(100, 0.0), (200, 0.2), (300, 0.4), (400, 0.4), (500, 0.5)] for s in (0, 1)})
    for name, rows in (("fast", fast), ("slow", slow), ("never", never)):
        _write(tmp_path / name, rows)
    out = tmp_path / "t.json"
    args = [str(tmp_path / n) for n in ("fast", "slow", "never")]
    args += ["--ci", "0.95", "--baseline", "slow", "--resamples", "20000", "--json", str(out)]
    assert compare.main(args) == 0
    tf, ts, tn = json.loads(out.read_text())
    b = tf["bootstrap"]
    assert b["env_steps_ci"] == [200, 400] and b["final_ci"] == [1.0, 1.0] and b["reached_share"] == 1.0
    assert b["wall_s_ci"] == pytest.approx([2.0, 4.0])
    assert tn["bootstrap"]["env_steps_ci"] == [None, None] and tn["bootstrap"]["reached_share"] == 0.0
    assert tn["bootstrap"]["final_ci"] == pytest.approx([0.5, 0.5])
    # against slow (500 in every draw): the seed mean's 400 / 500 = 0.8, draws 200 / 500 and 400 / 500
    v = tf["vs_baseline"]
    assert v["baseline"] == "slow" and v["env_steps_ratio"] == pytest.approx(0.8)
    assert v["env_steps_ratio_ci"] == pytest.approx([0.4, 0.8]) and v["wall_s_ratio_ci"] == pytest.approx(
        [0.4, 0.8]
    )
    assert ts["vs_baseline"]["env_steps_ratio"] == 1.0 and ts["vs_baseline"]["env_steps_ratio_ci"] == [
        1.0,
        1.0,
    ]
    # never reaching while the baseline does: no ratio, an infinite interval
    assert tn["vs_baseline"]["env_steps_ratio"] is None and tn["vs_baseline"]["env_steps_ratio_ci"] == [
        None,
        None,
    ]
    text = capsys.readouterr().out
    assert "[200, 400]" in text and "20% [20%, 60%]" in text  # fast saves 1 - 0.8 of slow's wall time
    assert "[inf, inf]" in text
    # the same draws with the same --ci-seed, other draws with another
    assert compare.main(args) == 0
    assert json.loads(out.read_text())[0]["bootstrap"] == b
    # a run that never evaluated (its column all NaN): no interval, no ratio, and no crash
    _write(tmp_path / "unevaluated", _rows({0: [(100, NAN), (200, NAN)]}))
    assert compare.main([str(tmp_path / "unevaluated"), str(tmp_path / "slow"), *args[3:]]) == 0
    tu = json.loads(out.read_text())[0]
    assert tu["bootstrap"]["env_steps_ci"] == [None, None] and tu["bootstrap"]["final_ci"] == [None, None]
    assert tu["vs_baseline"]["env_steps_ratio"] is None and tu["vs_baseline"]["env_steps_ratio_ci"] == [
        None,
        None,
    ]
    with pytest.raises(SystemExit) as e:
        compare.main([str(tmp_path / "fast"), "--baseline", "nope"])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        compare.main([str(tmp_path / "fast"), "--ci", "95"])
    assert e.value.code == 2
    assert "--ci must be a level" in capsys.readouterr().err
