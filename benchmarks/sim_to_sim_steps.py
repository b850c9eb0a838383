"""Where the torch runtime and the JAX acting rule part ways, step by step.

    python benchmarks/sim_to_sim_steps.py [--export general] [--arena heldout] [--episodes 100]
                                          [--seed 0] [--max-steps N] [--rows FILE]

``benchmarks/sim_to_sim.py`` compares whole episodes and reports the largest return difference; this
script finds the steps that make it. Along each episode the torch runtime drives (one environment at a time,
the same reset keys as ``sim_to_sim``), and at every step the JAX acting rule (darcjax.algo, the export's
weights) acts on the same observation. Both actions are stepped from the same state, and the step's reward
terms compared. The JAX side's own rollout (darcjax.evaluation, vmapped) runs too, so each episode's return
difference (torch - JAX) can be set against the sum of its per-step reward differences.

Prints one JSON line: episodes, steps, the largest action difference, the steps whose reward differs by
more than ``TOL`` and the terms that differ there, how many of those had a turn rate within ``AT`` of
``reward.turn_sharp_from`` on either side, the episodes whose return differs by more than ``RETURN_TOL``, and
whether each of them is matched by its steps' sum (to ``RETURN_TOL``). A difference the steps do not explain
comes from the JAX rollout's own path drifting from the torch one (it acts on its own observations).
``--rows`` writes one JSON line per differing step: episode, step, both actions, both executed turn rates
(rad/s), both sides' differing terms.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from darcjax.deploy import load_policy
from darcjax.deploy.shipped import resolve
from darcjax.env.reward import TERMS
from darcjax.evaluation import make_rollout
from darcjax.export import jax_policy, sim_env

TOL = 1e-3
"""Reward difference (per step) that counts as a difference."""
RETURN_TOL = 0.1
"""Return difference (per episode) that counts as a difference: the episode returns are float32 running sums
of a few hundred rewards of order 10, and the per-step differences under ``TOL`` add up too; together these
reach about 0.01."""
AT = 1e-5
"""Distance (rad/s) from ``reward.turn_sharp_from`` within which a turn rate counts as on the threshold."""


def compare_steps(env: Any, torch_act: Any, jax_act: Any, keys: jax.Array) -> tuple[dict, list[dict]]:
    """Drive one episode per reset key (E,) with ``torch_act`` (obs (O,) numpy -> action (2,)), acting at
    each step with ``jax_act`` too and stepping both actions from the same state. Returns per-episode arrays
    (torch return, summed per-step reward difference torch - JAX, length; (E,)) and one row per step whose
    reward terms differ by more than :data:`TOL`."""
    if env.config.control_latency:
        raise ValueError(
            "the per-step comparison needs control_latency 0: with latency the step executes a queued command"
        )
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    # The command the step executes (the next state's prev_command is zeroed on the step an episode ends).
    execute = jax.jit(lambda s, a: env._execute(s, a)[0])
    sharp = env.reward_config.turn_sharp_from
    returns, diffs, lengths, rows = [], [], [], []
    max_action_diff = 0.0
    for e, key in enumerate(keys):
        state, total = reset(key), 0.0
        for t in range(env.config.max_steps):
            a_t = np.asarray(torch_act(np.asarray(state.obs)), np.float32)
            a_j = np.asarray(jax_act(state.obs), np.float32)
            max_action_diff = max(max_action_diff, float(np.max(np.abs(a_t - a_j))))
            s_t, s_j = step(state, jnp.asarray(a_t)), step(state, jnp.asarray(a_j))
            dr = float(s_t.reward) - float(s_j.reward)
            total += dr
            terms = {
                k: (float(s_t.reward_terms[k]), float(s_j.reward_terms[k]))
                for k in TERMS
                if abs(float(s_t.reward_terms[k]) - float(s_j.reward_terms[k])) > TOL
            }
            if terms or abs(dr) > TOL:
                w_t = float(execute(state, jnp.asarray(a_t))[1])
                w_j = float(execute(state, jnp.asarray(a_j))[1])
                rows.append(
                    {
                        "episode": e,
                        "step": t,
                        "action_torch": a_t.tolist(),
                        "action_jax": a_j.tolist(),
                        "w_torch": w_t,
                        "w_jax": w_j,
                        "at_sharp_turn": bool(min(abs(abs(w_t) - sharp), abs(abs(w_j) - sharp)) <= AT),
                        "reward_diff": dr,
                        "terms": terms,
                    }
                )
            state = s_t
            if bool(state.metrics.finished):
                break
        returns.append(float(state.metrics.episode_return))
        diffs.append(total)
        lengths.append(int(state.metrics.episode_length))
    per_episode = {
        "torch_return": np.array(returns),
        "step_diff_sum": np.array(diffs),
        "length": np.array(lengths),
        "max_action_diff": max_action_diff,
    }
    return per_episode, rows


def summarize(per_episode: dict, rows: list[dict], jax_return: np.ndarray) -> dict[str, Any]:
    """The JSON line: counts over the differing steps, and each differing episode's return difference
    (torch - JAX rollout) against the sum of its steps' reward differences."""
    ret_diff = per_episode["torch_return"] - jax_return
    n_rows = np.bincount(np.array([r["episode"] for r in rows], np.int64), minlength=len(ret_diff))
    differing = np.flatnonzero(np.abs(ret_diff) > RETURN_TOL)
    explained = [bool(abs(ret_diff[e] - per_episode["step_diff_sum"][e]) <= RETURN_TOL) for e in differing]
    by_term: dict[str, int] = {}
    for r in rows:
        for k in r["terms"]:
            by_term[k] = by_term.get(k, 0) + 1
    return {
        "episodes": len(ret_diff),
        "steps": int(per_episode["length"].sum()),
        "max_action_diff": per_episode["max_action_diff"],
        "differing_steps": len(rows),
        "differing_steps_by_term": by_term,
        "differing_steps_at_sharp_turn": sum(r["at_sharp_turn"] for r in rows),
        "episodes_with_return_diff": len(differing),
        "max_abs_return_diff": float(np.max(np.abs(ret_diff))) if len(ret_diff) else 0.0,
        "return_diffs_explained_by_steps": int(sum(explained)),
        "differing_episodes": [int(e) for e in differing],
        "differing_steps_per_episode": [int(n_rows[e]) for e in differing],
        "return_diffs": [round(float(ret_diff[e]), 3) for e in differing],
        "step_diff_sums": [round(float(per_episode["step_diff_sum"][e]), 3) for e in differing],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--export", default="general", help="export folder, or a shipped policy's name")
    p.add_argument("--arena", help="arena to run on (default: the export's training arena)")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0, help="PRNG seed of the tasks (as sim_to_sim.py's)")
    p.add_argument("--max-steps", type=int, help="override env.max_steps")
    p.add_argument("--rows", help="also write one JSON line per differing step to this file")
    a = p.parse_args(argv)
    if a.episodes < 1:
        p.error("--episodes must be at least 1")
    t0 = time.perf_counter()
    folder = resolve(a.export)
    spec, agent, params = jax_policy(folder)
    policy = load_policy(folder)
    env = sim_env(spec, a.arena, **({} if a.max_steps is None else {"max_steps": a.max_steps}))
    key = jax.random.PRNGKey(a.seed)
    jax_out = jax.jit(make_rollout(env, agent, a.episodes))(params, key)
    reset_keys = jax.random.split(jax.random.split(key)[1], a.episodes)  # make_rollout's reset keys
    act_key = jax.random.PRNGKey(0)  # unused by the greedy rule
    jax_act = jax.jit(lambda obs: agent.act(params, obs[None], act_key, False)[0])
    per_episode, rows = compare_steps(env, lambda obs: policy.infer(obs[None])[0][0], jax_act, reset_keys)
    out = {"export": a.export, "arena": env.config.arena}
    out.update(summarize(per_episode, rows, np.asarray(jax_out.episode_return)))
    out["wall_s"] = round(time.perf_counter() - t0, 2)
    print(json.dumps(out))
    if a.rows:
        with open(a.rows, "w") as f:
            for r in rows:
                f.write(json.dumps(r) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
