"""How close a run's actors sit to the bounds of the action square, on the first observations of fresh
episodes: the check that told the circling of the large sweep arms from a policy that drives.

    python benchmarks/actor_saturation.py --run runs/NAME [--checkpoint best] [--observations 256]

Prints one JSON line per seed and actor: the mean action (v, w components in [-1, 1]), the share of
observations where each component is within 0.01 of a bound (tanh saturated: the policy gradient through
it is then near zero), and the env step of the checkpoint. The observations are the training env's resets
with its evaluation settings (no lidar noise, no obstacle jitter).
"""

from __future__ import annotations

import argparse
import json

import jax
import numpy as np

from darcjax.evaluation import make_eval_env
from darcjax.run_folder import load_checkpoint


def saturation(actions: np.ndarray, margin: float = 0.01) -> dict[str, list[float]]:
    """Mean action and share within ``margin`` of +-1, per component; ``actions`` (n, action_size)."""
    return {
        "mean_action": [round(float(x), 4) for x in np.mean(actions, axis=0)],
        "saturated": [round(float(x), 4) for x in np.mean(np.abs(actions) > 1.0 - margin, axis=0)],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", required=True, help="run folder written by python -m darcjax.train")
    p.add_argument("--checkpoint", default="best", help="best, last, or an env-step number")
    p.add_argument("--observations", type=int, default=256, help="fresh episodes to observe")
    p.add_argument("--seed", type=int, default=1, help="PRNG seed of the resets")
    a = p.parse_args(argv)
    if a.observations < 1:
        p.error("--observations must be at least 1")
    cfg, seeds, agent_state, step, source = load_checkpoint(a.run, a.checkpoint, log=lambda _: None)
    if cfg.agent.algo == "ppo":
        p.error("this reads the tanh actors of the off-policy agents; agent.algo ppo has none")
    from darcjax.algo import make_agent

    env = make_eval_env(cfg, cfg.env.arena)
    obs = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(a.seed), a.observations)).obs
    nets = make_agent(cfg.agent_config(), obs.shape[-1], env.action_size).networks
    for s in range(seeds):
        state = jax.tree.map(lambda x, s=s: x[s], agent_state)
        for i, actor in enumerate(state.actors):
            row = {"run": str(a.run), "checkpoint": source, "env_steps": step, "seed": s, "actor": i}
            row.update(saturation(np.asarray(nets.pi(actor, obs))))
            print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
