import math

import numpy as np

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
