"""``agent.algo: ppo`` in ``python -m darcjax.train``: Brax's PPO (``brax.training.agents.ppo.train``) on the
Brax adapter (:mod:`darcjax.env.adapters.brax`), writing darcjax's run folder.

The folder is the one :func:`darcjax.train.run` writes (``config.yaml``, ``run.json``, ``metrics.csv``,
TensorBoard under ``tb/``, ``checkpoints/`` and ``best/``, ``eval.json``), so ``darcjax.evaluate`` and
``darcjax.compare`` read it as any other run. At each of Brax's epochs (``train.eval_every`` env steps,
rounded to whole PPO updates) the policy's greedy action (tanh of the Gaussian's mean) is evaluated with
darcjax's own protocol (:func:`darcjax.evaluation.evaluate_agent`, the same keys as a DARC run at that step) and
one row per seed is logged: env_steps, seed, wall_s (training and evaluation since this seed's start,
compile excluded, as in a DARC run), env_steps_per_s (env_steps / wall_s), eval_wall_s (the evaluations'
share of wall_s), compile_s (seconds JAX spent compiling so far in this seed: :class:`CompileClock`), Brax's
loss figures (``ppo_*``) and the ``eval_*`` columns. Brax's ``ppo.train`` jits its own programs when it first
calls them (its first epoch compiles the training step), so darcjax cannot compile ahead as it does for DARC;
it measures the compile instead, from JAX's own compile events, and takes it out of wall_s. Seeds train one
after another. Checkpoints (the last parameters, and each seed's best by greedy success, with a leading seed
axis) are written when every seed is done; a PPO run does not resume.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from darcjax.checkpoints import Checkpoints
from darcjax.config import Config
from darcjax.evaluation import (
    EVAL_COLUMNS,
    eval_key,
    evaluate_agent,
    make_evaluator,
    over_seeds,
    summarize,
    summarize_seeds,
)
from darcjax.run_folder import ResumeError, RunResult, start_folder, write_eval
from darcjax.runlog import RunLog

COMPILE_EVENTS = (
    "/jax/core/compile/jaxpr_trace_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/backend_compile_duration",
)
"""JAX's monitoring events of a compile: tracing to a jaxpr, lowering to MLIR, XLA's compile (or its read
from the persistent compilation cache)."""


class CompileClock:
    """Seconds JAX spends compiling while the block runs (``with CompileClock() as clock: ...;
    clock.seconds()``): the union of the time spans of JAX's :data:`COMPILE_EVENTS`, so a trace nested in
    another (a jit called inside a traced function) counts once. ``seconds()`` may be read inside the block
    (the compiles finished so far)."""

    def __init__(self) -> None:
        self._spans: list[tuple[float, float]] = []

    def _listener(self, event: str, start: float, end: float, **_: Any) -> None:
        if event in COMPILE_EVENTS:
            self._spans.append((start, end))

    def __enter__(self) -> CompileClock:
        jax.monitoring.register_event_time_span_listener(self._listener)
        return self

    def __exit__(self, *_: Any) -> None:
        jax.monitoring.unregister_event_time_span_listener(self._listener)

    def seconds(self) -> float:
        """Length (s) of the union of the compile spans recorded so far."""
        total, end = 0.0, -math.inf
        for a, b in sorted(self._spans):
            if b > end:
                total += b - max(a, end)
                end = b
        return total


def num_evals(config: Config) -> int:
    """Brax's ``num_evals``: one at the start (not logged) and one every ``train.eval_every`` env steps
    (only at the end when 0)."""
    tc = config.train
    return (math.ceil(tc.total_env_steps / tc.eval_every) if tc.eval_every else 1) + 1


def _stack(trees: list[Any]) -> Any:
    return jax.tree.map(lambda *x: np.stack([np.asarray(v) for v in x]), *trees)


def run(
    config: Config,
    run_dir: str | Path,
    seeds: int = 1,
    resume: bool = False,
    progress: bool = True,
    log: Any = print,
    stop_after_chunks: int | None = None,
) -> Any:
    """Train ``config`` (``agent.algo: ppo``) with Brax's PPO into ``run_dir``; :func:`darcjax.train.run`'s
    arguments and result (``progress`` and ``stop_after_chunks`` have no effect)."""
    from brax.training.agents.ppo import train as brax_ppo

    from darcjax.algo import ppo as ppo_algo
    from darcjax.env.adapters.brax import NavBraxEnv, jax_compat

    if resume:
        raise ResumeError(
            "agent.algo ppo runs do not resume (Brax's ppo.train starts afresh); start a new run"
        )
    run_dir = Path(run_dir)
    tc, pc = config.train, config.ppo
    ev = make_evaluator(config)
    env = NavBraxEnv(config.env.arena, config.env, config.reward)
    evaluate_fn = over_seeds(ev.evaluate)
    start_folder(run_dir, config, seeds)
    runlog = RunLog(run_dir)
    rows_out: list[dict] = []
    last, best = [], []
    t_all = time.perf_counter()
    compile_s = 0.0
    for i in range(seeds):
        seed = tc.seed + i
        t0 = time.perf_counter()
        clock = CompileClock()
        seen: dict[str, Any] = {"eval_s": 0.0, "summary": None, "best": (-1.0, None, 0)}

        def policy_params_fn(
            step: int,
            make_policy: Any,
            params: Any,
            seed: int = seed,
            seen: dict = seen,
            clock: CompileClock = clock,
        ) -> None:
            if step == 0:
                return
            t_eval, c_eval = time.perf_counter(), clock.seconds()
            agent_state = jax.tree.map(lambda x: np.asarray(x)[None], params)
            out = evaluate_agent(ev, evaluate_fn, agent_state, eval_key(seed, step, 1), tc.eval_episodes)
            seen["eval_s"] += (time.perf_counter() - t_eval) - (clock.seconds() - c_eval)
            seen["summary"] = summary = summarize(out)
            seen["last"] = (params, step)
            if summary["success_rate"] > seen["best"][0]:
                seen["best"] = (summary["success_rate"], jax.device_get(params), step)

        def progress_fn(
            step: int,
            metrics: dict,
            seed: int = seed,
            t0: float = t0,
            seen: dict = seen,
            clock: CompileClock = clock,
        ) -> None:
            if step == 0:
                return
            compiling = clock.seconds()
            wall = time.perf_counter() - t0 - compiling
            row = {"env_steps": int(step), "seed": seed, "wall_s": round(wall, 3)}
            row["env_steps_per_s"] = step / max(wall, 1e-9)
            row["eval_wall_s"] = round(seen["eval_s"], 3)
            row["compile_s"] = round(compiling, 3)
            for k, v in metrics.items():
                if np.ndim(v) == 0 and k.startswith("training/") and k not in ("training/walltime",):
                    row["ppo_" + k.removeprefix("training/")] = float(v)
            s = seen["summary"]
            row.update({f"eval_{k}": (s[k] if s else float("nan")) for k in EVAL_COLUMNS})
            runlog.write([row])
            rows_out.append(row)
            seen["summary"] = None
            log(
                f"seed {seed}: {step} env steps, {wall:.0f} s + compile {compiling:.0f} s, greedy success "
                f"{row['eval_success_rate']:.3f}"
            )

        with jax_compat(), clock:
            _, params, _ = brax_ppo.train(
                environment=env,
                num_timesteps=tc.total_env_steps,
                num_envs=config.env.num_envs,
                episode_length=env.episode_length,
                learning_rate=pc.learning_rate,
                entropy_cost=pc.entropy_cost,
                discounting=config.agent.gamma,
                unroll_length=pc.unroll_length,
                batch_size=pc.batch_size,
                num_minibatches=pc.num_minibatches,
                num_updates_per_batch=pc.num_updates_per_batch,
                normalize_observations=True,
                reward_scaling=pc.reward_scaling,
                clipping_epsilon=pc.clipping_epsilon,
                gae_lambda=pc.gae_lambda,
                max_grad_norm=pc.max_grad_norm,
                network_factory=ppo_algo.network_factory(config.agent),
                seed=seed,
                num_evals=num_evals(config),
                run_evals=False,
                progress_fn=progress_fn,
                policy_params_fn=policy_params_fn,
            )
        compile_s += clock.seconds()
        last.append((jax.device_get(params), seen["last"][1]))
        best.append(seen["best"])
    train_s = time.perf_counter() - t_all - compile_s

    env_steps = max(step for _, step in last)
    ckpt = Checkpoints(run_dir, tc.keep_checkpoints)
    stacked_last = _stack([p for p, _ in last])
    keys = eval_key(tc.seed, env_steps, seeds)
    out = evaluate_agent(ev, evaluate_fn, stacked_last, keys, tc.eval_episodes)
    final = summarize_seeds(out)
    meta = {"env_steps": env_steps, "chunk": 0, "best_success": max(b[0] for b in best), "seeds": seeds}
    meta.update(wall_s=round(train_s, 3), compile_s=round(compile_s, 3), pools_included=False, algo="ppo")
    ckpt.save(env_steps, {"agent": stacked_last}, meta)
    best_step = max(b[2] for b in best)
    best_meta = {
        "env_steps": best_step,
        "success_rate": float(np.mean([b[0] for b in best])),
        "per_seed_env_steps": [b[2] for b in best],
    }
    ckpt.save_best(best_step, _stack([b[1] for b in best]), best_meta)
    write_eval(run_dir, env_steps, final, best_meta)
    log(
        f"done: {env_steps} env steps, train {train_s:.1f} s + compile {compile_s:.1f} s; final greedy success "
        f"{final['success_rate']:.3f} on {final['episodes']} episodes"
    )
    ckpt.close()
    runlog.close()
    return RunResult(run_dir, final, best_meta, rows_out, compile_s, train_s)
