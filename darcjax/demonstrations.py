"""Demonstrations: record the expert (:mod:`darcjax.planner`), save, load, validate.

Recording
    :func:`collect` runs the expert episode-synchronously (:func:`darcjax.planner.make_planner_rollout`) in the
    training env of a config (same observations, noise, rewards and termination as the learner) and keeps, in
    order, the transitions ``(obs, action, reward, next_obs = final_obs, terminal, truncated)`` of whole
    episodes (optionally only successful ones) until it has the number asked for; the last kept episode is
    cut there. Round r of arena a resets its environments from :func:`reset_keys` ``(seed, a, r, B)``, so a
    recording can be replayed exactly.

File format (``.npz``, read with ``allow_pickle=False``)
    Arrays (leading axis n): ``obs`` (n, O) float32, ``action`` (n, 2) float32 in [-1, 1], ``reward`` (n,)
    float32, ``next_obs`` (n, O) float32, ``terminal`` (n,) bool, ``truncated`` (n,) bool, ``episode`` (n,)
    int32 (round * B + environment index, per arena), ``step`` (n,) int32 (step within the episode),
    ``arena`` (n,) int32 (index into ``metadata["arenas"]``); and ``metadata``, a 0-d unicode array holding a
    JSON object: format and version, ``observation`` / ``action`` / ``reward`` blocks (see
    :func:`signature`), arenas, seed, planner constants, collection statistics, darcjax and JAX versions, and
    ``sha256`` over the arrays (:func:`checksum`), so corruption and truncation are detected.

Loading for training
    :func:`load_for_config` refuses a file whose observation layout, action mapping or reward constants differ
    from the run's config, naming each differing field with the file's and the config's value. Arena and
    episode limits may differ (transitions from other arenas are valid experience).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import jax
import numpy as np

from darcjax import __version__
from darcjax.config import EVALUATION_ONLY, Config, ConfigError
from darcjax.env import robot as robot_lib
from darcjax.planner import make_planner, make_planner_rollout
from darcjax.types import Transition

FORMAT = "darcjax-demonstrations"
FORMAT_VERSION = 1
ARRAYS = ("obs", "action", "reward", "next_obs", "terminal", "truncated", "episode", "step", "arena")
_DTYPES = {
    "obs": np.float32,
    "action": np.float32,
    "reward": np.float32,
    "next_obs": np.float32,
    "terminal": np.bool_,
    "truncated": np.bool_,
    "episode": np.int32,
    "step": np.int32,
    "arena": np.int32,
}
OBS_EXTRA_ORDER = (
    "goal_distance_m",
    "goal_heading_error_rad",
    "linear_velocity_mps",
    "angular_velocity_radps",
)
"""The four values after the normalised ranges in each observation, in order."""


@dataclass(frozen=True)
class Demonstrations:
    """A recording: ``transitions`` (NumPy, leading axis n), per-row ``episode``, ``step``, ``arena`` (n,)
    int32, and the ``metadata`` dict stored with them."""

    transitions: Transition
    episode: np.ndarray
    step: np.ndarray
    arena: np.ndarray
    metadata: dict[str, Any]

    def __len__(self) -> int:
        return int(self.transitions.reward.shape[0])

    def arrays(self) -> dict[str, np.ndarray]:
        """The stored arrays by name, in :data:`ARRAYS` order, in their file dtypes."""
        t = self.transitions
        raw = {
            "obs": t.obs,
            "action": t.action,
            "reward": t.reward,
            "next_obs": t.next_obs,
            "terminal": t.terminal,
            "truncated": t.truncated,
            "episode": self.episode,
            "step": self.step,
            "arena": self.arena,
        }
        return {k: np.ascontiguousarray(np.asarray(raw[k], _DTYPES[k])) for k in ARRAYS}


# --- what a file must agree on with a config --------------------------------------------------------------


def signature(config: Config) -> dict[str, dict[str, Any]]:
    """The fields a demonstration file must share with a run: the observation layout, the action mapping
    (with every constant of :func:`darcjax.env.robot.command`, the chain from an action to the executed and
    rewarded command: v_max, w_max, the fixed velocity, the wheel envelope's wheel geometry in m and the
    acceleration limits in m/s^2 and rad/s^2 over ``control_dt``) and the reward constants (the whole
    RewardConfig plus the env fields that decide rewards and terminals)."""
    ec, prof = config.env, robot_lib.profile(config.env.robot)
    return {
        "observation": {
            "size": ec.lidar_beams + len(OBS_EXTRA_ORDER),
            "lidar_beams": ec.lidar_beams,
            "lidar_fov": ec.lidar_fov,
            "lidar_min_range": ec.lidar_min_range,
            "lidar_max_range": ec.lidar_max_range,
            "range_scale": "range / lidar_max_range",
            "beam_order": "beam i at -fov/2 + i * fov / (beams - 1) rad from the heading",
            "extra": list(OBS_EXTRA_ORDER),
        },
        "action": {
            "size": 2,
            "v_max": prof.max_linear_velocity,
            "w_max": robot_lib.angular_range(prof, ec),
            "fixed_linear_velocity": ec.fixed_linear_velocity,
            "mapping": "v = (a0 + 1) / 2 * v_max (or the fixed velocity), w = a1 * w_max",
            # The executed command: the wheel envelope |v| + |w| L / 2 <= r * (v_max / r), then each of v, w
            # within acceleration * control_dt of the previous command (control_dt is in the reward block),
            # then back into the envelope within that limit. Files recorded before that last step lack the
            # chain's name, so they are refused.
            "command_chain": "envelope, acceleration limit, envelope fitted within the limit",
            "wheel_radius": prof.wheel_radius,
            "wheel_separation": prof.wheel_separation,
            "linear_acceleration": ec.linear_acceleration,
            "angular_acceleration": ec.angular_acceleration,
        },
        "reward": {
            **config.reward.model_dump(),
            "goal_radius": ec.goal_radius,
            "collision_distance": ec.collision_distance,
            "collision_rule": ec.collision_rule,
            "control_dt": ec.control_dt,
        },
    }


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        try:
            return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
        except (TypeError, ValueError):
            return False
    return a == b


def mismatches(metadata: dict[str, Any], config: Config) -> list[str]:
    """Human-readable differences between a file's signature and ``config``'s (empty when they agree)."""
    want = signature(config)
    out = []
    missing = False
    for block, fields in want.items():
        have = metadata.get(block)
        if not isinstance(have, dict):
            out.append(f"{block}: missing from the file")
            missing = True
            continue
        for name in sorted(set(fields) | set(have)):
            if name not in have:
                out.append(f"{block}.{name}: missing from the file (config has {fields[name]!r})")
                missing = True
            elif name not in fields:
                out.append(f"{block}.{name}: file has {have[name]!r}, unknown to this darcjax")
            elif not _same(have[name], fields[name]):
                out.append(f"{block}.{name}: file has {have[name]!r}, config has {fields[name]!r}")
    if missing:
        # An older darcjax recorded it without these fields: the setting they held then is unknown.
        out.append(
            "fields missing from the file: an older darcjax recorded it; re-record it (python -m darcjax.collect)"
        )
    return out


# --- file I/O ---------------------------------------------------------------------------------------------


def checksum(arrays: dict[str, np.ndarray]) -> str:
    """sha256 hex digest over each array's name, dtype, shape and bytes, in :data:`ARRAYS` order."""
    h = hashlib.sha256()
    for name in ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save(path: str | Path, demos: Demonstrations) -> Path:
    """Write ``demos`` to ``path`` (``.npz``; written to a temporary file, then renamed). Returns the path."""
    path = Path(path)
    arrays = demos.arrays()
    meta = {**demos.metadata, "format": FORMAT, "format_version": FORMAT_VERSION, "transitions": len(demos)}
    meta["sha256"] = checksum(arrays)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez(f, metadata=np.array(json.dumps(meta, sort_keys=True)), **arrays)
    os.replace(tmp, path)
    return path


def resolve(path: str | Path) -> Path:
    """``path`` as given if it exists, else relative to the shipped configs folder (``darcjax/configs/``),
    so a shipped config can name ``demos/corridor_3m.npz``. Returns the path as given when neither exists."""
    p = Path(path)
    if p.is_file() or p.is_absolute():
        return p
    shipped = Path(str(resources.files("darcjax") / "configs")) / p
    return shipped if shipped.is_file() else p


def load(path: str | Path) -> Demonstrations:
    """Read and verify a demonstration file; :class:`ConfigError` names the file and the problem
    (missing, not an npz, truncated, corrupt, wrong format, checksum mismatch, inconsistent shapes)."""
    p = resolve(path)
    where = f"demonstrations {p}"
    if not p.is_file():
        raise ConfigError(f"{where}: file not found")
    try:
        with np.load(p, allow_pickle=False) as z:
            names = set(z.files)
            missing = [k for k in ("metadata", *ARRAYS) if k not in names]
            if missing:
                raise ConfigError(f"{where}: not a darcjax demonstration file (missing {', '.join(missing)})")
            meta_raw = str(z["metadata"][()])
            arrays = {k: z[k] for k in ARRAYS}
    except ConfigError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as e:
        raise ConfigError(f"{where}: unreadable (truncated or corrupt file: {e})") from None
    try:
        meta = json.loads(meta_raw)
    except json.JSONDecodeError as e:
        raise ConfigError(f"{where}: corrupt metadata ({e})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ConfigError(f"{where}: not a darcjax demonstration file (format {meta.get('format')!r})")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ConfigError(
            f"{where}: format version {meta.get('format_version')!r}; this darcjax reads {FORMAT_VERSION}"
        )
    for k, a in arrays.items():
        if a.dtype != np.dtype(_DTYPES[k]):
            raise ConfigError(f"{where}: array {k} has dtype {a.dtype}, expected {np.dtype(_DTYPES[k])}")
    digest = checksum(arrays)
    if digest != meta.get("sha256"):
        raise ConfigError(
            f"{where}: checksum mismatch (arrays hash to {digest[:16]}..., metadata says "
            f"{str(meta.get('sha256'))[:16]}...): the file is corrupt"
        )
    n = arrays["reward"].shape[0] if arrays["reward"].ndim == 1 else -1
    obs_size = meta.get("observation", {}).get("size")
    want = {
        "obs": (n, obs_size),
        "action": (n, 2),
        "next_obs": (n, obs_size),
        **{k: (n,) for k in ("reward", "terminal", "truncated", "episode", "step", "arena")},
    }
    for k, shape in want.items():
        if arrays[k].shape != shape:
            raise ConfigError(f"{where}: array {k} has shape {arrays[k].shape}, expected {shape}")
    if n != meta.get("transitions"):
        raise ConfigError(f"{where}: {n} transitions, metadata says {meta.get('transitions')}")
    t = Transition(**{k: arrays[k] for k in ("obs", "action", "reward", "next_obs", "terminal", "truncated")})
    return Demonstrations(t, arrays["episode"], arrays["step"], arrays["arena"], meta)


def validate(demos: Demonstrations, config: Config, source: str = "demonstrations") -> None:
    """Raise :class:`ConfigError` listing every field where ``demos`` disagrees with ``config``, and if an
    action lies outside [-1, 1] or a value is not finite."""
    diff = mismatches(demos.metadata, config)
    if diff:
        raise ConfigError(f"{source}: recorded for a different setting than this config; " + "; ".join(diff))
    t = demos.transitions
    for k in ("obs", "action", "reward", "next_obs"):
        if not np.isfinite(getattr(t, k)).all():
            raise ConfigError(f"{source}: array {k} holds non-finite values")
    if len(demos) and np.abs(t.action).max() > 1.0:
        raise ConfigError(f"{source}: actions outside [-1, 1] (max |a| {np.abs(t.action).max():.3f})")


def load_for_config(path: str | Path, config: Config, log: Callable[[str], None] = print) -> Transition:
    """The transitions of the file at ``path`` (resolved by :func:`resolve`) as a NumPy
    :class:`~darcjax.algo.pools.Transition` with leading axis n, after checking it against ``config``;
    :class:`ConfigError` on a mismatch or a corrupt file. Demonstrations of other arenas are valid
    experience, but ``log`` says so when none of them is the config's arena."""
    demos = load(path)
    validate(demos, config, f"pools.demonstrations {resolve(path)}")
    arenas = list(demos.metadata.get("arenas", []))
    if arenas and config.env.arena not in arenas:
        log(
            f"note: pools.demonstrations {resolve(path)} was recorded in {', '.join(arenas)}, not in "
            f"{config.env.arena} (the run's arena)"
        )
    return demos.transitions


# --- recording --------------------------------------------------------------------------------------------


def reset_keys(seed: int, arena_index: int, round_index: int, num_envs: int) -> jax.Array:
    """The (num_envs,) reset keys of collection round ``round_index`` of arena ``arena_index``."""
    key = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(seed), arena_index), round_index)
    return jax.random.split(key, num_envs)


def make_env(config: Config, arena: str, max_episode_steps: int | None = None) -> Any:
    """The env a recording of ``arena`` runs in: the config's training env (noise included) with its arena
    replaced and, if given, ``env.max_steps = max_episode_steps``."""
    from darcjax import env as envlib

    overrides = {} if max_episode_steps is None else {"max_steps": max_episode_steps}
    return envlib.make(arena, config.env, config.reward, **overrides)


def reward_summary(reward: np.ndarray) -> dict[str, float]:
    """min, 5/25/50/75/95 % quantiles, max, mean and share of positive rewards of ``reward`` (n,)."""
    r = np.asarray(reward, np.float64)
    if r.size == 0:
        return {"n": 0}
    q = np.quantile(r, [0.05, 0.25, 0.5, 0.75, 0.95])
    return {
        "n": int(r.size),
        "min": float(r.min()),
        "q05": float(q[0]),
        "q25": float(q[1]),
        "median": float(q[2]),
        "q75": float(q[3]),
        "q95": float(q[4]),
        "max": float(r.max()),
        "mean": float(r.mean()),
        "positive_share": float((r > 0).mean()),
    }


def _split(total: int, parts: int) -> list[int]:
    base, extra = divmod(total, parts)
    return [base + (i < extra) for i in range(parts)]


def collect(
    config: Config,
    transitions: int,
    *,
    seed: int | None = None,
    arenas: Sequence[str] | None = None,
    successful_only: bool = False,
    max_episode_steps: int | None = None,
    num_envs: int | None = None,
    max_rounds: int = 50,
    log: Callable[[str], None] = print,
) -> Demonstrations:
    """Record ``transitions`` expert transitions in ``config``'s training env, split evenly over ``arenas``
    (default: the config's arena). Whole episodes (all, or only successful ones) are kept in order; the last
    one is cut at the total. ``num_envs`` environments per round (default ``env.num_envs``). The expert is
    the config's ``planner`` section (``config.replace(planner={...})`` tries another). Raises RuntimeError
    if ``max_rounds`` rounds of an arena do not yield enough."""
    if transitions < 1:
        raise ValueError(f"transitions must be at least 1 (got {transitions})")
    seed = config.train.seed if seed is None else seed
    arenas = list(arenas) if arenas else [config.env.arena]
    if held := [a for a in arenas if a in EVALUATION_ONLY]:
        raise ValueError(f"{held[0]} is evaluation only; demonstrations are training experience")
    n_envs = num_envs or config.env.num_envs
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ARRAYS}
    stats = []
    for ai, (arena, want) in enumerate(zip(arenas, _split(transitions, len(arenas)), strict=True)):
        env = make_env(config, arena, max_episode_steps)
        rollout = jax.jit(make_planner_rollout(env, make_planner(env, config.planner), n_envs, record=True))
        kept = episodes = successes = collisions = timeouts = 0
        r = 0
        while kept < want:
            if r >= max_rounds:
                raise RuntimeError(
                    f"{arena}: only {kept} of {want} transitions after {max_rounds} rounds of {n_envs} episodes "
                    f"(planner success {successes}/{episodes})"
                )
            out, rec = jax.device_get(rollout(reset_keys(seed, ai, r, n_envs)))
            tr, valid = rec.transitions, rec.valid
            for b in range(n_envs):
                episodes += 1
                successes += int(out.success[b])
                collisions += int(out.collision[b])
                timeouts += int(out.timeout[b])
                if kept >= want or (successful_only and not out.success[b]):
                    continue
                steps = np.flatnonzero(valid[:, b])[: want - kept]
                for k in ("obs", "action", "reward", "next_obs", "terminal", "truncated"):
                    parts[k].append(getattr(tr, k)[steps, b])
                parts["episode"].append(np.full(steps.size, r * n_envs + b, np.int32))
                parts["step"].append(steps.astype(np.int32))
                parts["arena"].append(np.full(steps.size, ai, np.int32))
                kept += steps.size
            r += 1
        stats.append(
            {
                "arena": arena,
                "arena_index": ai,
                "rounds": r,
                "num_envs": n_envs,
                "episodes": episodes,
                "success_rate": successes / episodes,
                "collision_rate": collisions / episodes,
                "timeout_rate": timeouts / episodes,
                "transitions": kept,
                "max_steps": env.config.max_steps,
            }
        )
        log(
            f"{arena}: planner success {successes}/{episodes} = {successes / episodes:.3f} "
            f"(collisions {collisions}, timeouts {timeouts}); kept {kept} transitions"
        )
    arrays = {k: np.concatenate(v) if v else np.zeros((0,), _DTYPES[k]) for k, v in parts.items()}
    t = Transition(**{k: arrays[k] for k in ("obs", "action", "reward", "next_obs", "terminal", "truncated")})
    meta = {
        **signature(config),
        "arenas": arenas,
        "seed": seed,
        "successful_only": successful_only,
        "max_episode_steps": max_episode_steps,
        "lidar_noise": config.env.lidar_noise,
        "planner": config.planner.to_dict(),
        "collection": stats,
        "reward_summary": reward_summary(arrays["reward"]),
        "darcjax_version": __version__,
        "jax_version": jax.__version__,
        "config_env": config.env.model_dump(),
    }
    return Demonstrations(t, arrays["episode"], arrays["step"], arrays["arena"], meta)


__all__ = [
    "ARRAYS",
    "Demonstrations",
    "OBS_EXTRA_ORDER",
    "checksum",
    "collect",
    "load",
    "load_for_config",
    "make_env",
    "mismatches",
    "reset_keys",
    "resolve",
    "reward_summary",
    "save",
    "signature",
    "validate",
]
