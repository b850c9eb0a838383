"""Declarative arenas: a rectangle enclosed by walls, static interior walls, movable obstacles, a start and
goal regions. Only boxes and discs (vertical capsules in the physics): mjx.ray cannot see cylinders.

A :class:`Layout` is plain frozen data; :func:`arena` returns the named ones. ``random`` is a generator:
:func:`random_layout` draws one procedural layout (rooms with doors, crates, pillars) whose obstacles come
from a fixed catalogue of shapes, so every random layout fits the same physics model (one mocap body per
catalogue slot; unused slots are parked far outside the arena). :func:`corridor_layout` draws procedural
corridors (width, length, obstacle count, shapes, sizes and places) from :data:`CORRIDOR_SHAPES`; the layout
families of the ``mix`` arena are in :mod:`darcjax.env.families`.

Geometry helpers (:func:`box_sdf`, :func:`disc_sdf`) are written against an array namespace ``xp`` so the
same formula serves NumPy (grid rasterisation at build time) and jax.numpy (clearance inside ``step``).
Units: metres, radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np


class LayoutError(ValueError):
    """A layout that cannot be used; the message names the layout and the problem."""


@dataclass(frozen=True)
class Box:
    """Rectangle centred at (x, y) with half extents (hx, hy), rotated by yaw (rad)."""

    x: float
    y: float
    hx: float
    hy: float
    yaw: float = 0.0

    @property
    def shape(self) -> tuple[str, float, float]:
        return ("box", self.hx, self.hy)

    def extent(self) -> tuple[float, float]:
        """Half extents of the axis-aligned bounding box."""
        c, s = abs(math.cos(self.yaw)), abs(math.sin(self.yaw))
        return (c * self.hx + s * self.hy, s * self.hx + c * self.hy)


@dataclass(frozen=True)
class Disc:
    """Disc of ``radius`` centred at (x, y); a vertical capsule in the physics."""

    x: float
    y: float
    radius: float
    yaw: float = 0.0
    """Unused by the geometry; kept so every obstacle has a pose (x, y, yaw)."""

    @property
    def shape(self) -> tuple[str, float, float]:
        return ("disc", self.radius, self.radius)

    def extent(self) -> tuple[float, float]:
        return (self.radius, self.radius)


Obstacle = Box | Disc


@dataclass(frozen=True)
class Layout:
    """One arena. ``bounds`` = (xmin, xmax, ymin, ymax) of the free interior; walls of
    ``wall_thickness`` enclose it. ``walls`` never move; ``obstacles`` may be jittered per episode."""

    name: str
    bounds: tuple[float, float, float, float]
    walls: tuple[Box, ...] = ()
    obstacles: tuple[Obstacle, ...] = ()
    start: tuple[float, float] = (0.0, 0.0)
    start_yaw: tuple[float, float] = (-math.pi, math.pi)
    """Range (rad) the start heading is drawn from."""
    goal_regions: tuple[tuple[float, float, float, float], ...] = ()
    """Rectangles (xmin, xmax, ymin, ymax) goals are drawn in; empty means anywhere."""
    goal_distance: tuple[float, float] = (0.0, math.inf)
    """Range of the straight-line start-goal distance (m)."""
    jitter_obstacles: bool = True
    """Whether ``env.obstacle_jitter`` moves this layout's obstacles."""
    wall_thickness: float = 0.2
    height: float = 0.5
    """Obstacle height in metres (the lidar plane is well below it)."""
    meta: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)

    def boundary(self) -> tuple[Box, ...]:
        """The four enclosing walls as boxes outside ``bounds``."""
        x0, x1, y0, y1 = self.bounds
        t = self.wall_thickness
        cx, cy, hx, hy = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2
        return (
            Box(cx, y0 - t / 2, hx + t, t / 2),
            Box(cx, y1 + t / 2, hx + t, t / 2),
            Box(x0 - t / 2, cy, t / 2, hy + t),
            Box(x1 + t / 2, cy, t / 2, hy + t),
        )

    def static_boxes(self) -> tuple[Box, ...]:
        """Boundary plus interior walls."""
        return self.boundary() + tuple(self.walls)

    def with_obstacles(self, obstacles: tuple[Obstacle, ...]) -> Layout:
        return replace(self, obstacles=tuple(obstacles))


# --- geometry (xp = numpy or jax.numpy) ---------------------------------------------------------------


def box_sdf(xp: Any, px: Any, py: Any, x: Any, y: Any, hx: Any, hy: Any, yaw: Any) -> Any:
    """Signed distance (m) from points (px, py) to a rotated box; negative inside. Broadcasts."""
    c, s = xp.cos(yaw), xp.sin(yaw)
    dx, dy = px - x, py - y
    ax = xp.abs(c * dx + s * dy) - hx
    ay = xp.abs(-s * dx + c * dy) - hy
    outside = xp.sqrt(xp.maximum(ax, 0.0) ** 2 + xp.maximum(ay, 0.0) ** 2)
    return outside + xp.minimum(xp.maximum(ax, ay), 0.0)


def disc_sdf(xp: Any, px: Any, py: Any, x: Any, y: Any, r: Any) -> Any:
    """Signed distance (m) from points (px, py) to a disc; negative inside. Broadcasts."""
    return xp.sqrt((px - x) ** 2 + (py - y) ** 2) - r


def obstacle_sdf(xp: Any, px: Any, py: Any, ob: Obstacle) -> Any:
    if isinstance(ob, Box):
        return box_sdf(xp, px, py, ob.x, ob.y, ob.hx, ob.hy, ob.yaw)
    return disc_sdf(xp, px, py, ob.x, ob.y, ob.radius)


def layout_sdf(layout: Layout, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """NumPy signed clearance from points to the nearest wall or obstacle surface (m)."""
    d = np.full(np.broadcast(px, py).shape, np.inf)
    for ob in layout.static_boxes() + tuple(layout.obstacles):
        d = np.minimum(d, obstacle_sdf(np, px, py, ob))
    return d


# --- validation ---------------------------------------------------------------------------------------


def validate(layout: Layout, clearance: float) -> None:
    """Raise :class:`LayoutError` if an obstacle leaves the bounds or the start is within ``clearance``
    (m) of a surface. Goal reachability is checked on the grid when the bank is built."""
    x0, x1, y0, y1 = layout.bounds
    if not (x0 < x1 and y0 < y1):
        raise LayoutError(f"layout {layout.name!r}: empty bounds {layout.bounds}")
    for kind, items in (("obstacle", layout.obstacles), ("wall", layout.walls)):
        for i, ob in enumerate(items):
            ex, ey = ob.extent()
            if (
                ob.x - ex < x0 - 1e-6
                or ob.x + ex > x1 + 1e-6
                or ob.y - ey < y0 - 1e-6
                or ob.y + ey > y1 + 1e-6
            ):
                raise LayoutError(
                    f"layout {layout.name!r}: {kind} {i} {ob} lies outside the bounds {layout.bounds}"
                )
    sx, sy = layout.start
    if not (x0 < sx < x1 and y0 < sy < y1):
        raise LayoutError(
            f"layout {layout.name!r}: start {layout.start} is outside the bounds {layout.bounds}"
        )
    d = float(layout_sdf(layout, np.array(sx), np.array(sy)))
    if d < clearance:
        what = "inside an obstacle" if d < 0 else f"only {d:.3f} m from an obstacle"
        raise LayoutError(
            f"layout {layout.name!r}: start {layout.start} is {what}; it needs a clearance of {clearance} m"
        )


# --- named arenas -------------------------------------------------------------------------------------


def _corridor(name: str, width: float, obstacles: tuple[Obstacle, ...], goal_margin: float) -> Layout:
    half_l, half_w = 13.0, width / 2
    ends = (
        (9.0, half_l - 0.5, -half_w + goal_margin, half_w - goal_margin),
        (-half_l + 0.5, -9.0, -half_w + goal_margin, half_w - goal_margin),
    )
    return Layout(
        name=name,
        bounds=(-half_l, half_l, -half_w, half_w),
        obstacles=obstacles,
        goal_regions=ends,
        goal_distance=(9.0, 13.0),
    )


def corridor_3m() -> Layout:
    """3 m x 26 m corridor, 8 obstacles, goals 9-13 m away near either end."""
    obs = (
        Disc(2.5, 0.55, 0.25),
        Box(4.6, -0.75, 0.3, 0.3, 0.4),
        Disc(7.0, 0.35, 0.2),
        Box(10.2, -0.45, 0.25, 0.4),
        Disc(-2.6, -0.6, 0.25),
        Box(-4.8, 0.7, 0.3, 0.3, -0.3),
        Disc(-7.2, -0.3, 0.2),
        Box(-10.4, 0.5, 0.4, 0.25),
    )
    return _corridor("corridor_3m", 3.0, obs, 0.4)


def corridor_3m_test() -> Layout:
    """Held-out 3 m corridor: same size, obstacles elsewhere."""
    obs = (
        Box(2.0, -0.6, 0.3, 0.3),
        Disc(4.0, 0.6, 0.25),
        Box(6.3, -0.2, 0.2, 0.45, 0.6),
        Disc(8.6, 0.65, 0.2),
        Disc(-1.9, 0.65, 0.2),
        Box(-3.9, -0.5, 0.35, 0.3),
        Disc(-6.1, 0.3, 0.25),
        Box(-8.7, -0.6, 0.3, 0.3, 0.8),
        Disc(11.0, -0.3, 0.2),
        Disc(-11.2, 0.4, 0.2),
    )
    return _corridor("corridor_3m_test", 3.0, obs, 0.4)


def _alternating(xs: tuple[float, ...], y: float, size: float, first_sign: float) -> tuple[Obstacle, ...]:
    obs: list[Obstacle] = []
    for i, x in enumerate(xs):
        sign = first_sign if i % 2 == 0 else -first_sign
        obs.append(Box(x, sign * y, size, size, 0.3 * i) if i % 3 == 1 else Disc(x, sign * y, size))
    return tuple(obs)


def corridor_2m() -> Layout:
    """2 m x 26 m corridor, 12 obstacles on alternating sides (free gaps >= 1.15 m)."""
    xs = (1.8, 3.6, 5.4, 7.2, 9.0, 11.0)
    obs = _alternating(xs, 0.5, 0.17, 1.0) + _alternating(tuple(-x for x in xs), 0.5, 0.17, -1.0)
    return _corridor("corridor_2m", 2.0, obs, 0.4)


def corridor_2m_test() -> Layout:
    """Held-out 2 m corridor: same width, obstacles elsewhere."""
    xs = (2.4, 4.3, 6.1, 8.1, 10.2, 12.0)
    obs = _alternating(xs, 0.5, 0.17, -1.0) + _alternating(tuple(-x for x in xs), 0.45, 0.17, 1.0)
    return _corridor("corridor_2m_test", 2.0, obs, 0.4)


def open_room() -> Layout:
    """Empty 20 m x 20 m room; goals 3-9 m from the start in any direction."""
    return Layout(name="open", bounds=(-10.0, 10.0, -10.0, 10.0), goal_distance=(3.0, 9.0))


def maze(cells: int = 5, size: float = 24.0, seed: int = 3) -> Layout:
    """~24 m x 24 m perfect maze of ``cells`` x ``cells`` rooms (a fixed depth-first spanning tree, plus
    two extra openings so there are loops); start at the centre room, goals in the corner rooms.
    Collinear wall pieces are merged into long boxes to keep the model small."""
    rng = np.random.RandomState(seed)
    cell = size / cells
    half = size / 2
    # open[(a, b)] for neighbouring rooms a, b.
    opened: set[tuple[tuple[int, int], tuple[int, int]]] = set()
    seen = {(cells // 2, cells // 2)}
    stack = [(cells // 2, cells // 2)]
    while stack:
        cx, cy = stack[-1]
        nbrs = [
            (cx + dx, cy + dy)
            for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1))
            if 0 <= cx + dx < cells and 0 <= cy + dy < cells and (cx + dx, cy + dy) not in seen
        ]
        if not nbrs:
            stack.pop()
            continue
        nxt = nbrs[rng.randint(len(nbrs))]
        opened.add(tuple(sorted(((cx, cy), nxt))))
        seen.add(nxt)
        stack.append(nxt)
    opened |= {((1, 0), (1, 1)), ((3, 3), (4, 3))}
    t = 0.2
    walls: list[Box] = []
    # Vertical walls between room (i, j) and (i + 1, j) at x = -half + (i + 1) * cell, merged along y.
    for i in range(cells - 1):
        x = -half + (i + 1) * cell
        run: list[int] = []
        for j in range(cells + 1):
            closed = j < cells and tuple(sorted(((i, j), (i + 1, j)))) not in opened
            if closed:
                run.append(j)
            elif run:
                y0, y1 = -half + run[0] * cell, -half + (run[-1] + 1) * cell
                walls.append(Box(x, (y0 + y1) / 2, t / 2, (y1 - y0) / 2))
                run = []
    for j in range(cells - 1):
        y = -half + (j + 1) * cell
        run = []
        for i in range(cells + 1):
            closed = i < cells and tuple(sorted(((i, j), (i, j + 1)))) not in opened
            if closed:
                run.append(i)
            elif run:
                x0, x1 = -half + run[0] * cell, -half + (run[-1] + 1) * cell
                walls.append(Box((x0 + x1) / 2, y, (x1 - x0) / 2, t / 2))
                run = []
    # Walls that touch the boundary would stick through it by t/2; trim them to the bounds.
    trimmed = []
    for w in walls:
        x0, x1 = max(w.x - w.hx, -half), min(w.x + w.hx, half)
        y0, y1 = max(w.y - w.hy, -half), min(w.y + w.hy, half)
        trimmed.append(Box((x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2))
    # Goals in the four corner rooms.
    lo, hi = (-half, -half + cell), (half - cell, half)
    regions = tuple((*xs, *ys) for xs in (lo, hi) for ys in (lo, hi))
    return Layout(
        name="maze",
        bounds=(-half, half, -half, half),
        walls=tuple(trimmed),
        goal_regions=regions,
        jitter_obstacles=False,
    )


# The catalogue of shapes a random layout's obstacles come from; each entry is (shape, slot count).
RANDOM_SHAPES: tuple[tuple[Obstacle, int], ...] = (
    (Box(0.0, 0.0, 1.0, 0.075), 12),  # wall segment, 2 m long
    (Box(0.0, 0.0, 0.25, 0.25), 6),  # crate
    (Disc(0.0, 0.0, 0.2), 6),  # pillar
)
RANDOM_HALF_SIZE = 6.0


def random_layout(rng: np.random.Generator, clearance: float) -> Layout:
    """One procedural 12 m x 12 m layout: up to two partition walls (built from 2 m segments) with a door
    each, plus crates and pillars at random poses. Obstacles keep ``clearance`` + 0.3 m from the start.
    Reachability of goals is checked by the caller (the bank), which draws again if none is reachable."""
    h = RANDOM_HALF_SIZE
    seg, crate, pillar = (s for s, _ in RANDOM_SHAPES)
    keep_out = clearance + 0.3
    obs: list[Obstacle] = []
    for axis in ("x", "y")[: rng.integers(1, 3)]:
        # Partition line at |offset| >= 1.2 m from the start; pieces of 2 m, one missing (a 2 m door).
        offset = rng.choice([-1, 1]) * rng.uniform(1.5, h - 1.5)
        door = rng.integers(0, 6)
        for k in range(6):
            if k == door:
                continue
            along = -h + 1.0 + 2.0 * k
            if axis == "x":
                obs.append(Box(offset, along, seg.hx, seg.hy, math.pi / 2))
            else:
                obs.append(Box(along, offset, seg.hx, seg.hy, 0.0))
    for shape, count in ((crate, int(rng.integers(2, 7))), (pillar, int(rng.integers(2, 7)))):
        placed = 0
        for _ in range(200):
            if placed == count:
                break
            x, y = rng.uniform(-h + 0.5, h - 0.5, size=2)
            if math.hypot(x, y) < keep_out + 0.4:
                continue
            yaw = float(rng.uniform(-math.pi, math.pi)) if isinstance(shape, Box) else 0.0
            obs.append(replace(shape, x=float(x), y=float(y), yaw=yaw))
            placed += 1
    return Layout(
        name="random",
        bounds=(-h, h, -h, h),
        obstacles=tuple(obs),
        goal_distance=(2.0, math.inf),
    )


# The catalogue of shapes a procedural corridor's obstacles come from; each entry is (shape, slot count).
# Sizes overlap the named corridors' and the rooms' shapes so that a mix of families needs few slots.
CORRIDOR_SHAPES: tuple[tuple[Obstacle, int], ...] = (
    (Disc(0.0, 0.0, 0.17), 4),
    (Disc(0.0, 0.0, 0.2), 4),
    (Disc(0.0, 0.0, 0.25), 3),
    (Box(0.0, 0.0, 0.17, 0.17), 3),
    (Box(0.0, 0.0, 0.25, 0.25), 3),  # the rooms' crate
    (Box(0.0, 0.0, 0.3, 0.3), 3),
    (Box(0.0, 0.0, 0.4, 0.25), 3),
    (Box(0.0, 0.0, 1.0, 0.075), 2),  # the rooms' 2 m wall segment: a shelf along a wall or a baffle across
)


@dataclass(frozen=True)
class CorridorFamily:
    """Ranges of the procedural corridors (:func:`corridor_layout`): metres, obstacles per metre."""

    width: tuple[float, float] = (1.8, 3.5)
    length: tuple[float, float] = (14.0, 28.0)
    density: tuple[float, float] = (0.15, 0.55)
    """Obstacles per metre of corridor (capped by the catalogue)."""
    start_margin: float = 1.0
    """Smallest distance of the start from the corridor's ends (m); it is drawn anywhere else along it."""
    side_gap: float = 0.15
    """Largest gap (m) between a wall and an obstacle placed against it."""
    baffle_gap: float = 1.0
    """A 2 m segment is placed across a corridor only if this much width (m) stays free beside it."""
    passage: float = 0.2
    """Free width (m) beyond twice the clearance that every cross-section keeps (bounding boxes)."""
    goal_distance: tuple[float, float] = (2.0, 16.0)
    """Straight-line start-goal distance (m): 16 m is about 600 steps at 0.26 m/s, inside the 1000-step
    episode with detours."""


CORRIDOR = CorridorFamily()


def _free_gap(intervals: list[tuple[float, float]], lo: float, hi: float) -> float:
    """Widest sub-interval of [lo, hi] not covered by ``intervals``."""
    best, cur = 0.0, lo
    for a, b in sorted(intervals):
        best = max(best, a - cur)
        cur = max(cur, b)
    return max(best, hi - cur)


def corridor_layout(rng: np.random.Generator, clearance: float, family: CorridorFamily = CORRIDOR) -> Layout:
    """One procedural corridor: width and length drawn from ``family``, obstacles from
    :data:`CORRIDOR_SHAPES` (discs and boxes of several sizes, boxes at any yaw, wall segments along a wall
    or across a wide corridor) against either wall or anywhere across, the start anywhere along it (at
    least ``start_margin`` from the ends), goals anywhere reachable ``goal_distance`` away.

    Obstacles keep ``clearance`` + 0.3 m from the start, and every cross-section keeps a free width of
    2 * ``clearance`` + ``passage`` between the obstacles' bounding boxes, so the two ends stay connected.
    Reachability of goals is checked by the caller (the bank) on its grid."""
    width = float(rng.uniform(*family.width))
    length = float(rng.uniform(*family.length))
    hx, hy = length / 2, width / 2
    sx = float(rng.uniform(-hx + family.start_margin, hx - family.start_margin))
    sy = float(rng.uniform(-hy + clearance + 0.05, hy - clearance - 0.05))
    keep_out = clearance + 0.3
    need = 2 * clearance + family.passage
    left = {i: count for i, (_, count) in enumerate(CORRIDOR_SHAPES)}
    target = min(int(round(length * rng.uniform(*family.density))), sum(left.values()))
    obs: list[Obstacle] = []
    for _ in range(8 * target):
        if len(obs) == target:
            break
        kinds = [i for i, c in left.items() if c > 0]
        shape = CORRIDOR_SHAPES[kinds[int(rng.integers(len(kinds)))]][0]
        place = ("wall", "wall", "across")[int(rng.integers(3))]
        side = float(rng.choice([-1.0, 1.0]))
        if isinstance(shape, Disc):
            yaw = 0.0
        elif shape.hx > 0.5:  # wall segment: along the wall, or a baffle across from one wall
            across = width - 2 * shape.hx >= family.baffle_gap and rng.uniform() < 0.5
            yaw, place = (math.pi / 2, "baffle") if across else (0.0, "wall")
        else:
            yaw = float(rng.uniform(-math.pi, math.pi))
        ob = replace(shape, x=0.0, y=0.0, yaw=yaw)
        ex, ey = ob.extent()
        if 2 * ey > width - need:
            continue
        x = float(rng.uniform(-hx + ex, hx - ex))
        if place == "wall":
            y = side * (hy - ey - float(rng.uniform(0.0, family.side_gap)))
        elif place == "baffle":
            y = side * (hy - ey)
        else:
            y = float(rng.uniform(-hy + ey, hy - ey))
        if math.hypot(x - sx, y - sy) < keep_out + max(ex, ey):
            continue
        # The cross-sections this obstacle spans (with a robot's clearance either side) keep a passage.
        near = [
            (o.y - o.extent()[1], o.y + o.extent()[1])
            for o in obs
            if abs(o.x - x) < ex + o.extent()[0] + 2 * clearance
        ]
        if _free_gap([*near, (y - ey, y + ey)], -hy, hy) < need:
            continue
        obs.append(replace(ob, x=x, y=y))
        left[next(i for i, (s, _) in enumerate(CORRIDOR_SHAPES) if s.shape == shape.shape)] -= 1
    return Layout(
        name="corridor",
        bounds=(-hx, hx, -hy, hy),
        obstacles=tuple(obs),
        start=(sx, sy),
        goal_distance=family.goal_distance,
    )


def jitter(layout: Layout, rng: np.random.Generator, amount: float) -> Layout:
    """Move each obstacle by a uniform offset in [-amount, amount]^2 (m), clamped inside the bounds."""
    if amount <= 0 or not layout.jitter_obstacles:
        return layout
    x0, x1, y0, y1 = layout.bounds
    out = []
    for ob in layout.obstacles:
        ex, ey = ob.extent()
        dx, dy = rng.uniform(-amount, amount, size=2)
        out.append(
            replace(
                ob,
                x=float(np.clip(ob.x + dx, x0 + ex, x1 - ex)),
                y=float(np.clip(ob.y + dy, y0 + ey, y1 - ey)),
            )
        )
    return layout.with_obstacles(tuple(out))


ARENAS = {
    "open": open_room,
    "corridor_3m": corridor_3m,
    "corridor_2m": corridor_2m,
    "corridor_3m_test": corridor_3m_test,
    "corridor_2m_test": corridor_2m_test,
    "maze": maze,
}
"""Named fixed arenas -> factory; ``random`` is :func:`random_layout` (a bank, built by the env)."""


def arena(name: str) -> Layout:
    """The fixed layout called ``name`` (for ``random``: an empty room of the random arena's size)."""
    if name == "random":
        h = RANDOM_HALF_SIZE
        return Layout(name="random", bounds=(-h, h, -h, h), goal_distance=(2.0, math.inf))
    if name in ("mix", "heldout", "validation"):
        raise LayoutError(
            f"arena {name!r} is a bank of procedural layouts, not one layout: darcjax.env.make({name!r}) builds "
            "it (its layouts are env.variants)"
        )
    if name not in ARENAS:
        raise LayoutError(f"unknown arena {name!r}; allowed: {', '.join([*ARENAS, 'random'])}")
    return ARENAS[name]()


# --- plain data (bank cache files) ----------------------------------------------------------------------


def obstacle_to_dict(ob: Obstacle) -> dict[str, Any]:
    if isinstance(ob, Box):
        return {"box": [ob.x, ob.y, ob.hx, ob.hy, ob.yaw]}
    return {"disc": [ob.x, ob.y, ob.radius, ob.yaw]}


def obstacle_from_dict(d: dict[str, Any]) -> Obstacle:
    if "box" in d:
        return Box(*(float(v) for v in d["box"]))
    return Disc(*(float(v) for v in d["disc"]))


def layout_to_dict(layout: Layout) -> dict[str, Any]:
    """A JSON-ready dict of ``layout`` (floats exact through ``json``; ``meta`` is left out)."""
    return {
        "name": layout.name,
        "bounds": list(layout.bounds),
        "walls": [obstacle_to_dict(w) for w in layout.walls],
        "obstacles": [obstacle_to_dict(o) for o in layout.obstacles],
        "start": list(layout.start),
        "start_yaw": list(layout.start_yaw),
        "goal_regions": [list(r) for r in layout.goal_regions],
        "goal_distance": list(layout.goal_distance),
        "jitter_obstacles": layout.jitter_obstacles,
        "wall_thickness": layout.wall_thickness,
        "height": layout.height,
    }


def layout_from_dict(d: dict[str, Any]) -> Layout:
    """Inverse of :func:`layout_to_dict`."""
    pair = lambda v: (float(v[0]), float(v[1]))  # noqa: E731
    return Layout(
        name=str(d["name"]),
        bounds=tuple(float(v) for v in d["bounds"]),
        walls=tuple(obstacle_from_dict(w) for w in d["walls"]),
        obstacles=tuple(obstacle_from_dict(o) for o in d["obstacles"]),
        start=pair(d["start"]),
        start_yaw=pair(d["start_yaw"]),
        goal_regions=tuple(tuple(float(v) for v in r) for r in d["goal_regions"]),
        goal_distance=pair(d["goal_distance"]),
        jitter_obstacles=bool(d["jitter_obstacles"]),
        wall_thickness=float(d["wall_thickness"]),
        height=float(d["height"]),
    )
