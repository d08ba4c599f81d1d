"""A simulated 3-D world with exact truth: rooms of convex solids, a LiDAR and a depth sensor.

The world is a union of convex solids (boxes and a ramp's wedge), each the intersection of
half-spaces ``n . x <= d``. Ray casting intersects every ray with every solid (the slab test
generalised to planes: a ray enters a solid at the largest entry and leaves at the smallest
exit over its faces). The truth of a voxel is whether its centre lies in a solid.

:func:`rooms` builds two rooms joined by a door, with a floor and a ceiling, boxes, a pillar,
a table (free space under its top) and a ramp; the robot drives a planar path through both.
:data:`LIDAR16` (16 rings of 360 beams, 20 m) and :data:`DEPTH` (a 70 x 50 depth camera of
58 x 45 degrees, 8 m, la3dm's 3,500 points) are the sensors; :func:`simulate` scans from poses
``(x, y, z, roll, pitch, yaw)``.

Semantic truth: every solid's class follows from its name (:func:`solid_class`, the classes of
:data:`ROOMS_CLASSES`); :meth:`World3D.label_at` and :meth:`World3D.labels_at` give the class
at points and voxels, and :func:`simulate` fills each scan's ``labels`` with the class of the
solid each beam hit (``-1`` for a beam that returned nothing or dropped out).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gpom.core.geometry import beam_points, directions, rotation_matrix
from gpom.core.scan import Scan, SensorModel
from gpom.errors import InputError

__all__ = [
    "DEPTH",
    "LIDAR16",
    "LIDAR64",
    "ROOMS_CLASSES",
    "ROOMS_CONFUSION",
    "BeamPattern",
    "Solid",
    "World3D",
    "box",
    "path_poses",
    "rooms",
    "simulate",
    "solid_class",
    "wedge",
]

#: The classes of the 3-D rooms (:func:`solid_class` of each solid's name); ``other``: a solid
#: whose name names none of the rest.
ROOMS_CLASSES: dict[int, str] = {
    1: "floor",
    2: "wall",
    3: "ceiling",
    4: "box",
    5: "pillar",
    6: "table",
    7: "ramp",
    8: "other",
}
#: Which room classes a segmentation network mistakes for which (weights of the wrong label,
#: :func:`gpom.sim.labels.noisy_labels`): the floor for the ramp, a wall for the ceiling or a
#: pillar, a box for the table...
ROOMS_CONFUSION: dict[int, dict[int, float]] = {
    1: {7: 0.6, 2: 0.4},
    2: {3: 0.4, 5: 0.4, 1: 0.2},
    3: {2: 1.0},
    4: {6: 0.5, 5: 0.3, 8: 0.2},
    5: {2: 0.6, 4: 0.4},
    6: {4: 0.7, 1: 0.3},
    7: {1: 0.7, 4: 0.3},
    8: {4: 1.0},
}
#: Name keywords -> class, the first that the (lower-case) name holds wins.
_NAME_CLASSES = (
    ("floor", 1),
    ("ceiling", 3),
    ("wall", 2),
    ("partition", 2),
    ("lintel", 2),
    ("box", 4),
    ("pillar", 5),
    ("table", 6),
    ("ramp", 7),
)


def solid_class(name: str) -> int:
    """The class (:data:`ROOMS_CLASSES`) of a solid named ``name``: ``floor``; ``wall`` for the
    walls, partitions and the lintel; ``ceiling``; ``box``; ``pillar``; ``table`` for its top and
    legs; ``ramp``; ``other`` for any other name."""
    low = name.lower()
    for word, cls in _NAME_CLASSES:
        if word in low:
            return cls
    return 8


@dataclass(frozen=True)
class Solid:
    """A convex solid: the points with ``normals @ x <= offsets`` (``[F, 3]``, ``[F]``)."""

    normals: np.ndarray
    offsets: np.ndarray
    name: str = "solid"

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Whether each of ``points [M, 3]`` lies inside (borders included)."""
        return np.all(points @ self.normals.T <= self.offsets + 1e-12, axis=1)

    def entry(self, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Distance ``[N]`` along each ray (unit ``dirs``) to where it enters the solid (0 from
        inside; inf if it misses)."""
        nd = dirs @ self.normals.T  # [N, F]
        gap = self.offsets - origins @ self.normals.T  # [N, F]: >= 0 on the inner side
        with np.errstate(divide="ignore", invalid="ignore"):
            t = gap / nd
        enter = np.max(np.where(nd < 0, t, -np.inf), axis=1)
        leave = np.min(np.where(nd > 0, t, np.inf), axis=1)
        parallel_out = np.any((nd == 0) & (gap < 0), axis=1)
        hit = (enter <= leave) & (leave > 0) & ~parallel_out
        return np.where(hit, np.maximum(enter, 0.0), np.inf)


def box(lo, hi, name: str = "box") -> Solid:
    """The axis-aligned box from corner ``lo`` to ``hi``."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    eye = np.eye(3)
    return Solid(np.vstack([eye, -eye]), np.concatenate([hi, -lo]), name)


def wedge(x0: float, x1: float, y0: float, y1: float, height: float, name: str = "ramp") -> Solid:
    """A ramp rising along x from 0 at ``x0`` to ``height`` at ``x1``, between ``y0`` and
    ``y1``, on the floor ``z = 0``."""
    slope = np.array([-height, 0.0, x1 - x0])  # the ramp's top: z (x1 - x0) <= height (x - x0)
    n = np.vstack([slope / np.linalg.norm(slope), [0, 0, -1], [1, 0, 0], [0, 1, 0], [0, -1, 0]])
    d = np.array([-height * x0 / np.linalg.norm(slope), 0.0, x1, y1, -y0])
    return Solid(n, d, name)


@dataclass(frozen=True)
class World3D:
    """Solids, the volume to map ``(x0, y0, z0, x1, y1, z1)`` and the robot's planar path
    (waypoints ``[K, 2]``)."""

    solids: tuple[Solid, ...]
    extent: tuple[float, ...]
    path: np.ndarray
    name: str = "world"
    sensor_height: float = 0.5

    @property
    def solid_classes(self) -> np.ndarray:
        """The class of each solid, ``int64 [len(solids)]`` (:func:`solid_class` of its name)."""
        return np.array([solid_class(solid.name) for solid in self.solids], dtype=np.int64)

    def cast(self, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """The distance ``[N]`` along each ray to the first solid (inf: none)."""
        t = np.full(len(origins), np.inf)
        for solid in self.solids:
            t = np.minimum(t, solid.entry(origins, dirs))
        return t

    def cast_labelled(self, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`cast`'s distances ``[N]`` (the same numbers) and the class ``int64 [N]`` of the
        solid each ray meets first (of two met at once, the first listed), ``-1`` for none."""
        t = np.full(len(origins), np.inf)
        which = np.full(len(origins), -1, dtype=np.intp)
        for k, solid in enumerate(self.solids):
            e = solid.entry(origins, dirs)
            which = np.where(e < t, k, which)
            t = np.minimum(t, e)
        classes = np.append(self.solid_classes, -1)
        return t, classes[which]

    def occupied(self, points: np.ndarray) -> np.ndarray:
        """Whether each of ``points [M, 3]`` lies in a solid."""
        inside = np.zeros(len(points), dtype=bool)
        for solid in self.solids:
            inside |= solid.contains(points)
        return inside

    def label_at(self, points: np.ndarray) -> np.ndarray:
        """Semantic truth at ``points [M, 3]`` -> ``int64 [M]``: the class of the solid holding
        each point (of several, the first listed), 0 outside every solid; ``> 0`` exactly where
        :meth:`occupied`."""
        points = np.asarray(points, dtype=float)
        out = np.zeros(len(points), dtype=np.int64)
        for solid, cls in zip(self.solids, self.solid_classes, strict=True):
            free = out == 0
            if free.any():
                out[np.flatnonzero(free)[solid.contains(points[free])]] = cls
        return out

    def visible(
        self, poses: np.ndarray, pattern: BeamPattern, points: np.ndarray, tol: float = 0.0
    ) -> np.ndarray:
        """Whether each of ``points [M, 3]`` is seen by the sensor ``pattern`` from some true
        pose of ``poses [K, 6]``: within its range and its field of view (the span of its
        beams' azimuths and elevations), and no solid between (a point up to ``tol`` past the
        first surface counts: the surface's own voxel). What a map could know; the rest is
        unknown to any mapper."""
        points = np.asarray(points, dtype=float)
        az, el = pattern.angles[:, 0], pattern.angles[:, 1]
        full = az.max() - az.min() > 1.9 * np.pi
        seen = np.zeros(len(points), dtype=bool)
        for pose in np.asarray(poses, dtype=float):
            origin = beam_points(pose, np.zeros(6), 0.0, np.zeros(2))
            v = points - origin
            d = np.linalg.norm(v, axis=1)
            local = v @ rotation_matrix(pose[3:])  # into the sensor frame
            a = np.arctan2(local[:, 1], local[:, 0])
            e = np.arctan2(local[:, 2], np.hypot(local[:, 0], local[:, 1]))
            inside = (d > 0) & (d <= pattern.sensor.max_range) & (e >= el.min()) & (e <= el.max())
            if not full:
                inside &= (a >= az.min()) & (a <= az.max())
            idx = np.flatnonzero(inside & ~seen)
            if idx.size:
                reach = self.cast(np.broadcast_to(origin, (idx.size, 3)), v[idx] / d[idx, None])
                seen[idx[reach >= d[idx] - tol]] = True
        return seen

    def truth_at(self, origin: np.ndarray, resolution: float, shape: tuple[int, ...]) -> np.ndarray:
        """Truth ``[nz, ny, nx]`` of the voxels of a grid (its centres in a solid)."""
        nz, ny, nx = shape
        axes = [origin[k] + (np.arange(n) + 0.5) * resolution for k, n in enumerate((nx, ny, nz))]
        gz, gy, gx = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
        pts = np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()])
        return self.occupied(pts).reshape(shape)

    def labels_at(
        self, origin: np.ndarray, resolution: float, shape: tuple[int, ...]
    ) -> np.ndarray:
        """Semantic truth ``int64 [nz, ny, nx]`` of the voxels of a grid: the class at each
        centre (:meth:`label_at`), 0 free; ``> 0`` exactly where :meth:`truth_at`."""
        nz, ny, nx = shape
        axes = [origin[k] + (np.arange(n) + 0.5) * resolution for k, n in enumerate((nx, ny, nz))]
        gz, gy, gx = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
        pts = np.column_stack([gx.ravel(), gy.ravel(), gz.ravel()])
        return self.label_at(pts).reshape(shape)


def rooms(seed: int = 0) -> World3D:
    """Two rooms (6 x 5 m and 5 x 5 m, 2.5 m high) joined by a 1 m door, with a floor slab, a
    ceiling, two boxes, a pillar, a table and a ramp; ``seed`` moves the furniture a little."""
    rng = np.random.default_rng(seed)
    jitter = rng.uniform(-0.3, 0.3, size=(6, 2))
    t, h = 0.2, 2.5  # wall thickness, room height
    solids = [
        box((-0.5, -0.5, -0.2), (11.5, 5.5, 0.0), "floor"),
        box((-0.5, -0.5, h), (11.5, 5.5, h + 0.2), "ceiling"),
        box((-0.5, -0.5, 0.0), (11.5, 0.0, h), "south wall"),
        box((-0.5, 5.0, 0.0), (11.5, 5.5, h), "north wall"),
        box((-0.5, 0.0, 0.0), (0.0, 5.0, h), "west wall"),
        box((11.0, 0.0, 0.0), (11.5, 5.0, h), "east wall"),
        box((6.0, 0.0, 0.0), (6.0 + t, 2.0, h), "partition (south of the door)"),
        box((6.0, 3.0, 0.0), (6.0 + t, 5.0, h), "partition (north of the door)"),
        box((6.0, 2.0, 2.1), (6.0 + t, 3.0, h), "lintel"),
    ]
    bx = np.array([[1.5, 3.5], [4.0, 1.0], [8.5, 4.0]]) + jitter[:3]
    solids += [
        box((bx[0, 0] - 0.4, bx[0, 1] - 0.4, 0.0), (bx[0, 0] + 0.4, bx[0, 1] + 0.4, 0.8), "box"),
        box((bx[1, 0] - 0.3, bx[1, 1] - 0.5, 0.0), (bx[1, 0] + 0.3, bx[1, 1] + 0.5, 1.2), "box"),
        box(
            (bx[2, 0] - 0.15, bx[2, 1] - 0.15, 0.0), (bx[2, 0] + 0.15, bx[2, 1] + 0.15, h), "pillar"
        ),
    ]
    tx, ty = np.array([9.0, 1.5]) + jitter[3]
    solids.append(box((tx - 0.6, ty - 0.4, 0.70), (tx + 0.6, ty + 0.4, 0.75), "table top"))
    for sx in (-0.55, 0.5):
        for sy in (-0.35, 0.3):
            solids.append(
                box((tx + sx, ty + sy, 0.0), (tx + sx + 0.05, ty + sy + 0.05, 0.70), "table leg")
            )
    rx = 2.0 + jitter[4, 0]
    solids.append(wedge(rx, rx + 1.5, 0.3, 1.3, 0.5))
    path = np.array(
        [
            [1.0, 1.2],
            [3.0, 2.5],
            [5.0, 3.0],
            [6.1, 2.5],
            [7.5, 2.5],
            [9.5, 3.2],
            [10.2, 1.0],
            [7.5, 1.0],
            [6.1, 2.5],
            [4.5, 4.2],
            [1.0, 4.2],
        ]
    )
    return World3D(tuple(solids), (-0.5, -0.5, -0.2, 11.5, 5.5, h + 0.2), path, "rooms")


def path_poses(world: World3D, spacing: float) -> np.ndarray:
    """Poses ``(x, y, z, 0, 0, yaw) [M, 6]`` every ``spacing`` metres along the world's path,
    the sensor at ``world.sensor_height``, facing along the path."""
    pts = np.asarray(world.path, dtype=float)
    seg = np.diff(pts, axis=0)
    length = np.linalg.norm(seg, axis=1)
    s = np.arange(0.0, length.sum(), spacing)
    cum = np.concatenate([[0.0], np.cumsum(length)])
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    xy = pts[k] + seg[k] * ((s - cum[k]) / length[k])[:, None]
    yaw = np.arctan2(seg[k, 1], seg[k, 0])
    poses = np.zeros((len(s), 6))
    poses[:, :2], poses[:, 2], poses[:, 5] = xy, world.sensor_height, yaw
    return poses


@dataclass(frozen=True)
class BeamPattern:
    """A 3-D range sensor: its beams' ``(azimuth, elevation) [n, 2]`` and its noise model."""

    angles: np.ndarray
    sensor: SensorModel = field(default_factory=SensorModel)
    name: str = "sensor"
    #: share of beams that return nothing (dark or glancing surfaces, rain): missing from the
    #: cloud, as a point-cloud sequence has them (NaN readings, dropped by the mapper), not
    #: no-returns (which would say the space free out to ``max_range``, through walls)
    dropout: float = 0.0
    #: share of beams whose return comes late (multipath, a reflection seen through glass):
    #: their range lengthened by up to ``max_range / 4``, uniform
    long_returns: float = 0.0


def _grid_angles(az: np.ndarray, el: np.ndarray) -> np.ndarray:
    a, e = np.meshgrid(az, el)
    return np.column_stack([a.ravel(), e.ravel()])


#: A 16-ring LiDAR (VLP-16-like: elevations -15..15 degrees, 360 beams a ring), 20 m.
LIDAR16 = BeamPattern(
    _grid_angles(
        np.linspace(-np.pi, np.pi, 360, endpoint=False), np.radians(np.linspace(-15, 15, 16))
    ),
    SensorModel(range_std=0.02, max_range=20.0, name="lidar16"),
    "lidar16",
)
#: A raw 64-ring LiDAR of today's robots (Ouster OS1-64-like: elevations -16.6..16.6 degrees,
#: 1,024 beams a ring, 65,536 a scan at 10 Hz, 120 m, range noise 0.03 m), with 2 % of its beams
#: dropping out and 0.1 % returning late.
LIDAR64 = BeamPattern(
    _grid_angles(
        np.linspace(-np.pi, np.pi, 1024, endpoint=False), np.radians(np.linspace(-16.6, 16.6, 64))
    ),
    SensorModel(range_std=0.03, max_range=120.0, name="lidar64"),
    "lidar64",
    dropout=0.02,
    long_returns=0.001,
)
#: A depth camera like la3dm's simulated one: 70 x 50 = 3,500 beams over 58 x 45 degrees, 8 m.
DEPTH = BeamPattern(
    _grid_angles(np.radians(np.linspace(-29, 29, 70)), np.radians(np.linspace(-22.5, 22.5, 50))),
    SensorModel(range_std=0.01, max_range=8.0, name="depth"),
    "depth",
)


def simulate(
    world: World3D,
    poses: np.ndarray,
    pattern: BeamPattern,
    told: np.ndarray | None = None,
    told_covs: np.ndarray | None = None,
    rng: np.random.Generator | int | None = 0,
) -> list[Scan]:
    """One scan per true pose ``[M, 6]``: each beam's true range to the first solid plus
    ``N(0, range_std^2)`` (inf beyond ``max_range`` or into nothing), with the pattern's late
    returns and dropouts (NaN: missing); the mapper is told the
    poses ``told`` (default: the true ones) with covariances ``told_covs [M, 6, 6]`` (default
    zero). ``Scan.labels``: the class of the solid each beam hit (:meth:`World3D.cast_labelled`;
    a late return keeps the class of the surface it came from), ``-1`` for a no-return or a
    dropped beam."""
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 2 or poses.shape[1] != 6:
        raise InputError(f"poses: expected [M, 6], got {poses.shape}")
    told = poses if told is None else np.asarray(told, dtype=float)
    covs = np.zeros((len(poses), 6, 6)) if told_covs is None else np.asarray(told_covs)
    gen = np.random.default_rng(rng)
    sensor = pattern.sensor
    scans = []
    for k, pose in enumerate(poses):
        origin = beam_points(pose, np.zeros(6), 0.0, np.zeros(2))
        dirs = directions(pattern.angles) @ rotation_matrix(pose[3:]).T
        r, classes = world.cast_labelled(np.broadcast_to(origin, dirs.shape), dirs)
        r = r + gen.normal(0.0, sensor.range_std, r.shape)
        if pattern.long_returns > 0:  # drawn only for a pattern that has them
            late = gen.random(r.shape) < pattern.long_returns
            r = np.where(late, r + gen.uniform(0.0, sensor.max_range / 4, r.shape), r)
        dark = gen.random(r.shape) < pattern.dropout if pattern.dropout > 0 else None
        r = np.where((r >= sensor.max_range) | ~np.isfinite(r), np.inf, np.maximum(r, 0.0))
        if dark is not None:
            r = np.where(dark, np.nan, r)
        classes = np.where(np.isfinite(r), classes, -1)
        scans.append(
            Scan(told[k], r, pattern.angles, pose_cov=covs[k], sensor=sensor, labels=classes)
        )
    return scans
