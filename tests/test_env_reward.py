"""Each reward term on hand-computed numbers (algorithm.md section 2, RewardConfig defaults)."""

import jax.numpy as jnp
import pytest

from darcjax.config import RewardConfig
from darcjax.env import reward as rw

RC = RewardConfig()


@pytest.mark.parametrize(
    ("d_prev", "d_next", "expected"),
    [(5.0, 4.9, 42.0), (5.0, 5.05, -21.0), (0.6, 0.45, 400.0), (0.55, 0.5, 21.0)],
)
def test_goal_term(d_prev, d_next, expected):
    # 420 per metre of progress; +400 once within 0.5 m (strictly below)
    assert float(rw.goal_term(jnp.float32(d_prev), jnp.float32(d_next), 0.5, RC)) == pytest.approx(
        expected, rel=1e-4
    )


@pytest.mark.parametrize(
    ("w", "expected"),
    [(0.0, -0.5), (0.09, -0.5), (-0.1, -2.0), (0.3, -2.0), (0.59, -2.0), (0.6, -100.0), (-1.8, -100.0)],
)
def test_turn_term(w, expected):
    assert float(rw.turn_term(jnp.float32(w), RC)) == pytest.approx(expected)


@pytest.mark.parametrize(
    ("d_min", "expected"),
    [(0.1, -200.0), (0.199, -200.0), (0.2, -4.0), (0.3, -2.0), (0.39, -0.2), (0.4, 0.0), (2.0, 0.0)],
)
def test_clearance_term(d_min, expected):
    # d_n = 0.2: -200 below it; -20 * (0.4 - d_min) in [0.2, 0.4); 0 beyond
    assert float(rw.clearance_term(jnp.float32(d_min), 0.2, RC)) == pytest.approx(expected, abs=1e-4)


@pytest.mark.parametrize(
    ("w", "w_prev", "expected"), [(0.5, -0.3, -4.0), (0.5, 0.0, 0.0), (-1.0, 0.5, -7.5), (0.3, 0.3, 0.0)]
)
def test_oscillation_term(w, w_prev, expected):
    assert float(rw.oscillation_term(jnp.float32(w), jnp.float32(w_prev), RC)) == pytest.approx(
        expected, abs=1e-5
    )


@pytest.mark.parametrize(("v", "expected"), [(0.26, 2.6), (0.21, 2.1), (0.2, 0.0), (0.1, -2.0), (0.0, -2.0)])
def test_speed_term(v, expected):
    assert float(rw.speed_term(jnp.float32(v), RC)) == pytest.approx(expected, abs=1e-5)


def test_terms_and_total_use_the_config():
    rc = RewardConfig(progress_gain=100.0, goal_reward=50.0, clearance_gain=10.0, speed_gain=1.0)
    parts = rw.terms(
        jnp.float32(3.0),
        jnp.float32(2.9),
        jnp.float32(0.25),
        jnp.array([0.25, 0.3]),
        jnp.array([0.25, -0.4]),
        0.5,
        0.2,
        rc,
    )
    assert set(parts) == set(rw.TERMS)
    # progress 100 * 0.1 = 10; turn -2; clearance -10 * (0.4 - 0.25) = -1.5; dw = 0.7 -> -3.5; speed 0.25
    expected = {"goal": 10.0, "turn": -2.0, "clearance": -1.5, "oscillation": -3.5, "speed": 0.25}
    for k, v in expected.items():
        assert float(parts[k]) == pytest.approx(v, abs=1e-4), k
    assert float(rw.total(parts)) == pytest.approx(sum(expected.values()), abs=1e-4)
