"""How much of an export's held-out shortfall is the layouts being new: its greedy success on layouts of its
own training bank against the procedural held-out layouts, family by family.

    python benchmarks/train_vs_heldout.py [--export general] [--layouts 1000] [--seed 1]

One episode on each of the first ``--layouts`` layouts of the ``mix`` bank (the export's training config
builds it: the layouts its environments started on) and of the ``heldout`` bank, with the evaluation
settings of ``darcjax.export.sim_env`` and darcjax.algo's greedy acting rule. Prints one JSON line per bank:
success, collision and timeout rates, SPL and path length over all its episodes, and the same rates per
layout family (the layout's name, ``darcjax.env.families``). The two banks mix their families in other shares (the held-out
set has no named corridors), so compare a family with itself: the last line gives ``mix - heldout`` for
each family both banks hold. A difference near zero says the policy fails as often on layouts it trained
on: what bounds it there is not novelty.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import jax
import numpy as np

from darcjax import xla_flags
from darcjax.deploy.shipped import resolve
from darcjax.evaluation import make_rollout, summarize, sweep_layout_names
from darcjax.export import jax_policy, sim_env

BANKS = ("mix", "heldout")
RATES = ("success_rate", "collision_rate", "timeout_rate")


def bank_summary(
    spec: Any, agent: Any, params: Any, arena: str, layouts: int, seed: int, **overrides: Any
) -> dict[str, Any]:
    """Greedy outcomes of ``layouts`` episodes, episode i on layout i of the bank, of an export's (``spec``,
    ``agent``, ``params``) as :func:`darcjax.export.jax_policy` gives them; ``overrides`` are EnvConfig
    fields on top of the export's env. ``first_variants``: the layouts the first (up to 8) episodes ran on."""
    if arena == "heldout":
        overrides = {"heldout_layouts": layouts, **overrides}
    env = sim_env(spec, arena, **overrides)
    rollout = jax.jit(make_rollout(env, agent, layouts, sweep=True))
    t0 = time.perf_counter()
    out = rollout(params, jax.random.key(seed))
    whole = summarize(out)
    row: dict[str, Any] = {"bank": arena, "episodes": int(whole.pop("episodes"))}
    row |= {k: round(float(v), 4) for k, v in whole.items()}
    family = np.array(sweep_layout_names(env, layouts))
    outcome = {k: np.asarray(getattr(out, k[: -len("_rate")])) for k in RATES}
    row["families"] = {
        f: {"episodes": int((family == f).sum())}
        | {k: round(float(outcome[k][family == f].mean()), 4) for k in RATES}
        for f in dict.fromkeys(family)
    }
    row["first_variants"] = [int(v) for v in np.asarray(out.variant)]
    row["wall_s"] = round(time.perf_counter() - t0, 2)
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--export", default="general", help="a shipped policy's name or an export folder")
    p.add_argument("--layouts", type=int, default=1000, help="layouts of each bank, one episode each")
    p.add_argument("--seed", type=int, default=1, help="PRNG seed of the starts and goals")
    a = p.parse_args(argv)
    xla_flags.apply()  # as the commands do
    policy = jax_policy(resolve(a.export))
    rows = [{"export": a.export, **bank_summary(*policy, bank, a.layouts, a.seed)} for bank in BANKS]
    for row in rows:
        print(json.dumps(row), flush=True)
    train, held = (r["families"] for r in rows)
    shared = {f: {k: round(train[f][k] - held[f][k], 4) for k in RATES} for f in train if f in held}
    print(json.dumps({"export": a.export, "mix_minus_heldout": shared}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
