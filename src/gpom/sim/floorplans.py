"""Seeded random floor plans: rooms off a corridor, doors, clutter (for exploration).

:func:`floor_plan` builds a :class:`~gpom.sim.worlds.World` from rectangles (and discs) by the
world's cell-centre rule:

1. the outer walls round ``size``;
2. a corridor of width ``corridor`` across the middle (along the longer side), walled on both sides;
3. each side split into rooms by binary space partition: a part whose longer side exceeds
   ``room_max`` is always split (and a part that can still be split, with probability
   ``split_probability``), across its longer side, at least ``room_min`` from either end; each
   split is a wall of thickness ``wall``;
4. doors (gaps of width ``door``) where they connect everything: one in each partition wall (which
   joins the two halves of its part), in a stretch of wall between the walls that meet it, and one
   into the corridor from every room along it;
5. clutter in the rooms: boxes and pillars, each at least ``clearance`` from every wall and other
   clutter, so a robot narrower than ``clearance`` (and ``door``) reaches every room.

``features`` hold ``rooms``, ``doors``, ``clutter`` (bounding boxes ``[K, 4]``) and the
``corridor`` ``[1, 4]``; ``regions`` the ``corridor`` and a 0.5 m square ``start`` centred where a
robot starts (the corridor's middle).

The world's semantic truth (``labels``, :data:`FLOORPLAN_CLASSES`): walls; door frames, the wall's
ends either side of each door (the last :data:`DOOR_FRAME` metres of wall; doors are open gaps,
no leaf); furniture (the clutter's boxes); pillars.
"""

from __future__ import annotations

import logging

import numpy as np

from gpom.errors import InputError
from gpom.sim.worlds import Rect, World

__all__ = ["DOOR_FRAME", "FLOORPLAN_CLASSES", "FLOORPLAN_CONFUSION", "floor_plan"]

logger = logging.getLogger(__name__)

_EPS = 1e-9

#: The classes of a floor plan (:attr:`~gpom.sim.worlds.World.labels`).
FLOORPLAN_CLASSES: dict[int, str] = {1: "wall", 2: "door frame", 3: "furniture", 4: "pillar"}
#: Which floor-plan classes a segmentation network mistakes for which (weights of the wrong label,
#: :func:`gpom.sim.labels.noisy_labels`): a wall for a door frame most, a door frame for a wall.
FLOORPLAN_CONFUSION: dict[int, dict[int, float]] = {
    1: {2: 0.6, 4: 0.25, 3: 0.15},
    2: {1: 0.8, 3: 0.2},
    3: {4: 0.5, 1: 0.5},
    4: {1: 0.5, 3: 0.5},
}
#: How far along a wall from a door's edge its cells are door frame [m].
DOOR_FRAME = 0.1


def _partition(
    rect: Rect,
    rng: np.random.Generator,
    room_min: float,
    room_max: float,
    wall: float,
    split_probability: float,
    rooms: list[Rect],
    walls: list[tuple[Rect, str]],
) -> None:
    """Binary space partition of ``rect`` into rooms; walls as ``(rect, "v" | "h")``."""
    x0, y0, x1, y1 = rect
    w, h = x1 - x0, y1 - y0
    can_x = w >= 2 * room_min + wall
    can_y = h >= 2 * room_min + wall
    must = max(w, h) > room_max
    if not (can_x or can_y) or not (must or rng.random() < split_probability):
        rooms.append(rect)
        return
    vertical = can_x and (not can_y or w > h or (w == h and rng.random() < 0.5))
    if vertical:
        x = rng.uniform(x0 + room_min, x1 - room_min - wall)
        walls.append(((x, y0, x + wall, y1), "v"))
        parts = [(x0, y0, x, y1), (x + wall, y0, x1, y1)]
    else:
        y = rng.uniform(y0 + room_min, y1 - room_min - wall)
        walls.append(((x0, y, x1, y + wall), "h"))
        parts = [(x0, y0, x1, y), (x0, y + wall, x1, y1)]
    for part in parts:
        _partition(part, rng, room_min, room_max, wall, split_probability, rooms, walls)


def _stretches(rect: Rect, kind: str, walls: list[tuple[Rect, str]]) -> list[tuple[float, float]]:
    """The stretches of wall ``rect`` between the perpendicular walls meeting it, as intervals
    along it."""
    if kind == "v":
        lo, hi = rect[1], rect[3]
        cuts = [
            (r[1], r[3])
            for r, k in walls
            if k == "h"
            and (abs(r[2] - rect[0]) < _EPS or abs(r[0] - rect[2]) < _EPS)
            and r[1] >= lo - _EPS
            and r[3] <= hi + _EPS
        ]
    else:
        lo, hi = rect[0], rect[2]
        cuts = [
            (r[0], r[2])
            for r, k in walls
            if k == "v"
            and (abs(r[3] - rect[1]) < _EPS or abs(r[1] - rect[3]) < _EPS)
            and r[0] >= lo - _EPS
            and r[2] <= hi + _EPS
        ]
    out, at = [], lo
    for a, b in sorted(cuts):
        if a > at:
            out.append((at, a))
        at = max(at, b)
    if hi > at:
        out.append((at, hi))
    return out


def _door(rect: Rect, kind: str, a: float, b: float, width: float, rng) -> Rect | None:
    """A door of ``width`` in stretch ``[a, b]`` of wall ``rect``, clear of its ends."""
    margin = 0.5 * width
    if b - a < width + 2 * margin:
        if b - a < width + 0.2:
            return None
        margin = 0.5 * (b - a - width)
    c = rng.uniform(a + margin + 0.5 * width, b - margin - 0.5 * width)
    if kind == "v":
        return (rect[0], c - 0.5 * width, rect[2], c + 0.5 * width)
    return (c - 0.5 * width, rect[1], c + 0.5 * width, rect[3])


def floor_plan(
    seed: int = 0,
    size: tuple[float, float] = (30.0, 20.0),
    resolution: float = 0.05,
    *,
    wall: float = 0.2,
    corridor: float = 2.0,
    door: float = 1.0,
    room_min: float = 3.0,
    room_max: float = 10.0,
    split_probability: float = 0.3,
    clutter: int = 3,
    clearance: float = 0.8,
) -> World:
    """A random floor plan: rooms either side of a corridor, doors, clutter (module docstring).

    Parameters
    ----------
    seed : seeds everything; the same seed gives the same world.
    size : ``(width, height)`` [m], the outer walls included.
    resolution : cell size of the ground-truth raster [m].
    wall, corridor, door : wall thickness, corridor width and door width [m].
    room_min, room_max : a room's smallest side; a larger side is always split [m].
    split_probability : chance of splitting a part that need not be split.
    clutter : at most this many boxes or pillars per room (uniform 0..clutter).
    clearance : the least gap between clutter and walls or other clutter [m].

    Returns
    -------
    :class:`~gpom.sim.worlds.World` named ``floor_plan(seed=...)``.
    """
    width, height = (float(v) for v in size)
    inner = min(width, height) - 2 * wall - corridor - 2 * wall
    if not (np.isfinite([width, height]).all() and inner >= 2 * room_min):
        raise InputError(
            f"size: {size} leaves no room for a corridor of {corridor} m and rooms of "
            f"{room_min} m either side"
        )
    if not (0 < door < room_min and wall > 0 and corridor > door and clearance > 0):
        raise InputError("need 0 < door < room_min, wall > 0, corridor > door and clearance > 0")
    if room_max < 2 * room_min + wall:
        raise InputError(f"room_max: must be >= 2 room_min + wall ({2 * room_min + wall} m)")
    rng = np.random.default_rng(seed)
    world = World.empty(
        (0.0, 0.0, width, height),
        resolution,
        name=f"floor_plan(seed={seed})",
        classes=FLOORPLAN_CLASSES,
    )
    for r in (
        (0.0, 0.0, width, wall),
        (0.0, height - wall, width, height),
        (0.0, 0.0, wall, height),
        (width - wall, 0.0, width, height),
    ):
        world.fill_rectangle(*r, label=1)

    # the corridor across the middle, along the longer side
    along_x = width >= height
    span = height if along_x else width
    lo = wall + room_min + wall
    hi = span - wall - room_min - wall - corridor
    c0 = rng.uniform(lo + 0.4 * (hi - lo), lo + 0.6 * (hi - lo))
    if along_x:
        corr = (wall, c0, width - wall, c0 + corridor)
        side_walls = [((wall, c0 - wall, width - wall, c0), "h")]
        side_walls.append(((wall, c0 + corridor, width - wall, c0 + corridor + wall), "h"))
        sides = [
            (wall, wall, width - wall, c0 - wall),
            (wall, c0 + corridor + wall, width - wall, height - wall),
        ]
    else:
        corr = (c0, wall, c0 + corridor, height - wall)
        side_walls = [((c0 - wall, wall, c0, height - wall), "v")]
        side_walls.append(((c0 + corridor, wall, c0 + corridor + wall, height - wall), "v"))
        sides = [
            (wall, wall, c0 - wall, height - wall),
            (c0 + corridor + wall, wall, width - wall, height - wall),
        ]
    rooms: list[Rect] = []
    walls: list[tuple[Rect, str]] = []
    for side in sides:
        _partition(side, rng, room_min, room_max, wall, split_probability, rooms, walls)
    for r, _ in side_walls + walls:
        world.fill_rectangle(*r, label=1)

    doors: list[Rect] = []
    door_kinds: list[str] = []  # the kind of wall each door is in
    for r, kind in walls:  # one door per partition wall joins its two halves
        stretches = [s for s in _stretches(r, kind, walls) if s[1] - s[0] >= door + 0.2]
        if not stretches:
            raise InputError("floor_plan: a wall with no room for a door; raise room_min")
        a, b = stretches[int(rng.integers(len(stretches)))]
        doors.append(_door(r, kind, a, b, door, rng))
        door_kinds.append(kind)
    for r, kind in side_walls:  # a door into the corridor from every room along it
        for a, b in _stretches(r, kind, walls):
            d = _door(r, kind, a, b, door, rng)
            if d is not None:
                doors.append(d)
                door_kinds.append(kind)
    for d in doors:
        world.fill_rectangle(*d, value=False)
    for d, kind in zip(doors, door_kinds, strict=True):  # the wall's ends beside a door: its frame
        if kind == "v":
            jambs = [(d[0], d[1] - DOOR_FRAME, d[2], d[1]), (d[0], d[3], d[2], d[3] + DOOR_FRAME)]
        else:
            jambs = [(d[0] - DOOR_FRAME, d[1], d[0], d[3]), (d[2], d[1], d[2] + DOOR_FRAME, d[3])]
        for jamb in jambs:
            world.label_rectangle(*jamb, label=2)

    placed: list[Rect] = []
    for room in rooms:
        for _ in range(int(rng.integers(0, clutter + 1))):
            for _try in range(30):
                if rng.random() < 0.7:
                    w, h = rng.uniform(0.3, 1.2, size=2)
                    pillar = False
                else:
                    w = h = 2.0 * rng.uniform(0.15, 0.3)
                    pillar = True
                x_lo, x_hi = room[0] + clearance, room[2] - clearance - w
                y_lo, y_hi = room[1] + clearance, room[3] - clearance - h
                if x_hi <= x_lo or y_hi <= y_lo:
                    break
                x, y = rng.uniform(x_lo, x_hi), rng.uniform(y_lo, y_hi)
                rect = (x, y, x + w, y + h)
                grown = (x - clearance, y - clearance, x + w + clearance, y + h + clearance)
                if any(_overlap(grown, o) for o in placed):
                    continue
                if pillar:
                    world.fill_circle(x + 0.5 * w, y + 0.5 * h, 0.5 * w, label=4)
                else:
                    world.fill_rectangle(*rect, label=3)
                placed.append(rect)
                break

    cx, cy = 0.5 * (corr[0] + corr[2]), 0.5 * (corr[1] + corr[3])
    world.regions = {"corridor": corr, "start": (cx - 0.25, cy - 0.25, cx + 0.25, cy + 0.25)}
    world.features = {
        "rooms": np.array(rooms).reshape(-1, 4),
        "doors": np.array(doors).reshape(-1, 4),
        "clutter": np.array(placed).reshape(-1, 4),
        "corridor": np.array([corr]),
    }
    logger.debug(
        "floor_plan(seed=%d): %d rooms, %d doors, %d clutter",
        seed,
        len(rooms),
        len(doors),
        len(placed),
    )
    return world


def _overlap(a: Rect, b: Rect) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]
