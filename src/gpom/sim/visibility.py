"""What a simulated vehicle's sensor reached, on a map's grid: where its beams ended, how far
each cell lies from them, which cells it could not see (the occluded cells, by kind), and the
best score a map could reach that is perfect near the data and knows nothing beyond it.

The rasters here are ``[ny, nx]`` on a grid given by its lower-left corner ``origin``, cell size
``resolution`` and ``shape`` (row 0 at the lowest y), as :class:`gpom.core.grid.OccupancyGrid` and
:class:`gpom.baselines.log_odds.OccupancyGridMap` lay theirs out.

- *Observed* cells: a beam passed through or ended in them, as the occupancy grid traces beams
  (:attr:`gpom.baselines.log_odds.OccupancyGridMap.observed_`).
- *Visible* cells (:func:`visible_cells`): in the line of sight of a scan, within its sensor's
  range and field of view; a cell seen from a pose but missed by its beams lies *between beams*.
- *Occluded* cells: neither observed nor visible, hidden from every pose: inside buildings,
  behind parked cars, deep in side streets (or beyond the sensor's range).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.ndimage import distance_transform_edt

from gpom.core.geometry import beam_points, wrap_angle
from gpom.core.scan import Scan
from gpom.errors import InputError
from gpom.sim.laser import cast_rays
from gpom.sim.worlds import World

__all__ = [
    "OCCLUDED_KINDS",
    "coverage",
    "distance_to",
    "hit_cells",
    "occluded_kinds",
    "oracle_probability",
    "visible_cells",
]

#: The kinds of occluded cells, in the order a cell is assigned to the first that holds it.
OCCLUDED_KINDS = ("buildings", "side_streets", "behind_cars", "elsewhere")

#: Angular step of the fan of sight lines :func:`visible_cells` casts from each pose [rad].
SIGHT_STEP = np.radians(0.25)


def _cells(points: np.ndarray, origin, resolution: float, shape) -> tuple[np.ndarray, ...]:
    ny, nx = shape
    ix = np.floor((points[:, 0] - origin[0]) / resolution).astype(np.intp)
    iy = np.floor((points[:, 1] - origin[1]) / resolution).astype(np.intp)
    inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    return iy[inside], ix[inside]


def hit_cells(
    scans: Sequence[Scan], origin, resolution: float, shape: tuple[int, int]
) -> np.ndarray:
    """``bool [ny, nx]``: the cells holding at least one beam's end point (a hit)."""
    if not (np.isfinite(resolution) and resolution > 0):
        raise InputError(f"resolution: must be finite and > 0, got {resolution}")
    out = np.zeros(shape, dtype=bool)
    for scan in scans:
        hit = scan.hit_mask()
        if hit.any():
            pts = beam_points(scan.pose, scan.sensor.mount, scan.ranges[hit], scan.bearings[hit])
            out[_cells(pts, origin, resolution, shape)] = True
    return out


def distance_to(mask: np.ndarray, resolution: float) -> np.ndarray:
    """Distance [m] from each cell's centre to the nearest cell of ``mask`` (``inf`` if none)."""
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return np.full(mask.shape, np.inf)
    return distance_transform_edt(~mask) * float(resolution)


def coverage(truth: np.ndarray, hits: np.ndarray, resolution: float, within: float) -> float:
    """Share of the occupied cells of ``truth`` within ``within`` metres of a hit cell."""
    truth = np.asarray(truth, dtype=bool)
    if truth.shape != np.shape(hits) or not truth.any():
        raise InputError(f"truth {truth.shape}, hits {np.shape(hits)}: same shapes, some occupied")
    return float(np.mean(distance_to(hits, resolution)[truth] <= within))


def oracle_probability(
    truth: np.ndarray, observed: np.ndarray, resolution: float, within: float
) -> np.ndarray:
    """The map that is exactly right within ``within`` metres of an observed cell and says
    p = 0.5 beyond: the most a map could do that infers only that far from its data. Its ROC
    bounds what such a map can score on the world."""
    truth = np.asarray(truth, dtype=bool)
    near = distance_to(observed, resolution) <= within
    return np.where(near, truth.astype(float), 0.5)


def visible_cells(
    world: World,
    scans: Sequence[Scan],
    origin,
    resolution: float,
    shape: tuple[int, int],
    step: float = SIGHT_STEP,
) -> np.ndarray:
    """``bool [ny, nx]``: the cells some scan could see, its sight unblocked up to the cell.

    From each scan's sensor position, sight lines every ``step`` radians across the span of its
    bearings are cast in ``world`` up to the sensor's ``max_range``; a cell is visible from that
    pose when its centre lies within the field of view and no farther along the nearest sight
    line than where that line meets an obstacle, plus one cell (so the first cell of a wall
    counts as seen)."""
    if not (np.isfinite(resolution) and resolution > 0):
        raise InputError(f"resolution: must be finite and > 0, got {resolution}")
    if not (np.isfinite(step) and step > 0):
        raise InputError(f"step: must be finite and > 0, got {step}")
    ny, nx = shape
    xs = origin[0] + (np.arange(nx) + 0.5) * resolution
    ys = origin[1] + (np.arange(ny) + 0.5) * resolution
    out = np.zeros(shape, dtype=bool)
    scans = list(scans)
    if not scans:
        return out
    # every scan's fan of sight lines, cast in one call
    fans, starts, headings, reaches = [], [], [], []
    for scan in scans:
        lo, hi = float(scan.bearings.min()), float(scan.bearings.max())
        fans.append(np.linspace(lo, hi, int(np.ceil((hi - lo) / step - 1e-9)) + 1))
        starts.append(beam_points(scan.pose, scan.sensor.mount, 0.0, 0.0))
        headings.append(scan.pose[2] + scan.sensor.mount[2])
        reaches.append(float(scan.sensor.max_range))
    counts = [f.size for f in fans]
    angles = np.concatenate([h + f for h, f in zip(headings, fans, strict=True)])
    origins = np.repeat(np.array(starts), counts, axis=0)
    ranges = np.split(cast_rays(world, origins, angles, max(reaches)), np.cumsum(counts)[:-1])
    for fan, start, heading, reach, r in zip(fans, starts, headings, reaches, ranges, strict=True):
        r = np.minimum(r, reach) + resolution
        c0, c1 = np.searchsorted(xs, [start[0] - reach - resolution, start[0] + reach + resolution])
        r0, r1 = np.searchsorted(ys, [start[1] - reach - resolution, start[1] + reach + resolution])
        dx = xs[c0:c1][None, :] - start[0]
        dy = ys[r0:r1][:, None] - start[1]
        bearing = wrap_angle(np.arctan2(dy, dx) - heading)
        d = (fan[-1] - fan[0]) / (fan.size - 1) if fan.size > 1 else step
        k = np.rint((bearing - fan[0]) / d).astype(np.intp)  # the nearest sight line
        in_view = (k >= 0) & (k < fan.size)
        seen = in_view & (np.hypot(dx, dy) <= r[np.clip(k, 0, fan.size - 1)])
        out[r0:r1, c0:c1] |= seen
    return out


def occluded_kinds(
    world: World,
    origin,
    resolution: float,
    shape: tuple[int, int],
    occluded: np.ndarray,
    car_margin: float = 2.5,
) -> dict[str, np.ndarray]:
    """The ``occluded`` cells (``bool [ny, nx]``) of a street world by kind, ``{kind: bool
    [ny, nx]}``, disjoint, in the order of :data:`OCCLUDED_KINDS`: ``"buildings"`` (inside a
    building's bounding box, ``world.features["buildings"]``), ``"side_streets"`` (inside a side
    street, cars parked there included), ``"behind_cars"`` (within ``car_margin`` metres of a
    parked car: the car itself and the kerb and pavement it hides) and ``"elsewhere"``.
    A cell belongs to a rectangle when its centre lies inside it."""
    occluded = np.asarray(occluded, dtype=bool)
    if occluded.shape != tuple(shape):
        raise InputError(f"occluded: expected shape {tuple(shape)}, got {occluded.shape}")
    ny, nx = shape
    xs = origin[0] + (np.arange(nx) + 0.5) * resolution
    ys = origin[1] + (np.arange(ny) + 0.5) * resolution

    def inside(rects: np.ndarray, margin: float = 0.0) -> np.ndarray:
        out = np.zeros(shape, dtype=bool)
        for x0, y0, x1, y1 in np.asarray(rects, dtype=float).reshape(-1, 4):
            cols = (xs >= x0 - margin) & (xs < x1 + margin)
            rows = (ys >= y0 - margin) & (ys < y1 + margin)
            out |= rows[:, None] & cols[None, :]
        return out

    feats = world.features
    empty = np.zeros((0, 4))
    left = occluded
    kinds: dict[str, np.ndarray] = {}
    for kind, area in (
        ("buildings", inside(feats.get("buildings", empty))),
        ("side_streets", inside(feats.get("side_streets", empty))),
        ("behind_cars", inside(feats.get("parked_cars", empty), car_margin)),
        ("elsewhere", np.ones(shape, dtype=bool)),
    ):
        kinds[kind] = left & area
        left = left & ~area
    return kinds
