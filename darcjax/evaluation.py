"""Greedy evaluation: one episode in each of a batch of environments, no noise, the acting rule alone.

Everything that evaluates an agent, for training (:mod:`darcjax.train`, :mod:`darcjax.ppo_train`) and for
``python -m darcjax.evaluate`` alike:

- the evaluation env (:func:`make_eval_env`: the config's env without noise, jitter or randomisation, plus
  any :data:`PERTURBATIONS`) and :func:`make_evaluator`, its agent and rollout without a training env or
  pools;
- the pure rollout (:func:`make_rollout`, inside jit) and its per-episode record (:func:`empty_record`,
  :func:`update_record`, which the planner's recording rollout shares);
- on the host: :func:`evaluate_agent` (rounds of ``train.eval_envs`` episodes per seed), the training
  runs' evaluation keys (:func:`eval_key`), and :func:`summarize`, the paper's protocol figures.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from darcjax import env as envlib
from darcjax.algo import make_agent
from darcjax.config import Config, ConfigError, EnvConfig
from darcjax.env.families import HELDOUT_SUITE

EVAL_COLUMNS = ("success_rate", "collision_rate", "timeout_rate", "mean_path_length_m", "spl", "mean_return")
"""The :func:`summarize` figures a training run logs in metrics.csv, each as ``eval_<name>``."""

PER_EPISODE = ("success", "collision", "timeout", "episode_return", "length", "path_length", "shortest_path")
"""The :class:`Outcomes` fields with one value per episode (the others describe the traced episodes)."""

PERTURBATIONS: dict[str, str] = {
    "lidar_noise": "lidar_noise",
    "beam_dropout": "beam_dropout",
    "latency": "control_latency",
    "wheel_speed_scale": "wheel_speed_scale",
    "acceleration_scale": "acceleration_scale",
    "robot": "robot",
}
"""What ``python -m darcjax.evaluate --perturb NAME=VALUE`` may change in the evaluation env: NAME -> the
:class:`~darcjax.config.EnvConfig` field it sets."""

RANDOMISATION = ("beam_dropout", "wheel_speed_scale", "acceleration_scale", "control_latency")
"""The env's domain-randomisation fields, beside ``lidar_noise``; their defaults are off."""


@struct.dataclass
class Outcomes:
    """Per-episode results of one rollout, each of shape (num_envs,) (or (seeds, num_envs))."""

    success: jax.Array
    collision: jax.Array
    timeout: jax.Array
    episode_return: jax.Array
    length: jax.Array
    """Steps."""
    path_length: jax.Array
    """Metres driven."""
    shortest_path: jax.Array
    """Metres, on the occupancy grid from start to goal."""
    trajectory: jax.Array
    """(max_steps + 1, num_traces, 2) robot positions in metres of the first few environments; NaN after the end."""
    goal: jax.Array
    """(num_traces, 2) their goals in metres."""
    variant: jax.Array | None = None
    """(num_traces,) int32 start-bank variant each traced episode ran in (``env.variants[i]`` is its layout;
    under the ``random`` arena, or with obstacle jitter, variants differ in their obstacles). None: unknown."""


def make_rollout(
    env: Any, agent: Any, num_envs: int, num_traces: int = 8, sweep: bool = False
) -> Callable[..., Outcomes]:
    """Return ``rollout(agent_state, key, first=0) -> Outcomes`` running every environment until its first
    episode ends.

    ``env`` must be built with evaluation settings (no lidar noise). The loop stops as soon as all episodes have
    ended, or after ``env.max_steps`` steps (every episode ends by then through truncation). Each episode
    starts from a random bank variant, or with ``sweep`` environment i from variant ``first + i`` (modulo the
    bank size; ``first`` an int32 scalar, so rounds of ``num_envs`` episodes go through the bank in order:
    one episode on each layout of a procedural bank).
    """
    max_steps = env.config.max_steps
    num_traces = min(num_traces, num_envs)
    step = jax.vmap(env.step)
    reset = jax.vmap(env.reset)
    reset_to = jax.vmap(env.reset_to)

    def rollout(agent_state: Any, key: jax.Array, first: jax.Array | int = 0) -> Outcomes:
        key, reset_key = jax.random.split(key)
        keys = jax.random.split(reset_key, num_envs)
        state = reset_to(keys, first + jnp.arange(num_envs)) if sweep else reset(keys)
        traj = jnp.full((max_steps + 1, num_traces, 2), jnp.nan).at[0].set(_position(state)[:num_traces])
        record = empty_record(num_envs)
        goal = state.goal[:num_traces]
        variant = state.variant[:num_traces]  # the first episode's layout: traces stop at its end

        def cond(carry: tuple) -> jax.Array:
            t, _, _, rec, _ = carry
            return (t < max_steps) & ~jnp.all(rec["done"])

        def body(carry: tuple) -> tuple:
            t, state, key, rec, traj = carry
            key, act_key = jax.random.split(key)
            action = agent.act(agent_state, state.obs, act_key, False)
            state = step(state, action)
            rec, _ = update_record(rec, state.metrics)
            # After an episode ends, the environment has reset: its position belongs to the next episode.
            pos = jnp.where(rec["done"][:num_traces, None], jnp.nan, _position(state)[:num_traces])
            traj = traj.at[t + 1].set(pos)
            return t + 1, state, key, rec, traj

        _, _, _, rec, traj = jax.lax.while_loop(cond, body, (jnp.int32(0), state, key, record, traj))
        rec.pop("done")
        return Outcomes(**rec, trajectory=traj, goal=goal, variant=variant)

    return rollout


def sweep_layout_names(env: Any, episodes: int, first: int = 0) -> list[str]:
    """The layout name of each of ``episodes`` episodes of a sweep (:func:`make_rollout` with ``sweep``):
    episode i runs on bank variant ``first + i`` modulo the bank size. On a procedural bank the name is the
    layout's family."""
    return [env.variants[(first + i) % env.num_variants].name for i in range(episodes)]


def empty_record(num_envs: int) -> dict[str, jax.Array]:
    """Per-env outcome slots (num_envs,) for rollouts that keep each env's first finished episode."""
    zeros_f, zeros_b = jnp.zeros(num_envs), jnp.zeros(num_envs, bool)
    return {
        "done": zeros_b,
        "success": zeros_b,
        "collision": zeros_b,
        "timeout": zeros_b,
        "episode_return": zeros_f,
        "length": jnp.zeros(num_envs, jnp.int32),
        "path_length": zeros_f,
        "shortest_path": zeros_f,
    }


def update_record(rec: dict[str, jax.Array], m: Any) -> tuple[dict[str, jax.Array], jax.Array]:
    """Fill the slots of envs whose first episode ended this step from their ``EpisodeMetrics`` ``m``;
    returns the record and that mask (num_envs,)."""
    new = m.finished & ~rec["done"]
    pick = lambda x, old: jnp.where(new, x, old)  # noqa: E731
    out = {
        "done": rec["done"] | m.finished,
        "success": pick(m.success, rec["success"]),
        "collision": pick(m.collision, rec["collision"]),
        "timeout": pick(m.timeout, rec["timeout"]),
        "episode_return": pick(m.episode_return, rec["episode_return"]),
        "length": pick(m.episode_length, rec["length"]),
        "path_length": pick(m.episode_path_length, rec["path_length"]),
        "shortest_path": pick(m.episode_shortest_path, rec["shortest_path"]),
    }
    return out, new


def _position(state: Any) -> jax.Array:
    """(num_envs, 2) robot positions in metres: the planar base's x and y joints."""
    return state.data.qpos[..., :2]


def summarize(outcomes: Outcomes) -> dict[str, float]:
    """The paper's protocol over all episodes in ``outcomes`` (any leading axes are pooled).

    Returns success_rate, collision_rate, timeout_rate, mean_path_length_m (successful episodes; NaN if none),
    spl (success weighted by shortest / max(shortest, driven)), mean_return, episodes.

    The shortest path is the 8-connected grid path (inflated by ``env.goal_clearance``), which exceeds the
    true shortest path by up to 8.2% (a straight line 22.5 degrees off a grid axis), so driven paths that
    much longer than the true optimum still score 1: compare SPL between runs, not with other papers' values.
    """
    success = np.asarray(outcomes.success, bool).ravel()
    path = np.asarray(outcomes.path_length, np.float64).ravel()
    shortest = np.asarray(outcomes.shortest_path, np.float64).ravel()
    n = success.size
    spl = np.where(success, shortest / np.maximum(np.maximum(shortest, path), 1e-9), 0.0)
    return {
        "success_rate": float(success.mean()),
        "collision_rate": float(np.asarray(outcomes.collision, bool).mean()),
        "timeout_rate": float(np.asarray(outcomes.timeout, bool).mean()),
        "mean_path_length_m": float(path[success].mean()) if success.any() else float("nan"),
        "spl": float(spl.mean()),
        "mean_return": float(np.asarray(outcomes.episode_return, np.float64).mean()),
        "episodes": int(n),
    }


def summarize_per_seed(outcomes: Outcomes) -> list[dict[str, float]]:
    """:func:`summarize` for each seed of outcomes with a leading seed axis."""
    seeds = np.asarray(outcomes.success).shape[0]
    return [summarize(jax.tree.map(lambda x, i=i: np.asarray(x)[i], outcomes)) for i in range(seeds)]


# --- the evaluation env and the evaluator -------------------------------------------------------------------


def evaluation_env_fields(perturb: Mapping[str, object] | None = None) -> dict[str, object]:
    """EnvConfig fields the evaluation env overrides: the paper's noise-free protocol (no range noise, no
    obstacle jitter, every randomisation field at its off default), then ``perturb`` (names of
    :data:`PERTURBATIONS`) on top. Raises ConfigError on another name; values are validated when the env is
    built."""
    fields: dict[str, object] = {"lidar_noise": 0.0, "obstacle_jitter": 0.0}
    fields.update({name: EnvConfig.model_fields[name].default for name in RANDOMISATION})
    for name, value in (perturb or {}).items():
        if name not in PERTURBATIONS:
            raise ConfigError(f"unknown perturbation {name!r}; allowed: {', '.join(PERTURBATIONS)}")
        fields[PERTURBATIONS[name]] = value
    return fields


def make_eval_env(config: Config, arena: str, perturb: Mapping[str, object] | None = None) -> Any:
    """The env greedy evaluations run in: the config's env on ``arena`` with :func:`evaluation_env_fields`
    (no lidar noise, obstacle jitter or randomisation, then ``perturb``), and the least settings a held-out
    set needs (:data:`darcjax.env.families.HELDOUT_SUITE`)."""
    ec = config.env
    need = {k: max(v, getattr(ec, k)) for k, v in HELDOUT_SUITE.get(arena, {}).items()}
    return envlib.make(arena, ec, config.reward, **{**evaluation_env_fields(perturb), **need})


@dataclass(frozen=True)
class Evaluator:
    """Greedy evaluation alone (no training env, no pools): ``evaluate(agent_state, key, first) -> Outcomes``
    on ``eval_env``, ``train.eval_envs`` episodes at a time (see :func:`make_evaluator`)."""

    config: Config
    eval_env: Any
    agent: Any
    evaluate: Callable[[Any, jax.Array, Any], Outcomes]


def make_evaluator(config: Config, perturb: Mapping[str, object] | None = None) -> Evaluator:
    """The evaluation of ``config``: its agent on ``train.eval_arena`` (default: the training arena),
    :func:`make_eval_env` with ``perturb`` on top; on a procedural bank the episodes sweep its layouts in
    order."""
    eval_env = make_eval_env(config, config.train.eval_arena or config.env.arena, perturb)
    agent = make_agent(config.agent_config(), eval_env.observation_size, eval_env.action_size)
    rollout = make_rollout(eval_env, agent, config.train.eval_envs, sweep=eval_env.procedural)
    return Evaluator(config, eval_env, agent, rollout)


def over_seeds(
    evaluate: Callable[[Any, jax.Array, Any], Outcomes],
) -> Callable[[Any, jax.Array, Any], Outcomes]:
    """``evaluate(agent_state, key, first)`` vmapped over a leading seed axis of the agent state and the key
    (``first`` shared) and jitted: what :func:`evaluate_agent` takes."""
    return jax.jit(jax.vmap(evaluate, in_axes=(0, 0, None)))


# --- on the host --------------------------------------------------------------------------------------------


def evaluate_agent(ev: Any, evaluate_fn: Any, agent_state: Any, key: jax.Array, episodes: int) -> Outcomes:
    """Greedy outcomes of ``episodes`` episodes per seed, in rounds of ``ev.config.train.eval_envs``
    environments (``ev`` an :class:`Evaluator` or a :class:`~darcjax.trainer.Trainer`): per-episode fields
    (seeds, episodes); the traced trajectories and goals are the first round's.
    ``agent_state`` and ``key`` have a leading seed axis; ``evaluate_fn(agent_state, keys, first)`` (see
    :func:`over_seeds`) gets each round's first episode index (round r: r * eval_envs), so on a procedural
    bank the episodes run on its layouts in order."""
    n_envs = ev.config.train.eval_envs
    rounds = math.ceil(episodes / n_envs)
    outs = []
    for r in range(rounds):
        keys = jax.vmap(lambda k, r=r: jax.random.fold_in(k, r))(key)
        outs.append(jax.device_get(evaluate_fn(agent_state, keys, np.int32(r * n_envs))))
    joined = {f: np.concatenate([getattr(o, f) for o in outs], axis=1)[:, :episodes] for f in PER_EPISODE}
    return outs[0].replace(**joined)


def eval_key(seed: int, env_steps: int, seeds: int) -> jax.Array:
    """(seeds, 2) keys of a training run's evaluation at ``env_steps``: seed ``seed + i`` evaluates on the
    tasks a one-seed run of that seed would."""

    def one(s: jax.Array) -> jax.Array:
        return jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(s), 0x5EED), env_steps)

    return jax.vmap(one)(seed + np.arange(seeds))


def summarize_seeds(outcomes: Outcomes) -> dict:
    """:func:`summarize` over all seeds, with each seed's own under ``per_seed``."""
    return {**summarize(outcomes), "per_seed": summarize_per_seed(outcomes)}


def eval_row(summary: dict | None, seed_index: int) -> dict[str, float]:
    """The ``eval_*`` columns of seed ``seed_index``'s metrics row: its figures in ``summary``
    (:func:`summarize_seeds`), or NaN when ``summary`` is None (no evaluation at that row)."""
    return {
        f"eval_{k}": (summary["per_seed"][seed_index][k] if summary else float("nan")) for k in EVAL_COLUMNS
    }
