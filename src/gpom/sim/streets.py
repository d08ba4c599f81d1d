"""Street scenes (the paper's Fig. 1): buildings, roads, side streets, parked cars and the path
of a vehicle that maps them, generated in code from a seed (deterministic, no files).

- :func:`street`: the Fig. 1 scene, about 140 m x 65 m: a ring of four roads the vehicle drives,
  solid buildings on both sides of them (each facing a driven road), side streets it passes but
  never enters (a through one and a dead end inside the ring, three leading off the map outside
  it) and cars parked along the kerbs. What stays hidden is what a street hides: the inside of
  buildings, the pavement behind parked cars and the depth of the side streets.
- :func:`town`: a 110 m x 110 m town block the vehicle crosses on one loop, leaving the southern
  streets and most building backs beyond its sensor's reach: a harder scene, where inference far
  from any data gives out.

See :class:`gpom.sim.worlds.World` for the raster and coordinate conventions. Both scenes label
what they build (``labels``, :data:`STREET_CLASSES`): buildings and parked vehicles, the only
solids the generators place (no poles, bins or trees).
"""

from __future__ import annotations

import logging

import numpy as np

from gpom.sim.worlds import Rect, World, overlaps

__all__ = ["STREET_CLASSES", "STREET_CONFUSION", "street", "town"]

logger = logging.getLogger(__name__)

#: The classes of :func:`street` and :func:`town` (:attr:`~gpom.sim.worlds.World.labels`).
STREET_CLASSES: dict[int, str] = {1: "building", 2: "vehicle"}
#: Which street classes a segmentation network mistakes for which (weights of the wrong label,
#: :func:`gpom.sim.labels.noisy_labels`): a building for a vehicle and back.
STREET_CONFUSION: dict[int, dict[int, float]] = {1: {2: 1.0}, 2: {1: 1.0}}


# ---------------------------------------------------------------------------- shared parts


def _split_lots(rect: Rect, rng: np.random.Generator, depth: int = 0) -> list[Rect]:
    """Recursively split a block into building lots separated by alleys (or party walls)."""
    x0, y0, x1, y1 = rect
    w, h = x1 - x0, y1 - y0
    longest = max(w, h)
    if depth >= 4 or longest < 12.0 or (depth >= 1 and longest < 24.0 and rng.random() < 0.3):
        return [rect]
    gap = 0.0 if rng.random() < 0.35 else rng.uniform(1.5, 3.5)
    frac = rng.uniform(0.35, 0.65)
    if w >= h:
        cut = x0 + frac * (w - gap)
        parts: list[Rect] = [(x0, y0, cut, y1), (cut + gap, y0, x1, y1)]
    else:
        cut = y0 + frac * (h - gap)
        parts = [(x0, y0, x1, cut), (x0, cut + gap, x1, y1)]
    return [lot for part in parts for lot in _split_lots(part, rng, depth + 1)]


def _building(lot: Rect, rng: np.random.Generator) -> list[Rect]:
    """One building on a lot: a rectangle set back a little, or an L-shape; [] for an empty lot."""
    x0, y0, x1, y1 = lot
    if (x1 - x0) < 3.0 or (y1 - y0) < 3.0 or rng.random() < 0.06:
        return []
    ins = rng.uniform(0.0, 0.8, size=4)
    bx0, by0, bx1, by1 = x0 + ins[0], y0 + ins[1], x1 - ins[2], y1 - ins[3]
    w, h = bx1 - bx0, by1 - by0
    if w < 2.5 or h < 2.5:
        return []
    if w >= 8.0 and h >= 8.0 and rng.random() < 0.3:
        # L-shape: drop one corner quadrant of random size
        cw, ch = rng.uniform(0.35, 0.6) * w, rng.uniform(0.35, 0.6) * h
        corner = rng.integers(4)
        right, top = corner % 2 == 1, corner // 2 == 1
        xs = bx1 - cw if right else bx0 + cw
        ys = by1 - ch if top else by0 + ch
        # full-height part beside the notch, plus the remaining part under/over it
        if right:
            a: Rect = (bx0, by0, xs, by1)
            b: Rect = (xs, by0, bx1, ys) if top else (xs, ys, bx1, by1)
        else:
            a = (xs, by0, bx1, by1)
            b = (bx0, by0, xs, ys) if top else (bx0, ys, xs, by1)
        return [a, b]
    return [(bx0, by0, bx1, by1)]


def _cars_along(
    kerb: Rect,
    horizontal: bool,
    side: int,
    keep_out: list[Rect],
    rng: np.random.Generator,
) -> list[Rect]:
    """Parked cars (~4.5 m x 1.8 m) along one kerb of a road rectangle.

    ``side`` = -1 parks against the low edge (bottom/left kerb), +1 against the high edge.
    """
    x0, y0, x1, y1 = kerb
    start, stop = (x0, x1) if horizontal else (y0, y1)
    cars: list[Rect] = []
    s = start + rng.uniform(0.5, 4.0)
    while True:
        length, width = rng.uniform(4.2, 4.8), rng.uniform(1.7, 1.9)
        if s + length > stop - 0.5:
            break
        if rng.random() < 0.55:
            off = rng.uniform(0.15, 0.4)
            if horizontal:
                cy0 = y0 + off if side < 0 else y1 - off - width
                car: Rect = (s, cy0, s + length, cy0 + width)
            else:
                cx0 = x0 + off if side < 0 else x1 - off - width
                car = (cx0, s, cx0 + width, s + length)
            if not any(overlaps(car, k, margin=1.0) for k in keep_out):
                cars.append(car)
                s += length + rng.uniform(0.8, 2.5)
                continue
        s += rng.uniform(1.0, 6.0)
    return cars


# ---------------------------------------------------------------------------- town
_TOWN_SIZE = 110.0


def town(seed: int = 0, resolution: float = 0.05) -> World:
    """A town block, 110 m x 110 m, most of it out of the vehicle's reach (the harder scene).

    Three horizontal roads (the main one in the middle) and two vertical ones, 8-12 m wide, with
    2 m sidewalks; each block is split into lots (alleys or party walls between them) holding solid
    buildings, rectangles or L-shapes. The six blocks beside the main road each get a side street
    (5.5-7 m, through or dead end) opening onto it, except the south-western one, whose side street
    opens sideways onto the west vertical road, out of sight of the main road.
    Cars (4.2-4.8 m x 1.7-1.9 m) park along the kerbs, away from junctions.

    The vehicle path (``paths["vehicle"]``, ~200 m) runs along the main road from the west edge to
    the east vertical road, then round the central-north block back to the first junction; the
    southern road and the backs of many buildings stay out of a 30 m sensor's reach or sight.

    ``features`` holds rectangles ``[K, 4]``: ``"roads"`` (main roads), ``"side_streets"``,
    ``"blocks"`` (inside the sidewalks), ``"buildings"`` (bounding boxes) and ``"parked_cars"``.
    ``regions``: ``"town"`` (everything), ``"south"`` (up to the southern road's centre line,
    more than 30 m from the path), ``"centre_north"`` (the block the path goes round).

    Parameters
    ----------
    seed : seeds the layout jitter, lots, building shapes and cars.
    resolution : cell size of the ground-truth raster [m].
    """
    rng = np.random.default_rng(seed)
    size = _TOWN_SIZE
    world = World.empty(
        (0.0, 0.0, size, size), resolution, name=f"town(seed={seed})", classes=STREET_CLASSES
    )
    # main roads: vertical at x ~ 35, 80; horizontal at y ~ 18, 55 (main), 92
    vc = [35.0 + rng.uniform(-3, 3), 80.0 + rng.uniform(-3, 3)]
    vw = [rng.uniform(9, 11), rng.uniform(8, 10)]
    hc = [18.0 + rng.uniform(-2, 2), 55.0 + rng.uniform(-3, 3), 92.0 + rng.uniform(-2, 2)]
    hw = [rng.uniform(8, 9), rng.uniform(10, 12), rng.uniform(8, 9)]
    v_roads: list[Rect] = [(c - w / 2, 0.0, c + w / 2, size) for c, w in zip(vc, vw, strict=True)]
    h_roads: list[Rect] = [(0.0, c - w / 2, size, c + w / 2) for c, w in zip(hc, hw, strict=True)]
    roads = v_roads + h_roads

    sidewalk, edge_inset = 2.0, 0.5
    xs = [(0.0, v_roads[0][0]), (v_roads[0][2], v_roads[1][0]), (v_roads[1][2], size)]
    ys = [
        (0.0, h_roads[0][1]),
        (h_roads[0][3], h_roads[1][1]),
        (h_roads[1][3], h_roads[2][1]),
        (h_roads[2][3], size),
    ]

    def inset(lo: float, hi: float) -> tuple[float, float]:
        return (
            lo + (edge_inset if lo <= 0.0 else sidewalk),
            hi - (edge_inset if hi >= size else sidewalk),
        )

    blocks: list[Rect] = []
    side_streets: list[Rect] = []
    keep_out: list[Rect] = []  # junction zones where nobody parks
    lots: list[Rect] = []
    for j, (bx0, bx1) in enumerate(xs):
        for i, (by0, by1) in enumerate(ys):
            bx0i, bx1i = inset(bx0, bx1)
            by0i, by1i = inset(by0, by1)
            blocks.append((bx0i, by0i, bx1i, by1i))
            central = i in (1, 2)
            if not central:
                lots += _split_lots((bx0i, by0i, bx1i, by1i), rng)
                continue
            sw = rng.uniform(5.5, 7.0)
            sideways = (i, j) == (
                1,
                0,
            )  # opens onto the west vertical road, hidden from the main one
            through = rng.random() < 0.5
            if sideways:
                # horizontal side street from the vertical road (x = bx1) westwards
                cy = rng.uniform(by0i + 0.35 * (by1i - by0i), by0i + 0.65 * (by1i - by0i))
                s0, s1 = cy - sw / 2, cy + sw / 2
                end = bx0 if through else bx1 - rng.uniform(0.5, 0.75) * (bx1 - bx0)
                street_rect: Rect = (end, s0, bx1, s1)
                lots += _split_lots((bx0i, by0i, bx1i, s0 - 1.0), rng)
                lots += _split_lots((bx0i, s1 + 1.0, bx1i, by1i), rng)
                if not through:
                    lots += _split_lots((bx0i, s0 - 1.0, end - 1.0, s1 + 1.0), rng)
                keep_out.append((end, s0, bx1 + vw[0] / 2, s1))
            else:
                # vertical side street opening onto the main road (row 1: at its top; row 2: bottom)
                cx = rng.uniform(bx0i + 0.35 * (bx1i - bx0i), bx0i + 0.65 * (bx1i - bx0i))
                s0, s1 = cx - sw / 2, cx + sw / 2
                depth = (by1 - by0) * (1.0 if through else rng.uniform(0.5, 0.75))
                if i == 1:
                    street_rect = (s0, by1 - depth, s1, by1)
                    keep_out.append((s0, by1 - depth, s1, by1 + hw[1] / 2))
                else:
                    street_rect = (s0, by0, s1, by0 + depth)
                    keep_out.append((s0, by0 - hw[1] / 2, s1, by0 + depth))
                lots += _split_lots((bx0i, by0i, s0 - 1.0, by1i), rng)
                lots += _split_lots((s1 + 1.0, by0i, bx1i, by1i), rng)
                if not through:
                    if i == 1:
                        lots += _split_lots((s0 - 1.0, by0i, s1 + 1.0, by1 - depth - 1.0), rng)
                    else:
                        lots += _split_lots((s0 - 1.0, by0 + depth + 1.0, s1 + 1.0, by1i), rng)
            side_streets.append(street_rect)

    buildings: list[Rect] = []
    for lot in lots:
        parts = _building(lot, rng)
        for part in parts:
            world.fill_rectangle(*part, label=1)
        if parts:
            bb = np.array(parts)
            buildings.append((bb[:, 0].min(), bb[:, 1].min(), bb[:, 2].max(), bb[:, 3].max()))

    # parked cars: along both kerbs of every main road, one kerb of every side street
    cars: list[Rect] = []
    for k, road in enumerate(roads):
        horizontal = k >= len(v_roads)
        others = [r for m, r in enumerate(roads) if m != k]
        for side in (-1, 1):
            cars += _cars_along(road, horizontal, side, others + keep_out, rng)
    for rect in side_streets:
        horizontal = (rect[2] - rect[0]) > (rect[3] - rect[1])
        cars += _cars_along(rect, horizontal, int(rng.choice([-1, 1])), roads, rng)
    for car in cars:
        world.fill_rectangle(*car, label=2)

    path = np.array(
        [
            (2.0, hc[1]),
            (vc[1], hc[1]),
            (vc[1], hc[2]),
            (vc[0], hc[2]),
            (vc[0], hc[1]),
        ]
    )
    world.paths = {"vehicle": path}
    world.regions = {
        "town": (0.0, 0.0, size, size),
        "south": (0.0, 0.0, size, hc[0]),
        "centre_north": (v_roads[0][2], h_roads[1][3], v_roads[1][0], h_roads[2][1]),
    }
    world.features = {
        "roads": np.array(roads),
        "side_streets": np.array(side_streets),
        "blocks": np.array(blocks),
        "buildings": np.array(buildings),
        "parked_cars": np.array(cars),
    }
    logger.debug(
        "town(seed=%d): %d buildings, %d side streets, %d parked cars, %.1f%% occupied",
        seed,
        len(buildings),
        len(side_streets),
        len(cars),
        100.0 * world.occupied.mean(),
    )
    return world


# ---------------------------------------------------------------------------- street
_SIDEWALK = 2.0  # along the driven roads
_SIDE_SIDEWALK = 1.0  # along the side streets


def _minus(rect: Rect, cut: Rect) -> list[Rect]:
    """``rect`` without ``cut``: up to four rectangles (below, above, left, right of it)."""
    if not overlaps(rect, cut):
        return [rect]
    x0, y0, x1, y1 = rect
    cx0, cy0, cx1, cy1 = max(cut[0], x0), max(cut[1], y0), min(cut[2], x1), min(cut[3], y1)
    parts = [(x0, y0, x1, cy0), (x0, cy1, x1, y1), (x0, cy0, cx0, cy1), (cx1, cy0, x1, cy1)]
    return [p for p in parts if p[2] - p[0] > 0.3 and p[3] - p[1] > 0.3]


def _row_buildings(
    row: Rect, front: str, rng: np.random.Generator, ends: float = 0.0
) -> list[list[Rect]]:
    """A row of buildings along a road: lots 6-15 m wide split by party walls or 1.2-2.5 m
    alleys, each built up to the row's back with its front set back 0-0.6 m; one in four has a
    notch (2-4 m deep) at a front corner, an L-shape. ``front`` names the side facing the road:
    ``"south"``, ``"north"``, ``"west"`` or ``"east"``; the first lot is at least ``ends`` wide,
    the last one nearly (a corner building reaching round the corner of a road). Returns each
    building's parts."""
    x0, y0, x1, y1 = row
    along_x = front in ("south", "north")
    lo, hi = (x0, x1) if along_x else (y0, y1)
    buildings: list[list[Rect]] = []
    s = lo
    while hi - s > 3.0:
        width = rng.uniform(6.0, 15.0)
        if s == lo:
            width = max(width, ends)
        # the last lot takes the rest where too little would remain for another
        end = hi if hi - (s + width) < max(4.0, ends) else s + width
        gap = 0.0 if rng.random() < 0.6 else rng.uniform(1.2, 2.5)
        setback = rng.uniform(0.0, 0.6)
        if along_x:
            b: Rect = (s, y0 + setback, end, y1) if front == "south" else (s, y0, end, y1 - setback)
        else:
            b = (x0 + setback, s, x1, end) if front == "west" else (x0, s, x1 - setback, end)
        parts = [b]
        depth = (b[3] - b[1]) if along_x else (b[2] - b[0])
        if rng.random() < 0.25 and end - s >= 8.0 and depth >= 6.0:
            nw, nd = rng.uniform(3.0, 0.45 * (end - s)), rng.uniform(2.0, min(4.0, 0.5 * depth))
            left = rng.random() < 0.5  # the notch at the low or the high end of the frontage
            a0, a1 = (s, s + nw) if left else (end - nw, end)
            notch = {
                "south": (a0, b[1], a1, b[1] + nd),
                "north": (a0, b[3] - nd, a1, b[3]),
                "west": (b[0], a0, b[0] + nd, a1),
                "east": (b[2] - nd, a0, b[2], a1),
            }[front]
            parts = _minus(b, notch)
        buildings.append(parts)
        s = end + gap
    return buildings


def street(seed: int = 0, resolution: float = 0.05) -> World:
    """The street of the paper's Fig. 1: a ring of roads driven by the vehicle, about 140 m x 65 m.

    Four roads with 2 m sidewalks close a ring: ``A`` (south, 10-12 m wide), ``B`` (north) and
    the cross roads ``C_west`` and ``C_east`` (9-10.5 m). Rows of solid buildings line them
    all: two rows back to back (7.5-9.5 m deep each) inside the ring, one row (8-10 m deep) all
    round outside it, built up to the map's edge, its corner buildings reaching round the ring's
    corners. Lots are 6-15 m wide, split by party walls or alleys (1.2-2.5 m); a quarter of the
    buildings are L-shaped (a notch at a front corner).

    Side streets (5.5-7 m, 1 m sidewalks), never driven: inside the ring a through street from A
    to B and a dead end from B reaching into the southern row; outside it one off A to the south
    edge, one off B to the north edge and one off C_east to the east edge. Cars (4.2-4.8 m x
    1.7-1.9 m) park along both kerbs of the roads and one kerb of each side street, away from
    junctions and side-street mouths.

    ``paths["vehicle"]`` drives the ring once on the roads' centre lines, anticlockwise from
    the south-west corner (A east, C_east north, B west, C_west south): every building faces a
    driven road and every side street's mouth is passed. What stays hidden is what a street
    hides: the inside of the buildings, the pavement behind parked cars, the depth of the side
    streets.

    ``features`` holds rectangles ``[K, 4]``: ``"roads"`` (carriageways), ``"side_streets"``,
    ``"blocks"`` (the inner block and the four rows outside the ring), ``"buildings"`` (bounding
    boxes) and ``"parked_cars"``. ``regions``: ``"street"`` (everything) and ``"ring"`` (inside
    the ring's roads).

    Parameters
    ----------
    seed : seeds the layout's sizes, lots, building shapes, side streets and cars.
    resolution : cell size of the ground-truth raster [m].
    """
    rng = np.random.default_rng(seed)
    sw = _SIDEWALK
    band_w, band_e, band_s, band_n = rng.uniform(8.0, 10.0, size=4)
    w_a = rng.uniform(10.0, 12.0)
    w_b, w_cw, w_ce = rng.uniform(9.0, 10.5, size=3)
    row_a, row_b = rng.uniform(7.5, 9.5, size=2)
    length = rng.uniform(90.0, 100.0)
    # edges across the map: band | sidewalk | road | sidewalk | inside | sidewalk | road | ...
    xe = np.cumsum([0.0, band_w, sw, w_cw, sw, length, sw, w_ce, sw, band_e])
    ye = np.cumsum([0.0, band_s, sw, w_a, sw, row_a + row_b, sw, w_b, sw, band_n])
    width, height = float(xe[-1]), float(ye[-1])
    world = World.empty(
        (0.0, 0.0, width, height), resolution, name=f"street(seed={seed})", classes=STREET_CLASSES
    )
    # the ring of roads the vehicle drives (carriageways, kerb to kerb)
    road_a: Rect = (xe[2], ye[2], xe[7], ye[3])
    road_b: Rect = (xe[2], ye[6], xe[7], ye[7])
    road_cw: Rect = (xe[2], ye[2], xe[3], ye[7])
    road_ce: Rect = (xe[6], ye[2], xe[7], ye[7])
    roads = [road_a, road_b, road_cw, road_ce]
    horizontal = [True, True, False, False]

    # side streets, never driven
    sws = rng.uniform(5.5, 7.0, size=5)
    xi0, xi1 = xe[4], xe[5]
    cx = [xi0 + rng.uniform(0.22, 0.4) * length, xi0 + rng.uniform(0.6, 0.8) * length]
    through: Rect = (cx[0] - sws[0] / 2, ye[3], cx[0] + sws[0] / 2, ye[6])
    dead_depth = sw + row_b + rng.uniform(0.35, 0.6) * row_a
    dead_end: Rect = (cx[1] - sws[1] / 2, ye[6] - dead_depth, cx[1] + sws[1] / 2, ye[6])
    south_x = xi0 + rng.uniform(0.45, 0.65) * length
    north_x = xi0 + rng.uniform(0.1, 0.3) * length
    east_y = rng.uniform(ye[4] + 0.3 * (row_a + row_b), ye[5] - 0.3 * (row_a + row_b))
    off_a: Rect = (south_x - sws[2] / 2, 0.0, south_x + sws[2] / 2, ye[2])
    off_b: Rect = (north_x - sws[3] / 2, ye[7], north_x + sws[3] / 2, height)
    off_c: Rect = (xe[7], east_y - sws[4] / 2, width, east_y + sws[4] / 2)
    side_streets = [through, dead_end, off_a, off_b, off_c]
    side_vertical = [True, True, True, True, False]

    # rows of buildings: (row, the side facing its road, the corner lots' least width)
    corner = max(xe[2], width - xe[7]) + 3.0
    rows: list[tuple[Rect, str, float]] = [
        ((xi0, ye[4], xi1, ye[4] + row_a), "south", 0.0),
        ((xi0, ye[4] + row_a, xi1, ye[5]), "north", 0.0),
        ((0.0, 0.0, width, ye[1]), "north", corner),
        ((0.0, ye[8], width, height), "south", corner),
        ((0.0, ye[1], xe[1], ye[8]), "east", 0.0),
        ((xe[8], ye[1], width, ye[8]), "west", 0.0),
    ]
    blocks = [(xi0, ye[4], xi1, ye[5])] + [row for row, _, _ in rows[2:]]
    cuts = [
        (r[0] - _SIDE_SIDEWALK, r[1] - _SIDE_SIDEWALK, r[2] + _SIDE_SIDEWALK, r[3] + _SIDE_SIDEWALK)
        for r in side_streets
    ]
    buildings: list[Rect] = []
    for row, front, ends in rows:
        for parts in _row_buildings(row, front, rng, ends):
            for cut in cuts:
                parts = [q for p in parts for q in _minus(p, cut)]
            parts = [p for p in parts if min(p[2] - p[0], p[3] - p[1]) >= 2.0]
            if not parts:
                continue
            for part in parts:
                world.fill_rectangle(*part, label=1)
            bb = np.array(parts)
            buildings.append((bb[:, 0].min(), bb[:, 1].min(), bb[:, 2].max(), bb[:, 3].max()))

    # parked cars: both kerbs of every road, one kerb of every side street
    mouths = []
    for r, vertical in zip(side_streets, side_vertical, strict=True):
        pad = 6.0  # into the road it opens onto
        mouths.append((r[0], r[1] - pad, r[2], r[3] + pad) if vertical else (r[0] - pad, *r[1:]))
    cars: list[Rect] = []
    for k, (road, horiz) in enumerate(zip(roads, horizontal, strict=True)):
        others = [r for m, r in enumerate(roads) if m != k]
        for side in (-1, 1):
            cars += _cars_along(road, horiz, side, others + mouths, rng)
    for r, vertical in zip(side_streets, side_vertical, strict=True):
        cars += _cars_along(r, not vertical, int(rng.choice([-1, 1])), roads, rng)
    for car in cars:
        world.fill_rectangle(*car, label=2)

    ya, yb = 0.5 * (ye[2] + ye[3]), 0.5 * (ye[6] + ye[7])
    xw, xc = 0.5 * (xe[2] + xe[3]), 0.5 * (xe[6] + xe[7])
    world.paths = {"vehicle": np.array([(xw, ya), (xc, ya), (xc, yb), (xw, yb), (xw, ya)])}
    world.regions = {
        "street": (0.0, 0.0, width, height),
        "ring": (xe[3], ye[3], xe[6], ye[6]),
    }
    world.features = {
        "roads": np.array(roads),
        "side_streets": np.array(side_streets),
        "blocks": np.array(blocks),
        "buildings": np.array(buildings),
        "parked_cars": np.array(cars),
    }
    logger.debug(
        "street(seed=%d): %.0f m x %.0f m, %d buildings, %d parked cars, %.1f%% occupied",
        seed,
        width,
        height,
        len(buildings),
        len(cars),
        100.0 * world.occupied.mean(),
    )
    return world
