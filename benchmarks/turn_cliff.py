"""How often a policy pays the sharp-turn price, and how often its turn action sits at exactly +-1.0.

    python benchmarks/turn_cliff.py [--export general] [--arena heldout] [--episodes 1000] [--seed 0]

The reward's turn term pays ``reward.turn_sharp_penalty`` once |w| >= ``reward.turn_sharp_from``; the
shipped configs set the angular range ``env.max_angular_velocity`` to that same 0.6 rad/s, so only an
executed turn at exactly the full rate pays it. Runs the export's weights greedily through darcjax.algo's
acting rule in the export's env with its evaluation settings, one episode per environment from its own
reset key, and counts over the episodes' steps: the steps that paid the sharp price, the steps whose angular
action was exactly +-1.0, and the steps whose executed |w| was at least ``turn_sharp_from``. Prints one JSON
line.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import jax
import jax.numpy as jnp

from darcjax.deploy.shipped import resolve
from darcjax.export import jax_policy, sim_env


def count_steps(env: Any, agent: Any, params: Any, episodes: int, seed: int) -> dict[str, int]:
    """Step ``episodes`` environments to the end of their first episode; counts over the live steps
    (``steps``), of those that paid the sharp-turn price (``sharp_steps``), whose angular action was exactly
    +-1.0 (``full_action_steps``) and whose executed |w| reached ``reward.turn_sharp_from``
    (``full_rate_steps``)."""
    rc = env.reward_config
    reset, step = jax.vmap(env.reset), jax.vmap(env.step)
    execute = jax.vmap(lambda s, a: env._execute(s, a)[0])
    act_key = jax.random.PRNGKey(0)  # unused by the greedy rule

    def body(carry, _):
        s, done = carry
        a = agent.act(params, s.obs, act_key, False)
        s2 = step(s, a)
        live = ~done
        # The command the step executes (the next state's prev_command is zeroed on the step an episode ends).
        w = execute(s, a)[:, 1]
        counts = (
            live.sum(),
            (live & (s2.reward_terms["turn"] == rc.turn_sharp_penalty)).sum(),
            (live & (jnp.abs(a[:, 1]) == 1.0)).sum(),
            (live & (jnp.abs(w) >= rc.turn_sharp_from)).sum(),
        )
        return (s2, done | s2.metrics.finished), counts

    @jax.jit
    def run(keys):
        carry = (reset(keys), jnp.zeros(keys.shape[0], bool))
        _, counts = jax.lax.scan(body, carry, None, env.config.max_steps)
        return [c.sum() for c in counts]

    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    steps, sharp, full_action, full_rate = (int(c) for c in run(keys))
    return {
        "steps": steps,
        "sharp_steps": sharp,
        "full_action_steps": full_action,
        "full_rate_steps": full_rate,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--export", default="general", help="export folder, or a shipped policy's name")
    p.add_argument("--arena", default="heldout", help="arena to run on (default: heldout)")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0, help="PRNG seed of the resets")
    p.add_argument("--max-steps", type=int, help="override env.max_steps")
    a = p.parse_args(argv)
    if a.episodes < 1:
        p.error("--episodes must be at least 1")
    t0 = time.perf_counter()
    spec, agent, params = jax_policy(resolve(a.export))
    env = sim_env(spec, a.arena, **({} if a.max_steps is None else {"max_steps": a.max_steps}))
    out: dict[str, Any] = {"export": a.export, "arena": env.config.arena, "episodes": a.episodes}
    out.update(count_steps(env, agent, params, a.episodes, a.seed))
    out["sharp_share"] = round(out["sharp_steps"] / max(out["steps"], 1), 6)
    out["turn_sharp_from"] = env.reward_config.turn_sharp_from
    out["wall_s"] = round(time.perf_counter() - t0, 2)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
