"""Learning through the adapters: Brax's PPO (``agent.algo: ppo``, so through ``python -m darcjax.train`` and
the Brax adapter) and Stable-Baselines3's TD3 (through ``gymnasium.make("darcjax/Open-v0")``) each train for
about a minute on a CPU and then beat a uniformly random policy on the same evaluation tasks.

The task: the open room with goals 1.5-3 m from the start and 150-step episodes (15 s; at the waffle's
0.26 m/s a straight drive covers the 1-2.5 m to the goal circle in 40-100 steps), so that a minute of CPU
training shows learning. The reward is dense (420 per metre of progress, +10 v above 0.2 m/s, -2 below it,
turn penalties): a random policy drives at 0.13 m/s on average, pays the slow and turn penalties nearly every
step and reaches a goal only when it happens to start close and aimed at it.

Pass mark, on tasks fixed by their keys or seeds (the same for both policies, so the comparison is paired):
the trained greedy policy's mean return exceeds the random policy's by at least MARGIN_SE standard errors of
the mean per-task difference, and by at least MIN_GAIN per episode. The margins and what the budgets reached
on three training seeds are stated at each test.
"""

from __future__ import annotations

import types

import jax
import numpy as np
import pytest

TASK = ["env.arena=open", "env.max_steps=150", "env.goal_distance=[1.5, 3.0]"]
MARGIN_SE = 4.0
"""Standard errors of the paired mean difference the trained policy must be ahead by (a one-sided z of 4:
a policy no better than random passes with probability about 3e-5)."""


def paired_gain(trained: np.ndarray, random: np.ndarray) -> tuple[float, float]:
    """(mean, standard error) of the per-task return difference trained - random, (n,) each."""
    d = np.asarray(trained, np.float64) - np.asarray(random, np.float64)
    return float(d.mean()), float(d.std(ddof=1) / np.sqrt(d.size))


def test_paired_gain_against_a_hand_computed_answer():
    # differences 1, 2, 3, 6: mean 3, sample std sqrt(14/3), se sqrt(14/3)/2
    mean, se = paired_gain(np.array([2.0, 4.0, 6.0, 10.0]), np.array([1.0, 2.0, 3.0, 4.0]))
    assert mean == pytest.approx(3.0) and se == pytest.approx(np.sqrt(14 / 3) / 2)


# --- Brax PPO through agent.algo ppo ---------------------------------------------------------------------

PPO_SEED = 0
PPO = [
    "agent.algo=ppo",
    "env.num_envs=64",
    "agent.actor_hidden=[64, 64]",
    "agent.critic_hidden=[64, 64]",
    "ppo.learning_rate=1e-3",
    "ppo.batch_size=16",
    "ppo.num_minibatches=4",
    "ppo.unroll_length=20",
    "train.total_env_steps=500000",
    "train.eval_every=500000",
    "train.eval_envs=64",
    "train.eval_episodes=64",
    f"train.seed={PPO_SEED}",
]
EVAL_TASKS = 128
PPO_MIN_GAIN = 300.0
"""Return per episode (the random policy's is about -530 on these tasks)."""
PPO_MIN_SUCCESS_GAIN = 0.2
"""Greedy success rate above the random policy's (about 0.06 on these tasks)."""


def random_agent() -> types.SimpleNamespace:
    """An ``Agent`` stand-in for :func:`darcjax.evaluation.make_rollout`: uniform actions in [-1, 1]^2."""

    def act(state, obs, key, explore):
        return jax.random.uniform(key, (*obs.shape[:-1], 2), minval=-1.0, maxval=1.0)

    return types.SimpleNamespace(act=act)


@pytest.mark.slow
def test_brax_ppo_beats_random(tmp_path):
    """Measured on this setting with seeds 0, 1, 2 (500,480 env steps; 64 training envs; Brax's compile
    about 35-85 s on a loaded 2-core CPU, the 500k steps 20-40 s), on 128 tasks: greedy success 0.47, 0.97,
    0.90 against random's 0.06, mean return 947, 1168, 1151 against -532 (standard errors
    about 20-50). The margins (a gain of 300, success +0.2) are a fifth and a half of the weakest seed's."""
    pytest.importorskip("brax")
    from darcjax import train
    from darcjax.config import builtin_config_path
    from darcjax.evaluate import load_checkpoint
    from darcjax.evaluation import make_rollout
    from darcjax.trainer import make_evaluator

    run = tmp_path / "ppo"
    args = ["--config", str(builtin_config_path("quick")), "--out", str(run)]
    assert train.main(args + [x for s in TASK + PPO for x in ("--set", s)]) == 0

    cfg, _, state, _, _ = load_checkpoint(run, "last", lambda *_: None)
    cfg = cfg.replace(train={"eval_envs": EVAL_TASKS, "eval_episodes": EVAL_TASKS})
    ev = make_evaluator(cfg)  # the evaluation env: no lidar noise
    key = jax.random.PRNGKey(2024)  # the tasks: the reset keys come from it before any action is drawn
    trained = jax.device_get(jax.jit(ev.evaluate)(jax.tree.map(lambda x: x[0], state), key, 0))
    rnd = jax.device_get(jax.jit(make_rollout(ev.eval_env, random_agent(), EVAL_TASKS))(None, key, 0))
    np.testing.assert_array_equal(trained.shortest_path, rnd.shortest_path)  # the same tasks
    gain, se = paired_gain(trained.episode_return, rnd.episode_return)
    assert gain >= MARGIN_SE * se and gain >= PPO_MIN_GAIN, (gain, se)
    success = (trained.success.mean(), rnd.success.mean())
    assert success[0] >= success[1] + PPO_MIN_SUCCESS_GAIN, success


# --- Stable-Baselines3 TD3 through the Gymnasium adapter -------------------------------------------------

TD3_SEED = 0
TD3_STEPS = 5_000
GYM_FIELDS = dict(max_steps=150, goal_distance=(1.5, 3.0), max_angular_velocity=0.6)
"""The PPO test's task (quick.yaml's angular range of 0.6 rad/s and the TASK fields) as overrides."""
GYM_TASKS = 64
TD3_MIN_GAIN = 300.0


def first_episodes(venv, policy, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(success, return) (n,) of each environment's first episode from ``venv.reset(seed=seed)``, acting
    with ``policy(obs (n, 28)) -> actions (n, 2)``; the native env's draws do not depend on the actions, so
    one seed gives every policy the same tasks."""
    n = venv.num_envs
    obs, _ = venv.reset(seed=seed)
    done, success, ret = np.zeros(n, bool), np.zeros(n), np.zeros(n)
    while not done.all():
        obs, r, term, trunc, info = venv.step(policy(obs))
        ret += np.where(done, 0.0, r)
        end = (term | trunc) & ~done
        if end.any():
            success[end] = info["episode_metrics"]["success"][end]
        done |= end
    return success, ret


@pytest.mark.slow
def test_sb3_td3_beats_random():
    """Measured on this setting with seeds 0, 1, 2 on 64 tasks (random's greedy success 0.03), one gradient
    step per env step after 1,000, one torch thread on a 2-core CPU:

    - 5,000 env steps (the test; 52-90 s each): success 0.30, 0.14, 0.09; paired return gain 1184, 993,
      560 (standard errors 56, 50, 38);
    - 10,000 env steps (95 s each, idle machine): success 0.92, 0.86, 0.88; gains 1677, 1686, 1673 (SE 57-58).

    The margins are the PPO test's: a gain of 300 (about half of the weakest 5,000-step seed's) and 4
    standard errors, and a success rate at least the random policy's."""
    pytest.importorskip("stable_baselines3")
    gymnasium = pytest.importorskip("gymnasium")
    import torch
    from stable_baselines3 import TD3
    from stable_baselines3.common.noise import NormalActionNoise

    from darcjax.env.adapters import gymnasium as gadapt

    # One torch thread: on two shared cores, torch's thread pool spends more CPU waiting than it saves on
    # 64-unit layers (measured: several times the CPU time of one thread for the same 10,000 steps).
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        trained, rnd = _td3_and_random(gymnasium, TD3, NormalActionNoise, gadapt)
    finally:
        torch.set_num_threads(threads)
    gain, se = paired_gain(trained[1], rnd[1])
    assert gain >= MARGIN_SE * se and gain >= TD3_MIN_GAIN, (gain, se)
    assert trained[0].mean() >= rnd[0].mean(), (trained[0].mean(), rnd[0].mean())


def _td3_and_random(gymnasium, TD3, NormalActionNoise, gadapt):
    """Train TD3 on the task, then the first episodes of the trained greedy policy and of a random one."""
    import torch

    torch.manual_seed(TD3_SEED)
    env = gymnasium.make("darcjax/Open-v0", **GYM_FIELDS)
    noise = NormalActionNoise(np.zeros(2), 0.2 * np.ones(2))
    model = TD3(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=TD3_STEPS,
        learning_starts=1000,
        batch_size=128,
        policy_kwargs=dict(net_arch=[64, 64]),
        action_noise=noise,
        seed=TD3_SEED,
    )
    model.learn(TD3_STEPS)

    venv = gadapt.NavVectorEnv(GYM_TASKS, nav_env=env.unwrapped.nav)
    rng = np.random.default_rng(0)
    trained = first_episodes(venv, lambda o: model.predict(o, deterministic=True)[0], seed=2024)
    rnd = first_episodes(venv, lambda o: rng.uniform(-1, 1, (len(o), 2)).astype(np.float32), seed=2024)
    return trained, rnd
