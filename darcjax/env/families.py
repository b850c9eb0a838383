"""Layout families, their generator seeds, and the held-out benchmark.

A family draws one layout from a NumPy generator: the procedural corridors
(:func:`~darcjax.env.layouts.corridor_layout`), the procedural rooms (:func:`~darcjax.env.layouts.random_layout`,
the ``random`` arena's generator) and the named training corridors with their obstacles jittered
(``env.mix_jitter``). Each family also declares the obstacle shapes it can use (its slot catalogue), so a
bank mixing families fits one physics model: one mocap slot per shape and count of the union.

Seeds. Layout ``i`` of family ``f`` for purpose ``p`` comes from its own generator,
``numpy.random.SeedSequence(entropy, spawn_key=(p, f.key, i))``: for training ``p = TRAIN`` and ``entropy`` is
``env.layout_seed``; the ``heldout`` set uses ``p = HELDOUT`` and the fixed entropy :data:`HELDOUT_ENTROPY`,
the ``validation`` set (for choosing checkpoints during training) ``p = VALIDATION`` and
:data:`VALIDATION_ENTROPY`. The purpose word is part of every seed, so no training seed (whatever
``env.layout_seed``) equals a held-out or a validation seed, nor a validation seed a held-out one, and a
training config cannot reach either purpose: only the ``heldout`` and ``validation`` arenas use them, and a
training config refuses both. (SeedSequence hashes its input into the generator state, so two
different seeds meeting in one state is excluded by odds of order 2^-128 (its 128-bit pool), not by arithmetic;
``tests/test_heldout.py`` checks the states and the layouts of the first thousand of each against the
training ones.) A layout depends on its index only, so a smaller bank is a prefix of a larger one.

Held-out benchmark (:data:`HELDOUT_SUITE`): ``corridor_3m_test``, ``corridor_2m_test``, ``heldout``
(:data:`HELDOUT_MIX` of the procedural families from the held-out seeds) and ``maze``. Config validation
refuses each of them as ``env.arena`` and as a family of ``env.mix``.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from darcjax.config import HELDOUT_SETS, MIX_FAMILIES, EnvConfig
from darcjax.env import layouts
from darcjax.env.layouts import Box, Layout, Obstacle

TRAIN, HELDOUT, VALIDATION = 0, 1, 2
"""Purpose words of the generator seeds (the first spawn-key entry)."""
HELDOUT_ENTROPY = 0x5EED_4E1D
"""Entropy of every held-out seed (training seeds take ``env.layout_seed``; the purpose word keeps them apart
whatever its value)."""
VALIDATION_ENTROPY = 0x5EED_7A11
"""Entropy of every validation seed (the purpose word keeps them apart from the other two)."""
HELDOUT_MIX = (("corridor", 0.5), ("rooms", 0.5))
"""The procedural held-out set's families and weights."""
HELDOUT_SUITE: dict[str, dict[str, int]] = {
    "corridor_3m_test": {},
    "corridor_2m_test": {},
    "heldout": {},
    "maze": {"max_steps": 2500},
}
"""The held-out sets and the least env settings each needs (a lower ``max_steps`` is raised to it): the
maze's grid paths reach 40 m, and 1000 steps at 0.26 m/s cover 26 m."""


@dataclass(frozen=True)
class Family:
    """One way to draw layouts: ``draw(rng, env_config) -> Layout`` (the bank validates it and draws
    again if it cannot be used); ``key`` is its spawn-key word (fixed: it names its seeds); ``shapes``
    is the catalogue (shape, largest count) its layouts' obstacles come from."""

    name: str
    key: int
    draw: Callable[[np.random.Generator, EnvConfig], Layout]
    shapes: tuple[tuple[Obstacle, int], ...]


def canonical(shape: tuple[str, float, float]) -> tuple[str, float, float]:
    """A shape key that a box rotated by 90 degrees shares: boxes as (long half side, short half side)."""
    kind, a, b = shape
    return (kind, max(a, b), min(a, b)) if kind == "box" else shape


def _catalogue(obstacles: tuple[Obstacle, ...]) -> tuple[tuple[Obstacle, int], ...]:
    """Each distinct (canonical) shape of ``obstacles`` with its count, boxes as their long side along x."""
    counts = Counter(canonical(o.shape) for o in obstacles)
    out = []
    for (kind, a, b), n in counts.items():
        out.append((Box(0.0, 0.0, a, b) if kind == "box" else layouts.Disc(0.0, 0.0, a), n))
    return tuple(out)


def _jittered(name: str) -> Callable[[np.random.Generator, EnvConfig], Layout]:
    def draw(rng: np.random.Generator, cfg: EnvConfig) -> Layout:
        return layouts.jitter(layouts.arena(name), rng, cfg.mix_jitter)

    return draw


def _rooms_shapes() -> tuple[tuple[Obstacle, int], ...]:
    # random_layout places at most two partitions of 5 segments: 10 of the catalogue's 12 slots.
    seg, *rest = layouts.RANDOM_SHAPES
    return ((seg[0], 10), *rest)


FAMILIES: dict[str, Family] = {
    "corridor": Family(
        "corridor",
        1,
        lambda rng, cfg: layouts.corridor_layout(rng, cfg.goal_clearance),
        layouts.CORRIDOR_SHAPES,
    ),
    "rooms": Family(
        "rooms",
        2,
        lambda rng, cfg: replace(layouts.random_layout(rng, cfg.goal_clearance), name="rooms"),
        _rooms_shapes(),
    ),
    "corridor_3m": Family(
        "corridor_3m", 3, _jittered("corridor_3m"), _catalogue(layouts.corridor_3m().obstacles)
    ),
    "corridor_2m": Family(
        "corridor_2m", 4, _jittered("corridor_2m"), _catalogue(layouts.corridor_2m().obstacles)
    ),
}
assert tuple(FAMILIES) == MIX_FAMILIES
assert set(HELDOUT_SUITE) == set(HELDOUT_SETS)


def rng_for(purpose: int, entropy: int, family: Family, index: int) -> np.random.Generator:
    """The generator of layout ``index`` of ``family`` for ``purpose`` (TRAIN, HELDOUT or VALIDATION)."""
    return np.random.default_rng(np.random.SeedSequence(entropy, spawn_key=(purpose, family.key, index)))


def assign(weights: dict[str, float], n: int) -> list[tuple[str, int]]:
    """(family, index within the family) of each of ``n`` bank variants: families interleaved so that every
    prefix holds each family's share of its length (largest remainder, ties to the first family), and the
    indices count up per family. Families of weight 0 get none."""
    names = [f for f, w in weights.items() if w > 0]
    total = sum(weights[f] for f in names)
    share = {f: weights[f] / total for f in names}
    count = dict.fromkeys(names, 0)
    out = []
    for j in range(n):
        f = max(names, key=lambda f: (share[f] * (j + 1) - count[f], -names.index(f)))
        out.append((f, count[f]))
        count[f] += 1
    return out


def bank_plan(cfg: EnvConfig) -> tuple[int, int, list[tuple[str, int]]]:
    """(purpose, entropy, assignment) of a procedural bank: ``mix`` from ``env.mix`` and
    ``env.mix_layouts`` with the training seeds, ``heldout`` from :data:`HELDOUT_MIX` and
    ``env.heldout_layouts`` with the held-out seeds, ``validation`` from :data:`HELDOUT_MIX` and
    ``env.validation_layouts`` with the validation seeds."""
    if cfg.arena == "heldout":
        return HELDOUT, HELDOUT_ENTROPY, assign(dict(HELDOUT_MIX), cfg.heldout_layouts)
    if cfg.arena == "validation":
        return VALIDATION, VALIDATION_ENTROPY, assign(dict(HELDOUT_MIX), cfg.validation_layouts)
    if cfg.arena == "mix":
        return TRAIN, cfg.layout_seed, assign(cfg.mix_weights(), cfg.mix_layouts)
    raise ValueError(f"arena {cfg.arena!r} has no procedural bank")


def slot_catalogue(names: list[str]) -> tuple[tuple[Obstacle, int], ...]:
    """The union of the families' catalogues: each canonical shape with the largest count any of them
    uses, in family order."""
    best: dict[tuple[str, float, float], tuple[Obstacle, int]] = {}
    for name in names:
        for shape, count in FAMILIES[name].shapes:
            key = canonical(shape.shape)
            if key not in best or best[key][1] < count:
                best[key] = (best.get(key, (shape, 0))[0], count)
    return tuple(best.values())


def bound_half_length(bounds: list[tuple[float, float, float, float]], thickness: float) -> float:
    """Half length (m) of the wall slots that enclose any of ``bounds``: the largest half side plus two
    wall thicknesses, so a wall spans its side and both corners."""
    half = max(max(x1 - x0, y1 - y0) / 2 for x0, x1, y0, y1 in bounds)
    return half + 2 * thickness


def boundary_slots(layout: Layout, half_length: float) -> tuple[Box, ...]:
    """The layout's four enclosing walls as equal long boxes (half extents ``wall_thickness / 2`` x
    ``half_length``), each centred on its side's outer strip: inside the bounds they are as near as the
    layout's own walls, so beams, clearance and grids see the same rectangle."""
    x0, x1, y0, y1 = layout.bounds
    t = layout.wall_thickness
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    wall = Box(0.0, 0.0, t / 2, half_length)
    return (
        replace(wall, x=x0 - t / 2, y=cy),
        replace(wall, x=x1 + t / 2, y=cy),
        replace(wall, x=cx, y=y0 - t / 2, yaw=math.pi / 2),
        replace(wall, x=cx, y=y1 + t / 2, yaw=math.pi / 2),
    )


def canvas(variants: list[Layout], name: str) -> Layout:
    """The empty layout that encloses every variant: the model's bounds (and the planner's grid)."""
    b = np.array([v.bounds for v in variants])
    bounds = (float(b[:, 0].min()), float(b[:, 1].max()), float(b[:, 2].min()), float(b[:, 3].max()))
    return Layout(name=name, bounds=bounds, jitter_obstacles=False)


__all__ = [
    "FAMILIES",
    "HELDOUT",
    "HELDOUT_ENTROPY",
    "HELDOUT_MIX",
    "HELDOUT_SUITE",
    "TRAIN",
    "VALIDATION",
    "VALIDATION_ENTROPY",
    "Family",
    "assign",
    "bank_plan",
    "boundary_slots",
    "canvas",
    "rng_for",
    "slot_catalogue",
]
