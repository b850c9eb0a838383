"""The Gymnasium adapter against the native env: the same observations, rewards, terminated and truncated flags
on the same keys and actions (single env and vector env), episode metrics checked against sums the test keeps
itself, check_env, seeding, render, the registered ids."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from _adapters import FIELDS, STEPS, N, actions  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

from darcjax.env import make  # noqa: E402
from darcjax.env.adapters import gymnasium as gadapt  # noqa: E402


@pytest.fixture(scope="module")
def nav():
    return make("corridor_2m", **FIELDS)


def test_check_env_passes(nav):
    env = gadapt.NavGymEnv(nav_env=nav, render_mode="rgb_array")
    check_env(env, skip_render_check=False)
    env_plain = gadapt.NavGymEnv(nav_env=nav)
    check_env(env_plain)


def test_single_env_equals_native(nav):
    env = gadapt.NavGymEnv(nav_env=nav)
    reset, step = jax.jit(nav.reset), jax.jit(nav.step)
    ended = {"terminated": 0, "truncated": 0}
    for seed in (0, 1, 2, 3):
        obs, _ = env.reset(seed=seed)
        state = reset(jax.random.PRNGKey(seed))
        np.testing.assert_array_equal(obs, np.asarray(state.obs))
        total = 0.0
        for t in range(FIELDS["max_steps"]):
            a = actions(t)[seed]
            obs, r, term, trunc, info = env.step(a)
            state = step(state, jnp.asarray(a))
            np.testing.assert_array_equal(obs, np.asarray(state.final_obs))
            assert r == float(state.reward)
            assert term == bool(state.terminated) and trunc == bool(state.truncated)
            assert info["reward_terms"] == pytest.approx({k: float(v) for k, v in state.reward_terms.items()})
            total += r
            assert obs in env.observation_space
            if term or trunc:
                ended["terminated" if term else "truncated"] += 1
                m = info["episode_metrics"]
                assert m["length"] == t + 1
                assert m["return"] == pytest.approx(total, rel=1e-5, abs=1e-3)
                assert m["success"] + m["collision"] + m["timeout"] == 1
                assert m["timeout"] == trunc
                break
            assert "episode_metrics" not in info
        else:
            pytest.fail("an episode outlived env.max_steps")
    assert ended["terminated"] and ended["truncated"], ended


def test_seeding(nav):
    env = gadapt.NavGymEnv(nav_env=nav)
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    c, _ = env.reset(seed=6)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # Unseeded resets after a seeded one follow the env's generator: the same sequence twice.
    env.reset(seed=9)
    first = [env.reset()[0] for _ in range(3)]
    env.reset(seed=9)
    again = [env.reset()[0] for _ in range(3)]
    np.testing.assert_array_equal(np.stack(first), np.stack(again))
    # options={"variant": i} starts on bank variant i
    env.reset(seed=0, options={"variant": 3})
    assert int(env.state.variant) == 3


def test_vector_env_equals_native(nav):
    venv = gadapt.NavVectorEnv(N, nav_env=nav)
    assert venv.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP
    obs, _ = venv.reset(seed=11)
    state = jax.jit(lambda k: nav.reset_batch(k, N))(jax.random.PRNGKey(11))
    step = jax.jit(jax.vmap(nav.step))
    np.testing.assert_array_equal(obs, np.asarray(state.obs))
    returns, lengths = np.zeros(N), np.zeros(N, int)
    ends = {"terminated": 0, "truncated": 0}
    for t in range(STEPS):
        a = actions(t)
        obs, r, term, trunc, info = venv.step(a)
        state = step(state, jnp.asarray(a))
        np.testing.assert_array_equal(obs, np.asarray(state.obs))
        np.testing.assert_array_equal(r, np.asarray(state.reward))
        np.testing.assert_array_equal(term, np.asarray(state.terminated))
        np.testing.assert_array_equal(trunc, np.asarray(state.truncated))
        assert obs.shape == (N, nav.observation_size) and obs in venv.observation_space
        returns += r
        lengths += 1
        done = term | trunc
        if done.any():
            np.testing.assert_array_equal(info["_final_obs"], done)
            np.testing.assert_array_equal(info["final_obs"][done], np.asarray(state.final_obs)[done])
            # the next episode's first observation differs from the last one's end
            assert not np.array_equal(info["final_obs"][done], obs[done])
            m = info["episode_metrics"]
            np.testing.assert_array_equal(m["length"][done], lengths[done])
            np.testing.assert_allclose(m["return"][done], returns[done], rtol=1e-5, atol=1e-3)
            np.testing.assert_array_equal(m["timeout"][done], trunc[done])
            ends["terminated"] += int(term.sum())
            ends["truncated"] += int(trunc.sum())
            returns[done], lengths[done] = 0.0, 0
        else:
            assert "final_obs" not in info
    assert ends["terminated"] and ends["truncated"], ends


def test_render_frame(nav):
    env = gadapt.NavGymEnv(nav_env=nav, render_mode="rgb_array", render_size=(320, 240))
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    assert frame.min() < 100 < frame.max()  # walls and robot drawn on a white background
    env.step(np.array([1.0, 0.0], np.float32))
    assert env.render().shape == frame.shape
    assert gadapt.NavGymEnv(nav_env=nav).render() is None  # no render mode: nothing drawn


def test_render_after_the_last_step_shows_its_end(nav):
    """After an episode's last step, render() draws where it ended, not the next start the native env has
    already placed. The answer: the same env with one more allowed step, run on the same key and actions,
    has not reset at that step (its state is the end), so its drawing is the frame expected."""
    env = gadapt.NavGymEnv(nav_env=nav, render_mode="rgb_array", render_size=(160, 160))
    longer = make("corridor_2m", **{**FIELDS, "max_steps": FIELDS["max_steps"] + 1})
    state = jax.jit(longer.reset)(jax.random.PRNGKey(1))
    step = jax.jit(longer.step)
    env.reset(seed=1)
    a = np.array([-1.0, 0.5], np.float32)  # turning on the spot (v = 0): no wall, no goal
    for _ in range(FIELDS["max_steps"]):
        *_, trunc, _ = env.step(a)
        state = step(state, jnp.asarray(a))
    assert trunc and not bool(state.truncated | state.terminated)
    end = gadapt.render_state(longer, state, (160, 160))
    np.testing.assert_array_equal(env.render(), end)
    np.testing.assert_array_equal(
        np.asarray(env.state.data.qpos[:2]), np.asarray(nav.bank.qpos[env.state.variant, :2])
    )
    assert not np.array_equal(gadapt.render_state(nav, env.state, (160, 160)), end)  # the next start differs
    env.reset(seed=2)
    np.testing.assert_array_equal(env.render(), gadapt.render_state(nav, env.state, (160, 160)))


def test_registered_ids():
    assert set(gadapt.IDS.values()) <= set(gymnasium.registry)
    env = gymnasium.make("darcjax/Corridor2m-v0", **FIELDS)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (28,)
    assert env.unwrapped.nav.config.arena == "corridor_2m"
    venv = gymnasium.make_vec(
        "darcjax/Corridor2m-v0", num_envs=3, vectorization_mode="vector_entry_point", **FIELDS
    )
    assert isinstance(venv, gadapt.NavVectorEnv) and venv.num_envs == 3
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (3, 28)
