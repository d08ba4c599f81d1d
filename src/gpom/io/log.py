"""The one return type of every log reader: :class:`Log` (scans, odometry, pose graph)."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from gpom.core.scan import Scan, SensorModel
from gpom.errors import InputError

__all__ = ["NO_RETURN_RANGE", "Edge", "Log", "NoReturn", "PoseGraph", "detect_no_return"]

#: How far a real laser's no-return reading is taken as free space [m], by default: readers
#: give their sensors this ``no_return_range`` (``reader.no_return_range`` or ``--sensor
#: no_return_range=V`` to change it). Measured on the five development logs, held-out AUC and
#: FPR at TPR 0.95 of the GP and the grid: 2 m best on four of them, then 5 m, 10 m and the
#: marker's own range (``benchmarks/experiments/real_logs.py``).
NO_RETURN_RANGE = 2.0

_MARKER_BAND = 0.002  # readings within 0.2% of the marker are no-return too (SICK's 32.759..32.767)


class Edge(NamedTuple):
    """A relative-pose constraint ``x_j = x_i (+) measurement`` (g2o ``EDGE_SE2``).

    ``i`` and ``j`` index :attr:`PoseGraph.vertices` (not the file's vertex ids);
    ``measurement`` is ``[3]``, ``information`` the ``[3, 3]`` inverse covariance of the error
    ``t2v(measurement^-1 (x_i^-1 x_j))``, i.e. in the frame of the measured pose.
    """

    i: int
    j: int
    measurement: np.ndarray
    information: np.ndarray


@dataclass(frozen=True, eq=False)
class PoseGraph:
    """A 2D pose graph.

    Parameters
    ----------
    vertices : pose estimates ``[V, 3]`` as the file gives them.
    vertex_ids : the file's vertex ids ``[V]`` (edges refer to positions, not ids).
    sequential : odometry edges ``i -> i+1``, sorted by ``i``.
    loops : loop-closure edges (any other edge).
    """

    vertices: np.ndarray
    vertex_ids: np.ndarray
    sequential: list[Edge] = field(default_factory=list)
    loops: list[Edge] = field(default_factory=list)

    @property
    def n_vertices(self) -> int:
        """Number of vertices."""
        return int(self.vertices.shape[0])

    @property
    def edges(self) -> list[Edge]:
        """All edges: sequential, then loops."""
        return [*self.sequential, *self.loops]


class NoReturn(NamedTuple):
    """What a log's no-return readings are: ``marker``, the reading a sensor writes for "no
    echo" (None where the format says it, e.g. ``inf`` or its maximum range); ``readings``, how
    many there are; ``free_to``, how far each is taken as free space [m]."""

    marker: float | None
    readings: int
    free_to: float


def detect_no_return(ranges: np.ndarray) -> tuple[float, float] | None:
    """The no-return marker of a log's finite readings ``ranges``, and the lowest reading that
    counts as one: ``(marker, threshold)``, or None.

    Lasers write "no echo" as one fixed value at or above their maximum range (CARMEN's 81.83 or
    81.91 m, SICK's 32.767 m, 50 m): the log's largest reading, repeated. A largest reading that
    is a real far wall is not taken for one: noise spreads a wall's readings over many values
    just below it. So the largest reading ``m`` is a marker when it occurs at least 3 times, at
    least as often as all readings between 0.9 m and the marker's band (the readings within 0.2%
    below ``m``, which are no-return too), and in at most half of the readings.
    """
    r = np.asarray(ranges, dtype=float).ravel()
    r = r[np.isfinite(r) & (r > 0)]
    if r.size == 0:
        return None
    m = float(r.max())
    threshold = m * (1.0 - _MARKER_BAND)
    at_max = int(np.count_nonzero(r == m))
    below = int(np.count_nonzero((r >= 0.9 * m) & (r < threshold)))
    if at_max < 3 or at_max < below or 2 * at_max > r.size:  # a marker leaves most readings
        return None
    return m, float(r[r >= threshold].min())


def mark_no_return(
    scans: list[Scan], no_return_range: float | None
) -> tuple[list[Scan], NoReturn | None]:
    """The scans with each sensor model's no-return readings marked: its ``max_range`` lowered
    to the detected marker's band (:func:`detect_no_return`, over the scans of that sensor) and
    its ``no_return_range`` set; and what was found (None when no reading is a no-return)."""
    by_sensor: dict[int, list[int]] = {}
    for k, s in enumerate(scans):
        by_sensor.setdefault(id(s.sensor), []).append(k)
    new: dict[int, SensorModel] = {}
    marker, count = None, 0
    for key, idx in by_sensor.items():
        sensor = scans[idx[0]].sensor
        ranges = np.concatenate([scans[k].ranges for k in idx])
        found = detect_no_return(ranges)
        max_range = sensor.max_range
        if found is not None:
            marker, max_range = found[0], min(max_range, found[1])
        with np.errstate(invalid="ignore"):
            count += int(np.count_nonzero(ranges >= max_range))
        new[key] = replace(sensor, max_range=max_range, no_return_range=no_return_range)
    scans = [replace(s, sensor=new[id(s.sensor)]) for s in scans]
    if count == 0:
        return scans, None
    free_to = min(sensor.free_length for sensor in new.values())
    return scans, NoReturn(marker, count, free_to)


@dataclass(frozen=True, eq=False)
class Log:
    """Scans and poses read from a log file.

    Parameters
    ----------
    scans : the laser scans; ``Scan.pose`` is the pose the file gives for the scan (robot frame;
        the laser's mounting offset is in ``Scan.sensor.mount``); ``pose_cov`` zeros unless the
        file gives it.
    source : the file read.
    format : the reader's name in :data:`gpom.io.READERS`.
    sensor : the sensor model of most scans, built from what the file says.
    odometry : the file's odometry poses ``[K, 3]``, or None.
    odometry_times : their timestamps ``[K]`` [s], or None.
    graph : the pose graph (g2o), or None.
    scan_vertex : for each scan, the index of its vertex in ``graph.vertices``, ``[N]``, or None.
    skipped : counts of what was read but not used (unknown message types, dropped scans).
    no_return : the log's no-return readings (:class:`NoReturn`), or None if it has none.
    """

    scans: list[Scan]
    source: str
    format: str
    sensor: SensorModel | None = None
    odometry: np.ndarray | None = None
    odometry_times: np.ndarray | None = None
    graph: PoseGraph | None = None
    scan_vertex: np.ndarray | None = None
    skipped: dict[str, int] = field(default_factory=dict)
    no_return: NoReturn | None = None

    def __len__(self) -> int:
        return len(self.scans)

    @property
    def pose_size(self) -> int:
        """The length of the scans' poses: 3 (2-D), 6 (3-D)."""
        return int(self.scans[0].pose.size) if self.scans else 3

    @property
    def poses(self) -> np.ndarray:
        """The scans' poses, ``[N, 3]`` (3-D: ``[N, 6]``)."""
        n = self.pose_size
        return np.array([s.pose for s in self.scans]).reshape(-1, n)

    @property
    def pose_covs(self) -> np.ndarray:
        """The scans' pose covariances, ``[N, 3, 3]`` (3-D: ``[N, 6, 6]``)."""
        n = self.pose_size
        return np.array([s.pose_cov for s in self.scans]).reshape(-1, n, n)

    @property
    def timestamps(self) -> np.ndarray:
        """The scans' timestamps ``[N]`` [s] (NaN where unknown)."""
        return np.array(
            [np.nan if s.timestamp is None else s.timestamp for s in self.scans], dtype=float
        )

    def with_poses(self, poses: np.ndarray, covs: np.ndarray | None = None) -> Log:
        """A copy whose scans have new poses ``[N, P]`` and covariances ``[N, P, P]`` (``P`` the
        poses' length, 3 or 6).

        ``covs=None`` keeps each scan's covariance. For a pose graph's result indexed by vertex,
        pass ``poses[log.scan_vertex]``.
        """
        poses = np.asarray(poses, dtype=float)
        n, p = len(self.scans), self.pose_size
        if poses.shape != (n, p):
            raise InputError(f"Log.with_poses: expected poses [{n}, {p}], got {poses.shape}")
        if covs is not None:
            covs = np.asarray(covs, dtype=float)
            if covs.shape != (n, p, p):
                raise InputError(f"Log.with_poses: expected covs [{n}, {p}, {p}], got {covs.shape}")
            covs = 0.5 * (covs + np.swapaxes(covs, -1, -2))
        scans = [
            replace(s, pose=poses[k], pose_cov=s.pose_cov if covs is None else covs[k])
            for k, s in enumerate(self.scans)
        ]
        return replace(self, scans=scans)

    def with_sensor(self, sensor: SensorModel) -> Log:
        """A copy in which every scan uses ``sensor``."""
        return replace(self, scans=[replace(s, sensor=sensor) for s in self.scans], sensor=sensor)

    def subset(self, index: slice | np.ndarray | list[int]) -> Log:
        """A copy holding only the scans ``index`` selects (the graph and odometry are kept)."""
        picked = np.arange(len(self.scans))[index]
        scans = [self.scans[k] for k in picked]
        vertex = None if self.scan_vertex is None else self.scan_vertex[picked]
        return replace(self, scans=scans, scan_vertex=vertex)


def most_common_sensor(scans: list[Scan]) -> SensorModel | None:
    """The sensor model shared by most scans (None for no scans)."""
    if not scans:
        return None
    counts = Counter(id(s.sensor) for s in scans)
    best = counts.most_common(1)[0][0]
    return next(s.sensor for s in scans if id(s.sensor) == best)
