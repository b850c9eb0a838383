"""How much of an export's held-out shortfall is the layouts being new: its greedy success on layouts of its
own training bank against the procedural held-out layouts, the same number of each.

    python benchmarks/train_vs_heldout.py [--export general] [--layouts 1000] [--seed 1]

One episode on each of the first ``--layouts`` layouts of the ``mix`` bank (the export's training config
builds it: the layouts its environments started on) and of the ``heldout`` bank, with the evaluation
settings of ``darcjax.export.sim_env`` and darcjax.algo's greedy acting rule. Prints one JSON line per bank
(success, collision and timeout rates, SPL, path length) and one with the difference ``mix - heldout``. A
small difference says the policy fails as often on layouts it trained on: what bounds it is not novelty.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import jax

from darcjax.deploy.shipped import resolve
from darcjax.evaluation import make_rollout, summarize
from darcjax.export import jax_policy, sim_env

BANKS = ("mix", "heldout")


def bank_summary(
    spec: Any, agent: Any, params: Any, arena: str, layouts: int, seed: int, **overrides: Any
) -> dict:
    """Greedy outcomes of ``layouts`` episodes, one on each of the bank's first layouts in order, of an
    export's (``spec``, ``agent``, ``params``) as :func:`darcjax.export.jax_policy` gives them; ``overrides``
    are EnvConfig fields on top of the export's env."""
    if arena == "heldout":
        overrides = {"heldout_layouts": layouts, **overrides}
    env = sim_env(spec, arena, **overrides)
    rollout = jax.jit(make_rollout(env, agent, layouts, sweep=True))
    t0 = time.perf_counter()
    out = summarize(rollout(params, jax.random.key(seed)))
    row = {k: round(float(v), 4) for k, v in out.items()}
    return {"bank": arena, **row, "wall_s": round(time.perf_counter() - t0, 2)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--export", default="general", help="a shipped policy's name or an export folder")
    p.add_argument("--layouts", type=int, default=1000, help="layouts of each bank, one episode each")
    p.add_argument("--seed", type=int, default=1, help="PRNG seed of the starts and goals")
    a = p.parse_args(argv)
    policy = jax_policy(resolve(a.export))
    rows = [{"export": a.export, **bank_summary(*policy, bank, a.layouts, a.seed)} for bank in BANKS]
    for row in rows:
        print(json.dumps(row), flush=True)
    keys = ("success_rate", "collision_rate", "timeout_rate", "spl")
    print(
        json.dumps(
            {"export": a.export, "mix_minus_heldout": {k: round(rows[0][k] - rows[1][k], 4) for k in keys}}
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
