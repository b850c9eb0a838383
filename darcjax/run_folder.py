"""A run folder: what ``python -m darcjax.train`` writes and every other command reads.

Layout::

    config.yaml      the run's config (``darcjax.config.dump``)
    run.json         {"seeds": N, "darcjax_version": ..., "xla_flags": ...}; written right after config.yaml
    metrics.csv      one row per seed per chunk (:mod:`darcjax.runlog`), TensorBoard events under tb/
    checkpoints/     the last few full train states; best/: the best agent (:mod:`darcjax.checkpoints`)
    eval.json        {"final": {...}, "best": {...}} once the run is done

This module owns the folder as a whole: starting one (:func:`start_folder`), reading what it was started with
(:func:`read_run`), refusing a resume with another config (:func:`check_saved`), clearing an attempt that
stopped before its first checkpoint (:func:`clear_attempt`), the full checkpoint's tree
(:func:`checkpoint_tree`) and meta (:class:`CheckpointMeta`), the final ``eval.json`` (:func:`write_eval`),
and loading an agent back (:func:`load_checkpoint`, :func:`load_agent`). The training, evaluation and
export commands import it; none of them imports another.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import jax

from darcjax import __version__
from darcjax import config as cfglib
from darcjax.algo import make_agent
from darcjax.checkpoints import CheckpointError, Checkpoints
from darcjax.config import Config, ConfigError
from darcjax.env.navigation import observation_size
from darcjax.runlog import MetricsError, check_metrics


class ResumeError(RuntimeError):
    """A run folder that cannot be resumed: another config or seed count, a damaged log, a checkpoint that
    cannot be restored into the current train state."""


@dataclass
class RunResult:
    """What a training call returns: its folder, the final and best evaluation summaries (empty and None
    when it stopped early), the metrics rows it logged, and its compile and training seconds."""

    run_dir: Path
    final: dict
    best: dict | None
    rows: list[dict] = field(default_factory=list)
    compile_s: float = 0.0
    train_s: float = 0.0
    interrupted: bool = False


@dataclass(frozen=True)
class CheckpointMeta:
    """The meta of a full checkpoint: where the run stood when it was written, so that a resume continues
    on the uninterrupted run's steps and schedules."""

    env_steps: int
    """Environment steps over all environments, warm-up included."""
    chunk: int
    """Chunks committed."""
    best_success: float
    """Best greedy success so far (-1: none evaluated)."""
    wall_s: float
    """Training wall seconds up to the last committed chunk (evaluations included, compile excluded)."""
    eval_wall_s: float
    """Seconds of greedy evaluation inside ``wall_s``."""
    pools_included: bool
    """Whether the tree holds the pools (else a resume refills them with random transitions)."""
    seeds: int
    last_eval: int
    """Trained env steps (warm-up excluded) at the last evaluation."""
    last_ckpt: int
    """Trained env steps at the last scheduled checkpoint."""

    def to_meta(self) -> dict[str, Any]:
        """The JSON object stored beside the checkpoint."""
        return asdict(self)

    @classmethod
    def from_meta(cls, meta: dict[str, Any], steps_per_chunk: int) -> CheckpointMeta:
        """Read a stored meta; those of older runs lack ``eval_wall_s`` (0 then) and the schedules (taken as
        the chunk count times ``steps_per_chunk``, where such runs evaluated and saved)."""
        chunk = int(meta["chunk"])
        return cls(
            env_steps=int(meta["env_steps"]),
            chunk=chunk,
            best_success=meta["best_success"],
            wall_s=meta["wall_s"],
            eval_wall_s=meta.get("eval_wall_s", 0.0),
            pools_included=bool(meta["pools_included"]),
            seeds=int(meta.get("seeds", 1)),
            last_eval=meta.get("last_eval", chunk * steps_per_chunk),
            last_ckpt=meta.get("last_ckpt", chunk * steps_per_chunk),
        )


def checkpoint_tree(state: Any, with_pools: bool) -> dict:
    """The pytree a full checkpoint holds of a (seed-batched) train state: agent, environments, key, step
    counter, and the pools when ``with_pools``."""
    tree = {"agent": state.agent, "env": state.env, "key": state.key, "env_steps": state.env_steps}
    if with_pools:
        tree["pools"] = state.pools
    return tree


def start_folder(run_dir: Path, config: Config, seeds: int) -> None:
    """Create ``run_dir`` (it must not exist) with its ``config.yaml`` and ``run.json``."""
    run_dir.mkdir(parents=True, exist_ok=False)
    cfglib.dump(config, run_dir / "config.yaml")
    # XLA_FLAGS as the run started: GPU programs compiled under other flags need not follow one path.
    info = {"seeds": seeds, "darcjax_version": __version__, "xla_flags": os.environ.get("XLA_FLAGS", "")}
    (run_dir / "run.json").write_text(json.dumps(info, indent=1))


def read_run(run_dir: str | Path) -> tuple[Config, int]:
    """(config, seeds) a run folder was started with, from its ``config.yaml`` and ``run.json``. Raises
    FileNotFoundError naming what is missing, ConfigError for a config this darcjax refuses."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.yaml").is_file():
        raise FileNotFoundError(f"{run_dir}: not a run folder (no config.yaml)")
    if not (run_dir / "run.json").is_file():
        raise FileNotFoundError(
            f"{run_dir}: run.json is missing (the run stopped while it was being created)"
        )
    try:
        seeds = json.loads((run_dir / "run.json").read_text()).get("seeds", 1)
    except (UnicodeDecodeError, json.JSONDecodeError, AttributeError):
        raise ConfigError(f"{run_dir / 'run.json'} is not the JSON object darcjax wrote (damaged?)") from None
    if not isinstance(seeds, int) or isinstance(seeds, bool) or seeds < 1:
        raise ConfigError(f"{run_dir / 'run.json'}: seeds must be a positive integer (got {seeds!r})")
    return cfglib.load(run_dir / "config.yaml"), seeds


def check_saved(run_dir: Path, config: Config, seeds: int) -> None:
    """Refuse (:class:`ResumeError`) to resume ``run_dir`` with another config or seed count than it was
    started with, or with a metrics.csv a resume could not continue."""
    try:
        saved, saved_seeds = read_run(run_dir)
    except FileNotFoundError as e:
        raise ResumeError(str(e)) from None
    try:
        check_metrics(run_dir)
    except MetricsError as e:
        raise ResumeError(f"{e}; move it away to resume") from None
    if saved_seeds != seeds:
        raise ResumeError(f"{run_dir} was started with {saved_seeds} seed(s), not {seeds}")
    if saved != config:
        a, b = _flat(saved.to_dict()), _flat(config.to_dict())
        diff = [
            f"{k} ({a.get(k)!r} saved, {b.get(k)!r} given)"
            for k in sorted(a.keys() | b.keys())
            if a.get(k) != b.get(k)
        ]
        raise ResumeError(
            f"{run_dir}: the config differs from its saved config.yaml in {', '.join(diff[:4])}"
            + (f" and {len(diff) - 4} more" if len(diff) > 4 else "")
            + "; resume with config.load(run_dir / 'config.yaml')"
        )


def _flat(d: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def latest_checkpoint(run_dir: Path, keep: int) -> int | None:
    """The env step of the newest full checkpoint in ``run_dir`` (None: none yet)."""
    ckpt = Checkpoints(run_dir, keep)
    try:
        return ckpt.latest()
    finally:
        ckpt.close()


def clear_attempt(run_dir: Path) -> None:
    """Remove what a run wrote besides its config (``config.yaml``, ``run.json`` stay)."""
    for name in ("checkpoints", "best", "tb"):
        shutil.rmtree(run_dir / name, ignore_errors=True)
    for name in ("metrics.csv", "eval.json"):
        (run_dir / name).unlink(missing_ok=True)


def write_eval(run_dir: Path, env_steps: int, final: dict, best: dict | None) -> None:
    """``eval.json`` of a finished run: the final evaluation (at ``env_steps``) and the best checkpoint's
    meta."""
    (run_dir / "eval.json").write_text(
        json.dumps({"final": {"env_steps": env_steps, **final}, "best": best}, indent=1)
    )


def source_name(which: str) -> str:
    """``best``, ``last``, or ``env step N`` for a checkpoint named by step."""
    return which if which in ("best", "last") else f"env step {which}"


def load_checkpoint(
    run_dir: str | Path, which: str = "best", log: Callable[[str], None] = print
) -> tuple[Config, int, Any, int, str]:
    """(config, seeds, agent state with a leading seed axis, env step, source) of a run's ``best`` or
    ``last`` checkpoint, or of the full checkpoint at a given env step (``which`` an env-step number).

    ``source`` names what was loaded: ``best``, ``last``, or the step number as given. ``best`` of a run that
    saved none (it stopped before its first evaluation) falls back to the last checkpoint: ``source`` is then
    ``last`` and ``log`` says so.
    """
    run_dir = Path(run_dir)
    cfg, seeds = read_run(run_dir)
    agent = make_agent(cfg.agent_config(), observation_size(cfg.env), 2)
    # Shapes alone (running the init eagerly costs seconds of dispatch), placed on the first local device so
    # that orbax restores device arrays there, as a concrete template would have had it.
    where = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    template = jax.tree.map(
        lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=where),
        jax.eval_shape(jax.vmap(agent.init), jax.random.split(jax.random.PRNGKey(0), seeds)),
    )
    ck = Checkpoints(run_dir, cfg.train.keep_checkpoints, read_only=True)  # reading writes nothing
    try:
        step = None if which in ("best", "last") else int(which)
        if step is not None and step not in ck.steps():
            raise FileNotFoundError(f"{run_dir} has no checkpoint at env step {step}; it has {ck.steps()}")
        if which != "best" and not ck.steps():
            raise FileNotFoundError(f"{run_dir} has no checkpoint yet (nothing in checkpoints/)")
        best = which == "best" and ck.best() is not None
        try:
            state, meta = ck.restore_agent(template, step, best=best, log=log)
        except CheckpointError as e:
            failed = step if step is not None else None if best else ck.latest()
            others = [s for s in ck.steps() if s != failed]
            raise CheckpointError(
                f"{e}; not loaded"
                + (
                    f" (the run's other checkpoints: --checkpoint {', '.join(map(str, others))})"
                    if others
                    else ""
                )
            ) from None
        except (ValueError, TypeError, KeyError) as e:  # orbax: the agent's shapes differ from the config's
            raise CheckpointError(
                f"{run_dir}: the {source_name(which)} checkpoint does not fit the run's config.yaml "
                f"({str(e).splitlines()[0][:200]})"
            ) from None
        env_steps = int(meta["env_steps"])
        source = "best" if best else "last" if step is None else which
        if which == "best" and not best:
            log(
                f"note: {run_dir} has no best checkpoint (nothing in best/); loaded the last checkpoint "
                f"instead, at env step {env_steps}"
            )
        return cfg, seeds, state, env_steps, source
    finally:
        ck.close()


def load_agent(
    run_dir: str | Path, which: str = "best", log: Callable[[str], None] = print
) -> tuple[Config, int, Any, int]:
    """(config, seeds, agent state with a leading seed axis, env step) of a run's ``best`` or ``last``
    checkpoint, or of the full checkpoint at a given env step: :func:`load_checkpoint` without the source
    (a fallback from ``best`` to ``last`` is still logged)."""
    return load_checkpoint(run_dir, which, log)[:4]
