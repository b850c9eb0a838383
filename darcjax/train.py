"""``python -m darcjax.train``: run a config, log, evaluate and checkpoint between compiled chunks.

    python -m darcjax.train [--config configs/NAME.yaml] [--set section.field=value ...] [--seeds N]
                            [--data-parallel D] [--out runs/NAME] [--resume runs/NAME]

With no arguments it runs the shipped ``quick.yaml`` into ``runs/quick-<time>``. The run folder receives
``config.yaml``, ``run.json``, ``metrics.csv``, TensorBoard events under ``tb/``, orbax checkpoints under
``checkpoints/`` and ``best/``, and ``eval.json`` at the end. Exit status: 0 done, 2 bad input (nothing
written), 3 stopped on a non-finite value, 130 interrupted by Ctrl-C or SIGTERM (a job scheduler's stop;
during training a checkpoint is written first; ``--resume`` of a run stopped before its first checkpoint
starts it over).
"""

from __future__ import annotations

import signal
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from darcjax import __version__, cli, compile_cache, demonstrations, memory, parallel
from darcjax import config as cfglib
from darcjax.algo import pools as poolslib
from darcjax.checkpoints import CheckpointError, Checkpoints
from darcjax.config import Config, ConfigError
from darcjax.env.layouts import LayoutError
from darcjax.evaluation import (  # noqa: F401 - EVAL_COLUMNS importable from here as before
    EVAL_COLUMNS,
    eval_key,
    eval_row,
    evaluate_agent,
    over_seeds,
    summarize_seeds,
)
from darcjax.run_folder import (  # noqa: F401 - read_run and RunResult importable from here as before
    CheckpointMeta,
    ResumeError,
    RunResult,
    check_saved,
    checkpoint_tree,
    clear_attempt,
    latest_checkpoint,
    read_run,
    start_folder,
    write_eval,
)
from darcjax.runlog import RunLog
from darcjax.trainer import (
    Trainer,
    finite,
    make_trainer,
    num_chunks,
    seed_keys,
    stats_to_rows,
    stored_transitions,
)


class NonFiniteError(RuntimeError):
    """Training produced a non-finite loss or parameter."""


@dataclass
class _Compiled:
    """Jitted, seed-vmapped trainer pieces (see :func:`compiled`)."""

    init: Any
    warmup: Any
    chunk: Any
    evaluate: Any
    check: Any
    trainer: Trainer
    """The trainer they come from (its mesh and specs place a data-parallel state)."""


def compiled(tr: Trainer) -> _Compiled:
    """The trainer's pieces vmapped over a leading seed axis and jitted (``chunk`` takes the unbatched start
    iteration), plus ``check(state, stats)``: finiteness of the agent and of each chunk statistic (the
    threshold may be infinite)."""

    def check(state: Any, stats: Any) -> Any:
        ok = jax.tree.map(lambda x: jax.numpy.isfinite(x).all(), stats)
        # The pools' threshold is +inf before the first re-partition and -inf when all experience counts as
        # excellent (P = 1): only NaN is a fault there.
        return finite(state.agent), ok.replace(threshold=~jax.numpy.isnan(stats.threshold).any())

    return _Compiled(
        init=jax.jit(jax.vmap(tr.init)),
        warmup=jax.jit(jax.vmap(tr.warmup)),
        chunk=jax.jit(jax.vmap(tr.chunk, in_axes=(0, None))),
        evaluate=over_seeds(tr.evaluate),
        check=jax.jit(check),
        trainer=tr,
    )


def _seed_sharding(seeds: int) -> NamedSharding | None:
    devices = jax.local_devices()
    if len(devices) < 2 or seeds % len(devices):
        return None
    return NamedSharding(Mesh(np.array(devices), ("seeds",)), PartitionSpec("seeds"))


def _leaf_sharding(sharding: NamedSharding, x: Any) -> NamedSharding:
    # An empty array has nothing to split; XLA hands such outputs back replicated, so they go in that way.
    return sharding if x.size else NamedSharding(sharding.mesh, PartitionSpec())


def shard_seeds(tree: Any, seeds: int) -> Any:
    """Spread the leading seed axis over all local devices when it divides evenly (else leave as is)."""
    sharding = _seed_sharding(seeds)
    if sharding is None:
        return tree
    return jax.device_put(tree, jax.tree.map(lambda x: _leaf_sharding(sharding, x), tree))


def state_shardings(tr: Trainer, state: Any, seeds: int) -> Any | None:
    """Where each leaf of a seed-batched train state (arrays or ``jax.ShapeDtypeStruct``) lives: with
    ``train.data_parallel`` > 1 the trainer's specs behind the seed axis (agent replicated; environments,
    pools and keys split over its devices; the seeds vmapped on each); otherwise the seed axis over the
    local devices when it divides evenly; None: where JAX puts it (one device)."""
    if tr.mesh is not None:
        return parallel.shardings(tr.specs, state, tr.mesh, leading=1)
    sharding = _seed_sharding(seeds)
    if sharding is None:
        return None
    return jax.tree.map(lambda x: _leaf_sharding(sharding, x), state)


def place_state(tr: Trainer, state: Any, seeds: int) -> Any:
    """``state`` put where :func:`state_shardings` says (init's output and restored checkpoints)."""
    where = state_shardings(tr, state, seeds)
    return state if where is None else jax.device_put(state, where)


@dataclass
class Programs:
    """The run's XLA executables, compiled side by side (see :func:`compile_programs`)."""

    init: Any
    warmup: Any
    chunk: Any
    evaluate: Any
    check: Any
    compile_s: float


def compile_programs(fns: _Compiled, keys: jax.Array, seeds: int) -> Programs:
    """Compile init, warm-up, one chunk (with its finiteness check) and the evaluation at once, each in its
    own thread (XLA compiles with the GIL released), from abstract shapes: the compile wall is the slowest
    program's, not the sum.
    With the persistent compilation cache on (:mod:`darcjax.compile_cache`) a repeated run reads them back.
    The state carries :func:`state_shardings`' placement (:func:`place_state`), so the executables take it
    as is."""
    t0 = time.perf_counter()
    state = jax.eval_shape(fns.init, keys)
    where = state_shardings(fns.trainer, state, seeds)
    if where is not None:
        state = jax.tree.map(lambda x, w: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=w), state, where)
    eval_keys = jax.ShapeDtypeStruct(keys.shape, keys.dtype)

    def chunk_and_check() -> tuple[Any, Any]:
        lowered = fns.chunk.lower(state, 0)
        chunk = lowered.compile()
        # The check takes the chunk's outputs as they come out of it: its shapes and its shardings.
        outputs = jax.tree.map(
            lambda info, where: jax.ShapeDtypeStruct(info.shape, info.dtype, sharding=where),
            lowered.out_info,
            chunk.output_shardings,
        )
        return chunk, fns.check.lower(*outputs).compile()

    jobs = {
        "init": lambda: fns.init.lower(keys).compile(),
        "warmup": lambda: fns.warmup.lower(state).compile(),
        "chunk": chunk_and_check,
        "evaluate": lambda: fns.evaluate.lower(state.agent, eval_keys, np.int32(0)).compile(),
    }
    with ThreadPoolExecutor(max_workers=len(jobs)) as pool:
        futures = {name: pool.submit(job) for name, job in jobs.items()}
        done = {name: f.result() for name, f in futures.items()}
    chunk, check = done.pop("chunk")
    return Programs(**done, chunk=chunk, check=check, compile_s=time.perf_counter() - t0)


def run(
    config: Config,
    run_dir: str | Path,
    seeds: int = 1,
    resume: bool = False,
    progress: bool = True,
    log: Any = print,
    stop_after_chunks: int | None = None,
) -> RunResult:
    """Train ``config`` with ``seeds`` vmapped seeds into ``run_dir`` (created; or, with ``resume``, continued
    from its last checkpoint, or begun again where it has none). A resumed run must be given the config and
    seeds saved in its folder (``config.load(run_dir / "config.yaml")``); others raise :class:`ResumeError`.

    Everything that can refuse the config (demonstrations, layouts, pool memory, shapes) is checked before
    the run folder is created, so a ``ConfigError`` or ``LayoutError`` leaves nothing on disk.
    ``stop_after_chunks`` ends the loop early after that many chunks in this call (tests use it to simulate an
    interruption); the run can then be resumed.
    """
    if config.agent.algo == "ppo":  # trained by Brax's PPO; the same run folder
        from darcjax import ppo_train

        return ppo_train.run(config, run_dir, seeds, resume, progress, log, stop_after_chunks)
    run_dir = Path(run_dir)
    tc = config.train
    if resume:
        check_saved(run_dir, config, seeds)
    demos = None
    if config.pools.demonstrations:
        demos = demonstrations.load_for_config(config.pools.demonstrations, config, log)
    tr = make_trainer(config, demos)
    fns = compiled(tr)
    poolslib.check_memory(config.pools, tr.env.observation_size, tr.env.action_size, copies=seeds)
    keys = seed_keys(tc.seed, seeds)
    jax.eval_shape(fns.init, keys)  # trace-time refusals (demonstrations that do not fit their pool)
    _check_run_memory(tr, fns, keys, seeds)
    if not resume:
        start_folder(run_dir, config, seeds)

    pool_mb = poolslib.pool_bytes(config.pools, tr.env.observation_size, tr.env.action_size) * seeds / 2**20
    log(poolslib.describe(config.pools, tr.env.observation_size, tr.env.action_size, copies=seeds))
    if tc.data_parallel > 1:
        d = tc.data_parallel
        log(
            f"data parallel over {d} {jax.local_devices()[0].platform} devices: {config.env.num_envs // d} "
            f"environments, 1/{d} of each pool and {config.agent.batch_size // d} rows of each minibatch per "
            "device; gradients averaged over the devices"
            + (f"; the {seeds} seeds vmapped on each device" if seeds > 1 else "")
        )
    run_rows = stored_transitions(config)
    if run_rows > config.pools.ordinary_capacity:
        log(
            f"note: the run stores {run_rows:,} transitions per seed, more than pools.ordinary_capacity "
            f"{config.pools.ordinary_capacity:,}: the oldest are overwritten from then on (on corridor_3m "
            "that was measured to undo what the policy had learned; see docs/results.md)"
        )
    with_pools = pool_mb <= tc.checkpoint_pools_max_mb
    if not with_pools:
        log(f"pools ({pool_mb:.0f} MB) exceed train.checkpoint_pools_max_mb; checkpoints leave them out")

    if resume and latest_checkpoint(run_dir, tc.keep_checkpoints) is None:
        # Stopped before its first checkpoint (during the compile, say): nothing to continue, so the
        # earlier attempt's log, events and best policy go and the run begins again from its config.
        log(f"{run_dir} has no checkpoint yet: starting it from the beginning with its saved config")
        clear_attempt(run_dir)
        resume = False
    ckpt = Checkpoints(run_dir, tc.keep_checkpoints)

    programs = compile_programs(fns, keys, seeds)
    compile_s = programs.compile_s
    log(
        f"compiled in {compile_s:.1f} s (init, warm-up, one chunk of {tr.steps_per_chunk} env steps and the "
        "evaluation, side by side)"
    )
    t0 = time.perf_counter()
    state = place_state(tr, programs.init(keys), seeds)
    best_success = -1.0
    chunk_index = 0
    wall_before = 0.0
    eval_before = 0.0  # seconds of greedy evaluation inside wall_before
    # Evaluation and checkpoint schedules, in trained env steps; kept in the checkpoints so that a resumed
    # run evaluates and saves at the steps the uninterrupted run would have.
    last_eval = last_ckpt = 0
    if resume:
        try:  # the newest checkpoint that passes its checksums (a damaged newer one is removed, and said so)
            tree, meta, step = ckpt.restore_newest(lambda m: checkpoint_tree(state, m["pools_included"]), log)
        except CheckpointError as e:
            raise ResumeError(f"{e}; nothing to resume from") from None
        except (ValueError, TypeError, KeyError) as e:  # orbax: shapes or structure differ
            raise ResumeError(
                f"{run_dir / 'checkpoints' / str(ckpt.latest())} does not fit this config's train state "
                f"(written by another darcjax version, or another environment model?): {str(e).splitlines()[0]}"
            ) from e
        state = state.replace(
            agent=tree["agent"], env=tree["env"], key=tree["key"], env_steps=tree["env_steps"]
        )
        # Restored arrays come back unsharded; the programs take the state placed as init's was.
        if meta["pools_included"]:
            state = place_state(tr, state.replace(pools=tree["pools"]), seeds)
        else:
            log(f"checkpoint has no pools: refilling them with {tc.warmup_transitions} random transitions")
            # The refill's steps are not training steps: the counter stays the checkpoint's.
            steps = jax.numpy.full_like(tree["env_steps"], int(meta["env_steps"]))
            state = programs.warmup(place_state(tr, state, seeds)).replace(env_steps=steps)
        chunk_index = meta["chunk"]
        best_success = meta["best_success"]
        had_best = ckpt.best() is not None
        best_meta = ckpt.best_meta(log)
        if best_meta is not None:  # perhaps saved after this checkpoint: the replay must beat it, not redo it
            best_success = max(best_success, best_meta["success_rate"])
        elif had_best:  # it failed its check and is gone: the next evaluation saves a best again
            best_success = -1.0
        wall_before = meta["wall_s"]
        eval_before = meta.get("eval_wall_s", 0.0)
        last_eval = meta.get("last_eval", chunk_index * tr.steps_per_chunk)
        last_ckpt = meta.get("last_ckpt", chunk_index * tr.steps_per_chunk)
        runlog = RunLog(run_dir, purge_step=int(meta["env_steps"]) + 1)
        runlog.truncate(int(meta["env_steps"]))
        log(f"resumed {run_dir} at {meta['env_steps']} env steps (chunk {chunk_index})")
    else:
        runlog = RunLog(run_dir)
        state = programs.warmup(state)
    jax.block_until_ready(state)
    chunk, evaluate_fn = programs.chunk, programs.evaluate
    log(f"set up in {time.perf_counter() - t0:.1f} s (init, and the warm-up's random steps or the restore)")

    total_chunks = num_chunks(config)
    env_steps = int(np.asarray(state.env_steps).ravel()[0])
    warm_steps = tr.warmup_iterations * config.env.num_envs
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(
            total=total_chunks * tr.steps_per_chunk,
            initial=chunk_index * tr.steps_per_chunk,
            unit="step",
            unit_scale=True,
            dynamic_ncols=True,
        )
    rows_out: list[dict] = []
    train_start = time.perf_counter()
    done_this_call = 0
    # Training wall time up to the last committed chunk (what a checkpoint keeps).
    committed_wall = wall_before
    eval_spent = 0.0  # evaluation seconds since train_start
    committed_eval = eval_before

    def save(step_no: int) -> None:
        meta = {
            "env_steps": step_no,
            "chunk": chunk_index,
            "best_success": best_success,
            "wall_s": committed_wall,
            "eval_wall_s": committed_eval,
            "pools_included": with_pools,
            "seeds": seeds,
            "last_eval": last_eval,
            "last_ckpt": last_ckpt,
        }
        ckpt.save(step_no, checkpoint_tree(state, with_pools), meta)

    def evaluate_now(agent_state: Any, step_no: int) -> dict:
        nonlocal best_success, eval_spent
        t_eval = time.perf_counter()
        out = evaluate_agent(
            tr, evaluate_fn, agent_state, eval_key(tc.seed, step_no, seeds), tc.eval_episodes
        )
        eval_spent += time.perf_counter() - t_eval
        summary = summarize_seeds(out)
        if summary["success_rate"] > best_success:
            # Saved before the score is raised: a Ctrl-C in the write leaves the score the saved policy's.
            ckpt.save_best(step_no, agent_state, {"env_steps": step_no, **summary})
            best_success = summary["success_rate"]
        return summary

    interrupted = False
    last_eval_summary: dict | None = None
    try:
        while chunk_index < total_chunks:
            # A chunk is taken whole or not at all: until the commit below, `state`, `chunk_index` and the
            # schedules are the previous chunk's, which is what Ctrl-C saves. Rows already logged past that
            # checkpoint, and a best policy already saved, are what the resumed run truncates and matches.
            new_state, stats = chunk(state, chunk_index * tc.chunk_iterations)
            ok_agent, ok_stats = programs.check(new_state, stats)
            if not bool(ok_agent) or not all(bool(v) for v in jax.tree.leaves(ok_stats)):
                bad = [
                    k
                    for k, v in zip(_stat_names(stats), jax.tree.leaves(ok_stats), strict=True)
                    if not bool(v)
                ]
                what = ", ".join(bad) if bad else "agent parameters"
                last = ckpt.latest()
                raise NonFiniteError(
                    f"non-finite {what} in the chunk ending at env step "
                    f"{warm_steps + (chunk_index + 1) * tr.steps_per_chunk}; training stopped; last good "
                    f"checkpoint: {'none' if last is None else run_dir / 'checkpoints' / str(last)}"
                    + (
                        "; a resume replays the same steps and stops here again on this device: start a new "
                        "run with a changed config (lower agent.critic_lr / agent.actor_lr, say)"
                        if with_pools
                        else "; checkpoints hold no pools, so a resume refills them and may not stop here again"
                    )
                )
            trained = (chunk_index + 1) * tr.steps_per_chunk
            steps_now = warm_steps + trained
            wall = wall_before + time.perf_counter() - train_start
            rows = stats_to_rows(stats)
            sps = ((done_this_call + 1) * tr.steps_per_chunk * seeds) / max(
                time.perf_counter() - train_start, 1e-9
            )
            for i, r in enumerate(rows):
                r.update(env_steps=steps_now, seed=tc.seed + i, wall_s=round(wall, 3), env_steps_per_s=sps)
                # Evaluation seconds inside wall_s (this chunk's evaluation, just below, comes after both).
                r["eval_wall_s"] = round(eval_before + eval_spent, 3)
            summary = None
            if chunk_index + 1 == total_chunks or (tc.eval_every and trained - last_eval >= tc.eval_every):
                summary = evaluate_now(new_state.agent, steps_now)
            for i, r in enumerate(rows):  # every row has the eval columns, NaN between evaluations
                r.update(eval_row(summary, i))
            runlog.write(rows)
            ckpt_due = bool(
                tc.checkpoint_every
                and trained - last_ckpt >= tc.checkpoint_every
                and chunk_index + 1 < total_chunks
            )
            # Commit the chunk in one assignment (CPython runs no signal handler inside it).
            state, chunk_index, env_steps, last_eval, last_ckpt, committed_wall, committed_eval = (
                new_state,
                chunk_index + 1,
                steps_now,
                trained if summary is not None else last_eval,
                trained if ckpt_due else last_ckpt,
                wall_before + time.perf_counter() - train_start,
                eval_before + eval_spent,
            )
            del new_state
            if summary is not None:
                last_eval_summary = summary
            done_this_call += 1
            rows_out.extend(rows)
            if ckpt_due:
                save(env_steps)
            if bar is not None:
                rates = [r["success_rate"] for r in rows if not np.isnan(r["success_rate"])]
                post = {"steps/s": f"{sps:,.0f}", "success": f"{np.mean(rates):.2f}" if rates else "-"}
                if last_eval_summary:
                    post["eval"] = f"{last_eval_summary['success_rate']:.2f}"
                bar.set_postfix(post, refresh=False)
                bar.update(tr.steps_per_chunk)
            if stop_after_chunks is not None and done_this_call >= stop_after_chunks:
                break
    except KeyboardInterrupt:
        interrupted = True
        log(f"\ninterrupted: saving a checkpoint at {env_steps} env steps")
        save(env_steps)
    finally:
        if bar is not None:
            bar.close()
    train_s = time.perf_counter() - train_start
    if interrupted or chunk_index < total_chunks:
        if not interrupted:
            save(env_steps)
        ckpt.close()
        runlog.close()
        return RunResult(run_dir, {}, None, rows_out, compile_s, train_s, interrupted)

    # The last chunk always evaluates; a resumed run that was already complete evaluates here.
    final = last_eval_summary if last_eval_summary is not None else evaluate_now(state.agent, env_steps)
    save(env_steps)
    best_step = ckpt.best()
    best = ckpt.meta(best_step, best=True) if best_step is not None else None
    write_eval(run_dir, env_steps, final, best)
    log(
        f"done: {env_steps} env steps, train {train_s:.1f} s + compile {compile_s:.1f} s; final greedy success "
        f"{final['success_rate']:.3f} on {final['episodes']} episodes; best {best_success:.3f}"
    )
    ckpt.close()
    runlog.close()
    return RunResult(run_dir, final, best, rows_out, compile_s, train_s)


def _check_run_memory(tr: Trainer, fns: _Compiled, keys: jax.Array, seeds: int) -> None:
    """ConfigError when the run cannot fit the devices or the host (see :mod:`darcjax.memory`)."""
    n = len(jax.local_devices())
    spread = n if n > 1 and seeds % n == 0 else 1
    if tr.mesh is not None:  # a lower bound still: the replicated agent is counted once
        spread = tr.config.train.data_parallel
    need = memory.training_need(tr, fns.init, fns.evaluate, keys, spread)
    memory.check(
        need, "lower env.num_envs, train.eval_envs, train.eval_episodes, the pools' capacities or --seeds"
    )


_eval_key = eval_key  # the name ppo_train and benchmarks knew
_checkpoint_tree = checkpoint_tree


def _stat_names(stats: Any) -> list[str]:
    paths = jax.tree_util.tree_flatten_with_path(stats)[0]
    return [jax.tree_util.keystr(p).strip(".[]'") for p, _ in paths]


def parse_args(argv: list[str] | None) -> tuple[Config, Path, int, bool]:
    """Validate the command line completely before anything touches the disk."""
    p = cli.Parser(prog="python -m darcjax.train", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", help="YAML config file (default: the shipped quick.yaml)")
    cli.add_overrides(p)
    p.add_argument("--seeds", type=int, default=None, help="independent seeds trained in one program")
    p.add_argument(
        "--data-parallel",
        type=int,
        default=None,
        metavar="D",
        help="train on D local devices, environments, pools and batches split over them "
        "(sets train.data_parallel)",
    )
    p.add_argument("--out", help="new run folder (default runs/<config>-<time>)")
    p.add_argument(
        "--resume",
        help="continue the run in this folder from its last checkpoint (start it over if it has none)",
    )
    compile_cache.add_option(p)
    a = p.parse_args(argv)
    compile_cache.configure(a)
    if a.resume:
        if a.config or a.set or a.out or a.seeds or a.data_parallel is not None:
            p.error(
                "--resume takes the run's own config and seeds; do not combine it with "
                "--config/--set/--out/--seeds/--data-parallel"
            )
        run_dir = Path(a.resume)
        try:
            cfg, seeds = read_run(run_dir)
        except FileNotFoundError as e:
            p.error(f"--resume {e}")
        except ConfigError as e:
            p.error(str(e))
        return cfg, run_dir, seeds, True
    path = Path(a.config) if a.config else cfglib.builtin_config_path("quick")
    if a.data_parallel is not None:
        a.set = [*(a.set or []), f"train.data_parallel={a.data_parallel}"]
    try:
        cfg = cfglib.load(path, a.set)
    except ConfigError as e:
        p.error(str(e))
    seeds = 1 if a.seeds is None else a.seeds
    if seeds < 1:
        p.error(f"--seeds must be at least 1 (got {seeds})")
    run_dir = Path(a.out) if a.out else Path("runs") / f"{path.stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    if run_dir.exists():
        p.error(
            f"run folder {run_dir} already exists; pass --resume {run_dir} to continue it or choose another --out"
        )
    if (why := cli.new_folder_problem(run_dir)) is not None:
        p.error(f"--out {why}")
    if cfg.pools.demonstrations and not demonstrations.resolve(cfg.pools.demonstrations).is_file():
        p.error(f"pools.demonstrations: file not found: {cfg.pools.demonstrations}")
    return cfg, run_dir, seeds, False


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    cfg, run_dir, seeds, resume = parse_args(argv)
    # A scheduler's SIGTERM (SLURM pre-emption, `timeout`) saves a checkpoint as Ctrl-C does.
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        return _main(cfg, run_dir, seeds, resume)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _main(cfg: Config, run_dir: Path, seeds: int, resume: bool) -> int:
    print(
        f"darcjax {__version__} | jax {jax.__version__} on {jax.devices()[0].platform} x{jax.device_count()} | "
        f"run {run_dir} | {cfg.env.arena} | {cfg.agent.algo} | {seeds} seed(s)"
        + (f" | data parallel x{cfg.train.data_parallel}" if cfg.train.data_parallel > 1 else "")
    )
    try:
        result = run(cfg, run_dir, seeds=seeds, resume=resume)
    except NonFiniteError as e:
        print(f"python -m darcjax.train: {e}", file=sys.stderr)
        return 3
    except (ResumeError, ConfigError, LayoutError) as e:  # refused before the run folder is written
        print(f"python -m darcjax.train: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # outside the chunk loop (set-up, compile, final evaluation): nothing saved now
        print(
            f"interrupted; python -m darcjax.train --resume {run_dir} continues from its last checkpoint "
            "(or starts over if none was written)",
            file=sys.stderr,
        )
        return 130
    return 130 if result.interrupted else 0


if __name__ == "__main__":
    raise SystemExit(main())
