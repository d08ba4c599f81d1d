"""Point clouds as 3-D scans: PCD files (``pypcd4``, ``pip install 'gpom[pcd]'``) and folders of
them.

A PCD file holds points ``x y z`` and, in its ``VIEWPOINT`` field (``tx ty tz qw qx qy qz``),
the pose of the sensor that took them. :func:`read_pcd` reads one as a :class:`~gpom.core.scan.Scan`
whose pose is the viewpoint (roll, pitch, yaw of its quaternion) and whose beams are the rays
from the sensor to the points, in the sensor's frame (:func:`cloud_scan`). A point at or
beyond the sensor's ``max_range`` is a no-return reading: free space along its ray up to the
sensor's :attr:`~gpom.core.scan.SensorModel.free_length`, no hit (as la3dm and OctoMap truncate
rays at their maximum range). Points whose coordinates are NaN or inf are dropped, with one
warning per file.

``points_frame``: where the points are. ``"world"`` (la3dm's layout, and what PCL writes when a
cloud has been transformed by its viewpoint) or ``"sensor"`` (a raw scan, to be moved by its
viewpoint).

A folder of PCD files (la3dm's layout, ``PREFIX_N.pcd``) is read in the numeric order of ``N``
by :func:`read_pcd_folder`, into one :class:`~gpom.io.log.Log` of format ``pcd``.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np

from gpom.core.geometry import quaternion_rpy, rotation_matrix, rpy_quaternion
from gpom.core.scan import Scan, SensorModel
from gpom.errors import InputError
from gpom.io.log import Log

__all__ = [
    "cloud_scan",
    "numbered_files",
    "pcd_files",
    "pcd_points",
    "quaternion_rpy",
    "read_pcd",
    "read_pcd_folder",
    "rpy_quaternion",
]

log = logging.getLogger(__name__)

FRAMES = ("world", "sensor")


def cloud_scan(
    points: np.ndarray,
    pose: np.ndarray,
    sensor: SensorModel | None = None,
    *,
    pose_cov: np.ndarray | None = None,
    points_frame: str = "world",
    timestamp: float | None = None,
    source: str = "points",
) -> Scan:
    """The 3-D :class:`~gpom.core.scan.Scan` of a point cloud ``points [N, 3]`` taken by a sensor at
    ``pose`` ``(x, y, z, roll, pitch, yaw)`` (the robot's pose; the sensor's mount on it is
    ``sensor.mount``), points in the ``"world"`` or the ``"sensor"`` frame. Each point becomes
    a beam: its range from the sensor and its azimuth and elevation in the sensor's frame.
    Non-finite points are dropped with a warning that names ``source``."""
    if points_frame not in FRAMES:
        raise InputError(f"points_frame: one of {FRAMES}, got {points_frame!r}")
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"{source}: expected points [N, 3], got shape {pts.shape}")
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (6,) or not np.all(np.isfinite(pose)):
        raise InputError(f"{source}: the sensor pose needs 6 finite numbers, got {pose}")
    sensor = sensor or SensorModel()
    finite = np.all(np.isfinite(pts), axis=1)
    if not finite.all():
        log.warning("%s: %d points with NaN or inf dropped", source, int((~finite).sum()))
        pts = pts[finite]
    scan0 = Scan(pose, np.zeros(0), np.zeros((0, 2)), sensor=sensor)
    mount = scan0.mount
    if points_frame == "world":
        # into the robot's frame, then the sensor's
        body = (pts - pose[:3]) @ rotation_matrix(pose[3:])
    else:  # the sensor's frame: through the mount into the robot's
        body = mount[:3] + pts @ rotation_matrix(mount[3:]).T
    local = (body - mount[:3]) @ rotation_matrix(mount[3:])
    ranges = np.linalg.norm(local, axis=1)
    azimuth = np.arctan2(local[:, 1], local[:, 0])
    elevation = np.arctan2(local[:, 2], np.hypot(local[:, 0], local[:, 1]))
    return Scan(
        pose,
        ranges,
        np.column_stack([azimuth, elevation]),
        pose_cov=pose_cov,
        sensor=sensor,
        timestamp=timestamp,
    )


def pcd_points(path: str | Path) -> np.ndarray:
    """The ``x y z`` points ``[N, 3]`` of a PCD file."""
    return _load(Path(path))[0]


def _load(path: Path):
    try:
        from pypcd4 import PointCloud
    except ImportError as err:
        raise InputError(
            f"{path}: reading PCD files needs pypcd4 (pip install 'gpom[pcd]')"
        ) from err
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    try:
        cloud = PointCloud.from_path(path)
    except Exception as err:  # pypcd4 raises many kinds on a bad header or body
        raise InputError(f"{path}: not a readable PCD file ({err})") from err
    fields = list(cloud.fields)
    missing = [f for f in ("x", "y", "z") if f not in fields]
    if missing:
        raise InputError(f"{path}: field FIELDS lacks {', '.join(missing)} (has {fields})")
    return cloud.numpy(("x", "y", "z")).astype(float), cloud


def read_pcd(
    path: str | Path, sensor: SensorModel | None = None, points_frame: str = "world"
) -> Scan:
    """The :class:`~gpom.core.scan.Scan` of one PCD file: its ``x y z`` points seen from its
    ``VIEWPOINT`` (see the module notes)."""
    path = Path(path)
    data, cloud = _load(path)
    viewpoint = np.asarray(cloud.metadata.viewpoint, dtype=float)
    if viewpoint.shape != (7,) or not np.all(np.isfinite(viewpoint)):
        raise InputError(f"{path}: field VIEWPOINT: need 7 finite numbers, got {viewpoint}")
    if not np.linalg.norm(viewpoint[3:]) > 0:
        raise InputError(f"{path}: field VIEWPOINT: the quaternion is zero")
    pose = np.concatenate([viewpoint[:3], quaternion_rpy(viewpoint[3:])])
    return cloud_scan(data, pose, sensor, points_frame=points_frame, source=str(path))


def numbered_files(folder: str | Path, suffixes: tuple[str, ...]) -> list[Path]:
    """The files of ``folder`` with one of ``suffixes``, in the numeric order of the number
    their names end with (``scan_2`` before ``scan_10``; names without one after, by name)."""
    folder = Path(folder)
    files = [p for p in folder.iterdir() if p.suffix.lower() in suffixes and p.is_file()]
    if not files:
        raise InputError(f"{folder}: no {' or '.join(suffixes)} files")

    def order(p: Path) -> tuple:
        m = re.search(r"(\d+)$", p.stem)
        return (0, int(m.group(1)), p.name) if m else (1, 0, p.name)

    return sorted(files, key=order)


def pcd_files(folder: str | Path) -> list[Path]:
    """The PCD files of ``folder`` in :func:`numbered_files`' order."""
    return numbered_files(folder, (".pcd",))


def read_pcd_folder(
    folder: str | Path,
    sensor: SensorModel | None = None,
    points_frame: str = "world",
    *,
    select: slice | None = None,
) -> Log:
    """Every PCD file of ``folder`` (:func:`pcd_files`' order) as the scans of one
    :class:`~gpom.io.log.Log`; a single ``.pcd`` file is a log of one scan. ``select``: which
    files to read, in order (None: all; as ``log.subset(select)`` of them all)."""
    folder = Path(folder)
    files = [folder] if folder.is_file() else pcd_files(folder)
    files = files[select or slice(None)]
    sensor = sensor or SensorModel()
    scans = [read_pcd(p, sensor, points_frame) for p in files]
    return Log(scans=scans, source=str(folder), format="pcd", sensor=sensor)
