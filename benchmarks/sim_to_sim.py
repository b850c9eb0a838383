"""Sim-to-sim check of an export: the torch runtime stepping the simulator one environment at a time versus
darcjax.evaluation's JAX rollout of the same weights on the same tasks (same reset keys).

    python benchmarks/sim_to_sim.py --export exported/NAME [--arena corridor_3m] [--episodes 100]
                                    [--seed 0] [--max-steps N] [--details]

Prints one JSON line: torch_success_rate, jax_success_rate, episodes, arena, outcome_agreement (share of
episodes with the same success / collision / timeout and length), max_return_diff, wall_s; ``--details``
adds the per-episode outcomes of both sides. The env is the export's training env (policy.json) with its
evaluation settings (no lidar noise, no obstacle jitter) on ``--arena`` (default: the training arena).
"""

from __future__ import annotations

import argparse
import json
import time

from darcjax.export import sim_to_sim


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--export", required=True, help="export folder written by python -m darcjax.export")
    p.add_argument("--arena", help="arena to run on (default: the export's training arena)")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0, help="PRNG seed of the tasks")
    p.add_argument("--max-steps", type=int, help="override env.max_steps")
    p.add_argument("--details", action="store_true", help="include per-episode outcomes")
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    overrides = {} if a.max_steps is None else {"max_steps": a.max_steps}
    out = sim_to_sim(a.export, a.arena, a.episodes, a.seed, **overrides)
    if not a.details:
        out.pop("torch")
        out.pop("jax")
    out["wall_s"] = round(time.perf_counter() - t0, 2)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
