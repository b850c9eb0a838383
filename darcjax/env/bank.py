"""The start bank: every layout, start and goal an environment's reset can draw, built on the host.

Under ``vmap`` an auto-reset evaluates the reset branch for every environment at every step, so a reset
must be cheap. The env therefore precomputes on the host a bank of N start variants:

- fixed arenas: N = ``env.start_variants``; each variant has its own start yaw and, if
  ``env.obstacle_jitter`` > 0, its own jittered obstacle positions (so jitter takes N distinct values,
  not a fresh continuous draw per episode);
- ``random``: N = ``env.random_layouts`` procedural rooms, one start yaw each;
- the procedural banks ``mix`` (N = ``env.mix_layouts``, the families of ``env.mix`` in its proportions),
  ``heldout`` (N = ``env.heldout_layouts``) and ``validation`` (N = ``env.validation_layouts``): one layout
  per variant, each drawn from its own generator
  seed (:mod:`darcjax.env.families`), with its own start yaw and goals from the same generator.

Per variant the bank stores the obstacle (mocap) poses, the start pose, the noise-free lidar scan at the
start (cast once at build time, by ``env.lidar_backend``), the geoms' poses at the start where the step's
``mjx.ray`` beams read them without running kinematics (mocap obstacles under the ``unicycle`` base), and ``env.goal_candidates`` goals drawn from the reachable free
cells of the variant's own occupancy grid (inflated by ``env.goal_clearance``) together with their grid
shortest-path lengths from the start (one distance field per variant). Goals are cell centres, so they
lie on a ``grid_resolution`` lattice. ``env.start_yaw``, ``env.start_offset`` and ``env.goal_distance``
override each layout's start heading range, start position and goal distance range.

Slots. The model has one mocap body per slot: the layout's own obstacles (jittered corridors), the
``random`` catalogue, or for the procedural banks the union of the families' catalogues plus four long wall
boxes that enclose each variant's rectangle (its bounds differ from variant to variant); the model's
bounds are then the canvas enclosing all variants. A variant's obstacles fill the slots of their shape (a
box also fits a slot of its shape turned by 90 degrees); unused slots are parked at :data:`PARK`.
Obstacles that no variant moves (a corridor without jitter) are world geoms of the model, not mocap bodies:
the bank's mocap arrays are then empty, (N, 0, 3) and (N, 0, 4), and ``EnvState.obstacles`` still holds
their poses for the clearance.

Cache. With ``env.bank_cache`` a built bank (its arrays, scans included, and its layouts) is written to
``<cache>/banks/<key>.npz``, ``<cache>`` being ``$DARCJAX_CACHE_DIR`` or ``$XDG_CACHE_HOME/darcjax`` or
``~/.cache/darcjax``; the key hashes the config fields that can change the bank, the base layout, the source
of the modules that build it and the versions of NumPy, SciPy, MuJoCo and JAX, so a stale file is never
read. A later build with the same key loads it (bit-identical arrays) instead of building.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from darcjax.config import PROCEDURAL_ARENAS, EnvConfig
from darcjax.env import families, layouts
from darcjax.env import grid as grid_lib
from darcjax.env.layouts import Box, Layout, LayoutError, Obstacle

PARK = 1000.0  # metres: where unused obstacle slots wait, far beyond any beam
TRIES = 100
"""Draws of a layout (or a jitter, or a start) before the bank gives up on it."""


@struct.dataclass
class StartBank:
    """Precomputed starts: N variants, M slots, B beams, G goals per variant."""

    qpos: jax.Array  # (N, 3) x, y, yaw
    obstacles: jax.Array  # (N, M, 3) x, y, yaw
    mocap_pos: jax.Array  # (N, M, 3); (N, 0, 3) when the obstacles never move (world geoms)
    mocap_quat: jax.Array  # (N, M, 4); (N, 0, 4) likewise
    scan: jax.Array  # (N, B) noise-free ranges (m)
    goals: jax.Array  # (N, G, 2) m
    goal_path: jax.Array  # (N, G) grid shortest path start -> goal (m)
    geom_xpos: jax.Array  # (N, ngeom, 3) m, every geom's position at the start (forward kinematics)
    geom_xmat: jax.Array  # (N, ngeom, 3, 3) likewise its frame; both (N, 0, ...) where no step reads them


@dataclass(frozen=True)
class HostBank:
    """What the host builds before the model: the model's layout (the arena's, or the canvas of a
    procedural bank), the variants' layouts, the slots, whether the obstacles never move, and the bank's
    host arrays (the :class:`StartBank` fields; ``scan`` once cast or loaded)."""

    base: Layout
    variants: tuple[Layout, ...]
    slots: tuple[Obstacle, ...]
    fixed: bool
    arrays: dict[str, np.ndarray]


def _yaw_quat(yaw: np.ndarray) -> np.ndarray:
    z = np.zeros_like(yaw)
    return np.stack([np.cos(yaw / 2), z, z, np.sin(yaw / 2)], axis=-1)


# --- slots ------------------------------------------------------------------------------------------------


def _expand(catalogue: tuple[tuple[Obstacle, int], ...]) -> tuple[Obstacle, ...]:
    out: list[Obstacle] = []
    for shape, count in catalogue:
        out += [shape] * count
    return tuple(out)


def _slots(arena: str, base: Layout) -> tuple[Obstacle, ...]:
    """Movable obstacle slots (shape + initial pose): the layout's obstacles, or the random catalogue."""
    if arena != "random":
        return tuple(base.obstacles)
    return _expand(layouts.RANDOM_SHAPES)


def _slot_poses(variant: Layout, slots: tuple[Obstacle, ...], extra: tuple[Obstacle, ...] = ()) -> np.ndarray:
    """(M, 3) poses: each of the variant's obstacles (and ``extra`` ones) fills the next free slot of the same
    shape, or else of its shape turned by 90 degrees (its yaw turned with it); the rest park."""
    queues: dict[tuple[str, float, float], list[Obstacle]] = {}
    for ob in (*variant.obstacles, *extra):
        queues.setdefault(ob.shape, []).append(ob)
    poses = np.zeros((len(slots), 3))
    free = []
    for i, slot in enumerate(slots):
        q = queues.get(slot.shape, [])
        if q:
            ob = q.pop(0)
            poses[i] = (ob.x, ob.y, ob.yaw)
        else:
            poses[i] = (PARK + 10.0 * i, PARK, 0.0)
            free.append(i)
    for i in free:
        kind, a, b = slots[i].shape
        q = queues.get((kind, b, a), []) if kind == "box" else []
        if q:
            ob = q.pop(0)
            poses[i] = (ob.x, ob.y, ob.yaw + math.pi / 2)
    left = sum(len(q) for q in queues.values())
    if left:
        raise LayoutError(f"layout {variant.name!r}: {left} obstacles have no slot of their shape")
    return poses


# --- starts and goals ----------------------------------------------------------------------------------


def _with_ranges(layout: Layout, cfg: EnvConfig) -> Layout:
    """``layout`` with the config's start heading and goal distance ranges, where set."""
    if cfg.start_yaw is not None:
        layout = replace(layout, start_yaw=tuple(cfg.start_yaw))
    if cfg.goal_distance is not None:
        layout = replace(layout, goal_distance=tuple(cfg.goal_distance))
    return layout


def _with_start(layout: Layout, cfg: EnvConfig, rng: np.random.Generator) -> Layout:
    """``layout`` with the config's ranges and, if ``env.start_offset`` is set, its start moved by a uniform
    offset to a place at least ``goal_clearance`` from every surface (LayoutError if none is found)."""
    layout = _with_ranges(layout, cfg)
    ox, oy = cfg.start_offset
    if ox == 0 and oy == 0:
        return layout
    x0, x1, y0, y1 = layout.bounds
    for _ in range(TRIES):
        x = layout.start[0] + float(rng.uniform(-ox, ox))
        y = layout.start[1] + float(rng.uniform(-oy, oy))
        if (
            x0 < x < x1
            and y0 < y < y1
            and float(layouts.layout_sdf(layout, np.array(x), np.array(y))) >= cfg.goal_clearance
        ):
            return replace(layout, start=(x, y))
    raise LayoutError(
        f"layout {layout.name!r}: no start within env.start_offset {list(cfg.start_offset)} m is clear"
    )


def _goal_candidates(
    variant: Layout, cfg: EnvConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """(G, 2) goals and (G,) shortest paths (m) among reachable free cells; LayoutError if there are none."""
    grid = grid_lib.rasterise(variant, cfg.grid_resolution, cfg.goal_clearance)
    dist = grid_lib.distance_field(grid, grid.cell(*variant.start))
    px, py = grid.centres()
    ok = np.isfinite(dist)
    if variant.goal_regions:
        inside = np.zeros_like(ok)
        for x0, x1, y0, y1 in variant.goal_regions:
            inside |= (px >= x0) & (px <= x1) & (py >= y0) & (py <= y1)
        ok &= inside
    euclid = np.hypot(px - variant.start[0], py - variant.start[1])
    lo, hi = variant.goal_distance
    ok &= (euclid >= max(lo, cfg.goal_radius + cfg.grid_resolution)) & (euclid <= hi)
    cells = np.flatnonzero(ok)
    if cells.size == 0:
        raise LayoutError(
            f"layout {variant.name!r}: no goal reachable from the start {variant.start} with clearance "
            f"{cfg.goal_clearance} m (goal regions {variant.goal_regions}, distance "
            f"{variant.goal_distance} m)"
        )
    pick = rng.choice(cells, size=cfg.goal_candidates, replace=cells.size < cfg.goal_candidates)
    goals = np.stack([px.ravel()[pick], py.ravel()[pick]], axis=-1)
    return goals, dist.ravel()[pick]


Goals = dict[int, tuple[np.ndarray, np.ndarray]]
"""id(layout) -> (goals (G, 2), shortest paths (G,)), filled while the variants are drawn."""


# --- variants ---------------------------------------------------------------------------------------------


def _variants(base: Layout, cfg: EnvConfig, rng: np.random.Generator, goals: Goals) -> list[Layout]:
    """The bank's layouts of a named arena or ``random``: random ones (each with a reachable goal; their
    candidates go into ``goals``), or jittered copies of ``base`` (``base`` itself, N times, when there is
    no jitter and no start offset)."""
    if cfg.arena == "random":
        out = []
        while len(out) < cfg.random_layouts:
            for _ in range(TRIES):
                lay = layouts.random_layout(rng, cfg.goal_clearance)
                try:
                    lay = _with_start(lay, cfg, rng)
                    layouts.validate(lay, cfg.goal_clearance)
                    goals[id(lay)] = _goal_candidates(lay, cfg, rng)
                except LayoutError:
                    continue
                out.append(lay)
                break
            else:
                raise LayoutError(f"random: could not generate a valid layout in {TRIES} tries")
        return out
    base = _with_ranges(base, cfg)
    layouts.validate(base, cfg.goal_clearance)
    jitter = cfg.obstacle_jitter > 0 and base.jitter_obstacles and bool(base.obstacles)
    if not jitter and cfg.start_offset == (0.0, 0.0):
        return [base] * cfg.start_variants
    out = []
    for _ in range(cfg.start_variants):
        for _ in range(TRIES):
            lay = layouts.jitter(base, rng, cfg.obstacle_jitter) if jitter else base
            try:
                lay = _with_start(lay, cfg, rng)
                layouts.validate(lay, cfg.goal_clearance)
            except LayoutError:
                continue
            out.append(lay)
            break
        else:
            raise LayoutError(
                f"layout {base.name!r}: obstacle_jitter {cfg.obstacle_jitter} m (start offset "
                f"{list(cfg.start_offset)} m) keeps blocking the start"
            )
    return out


def draw_layout(
    family: families.Family, purpose: int, entropy: int, index: int, cfg: EnvConfig
) -> tuple[Layout, np.ndarray, np.ndarray, float]:
    """Layout ``index`` of ``family`` (its own generator, :func:`darcjax.env.families.rng_for`) with the
    config's start settings, validated, with its goal candidates, shortest paths and start yaw: a pure
    function of its arguments. Draws again (same generator) while a draw cannot be used."""
    rng = families.rng_for(purpose, entropy, family, index)
    last = None
    for _ in range(TRIES):
        lay = family.draw(rng, cfg)
        try:
            lay = _with_start(lay, cfg, rng)
            layouts.validate(lay, cfg.goal_clearance)
            goals, paths = _goal_candidates(lay, cfg, rng)
        except LayoutError as e:
            last = e
            continue
        return lay, goals, paths, float(rng.uniform(*lay.start_yaw))
    raise LayoutError(
        f"family {family.name!r}: layout {index} was not usable in {TRIES} draws (last: {last})"
    )


def build_bank_arrays(
    variants: list[Layout],
    slots: tuple[Obstacle, ...],
    cfg: EnvConfig,
    rng: np.random.Generator | None,
    goals_of: Goals | None = None,
    yaws: list[float] | None = None,
    bound_half: float | None = None,
) -> dict[str, np.ndarray]:
    """Host arrays of the bank except the scans (see :class:`StartBank`). ``goals_of`` holds goal
    candidates already drawn, ``yaws`` start yaws already drawn (else from ``rng``); with ``bound_half``
    each variant's enclosing walls fill wall slots of that half length
    (:func:`darcjax.env.families.boundary_slots`). Raises LayoutError when a variant has no reachable goal."""
    n = len(variants)
    goals_of = {} if goals_of is None else goals_of
    goals = np.zeros((n, cfg.goal_candidates, 2), np.float32)
    paths = np.zeros((n, cfg.goal_candidates), np.float32)
    poses = np.zeros((n, len(slots), 3), np.float32)
    qpos = np.zeros((n, 3), np.float32)
    shared = len({id(lay) for lay in variants}) == 1
    for i, lay in enumerate(variants):
        if id(lay) not in goals_of:
            goals_of[id(lay)] = _goal_candidates(lay, cfg, rng)
        g, p = goals_of[id(lay)]
        extra = () if bound_half is None else families.boundary_slots(lay, bound_half)
        slot_pose = _slot_poses(lay, slots, extra)
        if shared and n > 1:
            # One shared layout: still draw each variant's goals afresh from the candidates.
            k = rng.integers(0, cfg.goal_candidates, size=cfg.goal_candidates)
            g, p = g[k], p[k]
        goals[i], paths[i], poses[i] = g, p, slot_pose
        qpos[i] = (*lay.start, yaws[i] if yaws is not None else rng.uniform(*lay.start_yaw))
    mocap_pos = np.concatenate([poses[..., :2], np.zeros_like(poses[..., :1])], axis=-1)
    return {
        "qpos": qpos,
        "obstacles": poses,
        "mocap_pos": mocap_pos.astype(np.float32),
        "mocap_quat": _yaw_quat(poses[..., 2]).astype(np.float32),
        "goals": goals,
        "goal_path": paths,
    }


def _procedural(cfg: EnvConfig) -> HostBank:
    """The host bank of ``mix`` or ``heldout``: every variant from :func:`draw_layout`."""
    purpose, entropy, plan = families.bank_plan(cfg)
    drawn = [draw_layout(families.FAMILIES[f], purpose, entropy, i, cfg) for f, i in plan]
    variants = [d[0] for d in drawn]
    names = list(dict.fromkeys(f for f, _ in plan))
    thickness = variants[0].wall_thickness
    half = families.bound_half_length([v.bounds for v in variants], thickness)
    wall = Box(0.0, 0.0, thickness / 2, half)
    slots = (wall,) * 4 + _expand(families.slot_catalogue(names))
    goals_of = {id(v): (d[1], d[2]) for v, d in zip(variants, drawn, strict=True)}
    arrays = build_bank_arrays(variants, slots, cfg, None, goals_of, [d[3] for d in drawn], half)
    return HostBank(families.canvas(variants, cfg.arena), tuple(variants), slots, False, arrays)


def host_bank(base: Layout | None, cfg: EnvConfig) -> HostBank:
    """Everything of the bank but the scans, for arena ``cfg.arena`` on layout ``base`` (ignored by the
    procedural banks). ``cfg`` is resolved. Raises LayoutError."""
    if cfg.arena in PROCEDURAL_ARENAS:
        return _procedural(cfg)
    rng = np.random.default_rng(cfg.layout_seed)
    goals: Goals = {}
    variants = _variants(base, cfg, rng, goals)
    slots = _slots(cfg.arena, base)
    arrays = build_bank_arrays(variants, slots, cfg, rng, goals)
    poses = arrays["obstacles"]
    fixed = cfg.arena != "random" and (poses.shape[1] == 0 or float(np.ptp(poses, axis=0).max()) == 0.0)
    if fixed:
        for k in ("mocap_pos", "mocap_quat"):
            arrays[k] = arrays[k][:, :0]
    return HostBank(base, tuple(variants), slots, fixed, arrays)


def start_scans(
    scan_at: Callable[[jax.Array, jax.Array, jax.Array], tuple[jax.Array, ...]],
    arrays: dict[str, np.ndarray],
    chunk: int = 256,
) -> tuple[np.ndarray, ...]:
    """Per-variant arrays of the starts, float32, leading axis N: ``scan_at(qpos, mocap_pos, mocap_quat)``
    of one variant (forward kinematics, then the beams: the noise-free scan (B,) m and what else it
    returns), vmapped in chunks of ``chunk`` (padded to one shape so it compiles once)."""
    fn = jax.jit(jax.vmap(scan_at))
    n = arrays["qpos"].shape[0]
    out = []
    for i in range(0, n, chunk):
        sl = slice(i, min(n, i + chunk))
        q, mp, mq = arrays["qpos"][sl], arrays["mocap_pos"][sl], arrays["mocap_quat"][sl]
        pad = chunk - q.shape[0]
        if pad and n > chunk:
            q, mp, mq = (np.concatenate([a, np.repeat(a[-1:], pad, 0)]) for a in (q, mp, mq))
        out.append([np.asarray(x)[: sl.stop - sl.start] for x in fn(q, mp, mq)])
    return tuple(
        np.asarray(jnp.asarray(np.concatenate(parts), jnp.float32)) for parts in zip(*out, strict=True)
    )


# --- cache ------------------------------------------------------------------------------------------------

_NOT_BANK = frozenset({"num_envs", "max_steps", "lidar_noise", "bank_cache"})
"""EnvConfig fields that never change a bank (every other field is part of the key)."""
_CODE = ("bank", "families", "layouts", "grid", "lidar", "planar", "mjcf", "robot", "navigation")
"""Modules of darcjax.env whose source is part of the key (with darcjax.config)."""
ARRAYS = (
    "qpos",
    "obstacles",
    "mocap_pos",
    "mocap_quat",
    "scan",
    "goals",
    "goal_path",
    "geom_xpos",
    "geom_xmat",
)


def cache_dir() -> Path:
    """``$DARCJAX_CACHE_DIR``, else ``$XDG_CACHE_HOME/darcjax``, else ``~/.cache/darcjax``."""
    if os.environ.get("DARCJAX_CACHE_DIR"):
        return Path(os.environ["DARCJAX_CACHE_DIR"])
    root = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(root) / "darcjax"


def _code_digest() -> str:
    h = hashlib.sha256()
    here = Path(__file__).parent
    for name in _CODE:
        h.update((here / f"{name}.py").read_bytes())
    h.update((here.parent / "config.py").read_bytes())
    return h.hexdigest()


def cache_key(base: Layout | None, cfg: EnvConfig) -> str:
    """sha256 over what determines the bank of ``cfg`` (resolved) on ``base``."""
    import mujoco
    import scipy

    from darcjax import __version__

    payload = {
        "fields": cfg.model_dump(exclude=set(_NOT_BANK)),
        "base": None if base is None else layouts.layout_to_dict(base),
        "code": _code_digest(),
        "versions": [__version__, np.__version__, scipy.__version__, mujoco.__version__, jax.__version__],
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=repr).encode()).hexdigest()


def cache_path(base: Layout | None, cfg: EnvConfig) -> Path:
    return cache_dir() / "banks" / f"{cache_key(base, cfg)}.npz"


def _layouts_json(items: tuple[Layout, ...]) -> tuple[str, np.ndarray]:
    """Distinct layouts (by identity) as JSON, and each item's index among them."""
    first: dict[int, int] = {}
    unique: list[Layout] = []
    index = np.zeros(len(items), np.int32)
    for i, lay in enumerate(items):
        if id(lay) not in first:
            first[id(lay)] = len(unique)
            unique.append(lay)
        index[i] = first[id(lay)]
    return json.dumps([layouts.layout_to_dict(u) for u in unique]), index


def save(path: Path, key: str, bank: HostBank) -> None:
    """Write ``bank`` (scans included) to ``path`` atomically; a folder that cannot be written is
    skipped with a warning."""
    variants, index = _layouts_json(bank.variants)
    meta = {
        "key": key,
        "base": layouts.layout_to_dict(bank.base),
        "slots": [layouts.obstacle_to_dict(s) for s in bank.slots],
        "fixed": bank.fixed,
    }
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            np.savez(
                f,
                meta=np.array(json.dumps(meta)),
                variants=np.array(variants),
                variant_index=index,
                **bank.arrays,
            )
        os.replace(tmp, path)
    except OSError as e:
        warnings.warn(f"start bank not cached ({path}): {e}", stacklevel=2)


def load(path: Path, key: str) -> HostBank | None:
    """The bank cached at ``path`` under ``key``, or None (missing, another key, unreadable)."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"][()]))
            if meta.get("key") != key:
                return None
            unique = [layouts.layout_from_dict(d) for d in json.loads(str(z["variants"][()]))]
            variants = tuple(unique[i] for i in z["variant_index"])
            arrays = {k: z[k] for k in ARRAYS if k in z.files}
    except (OSError, ValueError, KeyError, EOFError, TypeError, json.JSONDecodeError):
        return None
    n = len(variants)
    # The geoms' poses are kept only where the beams read mocap geoms (build fills them in empty otherwise).
    if set(ARRAYS) - set(arrays) - {"geom_xpos", "geom_xmat"} or any(
        a.shape[0] != n for a in arrays.values()
    ):
        return None
    slots = tuple(layouts.obstacle_from_dict(s) for s in meta["slots"])
    return HostBank(layouts.layout_from_dict(meta["base"]), variants, slots, bool(meta["fixed"]), arrays)


__all__ = [
    "PARK",
    "HostBank",
    "StartBank",
    "build_bank_arrays",
    "cache_dir",
    "cache_key",
    "draw_layout",
    "host_bank",
    "start_scans",
]
