"""benchmarks/collision_geometry.py: the nearest surface's distance and bearing against hand-computed poses in
the open room and beside a turned box and a disc, the per-collision summary against hand-made records, and the rollout's outcomes against
darcjax.evaluation's rollout of the same weights on the same tasks."""

import json
import math
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/ sits beside darcjax/, not in it

from benchmarks import collision_geometry as cg  # noqa: E402
from darcjax import config as cfglib  # noqa: E402
from darcjax import env as envlib  # noqa: E402
from darcjax.evaluation import make_rollout  # noqa: E402
from darcjax.export import jax_policy, sim_env  # noqa: E402

QUICK = Path(__file__).resolve().parents[1] / "configs" / "quick.yaml"


@pytest.mark.parametrize(
    ("pose", "clearance", "bearing_deg"),
    [
        # the open room's walls stand at x, y = +-10 m (inner faces)
        ((9.0, 0.0, math.pi / 2), 1.0, -90.0),  # heading north, the east wall on the right
        ((0.0, -9.5, 0.0), 0.5, -90.0),  # heading east, the south wall on the right
        ((0.0, 9.7, 0.0), 0.3, 90.0),  # heading east, the north wall on the left
        ((-9.8, 2.0, math.pi), 0.2, 0.0),  # heading west, the west wall ahead
        ((9.6, -3.0, math.pi), 0.4, 180.0),  # heading west, the east wall behind
        ((1.0, 9.0, -math.pi / 4), 1.0, 135.0),  # heading south-east, the north wall behind on the left
    ],
)
def test_nearest_surface_hand_computed(pose, clearance, bearing_deg):
    cfg = cfglib.load(QUICK)
    env = envlib.make("open", cfg.env, cfg.reward)
    obstacles = env.reset(jax.random.PRNGKey(0)).obstacles
    c, b = cg.nearest_surface(env, jnp.asarray(pose, jnp.float32), obstacles)
    assert float(c) == pytest.approx(clearance, abs=1e-5)
    got = math.degrees(float(b))
    assert min(abs(got - bearing_deg), 360 - abs(got - bearing_deg)) < 1e-3


@pytest.mark.parametrize(
    ("robot", "heading", "clearance", "bearing_deg"),
    [
        # box slot 3 (half extents 0.25 x 0.4 m) at the origin turned by 0.5 rad; in its frame:
        ((0.40, 0.0), 0.5 + math.pi / 2, 0.15, 90.0),  # 0.15 m off its short face, the face on the left
        ((0.0, 0.60), 0.5, 0.20, -90.0),  # 0.2 m off its long face, heading along the box's x: on the right
        ((0.35, 0.50), 0.5, math.sqrt(0.02), -135.0),  # 0.1 m off both faces: its corner, behind on the right
    ],
)
def test_nearest_surface_hand_computed_obstacles(robot, heading, clearance, bearing_deg):
    """A turned box and a disc moved into the middle of corridor_3m, the other slots far outside it; the
    robot's position is given in the box's frame."""
    cfg = cfglib.load(QUICK)
    env = envlib.make("corridor_3m", cfg.env, cfg.reward)
    shapes = [s.shape for s in env.slots]
    assert shapes[3] == ("box", 0.25, 0.4) and shapes[0] == ("disc", 0.25, 0.25)
    obstacles = np.array([[100.0 + 10 * i, 100.0, 0.0] for i in range(len(shapes))], np.float32)
    obstacles[3] = (0.0, 0.0, 0.5)
    obstacles[0] = (6.0, 0.0, 0.0)
    c, s = math.cos(0.5), math.sin(0.5)
    xy = (c * robot[0] - s * robot[1], s * robot[0] + c * robot[1])
    got_c, got_b = cg.nearest_surface(env, jnp.asarray((*xy, heading), jnp.float32), jnp.asarray(obstacles))
    assert float(got_c) == pytest.approx(clearance, abs=1e-5)
    got = math.degrees(float(got_b))
    assert min(abs(got - bearing_deg), 360 - abs(got - bearing_deg)) < 1e-3
    # the disc (radius 0.25 m) at (6, 0): 0.2 m off it in the direction 1 rad, heading 0.3 rad left of it
    pose = (6.0 + 0.45 * math.cos(1.0), 0.45 * math.sin(1.0), 1.0 + math.pi - 0.3)
    got_c, got_b = cg.nearest_surface(env, jnp.asarray(pose, jnp.float32), jnp.asarray(obstacles))
    assert float(got_c) == pytest.approx(0.2, abs=1e-5)
    assert math.degrees(float(got_b)) == pytest.approx(math.degrees(0.3), abs=1e-3)


def test_summary_hand_counted():
    n = 5
    rec = {
        "success": np.array([1, 0, 0, 0, 0], bool),
        "collision": np.array([0, 1, 1, 1, 0], bool),
        "timeout": np.array([0, 0, 0, 0, 1], bool),
        "bearing": np.radians([0.0, 10.0, -100.0, 170.0, 0.0]),
        "clearance": np.array([1.0, 0.21, 0.22, 0.23, 1.0]),
        "min_beam": np.array([1.0, 0.21, 0.5, 3.5, 1.0]),
        "command": np.array([[0.1, 0.0], [0.2, 0.5], [0.1, -0.1], [0.0, 0.2], [0.1, 0.0]]),
        "action": np.array([[0, 0], [1, 1.0], [1, -0.5], [0, 0.995], [0, 0]], float),
        "goal_distance": np.array([1.0, 2.0, 3.0, 4.0, 5.0]),
        "goal_heading": np.radians([0.0, 20.0, 0.0, -170.0, 0.0]),
        "close_steps": np.array([0, 4, 6, 8, 0]),
    }
    got = cg.summary(rec, math.pi)
    assert got["episodes"] == n and got["collisions"] == 3
    assert (got["success_rate"], got["collision_rate"], got["timeout_rate"]) == (0.2, 0.6, 0.2)
    assert got["inside_fov_share"] == round(1 / 3, 4)  # only the one at 10 degrees lies within +-90
    # bins of 30 degrees from -180: -100 in [-120, -90), 10 in [0, 30), 170 in [150, 180]
    assert got["bearing_hist_30deg_from_minus180"] == [0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 0, 1]
    assert got["median_abs_bearing_deg"] == 100.0 and got["median_clearance_m"] == 0.22
    assert got["median_min_beam_m"] == 0.5 and got["median_v"] == 0.1 and got["median_abs_w"] == 0.2
    assert got["action_w_saturated_share"] == round(2 / 3, 4) and got["median_close_steps"] == 6.0
    # toward the goal: 10 against 20 (yes), -100 against 0 (no), 170 against -170 (20 apart: yes)
    assert got["toward_goal_share"] == round(2 / 3, 4)
    assert got["median_goal_distance_m"] == 3.0 and got["median_abs_goal_heading_deg"] == 20.0
    # By family: episodes 0, 2, 4 in rooms (one collision, at -100), 1 and 3 in corridors (two, both toward
    # their goals).
    fam = cg.by_family(rec, math.pi, np.array(["rooms", "corridor", "rooms", "corridor", "rooms"]))
    assert list(fam) == ["rooms", "corridor"]
    assert (fam["rooms"]["episodes"], fam["rooms"]["collisions"], fam["rooms"]["toward_goal_share"]) == (
        3,
        1,
        0.0,
    )
    assert fam["rooms"]["success_rate"] == round(1 / 3, 4) and fam["rooms"]["timeout_rate"] == round(1 / 3, 4)
    assert (fam["corridor"]["episodes"], fam["corridor"]["collisions"]) == (2, 2)
    assert fam["corridor"]["toward_goal_share"] == 1.0 and fam["corridor"]["median_abs_bearing_deg"] == 90.0


def test_rollout_outcomes_match_the_evaluation_rollout():
    """The shipped policy on 12 procedural held-out layouts: the same episodes end the same way as in
    darcjax.evaluation's rollout (swept in bank order there too), and each collision's last step began
    clear of the collision distance."""
    folder = Path(__file__).resolve().parents[1] / "darcjax" / "policies" / "general"
    spec, agent, params = jax_policy(folder)
    env = sim_env(spec, "heldout")
    rec = cg.rollout_last_steps(env, agent, params, 12, seed=3)
    out = jax.jit(make_rollout(env, agent, 12, sweep=env.procedural))(params, jax.random.PRNGKey(3))
    for f in ("success", "collision", "timeout"):
        np.testing.assert_array_equal(rec[f], np.asarray(getattr(out, f)))
    assert (rec["success"] | rec["collision"] | rec["timeout"]).all()
    hit = rec["collision"]
    assert (rec["clearance"][hit] >= env.config.collision_distance).all()
    # the last step began where the traced trajectory ends (the first 8 episodes; NaN after the end)
    traced = np.asarray(out.trajectory)
    for i in range(8):
        path = traced[:, i][~np.isnan(traced[:, i, 0])]
        np.testing.assert_allclose(rec["pose"][i, :2], path[-1], atol=1e-5)


def test_script_prints_one_line_and_the_rows(tmp_path, capsys):
    rows = tmp_path / "rows.jsonl"
    assert cg.main(["--arena", "corridor_3m_test", "--episodes", "8", "--rows", str(rows)]) == 0
    line = json.loads(capsys.readouterr().out)
    assert line["episodes"] == 8 and line["arena"] == "corridor_3m_test"
    written = [json.loads(r) for r in rows.read_text().splitlines()]
    assert len(written) == line["collisions"]
    with pytest.raises(SystemExit):
        cg.main(["--export", str(tmp_path / "none")])
