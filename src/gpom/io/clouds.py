"""Folders of 3-D scans with a poses file: the KITTI odometry layout and the like.

A folder of scans in the sensor's frame, one file per scan, and a text file of the sensor's pose
at each, in the scans' order (numeric order of the number their names end with):

* scans: KITTI Velodyne ``.bin`` files (``float32`` ``x y z reflectance``) or ``.pcd`` files
  (their ``VIEWPOINT`` ignored), in the folder or in its ``velodyne/`` subfolder;
* poses (:func:`read_poses_file`): one line per scan, either KITTI's 12 numbers (the 3 x 4
  matrix ``[R | t]`` row by row) or TUM's 8 (``time x y z qx qy qz qw``, as ``evo`` writes
  them), in ``poses.txt`` beside the scans or given as ``poses=``; a KITTI sequence folder
  ``sequences/NN`` also finds ``poses/NN.txt`` of the odometry dataset;
* calibration (KITTI's ``calib.txt`` with its ``Tr:`` line, the Velodyne-to-camera transform):
  KITTI's poses are of the left camera, so with a calibration the scans' poses become
  ``Tr^-1 P_i Tr``, the Velodyne's poses in the frame of the first Velodyne scan (z up, as kiss-
  icp and KITTI's LiDAR users take them);
* times: KITTI's ``times.txt`` (one number per scan), else the TUM file's times.

Each scan is read by :func:`gpom.io.pcd.cloud_scan` (points in the sensor's frame): no-return
readings at ``max_range``, NaN and inf points dropped with one warning per file. The poses carry
no covariance (SLAM-corrected); set one with :meth:`~gpom.io.log.Log.with_poses`.

Class labels, when the folder has them (points dropped as invalid drop their labels too):

* ``labels/NNNNNN.label`` beside ``velodyne/NNNNNN.bin`` (SemanticKITTI,
  :func:`read_semantickitti_labels`): one ``uint32`` a point, the semantic class in its lower 16
  bits (kept as :attr:`~gpom.core.scan.Scan.labels`), the instance in its upper 16 (not kept);
  without ``labels/``, a ``.pcd`` scan's ``label`` field;
* ``probabilities/NNNNNN.npy`` (:func:`read_label_probabilities`): a ``[points, classes]`` float
  array a scan, a segmentation network's class probabilities (kept as
  :attr:`~gpom.core.scan.Scan.label_probabilities`).

With ``labels/`` (or ``probabilities/``), every scan read needs its file there, one entry a
point of its scan file (a count that differs is an error naming both).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from gpom.core.geometry import quaternion_transform, rotation_rpy
from gpom.core.scan import SensorModel
from gpom.errors import InputError
from gpom.io.log import Log
from gpom.io.pcd import cloud_scan, numbered_files, pcd_cloud

__all__ = [
    "SCAN_SUFFIXES",
    "read_cloud_folder",
    "read_kitti_calibration",
    "read_label_probabilities",
    "read_poses_file",
    "read_semantickitti_labels",
    "read_velodyne_bin",
    "scan_folder",
]

#: Scan files a folder may hold.
SCAN_SUFFIXES = (".bin", ".pcd")

#: How far a row of class probabilities may sum from 1 and be normalised (farther: an error).
PROBABILITY_SUM_TOLERANCE = 1e-3


def _numbers(tokens: list[str], where: str) -> np.ndarray:
    try:
        values = np.array([float(t) for t in tokens])
    except ValueError:
        raise InputError(f"{where}: not a number in {' '.join(tokens)!r}") from None
    if not np.all(np.isfinite(values)):
        raise InputError(f"{where}: NaN or inf in {' '.join(tokens)!r}")
    return values


def read_poses_file(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """The poses ``[N, 4, 4]`` (homogeneous transforms) of a KITTI or TUM poses file, and the
    TUM file's times ``[N]`` (None for KITTI). Blank lines and ``#`` comments are skipped; every
    pose line must be of the same kind."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such poses file")
    poses, times, kind = [], [], None
    with path.open() as fh:
        for lineno, line in enumerate(fh, 1):
            tokens = line.split()
            if not tokens or tokens[0].startswith("#"):
                continue
            where = f"{path}:{lineno}"
            this = {12: "kitti", 8: "tum"}.get(len(tokens))
            if this is None:
                raise InputError(
                    f"{where}: expected 12 numbers (KITTI: the 3 x 4 pose row by row) or 8 (TUM: "
                    f"time x y z qx qy qz qw), got {len(tokens)}"
                )
            if kind is not None and this != kind:
                raise InputError(f"{where}: a {this.upper()} line in a {kind.upper()} poses file")
            kind = this
            v = _numbers(tokens, where)
            T = np.eye(4)
            if kind == "kitti":
                T[:3] = v.reshape(3, 4)
                if not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-3):
                    raise InputError(f"{where}: the rotation is not orthonormal")
            else:
                try:
                    T = quaternion_transform(v[1:4], v[[7, 4, 5, 6]])  # w, x, y, z
                except ValueError as exc:
                    raise InputError(f"{where}: field qx qy qz qw: {exc}") from None
                times.append(v[0])
            poses.append(T)
    if not poses:
        raise InputError(f"{path}: no poses")
    return np.array(poses), (np.array(times) if kind == "tum" else None)


def read_kitti_calibration(path: str | Path) -> np.ndarray:
    """The Velodyne-to-camera transform ``[4, 4]`` of a KITTI ``calib.txt`` (its ``Tr:`` line;
    ``Tr_velo_to_cam:`` of the raw data's ``calib_velo_to_cam.txt`` style also)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such calibration file")
    with path.open() as fh:
        for lineno, line in enumerate(fh, 1):
            name, _, rest = line.partition(":")
            if name.strip() in ("Tr", "Tr_velo_to_cam"):
                v = _numbers(rest.split(), f"{path}:{lineno}")
                if len(v) != 12:
                    raise InputError(f"{path}:{lineno}: field Tr: 12 numbers, got {len(v)}")
                T = np.eye(4)
                T[:3] = v.reshape(3, 4)
                return T
    raise InputError(f"{path}: field Tr: no 'Tr:' line (the Velodyne-to-camera transform)")


def read_velodyne_bin(path: str | Path) -> np.ndarray:
    """The points ``[N, 3]`` of a KITTI Velodyne scan (``float32`` ``x y z reflectance``)."""
    path = Path(path)
    raw = np.fromfile(path, dtype="<f4")
    if raw.size % 4:
        raise InputError(
            f"{path}: {path.stat().st_size} bytes, not whole points of 4 float32 "
            "(x y z reflectance)"
        )
    return raw.reshape(-1, 4)[:, :3].astype(float)


def read_semantickitti_labels(
    path: str | Path, n_points: int | None = None, scan: str | Path | None = None
) -> np.ndarray:
    """The semantic class ids ``int64 [N]`` of a SemanticKITTI ``.label`` file (``uint32`` a
    point: the class in the lower 16 bits, the instance in the upper 16, dropped).
    ``n_points``: the point count of the scan file ``scan``, which the file's must equal."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such label file")
    size = path.stat().st_size
    if size % 4:
        raise InputError(f"{path}: {size} bytes, not whole labels of one uint32 each")
    raw = np.fromfile(path, dtype="<u4")
    if n_points is not None and raw.size != n_points:
        of = f" of {scan}" if scan is not None else ""
        raise InputError(f"{path}: {raw.size} labels for the {n_points} points{of}")
    return (raw & 0xFFFF).astype(np.int64)


def read_label_probabilities(
    path: str | Path, n_points: int | None = None, scan: str | Path | None = None
) -> np.ndarray:
    """The class probabilities ``[N, K]`` of one scan's ``.npy`` file, each row normalised to sum
    to 1 (a row must sum within :data:`PROBABILITY_SUM_TOLERANCE` of 1). ``n_points``: the
    point count of the scan file ``scan``, which the file's rows must equal."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such probabilities file")
    try:
        p = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as err:
        raise InputError(f"{path}: not a readable .npy file ({err})") from None
    if p.ndim != 2 or p.dtype.kind not in "fiu":
        raise InputError(f"{path}: expected a [points, classes] array of numbers, got {p.shape}")
    if n_points is not None and p.shape[0] != n_points:
        of = f" of {scan}" if scan is not None else ""
        raise InputError(
            f"{path}: {p.shape[0]} rows of probabilities for the {n_points} points{of}"
        )
    p = p.astype(float)
    bad = ~np.all(np.isfinite(p) & (p >= 0), axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InputError(f"{path}: row {k}: NaN, inf or a negative probability")
    sums = p.sum(axis=1)
    off = np.abs(sums - 1.0) > PROBABILITY_SUM_TOLERANCE
    if off.any():
        k = int(np.flatnonzero(off)[0])
        raise InputError(
            f"{path}: row {k} sums to {sums[k]:.6g}, not 1 (within {PROBABILITY_SUM_TOLERANCE:g}); "
            f"{int(off.sum())} rows are off"
        )
    return p / sums[:, None]


def scan_folder(folder: str | Path) -> Path | None:
    """Where the scans of ``folder`` are (the folder or its ``velodyne/``), or None."""
    folder = Path(folder)
    for where in (folder / "velodyne", folder):
        if where.is_dir() and any(p.suffix.lower() in SCAN_SUFFIXES for p in where.iterdir()):
            return where
    return None


def _poses_path(folder: Path) -> Path:
    here = folder / "poses.txt"
    if here.is_file():
        return here
    if re.fullmatch(r"\d+", folder.name):  # dataset/sequences/NN -> dataset/poses/NN.txt
        kitti = folder.parent.parent / "poses" / f"{folder.name}.txt"
        if kitti.is_file():
            return kitti
    raise InputError(
        f"{folder}: no poses file (poses.txt beside the scans, or KITTI's poses/NN.txt); "
        "give one with poses="
    )


def read_cloud_folder(
    folder: str | Path,
    sensor: SensorModel | None = None,
    *,
    poses: str | Path | None = None,
    calibration: str | Path | None = None,
    select: slice | None = None,
) -> Log:
    """The scans of a folder with a poses file (see the module notes) as one
    :class:`~gpom.io.log.Log` of format ``clouds``.

    ``poses``: the poses file, a path or a name in the folder (None: ``poses.txt`` or KITTI's
    ``poses/NN.txt``; ``gpom map --set reader.poses=odom_poses.txt``);
    ``calibration``: KITTI's ``calib.txt`` (None: the one beside the scans, if any; without one
    the poses are the sensor's own); ``select``: which scans to read, in order (None: all; the
    log is what reading all and taking ``log.subset(select)`` gives, without reading the rest).
    Class labels from ``labels/`` and class probabilities from ``probabilities/`` (module
    notes), when the folder has them.
    """
    folder = Path(folder)
    where = scan_folder(folder)
    if where is None:
        suffixes = ", ".join(SCAN_SUFFIXES)
        raise InputError(f"{folder}: no scan files ({suffixes}) here or in velodyne/")
    files = numbered_files(where, SCAN_SUFFIXES)
    if poses is not None:
        poses_path = Path(poses)
        if not poses_path.is_absolute() and not poses_path.exists():
            poses_path = folder / poses_path  # a name in the folder
    else:
        poses_path = _poses_path(folder)
    T, times = read_poses_file(poses_path)
    if len(T) != len(files):
        raise InputError(
            f"{poses_path}: {len(T)} poses for {len(files)} scans in {where}; one pose per scan"
        )
    calib = Path(calibration) if calibration is not None else folder / "calib.txt"
    if calibration is not None or calib.is_file():
        Tr = read_kitti_calibration(calib)
        T = np.linalg.inv(Tr) @ T @ Tr
    kitti_times = folder / "times.txt"
    if times is None and kitti_times.is_file():
        times = np.atleast_1d(np.loadtxt(kitti_times, dtype=float))
        if len(times) != len(files):
            raise InputError(f"{kitti_times}: {len(times)} times for {len(files)} scans")
    sensor = sensor or SensorModel()
    label_dir, prob_dir = folder / "labels", folder / "probabilities"
    scans = []
    for k in range(len(files))[select or slice(None)]:
        path = files[k]
        labels, probabilities = None, None
        if path.suffix.lower() == ".bin":
            points = read_velodyne_bin(path)
        else:
            points, labels, _ = pcd_cloud(path)
        if label_dir.is_dir():
            labels = read_semantickitti_labels(label_dir / f"{path.stem}.label", len(points), path)
        if prob_dir.is_dir():
            probabilities = read_label_probabilities(
                prob_dir / f"{path.stem}.npy", len(points), path
            )
        pose = np.concatenate([T[k, :3, 3], rotation_rpy(T[k, :3, :3])])
        scans.append(
            cloud_scan(
                points,
                pose,
                sensor,
                points_frame="sensor",
                timestamp=None if times is None else float(times[k]),
                source=str(path),
                labels=labels,
                label_probabilities=probabilities,
            )
        )
    return Log(scans=scans, source=str(folder), format="clouds", sensor=sensor)
