import math

import numpy as np
import pytest

from darcjax.evaluation import Outcomes
from darcjax.plotting import plot_curves, plot_trajectories


def test_curves_one_line_per_seed_skipping_nan(tmp_path):
    rows = [
        {
            "env_steps": float(s),
            "seed": float(seed),
            "q_value": float(s * (seed + 1)),
            "eval_success_rate": (0.5 if s % 2 == 0 else math.nan),
        }
        for seed in range(2)
        for s in range(1, 5)
    ]
    fig = plot_curves(rows, ("q_value", "eval_success_rate"), str(tmp_path / "c.png"))
    assert (tmp_path / "c.png").stat().st_size > 5000
    q_ax, ev_ax = fig.axes
    assert len(q_ax.lines) == 2 and len(ev_ax.lines) == 2
    np.testing.assert_array_equal(q_ax.lines[1].get_ydata(), [2.0, 4.0, 6.0, 8.0])
    np.testing.assert_array_equal(ev_ax.lines[0].get_xdata(), [2.0, 4.0])  # NaN rows skipped


def test_trajectories_coloured_by_outcome(tmp_path):
    from darcjax.env import make

    env = make("open", start_variants=2, goal_candidates=4)
    t = np.full((5, 3, 2), np.nan)
    t[:4, 0] = [[0, 0], [1, 0], [2, 0], [3, 0]]
    t[:2, 1] = [[0, 0], [0, 1]]
    t[:3, 2] = [[0, 0], [-1, 0], [-2, 0]]
    out = Outcomes(
        success=np.array([True, False, False]),
        collision=np.array([False, True, False]),
        timeout=np.array([False, False, True]),
        episode_return=np.zeros(3),
        length=np.array([3, 1, 2]),
        path_length=np.zeros(3),
        shortest_path=np.zeros(3),
        trajectory=t,
        goal=np.array([[3.5, 0.0], [0.0, 3.0], [-3.0, 0.0]]),
    )
    fig = plot_trajectories(env, out, str(tmp_path / "t.png"))
    assert (tmp_path / "t.png").stat().st_size > 5000
    ax = fig.axes[0]
    paths = [ln for ln in ax.lines if len(ln.get_xdata()) > 1]
    assert [len(ln.get_xdata()) for ln in paths] == [4, 2, 3]  # NaN tails dropped
    assert [ln.get_color() for ln in paths] == ["tab:blue", "tab:red", "tab:orange"]


def _eval_rows(values):
    """metrics rows from {seed: [eval success at env step 100, 200, ...]}."""
    return [
        {"env_steps": 100.0 * (i + 1), "seed": float(s), "wall_s": float(i), "eval_success_rate": v}
        for s, vals in values.items()
        for i, v in enumerate(vals)
    ]


def test_seed_curves_one_mean_line_and_band_per_run(tmp_path):
    from darcjax.plotting import plot_seed_curves

    runs = {
        "a": _eval_rows({0: [math.nan, 0.25, 0.5], 1: [math.nan, 0.75, 1.0]}),
        "b": _eval_rows({0: [0.0, 0.5, 1.0]}),
        "never evaluated": _eval_rows({0: [math.nan, math.nan]}),
    }
    fig = plot_seed_curves(runs, threshold=0.6, path=str(tmp_path / "s.png"))
    assert (tmp_path / "s.png").stat().st_size > 5000
    ax = fig.axes[0]
    assert len(ax.lines) == 3 and len(ax.collections) == 2  # two means and the threshold; two bands
    np.testing.assert_array_equal(ax.lines[0].get_xdata(), [200.0, 300.0])
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), [0.5, 0.75])
    np.testing.assert_array_equal(ax.lines[2].get_ydata(), [0.6, 0.6])
    band = ax.collections[0].get_paths()[0].vertices
    assert band[:, 1].min() == 0.25 and band[:, 1].max() == 1.0
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["a", "b", "threshold 0.6"]
    assert len(plot_seed_curves(runs, threshold=None).axes[0].lines) == 2


def test_seed_curves_against_wall_seconds_place_each_step_at_its_wall_time(tmp_path):
    from darcjax.plotting import plot_comparison, plot_seed_curves

    # seed 0 logs the wall of its program; a second program's seed reached the same steps later
    rows = _eval_rows({0: [0.2, 0.4, 0.6]}) + [
        {"env_steps": 100.0 * (i + 1), "seed": 1.0, "wall_s": 10.0 * (i + 1), "eval_success_rate": v}
        for i, v in enumerate([0.0, 0.2, 0.4])
    ]
    rows.append({"env_steps": 400.0, "seed": 0.0, "wall_s": math.nan, "eval_success_rate": 0.9})
    ax = plot_seed_curves({"a": rows}, threshold=None, x="wall_s").axes[0]
    # the largest wall at each step (the slower program's), the step without a wall left out
    np.testing.assert_array_equal(ax.lines[0].get_xdata(), [10.0, 20.0, 30.0])
    np.testing.assert_allclose(ax.lines[0].get_ydata(), [0.1, 0.3, 0.5])
    assert ax.get_xlabel() == "training wall (s)"
    with pytest.raises(ValueError, match="x must be"):
        plot_seed_curves({"a": rows}, x="episodes")
    fig = plot_comparison({"a": rows}, path=str(tmp_path / "c.png"))
    assert [a.get_xlabel() for a in fig.axes] == ["env steps", "training wall (s)"]
    assert (tmp_path / "c.png").stat().st_size > 5000


def test_throughput_log_log_with_the_linear_reference(tmp_path):
    from darcjax.plotting import plot_throughput

    fig = plot_throughput([1, 10, 100], [50.0, 400.0, 1000.0], "cpu", path=str(tmp_path / "t.png"))
    assert (tmp_path / "t.png").stat().st_size > 5000
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log" and len(ax.lines) == 2
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), [50.0, 400.0, 1000.0])
    np.testing.assert_array_equal(ax.lines[1].get_ydata(), [50.0, 500.0, 5000.0])


def test_observation_bars(tmp_path):
    import pytest

    from darcjax.plotting import plot_observation

    obs = np.concatenate([np.linspace(0.1, 1.0, 24), [4.0, -0.5, 0.2, 0.1]])
    fig = plot_observation(obs, path=str(tmp_path / "o.png"))
    assert (tmp_path / "o.png").stat().st_size > 5000
    heights = [p.get_height() for p in fig.axes[0].patches]
    np.testing.assert_allclose(heights, obs)
    with pytest.raises(ValueError, match="27 values"):
        plot_observation(obs[:-1])
