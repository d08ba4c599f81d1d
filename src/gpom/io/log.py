"""The one return type of every log reader: :class:`Log` (scans, odometry, pose graph)."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from gpom.errors import InputError
from gpom.scan import Scan, SensorModel

__all__ = ["Edge", "Log", "PoseGraph"]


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

    def __len__(self) -> int:
        return len(self.scans)

    @property
    def poses(self) -> np.ndarray:
        """The scans' poses, ``[N, 3]``."""
        return np.array([s.pose for s in self.scans]).reshape(-1, 3)

    @property
    def pose_covs(self) -> np.ndarray:
        """The scans' pose covariances, ``[N, 3, 3]``."""
        return np.array([s.pose_cov for s in self.scans]).reshape(-1, 3, 3)

    @property
    def timestamps(self) -> np.ndarray:
        """The scans' timestamps ``[N]`` [s] (NaN where unknown)."""
        return np.array(
            [np.nan if s.timestamp is None else s.timestamp for s in self.scans], dtype=float
        )

    def with_poses(self, poses: np.ndarray, covs: np.ndarray | None = None) -> Log:
        """A copy whose scans have new poses ``[N, 3]`` and covariances ``[N, 3, 3]``.

        ``covs=None`` keeps each scan's covariance. For a pose graph's result indexed by vertex,
        pass ``poses[log.scan_vertex]``.
        """
        poses = np.asarray(poses, dtype=float)
        if poses.shape != (len(self.scans), 3):
            raise InputError(
                f"Log.with_poses: expected poses [{len(self.scans)}, 3], got {poses.shape}"
            )
        if covs is not None:
            covs = np.asarray(covs, dtype=float)
            if covs.shape != (len(self.scans), 3, 3):
                raise InputError(
                    f"Log.with_poses: expected covs [{len(self.scans)}, 3, 3], got {covs.shape}"
                )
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
