"""The Brax adapter under Brax's own training wrappers against the native env: observations, rewards, done
and truncation flags equal on the same keys and actions, each episode restarts on the native env's fresh
draw, the per-step metrics sum to the native episode metrics; Brax's SAC runs on it unchanged."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("brax")

from _adapters import FIELDS, STEPS, N, actions  # noqa: E402
from brax.envs.wrappers import training as brax_training  # noqa: E402

from darcjax.env import make  # noqa: E402
from darcjax.env.adapters.brax import METRICS, NavBraxEnv, jax_compat  # noqa: E402


@pytest.fixture(scope="module")
def nav():
    return make("corridor_2m", **FIELDS)


def test_wrapped_env_equals_native(nav):
    env = NavBraxEnv(nav_env=nav)
    assert env.observation_size == 28 and env.action_size == 2 and env.episode_length == 60
    wrapped = brax_training.wrap(env, episode_length=env.episode_length)
    keys = jax.random.split(jax.random.PRNGKey(3), N)
    state = jax.jit(wrapped.reset)(keys)
    native = jax.jit(jax.vmap(nav.reset))(keys)
    np.testing.assert_array_equal(state.obs, native.obs)
    w_step, n_step = jax.jit(wrapped.step), jax.jit(jax.vmap(nav.step))
    first_goal = np.asarray(native.goal)
    sums = {k: np.zeros(N) for k in METRICS}
    seen = {"terminated": 0, "truncated": 0, "new_goal": 0}
    for t in range(STEPS):
        a = jnp.asarray(actions(t))
        state, native = w_step(state, a), n_step(native, a)
        np.testing.assert_array_equal(state.obs, native.obs)
        np.testing.assert_array_equal(state.reward, native.reward)
        done = np.asarray(native.terminated | native.truncated)
        np.testing.assert_array_equal(state.done, done.astype(np.float32))
        np.testing.assert_array_equal(state.info["truncation"], np.asarray(native.truncated, np.float32))
        for k in METRICS:
            sums[k] += np.asarray(state.metrics[k])
        if done.any():
            m = jax.tree.map(np.asarray, native.metrics)
            np.testing.assert_allclose(sums["success"][done], m.success[done])
            np.testing.assert_allclose(sums["collision"][done], m.collision[done])
            np.testing.assert_allclose(sums["timeout"][done], m.timeout[done])
            np.testing.assert_allclose(sums["path_length"][done], m.episode_path_length[done], atol=1e-4)
            np.testing.assert_allclose(sums["shortest_path"][done], m.episode_shortest_path[done], rtol=1e-6)
            total = sum(sums[f"reward_{k}"] for k in ("goal", "turn", "clearance", "oscillation", "speed"))
            np.testing.assert_allclose(total[done], m.episode_return[done], rtol=1e-4, atol=1e-2)
            seen["terminated"] += int(native.terminated.sum())
            seen["truncated"] += int(native.truncated.sum())
            # a fresh draw, not the environment's first start again
            seen["new_goal"] += int((np.abs(np.asarray(native.goal) - first_goal).sum(-1) > 1e-6)[done].sum())
            for k in METRICS:
                sums[k][done] = 0.0
    assert seen["terminated"] and seen["truncated"], seen
    assert seen["new_goal"] > 0, seen


@pytest.mark.slow
def test_sac_runs_unchanged(nav):
    from brax.training.agents.sac import train as sac

    env = NavBraxEnv(nav_env=nav)
    with jax_compat():
        _, params, metrics = sac.train(
            environment=env,
            num_timesteps=512,
            episode_length=env.episode_length,
            num_envs=8,
            batch_size=32,
            min_replay_size=128,
            grad_updates_per_step=1,
            num_evals=2,
            num_eval_envs=4,
            seed=0,
        )
    assert "device_put_replicated" not in vars(jax)  # put back only inside the block
    assert np.isfinite(metrics["eval/episode_reward"])
    for k in ("success", "collision", "timeout", "path_length"):
        assert f"eval/episode_{k}" in metrics
