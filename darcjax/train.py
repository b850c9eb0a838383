"""``python -m darcjax.train``: run a config, log, evaluate and checkpoint between compiled chunks.

    python -m darcjax.train [--config configs/NAME.yaml] [--set section.field=value ...] [--seeds N]
                            [--data-parallel D] [--out runs/NAME] [--resume runs/NAME]

With no arguments it runs the shipped ``quick.yaml`` into ``runs/quick-<time>``. The run folder receives
``config.yaml``, ``run.json``, ``metrics.csv``, TensorBoard events under ``tb/``, orbax checkpoints under
``checkpoints/`` and ``best/``, and ``eval.json`` at the end. Exit status: 0 done, 2 bad input (nothing
written), 3 stopped on a non-finite value, 130 interrupted by Ctrl-C or SIGTERM (a job scheduler's stop;
during training the chunk in flight finishes and a checkpoint is written first, a second Ctrl-C stops at once
with the last committed chunk's checkpoint; ``--resume`` of a run stopped before its first checkpoint starts
it over).
"""

from __future__ import annotations

import dataclasses
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from darcjax import __version__, cli, compile_cache, demonstrations, ppo_train, xla_flags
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
    summarize_seeds,
)
from darcjax.programs import (  # noqa: F401 - the programs' names importable from here as before
    Built,
    Compiled,
    Programs,
    Recent,
    check_run_memory,
    compile_programs,
    compiled,
    place_state,
    shard_seeds,
    state_shardings,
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
    agent_updates,
    make_trainer,
    num_chunks,
    seed_keys,
    stats_to_rows,
    stored_transitions,
)

RECENT = Recent(size=3)
"""The last three runs' trainers and programs in this process: :func:`run` of one of their configs again (a
re-run notebook cell, a resume, a test after its reference run) starts training at once. ``RECENT.clear()``
lets their memory go."""


class NonFiniteError(RuntimeError):
    """Training produced a non-finite loss or parameter."""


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
        return ppo_train.run(config, run_dir, seeds, resume, progress, log, stop_after_chunks)
    run_dir = Path(run_dir)
    built, keys, key = _prepare(config, run_dir, seeds, resume, log)
    tr = built.trainer
    if not resume:
        start_folder(run_dir, config, seeds)
    with_pools = _describe(tr, seeds, log)
    if resume and latest_checkpoint(run_dir, config.train.keep_checkpoints) is None:
        # Stopped before its first checkpoint (during the compile, say): nothing to continue, so the
        # earlier attempt's log, events and best policy go and the run begins again from its config.
        log(f"{run_dir} has no checkpoint yet: starting it from the beginning with its saved config")
        clear_attempt(run_dir)
        resume = False
    loop = _Loop(tr, run_dir, seeds, with_pools, log)
    try:
        if built.programs is None:
            programs = compile_programs(built.fns, keys, seeds, identity=key[2])  # the demos' digest
            built.programs = dataclasses.replace(programs, compile_s=0.0)  # what a repeat compiles
            RECENT.put(key, built)
            log(
                f"compiled in {programs.compile_s:.1f} s (init, warm-up, one chunk of {tr.steps_per_chunk} "
                "env steps and the evaluation, side by side)"
            )
        else:
            programs = built.programs
            log("programs reused from an earlier run of this config in this process: nothing compiled")
        loop.start(programs, keys, resume)
        interrupted = loop.train(progress, stop_after_chunks)
        if interrupted or loop.at.chunk < loop.total_chunks:
            if not interrupted:
                loop.save()
            return RunResult(run_dir, {}, None, loop.rows, programs.compile_s, loop.train_s, interrupted)
        final, best = loop.finish()
        return RunResult(run_dir, final, best, loop.rows, programs.compile_s, loop.train_s)
    finally:
        loop.close()


def _prepare(config: Config, run_dir: Path, seeds: int, resume: bool, log: Any) -> tuple[Built, Any, tuple]:
    """Every refusal before the disk is touched: a resume's saved config, the demonstrations, the layouts
    (building the trainer), the pools' and the run's memory, trace-time shapes. Returns the trainer and its
    seed-vmapped pieces (with the programs where :data:`RECENT` has them), the seeds' keys and the key of
    :data:`RECENT`."""
    if resume:
        check_saved(run_dir, config, seeds)
    demos = None
    if config.pools.demonstrations:
        demos = demonstrations.load_for_config(config.pools.demonstrations, config, log)
    key = Recent.key(config, seeds, demos)
    built = RECENT.get(key)
    if built is None:
        tr = make_trainer(config, demos)
        built = Built(tr, compiled(tr))
    tr, fns = built.trainer, built.fns
    poolslib.check_memory(config.pools, tr.env.observation_size, tr.env.action_size, copies=seeds)
    keys = seed_keys(config.train.seed, seeds)
    state = jax.eval_shape(fns.init, keys)  # trace-time refusals (demonstrations that do not fit their pool)
    check_run_memory(tr, fns, keys, seeds)
    if resume:
        _check_resume_fits(run_dir, tr, state)
    return built, keys, key


def _not_fitting(folder: Path, e: Exception) -> ResumeError:
    return ResumeError(
        f"{folder} does not fit this config's train state (written by another darcjax version, or another "
        f"environment model?): {str(e).splitlines()[0]}"
    )


def _check_resume_fits(run_dir: Path, tr: Trainer, state: Any) -> None:
    """:class:`ResumeError` when the newest checkpoint's leaves are not those of this config's train state
    (``state``: its shapes), found from the checkpoint's metadata before the compile. A damaged newest
    checkpoint is left to the resume itself, which falls back past it."""
    if not (run_dir / "checkpoints").is_dir():
        return
    ckpt = Checkpoints(run_dir, tr.config.train.keep_checkpoints, read_only=True)
    quiet = lambda *_: None  # noqa: E731 - the resume itself says what it finds
    try:
        step = ckpt.latest()
        if step is None:
            return
        try:
            meta = CheckpointMeta.from_meta(ckpt.meta(step, log=quiet), tr.steps_per_chunk)
        except (CheckpointError, KeyError, TypeError, ValueError):
            return
        try:
            ckpt.check_fits(checkpoint_tree(state, meta.pools_included), step, quiet)
        except CheckpointError:
            return
        except ValueError as e:
            raise _not_fitting(ckpt.folder(step), e) from None
    finally:
        ckpt.close()


def _describe(tr: Trainer, seeds: int, log: Any) -> bool:
    """Log the pools, the data-parallel split, an overwriting pool and a learning-rate decay that does not
    span the run; returns whether checkpoints hold the pools (``train.checkpoint_pools_max_mb``)."""
    config, tc = tr.config, tr.config.train
    obs, act = tr.env.observation_size, tr.env.action_size
    pool_mb = poolslib.pool_bytes(config.pools, obs, act) * seeds / 2**20
    log(poolslib.describe(config.pools, obs, act, copies=seeds))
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
    ac = config.agent
    decay, updates, final = (
        config.agent_config().lr_decay_updates,
        agent_updates(config),
        ac.lr_final_fraction,
    )
    # Only where every network steps once per update (TD3's actor and DA-DDPG's critics do not), and only for
    # a decay that changes the rates. A number counts optimiser steps, not the run's (`run` follows it).
    if decay and decay != updates and final != 1.0 and ac.algo in cfglib.ONE_STEP_PER_UPDATE:
        if decay < updates:
            where = (
                f"reach {final:g} x their start after {decay:,} updates and stay there for the last "
                f"{updates - decay:,}"
            )
        else:
            where = f"end the run at {1 - (1 - final) * updates / decay:.3g} x their start, not at {final:g}"
        log(
            f"note: agent.lr_decay_updates is {decay:,} and the run makes {updates:,} updates per seed: the "
            f"learning rates {where} (set agent.lr_decay_updates={updates}, or run, to decay over the whole run)"
        )
    with_pools = pool_mb <= tc.checkpoint_pools_max_mb
    if not with_pools:
        log(f"pools ({pool_mb:.0f} MB) exceed train.checkpoint_pools_max_mb; checkpoints leave them out")
    return with_pools


class _Clock:
    """Training wall seconds (evaluations included, compile excluded): the run's before this call, plus
    this call's since the chunk loop began."""

    def __init__(self, wall_before: float, eval_before: float) -> None:
        self.wall_before, self.eval_before = wall_before, eval_before
        self.start = time.perf_counter()
        self.eval_spent = 0.0
        """Evaluation seconds since ``start``."""

    def since_start(self) -> float:
        return time.perf_counter() - self.start

    def wall(self) -> float:
        return self.wall_before + self.since_start()

    def eval_wall(self) -> float:
        return self.eval_before + self.eval_spent


class _Loop:
    """The host side of a run between compiled chunks: the train state and where the run stands
    (:attr:`at`, the meta a checkpoint keeps), the log, the checkpoints, the evaluations and the clock.

    A chunk is taken whole or not at all (:meth:`_chunk`): until its commit, :attr:`state` and :attr:`at`
    are the previous chunk's, which is what Ctrl-C saves. Rows already logged past that checkpoint, and a
    best agent already saved, are what a resumed run truncates and matches. ``at.best_success`` is the
    running best, raised by each evaluation right after its best agent is saved.
    """

    def __init__(self, tr: Trainer, run_dir: Path, seeds: int, with_pools: bool, log: Any) -> None:
        self.tr, self.run_dir, self.seeds, self.with_pools, self.log = tr, run_dir, seeds, with_pools, log
        self.tc = tr.config.train
        self.total_chunks = num_chunks(tr.config)
        self.warm_steps = tr.warmup_iterations * tr.config.env.num_envs
        self.ckpt = Checkpoints(run_dir, self.tc.keep_checkpoints)
        self.runlog: RunLog | None = None
        self.rows: list[dict] = []
        self.last_summary: dict | None = None
        self.done = 0
        """Chunks committed in this call."""
        self.train_s = 0.0

    # --- start: a fresh run's warm-up, or a resume from the newest intact checkpoint ---------------------

    def start(self, programs: Programs, keys: jax.Array, resume: bool) -> None:
        t0 = time.perf_counter()
        self.programs = programs
        state = place_state(self.tr, programs.init(keys), self.seeds)
        if resume:
            state, at = self._restore(state)
            self.runlog = RunLog(self.run_dir, purge_step=at.env_steps + 1)
            self.runlog.truncate(at.env_steps)
            self.log(f"resumed {self.run_dir} at {at.env_steps} env steps (chunk {at.chunk})")
        else:
            at = CheckpointMeta(
                env_steps=0,
                chunk=0,
                best_success=-1.0,
                wall_s=0.0,
                eval_wall_s=0.0,
                pools_included=self.with_pools,
                seeds=self.seeds,
                last_eval=0,
                last_ckpt=0,
            )
            self.runlog = RunLog(self.run_dir)
            state = programs.warmup(state)
        jax.block_until_ready(state)
        self.log(
            f"set up in {time.perf_counter() - t0:.1f} s (init, and the warm-up's random steps or the restore)"
        )
        # The step counter is the state's: after a restore without pools it stays the checkpoint's.
        steps = int(np.asarray(state.env_steps).ravel()[0])
        self.state = state
        self.at = dataclasses.replace(at, env_steps=steps, pools_included=self.with_pools, seeds=self.seeds)

    def _restore(self, state: Any) -> tuple[Any, CheckpointMeta]:
        """``state`` (init's, placed) with the newest intact checkpoint's leaves, and its meta; the best
        success is the best checkpoint's when that one is newer. :class:`ResumeError` when none fits."""
        tr, ckpt, spc = self.tr, self.ckpt, self.tr.steps_per_chunk
        try:  # the newest checkpoint that passes its checksums (a damaged newer one is removed, and said so)
            tree, meta, _ = ckpt.restore_newest(
                lambda m: checkpoint_tree(state, CheckpointMeta.from_meta(m, spc).pools_included), self.log
            )
        except CheckpointError as e:
            raise ResumeError(f"{e}; nothing to resume from") from None
        except (ValueError, TypeError, KeyError) as e:  # orbax: shapes or structure differ
            raise _not_fitting(self.run_dir / "checkpoints" / str(ckpt.latest()), e) from e
        at = CheckpointMeta.from_meta(meta, spc)
        state = state.replace(
            agent=tree["agent"], env=tree["env"], key=tree["key"], env_steps=tree["env_steps"]
        )
        # Restored arrays come back unsharded; the programs take the state placed as init's was.
        if at.pools_included:
            state = place_state(tr, state.replace(pools=tree["pools"]), self.seeds)
        else:
            self.log(
                f"checkpoint has no pools: refilling them with {self.tc.warmup_transitions} random transitions"
            )
            # The refill's steps are not training steps: the counter stays the checkpoint's.
            steps = jax.numpy.full_like(tree["env_steps"], at.env_steps)
            state = self.programs.warmup(place_state(tr, state, self.seeds)).replace(env_steps=steps)
        had_best = ckpt.best() is not None
        best_meta = ckpt.best_meta(self.log)
        if best_meta is not None:  # perhaps saved after this checkpoint: the replay must beat it, not redo it
            at = dataclasses.replace(at, best_success=max(at.best_success, best_meta["success_rate"]))
        elif had_best:  # it failed its check and is gone: the next evaluation saves a best again
            at = dataclasses.replace(at, best_success=-1.0)
        return state, at

    # --- the chunk loop ----------------------------------------------------------------------------------

    def train(self, progress: bool, stop_after_chunks: int | None) -> bool:
        """Run chunks until the last, or ``stop_after_chunks`` of them; True when Ctrl-C (or SIGTERM) stopped
        it, after a checkpoint of the last committed chunk."""
        bar = self._bar() if progress else None
        self.clock = _Clock(self.at.wall_s, self.at.eval_wall_s)
        try:
            with _StopOnSignal() as stop:
                while self.at.chunk < self.total_chunks:
                    self._chunk(bar)
                    if stop.requested:
                        raise KeyboardInterrupt
                    if stop_after_chunks is not None and self.done >= stop_after_chunks:
                        break
        except KeyboardInterrupt:
            self.log(f"\ninterrupted: saving a checkpoint at {self.at.env_steps} env steps")
            self.save()
            return True
        finally:
            self.train_s = self.clock.since_start()
            if bar is not None:
                bar.close()
        return False

    def _chunk(self, bar: Any) -> None:
        """One chunk: run it, stop on a non-finite value, log its rows (evaluating when due), commit it, and
        checkpoint when due."""
        tc, at = self.tc, self.at
        new_state, stats = self.programs.chunk(self.state, at.chunk * tc.chunk_iterations)
        self._stop_if_not_finite(new_state, stats)
        trained = (at.chunk + 1) * self.tr.steps_per_chunk
        steps_now = self.warm_steps + trained
        last = at.chunk + 1 == self.total_chunks
        rows, sps = self._rows(stats, steps_now)
        summary = None
        if last or (tc.eval_every and trained - at.last_eval >= tc.eval_every):
            summary = self.evaluate(new_state.agent, steps_now)
        for i, r in enumerate(rows):  # every row has the eval columns, NaN between evaluations
            r.update(eval_row(summary, i))
        self.runlog.write(rows)
        ckpt_due = bool(tc.checkpoint_every and trained - at.last_ckpt >= tc.checkpoint_every and not last)
        # Commit the chunk in one assignment (CPython runs no signal handler inside it).
        self.state, self.at = (
            new_state,
            dataclasses.replace(
                self.at,
                env_steps=steps_now,
                chunk=at.chunk + 1,
                wall_s=self.clock.wall(),
                eval_wall_s=self.clock.eval_wall(),
                last_eval=trained if summary is not None else at.last_eval,
                last_ckpt=trained if ckpt_due else at.last_ckpt,
            ),
        )
        del new_state
        if summary is not None:
            self.last_summary = summary
        self.done += 1
        self.rows.extend(rows)
        if ckpt_due:
            self.save()
        if bar is not None:
            self._show(bar, rows, sps)

    def _stop_if_not_finite(self, state: Any, stats: Any) -> None:
        """:class:`NonFiniteError` naming the non-finite statistics (or the agent's parameters)."""
        ok_agent, ok_stats = self.programs.check(state, stats)
        if bool(ok_agent) and all(bool(v) for v in jax.tree.leaves(ok_stats)):
            return
        bad = [k for k, v in zip(_stat_names(stats), jax.tree.leaves(ok_stats), strict=True) if not bool(v)]
        what = ", ".join(bad) if bad else "agent parameters"
        last = self.ckpt.latest()
        raise NonFiniteError(
            f"non-finite {what} in the chunk ending at env step "
            f"{self.warm_steps + (self.at.chunk + 1) * self.tr.steps_per_chunk}; training stopped; last good "
            f"checkpoint: {'none' if last is None else self.run_dir / 'checkpoints' / str(last)}"
            + (
                "; a resume replays the same steps and stops here again on this device: start a new "
                "run with a changed config (lower agent.critic_lr / agent.actor_lr, say)"
                if self.with_pools
                else "; checkpoints hold no pools, so a resume refills them and may not stop here again"
            )
        )

    def _rows(self, stats: Any, steps_now: int) -> tuple[list[dict], float]:
        """One metrics row per seed of a chunk's statistics, and this call's env steps per second."""
        sps = ((self.done + 1) * self.tr.steps_per_chunk * self.seeds) / max(self.clock.since_start(), 1e-9)
        wall = self.clock.wall()
        rows = stats_to_rows(stats)
        for i, r in enumerate(rows):
            r.update(env_steps=steps_now, seed=self.tc.seed + i, wall_s=round(wall, 3), env_steps_per_s=sps)
            # Evaluation seconds inside wall_s (this chunk's evaluation comes after both).
            r["eval_wall_s"] = round(self.clock.eval_wall(), 3)
        return rows, sps

    def evaluate(self, agent_state: Any, step_no: int) -> dict:
        """Greedy summary (with ``per_seed``) of ``agent_state`` at ``step_no`` env steps; a better success
        than the best so far saves the agent to ``best/`` first."""
        tc = self.tc
        t_eval = time.perf_counter()
        out = evaluate_agent(
            self.tr,
            self.programs.evaluate,
            agent_state,
            eval_key(tc.seed, step_no, self.seeds),
            tc.eval_episodes,
        )
        self.clock.eval_spent += time.perf_counter() - t_eval
        summary = summarize_seeds(out)
        if summary["success_rate"] > self.at.best_success:
            # Saved before the score is raised: a Ctrl-C in the write leaves the score the saved policy's.
            self.ckpt.save_best(step_no, agent_state, {"env_steps": step_no, **summary})
            self.at = dataclasses.replace(self.at, best_success=summary["success_rate"])
        return summary

    def save(self) -> None:
        """Checkpoint the last committed chunk (unless its scheduled checkpoint is already written)."""
        if self.ckpt.latest() == self.at.env_steps:
            return
        self.ckpt.save(self.at.env_steps, checkpoint_tree(self.state, self.with_pools), self.at.to_meta())

    def _bar(self) -> Any:
        from tqdm.auto import tqdm

        spc = self.tr.steps_per_chunk
        return tqdm(
            total=self.total_chunks * spc,
            initial=self.at.chunk * spc,
            unit="step",
            unit_scale=True,
            dynamic_ncols=True,
        )

    def _show(self, bar: Any, rows: list[dict], sps: float) -> None:
        rates = [r["success_rate"] for r in rows if not np.isnan(r["success_rate"])]
        post = {"steps/s": f"{sps:,.0f}", "success": f"{np.mean(rates):.2f}" if rates else "-"}
        if self.last_summary:
            post["eval"] = f"{self.last_summary['success_rate']:.2f}"
        bar.set_postfix(post, refresh=False)
        bar.update(self.tr.steps_per_chunk)

    # --- the end -----------------------------------------------------------------------------------------

    def finish(self) -> tuple[dict, dict | None]:
        """The last checkpoint and ``eval.json`` of a finished run: (final summary, best checkpoint's meta)."""
        # The last chunk always evaluates; a resumed run that was already complete evaluates here.
        final = (
            self.last_summary
            if self.last_summary is not None
            else self.evaluate(self.state.agent, self.at.env_steps)
        )
        self.save()
        best_step = self.ckpt.best()
        best = self.ckpt.meta(best_step, best=True) if best_step is not None else None
        write_eval(self.run_dir, self.at.env_steps, final, best)
        self.log(
            f"done: {self.at.env_steps} env steps, train {self.train_s:.1f} s + compile {self.programs.compile_s:.1f} s; "
            f"final greedy success {final['success_rate']:.3f} on {final['episodes']} episodes; best "
            f"{self.at.best_success:.3f}"
        )
        return final, best

    def close(self) -> None:
        self.ckpt.close()
        if self.runlog is not None:
            self.runlog.close()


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
    xla_flags.apply()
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


def _take_signal(signum: int, handler: Any) -> Any:
    """Install ``handler`` for ``signum`` and return the one it replaced; None (nothing installed) where the
    process was started ignoring that signal (``nohup``, a background job's SIGINT): it stays ignored."""
    if signal.getsignal(signum) is signal.SIG_IGN:
        return None
    return signal.signal(signum, handler)


class _StopOnSignal:
    """While the chunk loop runs, the first Ctrl-C or SIGTERM only asks it to stop after the chunk in flight
    (its evaluation and checkpoint included); a second raises :class:`KeyboardInterrupt` at once.

    An exception raised from a signal handler lands wherever the main thread is, inside a library's lock
    included (TensorBoard's writer queue, say), and the save and close after it then wait on that lock
    forever. A flag read between chunks stops at a clean point instead. Handlers can be set only from the
    main thread; elsewhere (a run started in a worker thread) the flag stays unset and Ctrl-C acts as before.
    A signal the process was started ignoring (``nohup``, a background job's SIGINT) stays ignored.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.requested = False
        self.previous: dict[int, Any] = {}

    def __enter__(self) -> _StopOnSignal:
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                if (previous := _take_signal(s, self._handle)) is not None:
                    self.previous[s] = previous
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested:  # asked twice: stop now
            raise KeyboardInterrupt
        self.requested = True
        # os.write, not print: the handler may run inside a print to the same stream.
        os.write(2, b"\nstopping after the chunk in flight, then saving a checkpoint (again to stop now)\n")

    def __exit__(self, *exc: object) -> None:
        for s, handler in self.previous.items():
            signal.signal(s, handler)


def main(argv: list[str] | None = None) -> int:
    cfg, run_dir, seeds, resume = parse_args(argv)
    # A scheduler's SIGTERM (SLURM pre-emption, `timeout`) saves a checkpoint as Ctrl-C does.
    previous = _take_signal(signal.SIGTERM, _interrupt)
    try:
        return _main(cfg, run_dir, seeds, resume)
    finally:
        if previous is not None:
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
    except jax.errors.JaxRuntimeError as e:
        if (why := cli.out_of_memory(e)) is None:
            raise
        print(
            f"python -m darcjax.train: error: {why}. python -m darcjax.train --resume {run_dir} continues "
            "from the run's last checkpoint, if one was written",
            file=sys.stderr,
        )
        return 1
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
