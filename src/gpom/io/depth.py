"""Folders of depth-camera frames (RGB-D data sets) as 3-D scans: 7-Scenes, TUM RGB-D, ScanNet.

A depth frame is a 16-bit single-channel PNG whose pixels hold the depth (the distance along
the optical axis) in units of ``1 / depth_scale`` m. Three layouts, told apart by their files
(:func:`depth_layout`):

* ``7scenes`` (Microsoft 7-Scenes, as tsdf-fusion packages it): ``frame-NNNNNN.depth.png``
  (millimetres), ``frame-NNNNNN.pose.txt`` (the 4 x 4 camera-to-world transform) and
  ``camera-intrinsics.txt`` (the 3 x 3 matrix ``K``); or a scene as 7-Scenes ships it, its
  sequences' frames in ``seq-NN/`` folders (one world frame for them all, read in sequence
  order), without an intrinsics file: 7-Scenes' stated Kinect intrinsics,
  :data:`SEVEN_SCENES_INTRINSICS` (fx = fy = 585, cx = 320, cy = 240), unless a
  ``camera-intrinsics.txt`` is there (or in the first sequence) or ``intrinsics=`` says;
* ``tum`` (TUM RGB-D): ``depth.txt`` (lines ``timestamp filename``, ``#`` comments),
  ``groundtruth.txt`` (``timestamp tx ty tz qx qy qz qw``, the camera's pose) and the PNGs it
  names (5000 per metre). Each frame takes the ground-truth pose nearest in time, if within
  ``max_time_difference`` (0.02 s, as TUM's ``associate.py``); frames without one are dropped
  with one warning. TUM ships no intrinsics file: TUM's recommended set for its registered
  depth images, :data:`TUM_INTRINSICS` (fx = fy = 525, cx = 319.5, cy = 239.5), unless a
  ``camera-intrinsics.txt`` is there or ``intrinsics=`` says;
* ``scannet`` (ScanNet's ``SensReader`` export): ``depth/N.png`` (millimetres), ``pose/N.txt``
  (4 x 4 camera-to-world) and ``intrinsic/intrinsic_depth.txt`` (4 x 4, ``K`` its top-left
  3 x 3). Frames whose pose holds inf or NaN (tracking lost) are dropped with one warning.

Each kept pixel ``(u, v)`` (every ``pixel_stride``-th column and row from the top-left
corner, :data:`PIXEL_STRIDE` = 4 by default: 19,200 rays from a 640 x 480 frame) is a ray from
the camera centre through the pixel, ``z K^-1 [u, v, 1]`` for its depth ``z``, and becomes a
beam of range ``|p|`` and ``(azimuth, elevation)`` in the sensor frame
(:func:`gpom.io.pcd.cloud_scan`). Pixels reading 0 or 65535 (no measurement) are dropped and
counted in ``Log.skipped["invalid_readings"]``, with one warning per log. A reading whose range is
at or beyond the sensor's ``max_range`` (:data:`MAX_RANGE`, 4 m: a Kinect's specified range) is
no hit: free space along its ray up to ``max_range`` (the surface is farther).

Frames: the camera frame of the files is the optical one (x right, y down, z forward). A scan's
pose is the camera's pose with its axes named as a robot's body (x forward along the optical
axis, y left, z up; the sensor mount is the identity), so that a beam's azimuth and elevation
are its angles left and up of the optical axis. The world is the data set's, turned so that
its up axis is +z (``up``; ``auto``: the data set axis nearest the cameras' mean up direction,
which is ``-y`` for 7-Scenes, whose world has y down, as a camera's optical frame);
``up="+z"`` keeps the data set's world as it is.

Noise (Nguyen, Izadi and Lovell 2012, a Kinect): the depth's standard deviation grows with the
depth, :func:`kinect_depth_std` ``0.0012 + 0.0019 (z - 0.4)^2`` m, and along a ray it is
``r / z`` times that. A :class:`~gpom.core.scan.SensorModel` has one ``range_std``, so each
frame's sensor model takes the median of its hits' standard deviations (frames whose medians
agree to 0.1 mm share one model); nearer hits of the frame are given more noise than they
have, farther ones less (at 4 m the model says 2.6 cm). The lateral noise, about 0.8 pixels
(the same paper), is the ``bearing_std`` ``0.8 / f`` rad. ``--sensor range_std=V`` sets one
value for every frame instead. The poses carry no covariance.
"""

from __future__ import annotations

import logging
import re
from collections import Counter
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from gpom.core.geometry import quaternion_transform, rotation_matrix, rotation_rpy
from gpom.core.scan import SensorModel
from gpom.errors import InputError
from gpom.io._text import Line, Tally, counted, open_text, text_lines
from gpom.io.log import Log, NoReturn, most_common_sensor
from gpom.io.pcd import cloud_scan, numbered_files

__all__ = [
    "DEPTH_SCALES",
    "INVALID_DEPTHS",
    "LAYOUTS",
    "MAX_RANGE",
    "PIXEL_STRIDE",
    "SEVEN_SCENES_INTRINSICS",
    "TUM_INTRINSICS",
    "camera_pose",
    "depth_layout",
    "depth_points",
    "kinect_depth_std",
    "read_depth_folder",
    "read_depth_png",
    "read_intrinsics",
]

logger = logging.getLogger(__name__)

LAYOUTS = ("7scenes", "tum", "scannet")
"""The layouts :func:`read_depth_folder` reads."""

DEPTH_SCALES = {"7scenes": 1000.0, "tum": 5000.0, "scannet": 1000.0}
"""Depth units per metre of each layout (``depth_scale=`` overrides)."""

PIXEL_STRIDE = 4
"""Every how many pixels a ray is kept, across and down: 4 gives 160 x 120 = 19,200 rays from a
640 x 480 frame."""

MAX_RANGE = 4.0
"""A Kinect's specified range [m]: readings at or beyond it are no hits, free space up to it."""

TUM_INTRINSICS = (525.0, 525.0, 319.5, 239.5)
#: 7-Scenes' Kinect (fx, fy, cx, cy), as the data set's page states them: its scenes ship no
#: intrinsics file.
SEVEN_SCENES_INTRINSICS = (585.0, 585.0, 320.0, 240.0)
#: A 7-Scenes scene's sequence folders (``seq-01``, ...).
_7SCENES_SEQUENCE = re.compile(r"^seq-?(\d+)$", re.IGNORECASE)
"""TUM RGB-D's recommended intrinsics for its registered depth images (ROS's defaults):
``(fx, fy, cx, cy)``."""

INVALID_DEPTHS = (0, 65535)
"""Pixel values that are no measurement."""

LATERAL_STD_PIXELS = 0.8
"""Lateral noise of a Kinect's depth, in pixels (Nguyen et al. 2012)."""

UP_AXES = ("auto", "+x", "-x", "+y", "-y", "+z", "-z")
"""Up axes ``up=`` takes, and ``auto``."""

# the rotation that turns each data set axis into +z (a proper rotation, exact entries)
_UP_ROTATIONS = {
    "+z": np.eye(3),
    "-z": np.diag([1.0, -1.0, -1.0]),
    "+y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
    "-y": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),
    "+x": np.array([[0.0, 0, -1], [0, 1, 0], [1, 0, 0]]),
    "-x": np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]]),
}

# optical (x right, y down, z forward) -> body (x forward, y left, z up) coordinates
_OPTICAL_TO_BODY = np.array([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]])

_7SCENES_DEPTH = re.compile(r"^(.*?)(\d+)\.depth\.png$", re.IGNORECASE)
_GROUNDTRUTH_FIELDS = ("timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw")


def kinect_depth_std(z: np.ndarray | float) -> np.ndarray:
    """The standard deviation [m] of a Kinect's depth reading at depth ``z`` [m] (Nguyen, Izadi
    and Lovell 2012, axial noise): ``0.0012 + 0.0019 (z - 0.4)^2``."""
    z = np.asarray(z, dtype=float)
    return 0.0012 + 0.0019 * (z - 0.4) ** 2


class _Frame(NamedTuple):
    depth: Path
    pose: np.ndarray  # 4 x 4 camera-to-world, optical frame
    timestamp: float | None


# -- the layouts' files ----------------------------------------------------------------------------
def depth_layout(folder: str | Path) -> str | None:
    """The layout of a folder of depth frames (a key of :data:`LAYOUTS`), or None: ``tum`` with
    a ``depth.txt``, ``scannet`` with ``depth/`` and ``pose/`` folders, ``7scenes`` with
    ``*.depth.png`` files (or ``seq-NN`` folders of them)."""
    folder = Path(folder)
    if not folder.is_dir():
        return None
    if (folder / "depth.txt").is_file():
        return "tum"
    if (folder / "depth").is_dir() and (folder / "pose").is_dir():
        return "scannet"
    if _7scenes_folders(folder):
        return "7scenes"
    return None


def _has_7scenes_frames(folder: Path) -> bool:
    return any(_7SCENES_DEPTH.match(p.name) for p in folder.iterdir())


def _7scenes_folders(folder: Path) -> list[Path]:
    """The folders of 7-Scenes frames: ``folder`` itself if it holds frames, else its
    ``seq-NN`` folders that do, in sequence order; [] if neither."""
    if _has_7scenes_frames(folder):
        return [folder]
    found = []
    for p in folder.iterdir():
        m = _7SCENES_SEQUENCE.match(p.name)
        if m and p.is_dir() and _has_7scenes_frames(p):
            found.append((int(m.group(1)), p.name, p))
    return [p for _, _, p in sorted(found)]


def _lines(path: Path, tag: str) -> list[Line]:
    """The non-blank, non-comment lines of a text file, as :class:`Line` s whose tag is
    ``tag`` (the fields follow it)."""
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    out = []
    with open_text(path) as (name, stream):
        for lineno, text in text_lines(name, stream):
            tokens = text.split()
            if tokens and not tokens[0].startswith("#"):
                out.append(Line(name, lineno, [tag, *tokens]))
    return out


def _matrix(path: Path, tag: str, field: str, shapes: Sequence[int]) -> np.ndarray:
    """A square matrix of one of the sizes ``shapes`` written a row a line (or all on one
    line); NaN and inf allowed (the caller decides)."""
    lines = _lines(path, tag)
    rows = [
        line.floats(1, len(line.tokens) - 1, f"{field}[{r}]", finite=False)
        for r, line in enumerate(lines)
    ]
    what = " or ".join(f"{n} x {n}" for n in shapes)
    for n in shapes:
        if len(rows) == 1 and rows[0].size == n * n:
            return rows[0].reshape(n, n)
    n = len(rows)
    if n not in shapes:
        raise InputError(
            f"{path}: {tag} field '{field}': expected {what} numbers, a row a line; got "
            f"{counted(n, 'line')} of {sum(r.size for r in rows)} numbers"
        )
    for r, (line, row) in enumerate(zip(lines, rows, strict=True)):
        if row.size != n:
            raise line.error(
                f"field '{field}[{r}]': expected {n} numbers (row {r} of the {n} x {n} "
                f"matrix), got {row.size}"
            )
    return np.array(rows)


def _check_rigid(T: np.ndarray, path: Path, tag: str) -> None:
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6):
        raise InputError(
            f"{path}: {tag} field 'T[3]': the last row of a rigid transform is "
            f"0 0 0 1, got {' '.join(f'{v:g}' for v in T[3])}"
        )
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-3) or np.linalg.det(R) <= 0:
        raise InputError(f"{path}: {tag} field 'T': the rotation is not orthonormal")


def _pose_file(path: Path) -> np.ndarray:
    """A 4 x 4 camera-to-world transform (NaN or inf entries returned as they are)."""
    T = _matrix(path, "pose", "T", (4,))
    if np.all(np.isfinite(T)):
        _check_rigid(T, path, "pose")
    return T


def read_intrinsics(path: str | Path) -> np.ndarray:
    """The 3 x 3 intrinsic matrix ``K`` of a file holding it (7-Scenes' ``camera-intrinsics.txt``)
    or a 4 x 4 matrix with ``K`` in its top-left corner (ScanNet's ``intrinsic_depth.txt``)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such intrinsics file (the 3 x 3 camera matrix K)")
    K = _matrix(path, "intrinsics", "K", (3, 4))[:3, :3]
    return _check_intrinsics(K, str(path))


def _check_intrinsics(K: np.ndarray, where: str) -> np.ndarray:
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise InputError(f"{where}: intrinsics field 'K': expected 3 x 3 finite numbers")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise InputError(
            f"{where}: intrinsics field 'K': the focal lengths fx = K[0][0], fy = K[1][1] must "
            f"be > 0, got {K[0, 0]:g}, {K[1, 1]:g}"
        )
    if K[1, 0] != 0 or not np.allclose(K[2], [0, 0, 1]):
        raise InputError(
            f"{where}: intrinsics field 'K': not a camera matrix (K[1][0] must be 0 and the "
            f"last row 0 0 1), got {K.tolist()}"
        )
    return K


def _intrinsics(option: Any, folder: Path, layout: str) -> np.ndarray:
    if option is not None:
        if isinstance(option, str | Path):
            return read_intrinsics(option)
        try:
            values = np.asarray(option, dtype=float)
        except (TypeError, ValueError):
            raise InputError(
                f"reader.intrinsics: a file, a 3 x 3 matrix or [fx, fy, cx, cy], got {option!r}"
            ) from None
        if values.shape == (4,):
            fx, fy, cx, cy = values
            values = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
        return _check_intrinsics(values, "reader.intrinsics")
    here = folder / "camera-intrinsics.txt"
    if layout == "scannet":
        return read_intrinsics(folder / "intrinsic" / "intrinsic_depth.txt")
    if layout == "tum" and not here.is_file():
        fx, fy, cx, cy = TUM_INTRINSICS
        return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    sequences = _7scenes_folders(folder) if layout == "7scenes" else []
    if sequences and sequences[0] != folder and not here.is_file():  # a scene of seq-NN folders
        inner = sequences[0] / "camera-intrinsics.txt"
        if inner.is_file():
            return read_intrinsics(inner)
        fx, fy, cx, cy = SEVEN_SCENES_INTRINSICS  # as 7-Scenes ships a scene
        return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    if not here.is_file():
        raise InputError(
            f"{here}: no such intrinsics file (the 3 x 3 camera matrix K); add it, or give the "
            "camera's as the reader option intrinsics=[fx, fy, cx, cy] (gpom map: --set "
            "reader.intrinsics=[585,585,320,240], 7-Scenes' Kinect)"
        )
    return read_intrinsics(here)


def _7scenes_frames(folder: Path) -> list[_Frame]:
    frames = []
    for here in _7scenes_folders(folder):
        found = []
        for p in here.iterdir():
            m = _7SCENES_DEPTH.match(p.name)
            if m and p.is_file():
                pose = here / f"{m.group(1)}{m.group(2)}.pose.txt"
                found.append((int(m.group(2)), p.name, p, pose))
        for _, _, depth, pose in sorted(found):
            if not pose.is_file():
                raise InputError(f"{pose}: no such pose file (the pose of {depth.name})")
            frames.append(_Frame(depth, _pose_file(pose), None))
    return frames


def _scannet_frames(folder: Path) -> list[_Frame]:
    frames = []
    for depth in numbered_files(folder / "depth", (".png",)):
        pose = folder / "pose" / f"{depth.stem}.txt"
        if not pose.is_file():
            raise InputError(f"{pose}: no such pose file (the pose of depth/{depth.name})")
        frames.append(_Frame(depth, _pose_file(pose), None))
    return frames


def _groundtruth(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """TUM's ground truth: times ``[M]`` and camera-to-world transforms ``[M, 4, 4]``."""
    times, poses = [], []
    for line in _lines(path, "groundtruth"):
        if len(line.tokens) != 9:
            raise line.error(
                f"expected 8 fields ({' '.join(_GROUNDTRUTH_FIELDS)}), got {len(line.tokens) - 1}"
            )
        try:
            v = np.array(line.tokens[1:], dtype=float)
        except ValueError:
            v = None
        if v is None or not np.all(np.isfinite(v)):  # name the field at fault
            v = np.array([line.float(k + 1, f) for k, f in enumerate(_GROUNDTRUTH_FIELDS)])
        try:
            poses.append(quaternion_transform(v[1:4], v[[7, 4, 5, 6]]))  # w, x, y, z
        except ValueError as exc:
            raise line.error(f"field 'qx qy qz qw': {exc}") from None
        times.append(v[0])
    if not times:
        raise InputError(f"{path}: no poses")
    return np.array(times), np.array(poses)


def _tum_frames(folder: Path, max_time_difference: float, skipped: Counter[str]) -> list[_Frame]:
    gt_path = folder / "groundtruth.txt"
    if not gt_path.is_file():
        raise InputError(f"{gt_path}: no such file (TUM's ground-truth poses of the camera)")
    t_gt, T_gt = _groundtruth(gt_path)
    order = np.argsort(t_gt, kind="stable")
    t_gt, T_gt = t_gt[order], T_gt[order]
    frames, unposed = [], Tally()
    for line in _lines(folder / "depth.txt", "depth"):
        if len(line.tokens) != 3:
            raise line.error(f"expected 2 fields (timestamp filename), got {len(line.tokens) - 1}")
        t = line.float(1, "timestamp")
        depth = folder / line.tokens[2]
        if not depth.is_file():
            raise line.error(f"field 'filename': no such file {depth}")
        k = int(np.searchsorted(t_gt, t))
        near = [j for j in (k - 1, k) if 0 <= j < t_gt.size]
        j = min(near, key=lambda j: abs(t_gt[j] - t))
        if abs(t_gt[j] - t) > max_time_difference:
            unposed.add(line.where("timestamp"))
            continue
        frames.append(_Frame(depth, T_gt[j], t))
    if unposed:
        skipped["no_pose"] = unposed.count
        logger.warning(
            "%s: %s without a ground-truth pose within %g s dropped, first at %s",
            folder,
            counted(unposed.count, "depth frame"),
            max_time_difference,
            unposed.first,
        )
    return frames


# -- a frame's rays --------------------------------------------------------------------------------
def _pillow() -> Any:
    try:
        from PIL import Image
    except ImportError as err:
        raise InputError(
            "reading depth frames (16-bit PNG) needs Pillow: pip install 'gpom[depth]'"
        ) from err
    return Image


def read_depth_png(path: str | Path) -> np.ndarray:
    """The raw values ``[H, W]`` (``uint16``) of a 16-bit single-channel depth PNG (Pillow,
    ``pip install 'gpom[depth]'``)."""
    path = Path(path)
    Image = _pillow()
    if not path.is_file():
        raise InputError(f"{path}: no such depth image")
    try:
        with Image.open(path) as im:
            mode = im.mode
            fmt = im.format
            data = np.array(im)
    except (OSError, ValueError, SyntaxError) as err:  # Pillow's kinds for unreadable files
        raise InputError(f"{path}: not a readable image ({err})") from err
    # Pillow reads 16-bit greyscale PNGs as I;16 (older versions: I, 32-bit)
    sixteen = mode.startswith("I;16") or (
        mode == "I" and fmt == "PNG" and data.size and data.min() >= 0 and data.max() <= 65535
    )
    if not sixteen or data.ndim != 2:
        raise InputError(
            f"{path}: field 'mode': a depth image is 16-bit single channel, this one is {mode} "
            f"({fmt}, shape {data.shape})"
        )
    return data.astype(np.uint16)


def depth_points(
    depth: np.ndarray, K: np.ndarray, depth_scale: float, pixel_stride: int = PIXEL_STRIDE
) -> tuple[np.ndarray, int]:
    """The points ``[N, 3]`` in the camera's optical frame (x right, y down, z forward) of every
    ``pixel_stride``-th pixel (across and down, from the top-left) of a depth image of raw
    values ``depth [H, W]`` (``depth_scale`` per metre) with intrinsics ``K``: ``z K^-1 [u, v,
    1]``, ``u`` the column and ``v`` the row; and how many of those pixels are invalid
    (:data:`INVALID_DEPTHS`), which are left out."""
    raw = np.asarray(depth)[::pixel_stride, ::pixel_stride]
    v, u = np.mgrid[0 : depth.shape[0] : pixel_stride, 0 : depth.shape[1] : pixel_stride]
    ok = ~np.isin(raw, INVALID_DEPTHS)
    z = raw[ok].astype(float) / depth_scale
    pixels = np.column_stack([u[ok], v[ok], np.ones(z.size)])
    rays = pixels @ np.linalg.inv(K).T  # z component 1: K's last row is 0 0 1
    return rays * (z / rays[:, 2])[:, None], int(raw.size - z.size)


def camera_pose(T: np.ndarray) -> np.ndarray:
    """gpom's 6-D pose ``(x, y, z, roll, pitch, yaw)`` of a 4 x 4 transform ``T``: its rotation
    first made exactly orthonormal (the nearest rotation; files give a few digits), then
    :func:`gpom.core.geometry.rotation_rpy`, exact also where that is not (pitch +-90 degrees:
    roll 0, the turn about the vertical all in yaw), so that
    :func:`gpom.core.geometry.rotation_matrix` of the angles is the rotation."""
    T = np.asarray(T, dtype=float)
    U, _, Vt = np.linalg.svd(T[:3, :3])
    R = U @ Vt
    if np.linalg.det(R) < 0:
        raise InputError(f"camera_pose: a reflection, not a rotation: {T[:3, :3].tolist()}")
    rpy = rotation_rpy(R)
    if not np.allclose(rotation_matrix(rpy), R, atol=1e-9):
        pitch = -np.pi / 2 if R[2, 0] > 0 else np.pi / 2
        rpy = np.array([0.0, pitch, np.arctan2(-R[0, 1], R[1, 1])])
    return np.concatenate([T[:3, 3], rpy])


def _up(option: str, poses: list[np.ndarray], folder: Path) -> np.ndarray:
    if option not in UP_AXES:
        raise InputError(f"reader.up: one of {', '.join(UP_AXES)}, got {option!r}")
    if option == "auto":
        mean_up = -np.mean([T[:3, 1] for T in poses], axis=0)  # optical y is down
        k = int(np.argmax(np.abs(mean_up)))
        option = ("+" if mean_up[k] > 0 else "-") + "xyz"[k]
        if abs(mean_up[k]) < 0.5:  # the cameras agree on no up
            option = "+z"
        logger.info("%s: the world's up axis taken as %s (the cameras' mean up)", folder, option)
    return _UP_ROTATIONS[option]


# -- the reader ------------------------------------------------------------------------------------
def read_depth_folder(
    folder: str | Path,
    sensor: SensorModel | None = None,
    *,
    layout: str | None = None,
    pixel_stride: int = PIXEL_STRIDE,
    depth_scale: float | None = None,
    intrinsics: Any = None,
    up: str = "auto",
    max_time_difference: float = 0.02,
    select: slice | None = None,
) -> Log:
    """The depth frames of a folder (see the module notes) as the 3-D scans of one
    :class:`~gpom.io.log.Log` of format ``depth``, in the frames' order (number, or
    ``depth.txt``'s).

    Parameters
    ----------
    folder : the folder of frames.
    sensor : one sensor model for every frame (its mount is set to the identity); None: a
        Kinect's, the range noise at each frame's depth (module notes), ``max_range``
        :data:`MAX_RANGE` (``--sensor max_range=V`` to change it).
    layout : ``7scenes``, ``tum`` or ``scannet``; None: :func:`depth_layout`.
    pixel_stride : every how many pixels a ray is kept, across and down (:data:`PIXEL_STRIDE`,
        4: 19,200 rays from a 640 x 480 frame; 1: every pixel).
    depth_scale : depth units per metre; None: the layout's (:data:`DEPTH_SCALES`: 1000, TUM
        5000).
    intrinsics : the camera matrix: a file (3 x 3, or 4 x 4 with ``K`` top-left), a 3 x 3
        matrix or ``(fx, fy, cx, cy)``; None: the layout's file (TUM: :data:`TUM_INTRINSICS`
        unless a ``camera-intrinsics.txt`` is there).
    up : the data set's axis that points up (``+x`` .. ``-z``), turned into +z; ``auto``: the
        axis nearest the cameras' mean up direction; ``+z`` keeps the data set's world.
    max_time_difference : TUM: the farthest in time a frame's ground-truth pose may be [s].
    select : which frames to read, in order (None: all; the log is ``log.subset(select)`` of
        them all, without decoding the others' PNGs).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: no such folder of depth frames")
    layout = depth_layout(folder) if layout is None else layout
    if layout not in LAYOUTS:
        if layout is None:
            raise InputError(
                f"{folder}: no depth frames (7-Scenes' frame-N.depth.png, TUM's depth.txt, or "
                "ScanNet's depth/ and pose/)"
            )
        raise InputError(f"reader.layout: one of {', '.join(LAYOUTS)}, got {layout!r}")
    if isinstance(pixel_stride, bool) or not isinstance(pixel_stride, int | np.integer):
        raise InputError(f"reader.pixel_stride: a whole number >= 1, got {pixel_stride!r}")
    if pixel_stride < 1:
        raise InputError(f"reader.pixel_stride: a whole number >= 1, got {pixel_stride}")
    scale = DEPTH_SCALES[layout] if depth_scale is None else float(depth_scale)
    if not (np.isfinite(scale) and scale > 0):
        raise InputError(f"reader.depth_scale: depth units per metre, > 0, got {depth_scale!r}")
    if not (np.isfinite(max_time_difference) and max_time_difference >= 0):
        raise InputError(f"reader.max_time_difference: seconds, >= 0, got {max_time_difference!r}")
    skipped: Counter[str] = Counter()
    if layout == "tum":
        frames = _tum_frames(folder, float(max_time_difference), skipped)
    elif layout == "scannet":
        frames = _scannet_frames(folder)
    else:
        frames = _7scenes_frames(folder)
    if not frames:
        raise InputError(f"{folder}: no depth frames with a pose")
    K = _intrinsics(intrinsics, folder, layout)

    bad = [f for f in frames if not np.all(np.isfinite(f.pose))]
    if bad:
        skipped["invalid_pose"] = len(bad)
        logger.warning(
            "%s: %s with inf or NaN in the pose dropped, first %s",
            folder,
            counted(len(bad), "frame"),
            bad[0].depth,
        )
        frames = [f for f in frames if np.all(np.isfinite(f.pose))]
        if not frames:
            raise InputError(f"{folder}: no depth frame has a finite pose")

    A = np.eye(4)
    A[:3, :3] = _up(up, [f.pose for f in frames], folder)
    body = np.eye(4)
    body[:3, :3] = _OPTICAL_TO_BODY.T  # body -> optical coordinates
    lateral = LATERAL_STD_PIXELS / float(np.mean([K[0, 0], K[1, 1]]))
    sensors: dict[float, SensorModel] = {}
    fixed = None if sensor is None else replace(sensor, mount=(0.0,) * 6)
    max_range = MAX_RANGE if fixed is None else fixed.max_range
    invalid, beyond, scans = Tally(), 0, []
    for frame in frames[select or slice(None)]:
        raw = read_depth_png(frame.depth)
        points, n_invalid = depth_points(raw, K, scale, pixel_stride)
        invalid.add(str(frame.depth), n_invalid)
        ranges = np.linalg.norm(points, axis=1)
        hit = ranges < max_range
        beyond += int(np.count_nonzero(~hit))
        if fixed is None:
            std = kinect_depth_std(points[hit, 2]) * ranges[hit] / points[hit, 2]
            key = round(
                float(np.median(std)) if std.size else float(kinect_depth_std(max_range)), 4
            )
            if key not in sensors:
                sensors[key] = SensorModel(
                    range_std=key,
                    bearing_std=lateral,
                    max_range=max_range,
                    mount=(0.0,) * 6,
                    name="depth camera",
                )
            frame_sensor = sensors[key]
        else:
            frame_sensor = fixed
        pose = camera_pose(A @ frame.pose @ body)
        scans.append(
            cloud_scan(
                points @ _OPTICAL_TO_BODY.T,
                pose,
                frame_sensor,
                points_frame="sensor",
                timestamp=frame.timestamp,
                source=str(frame.depth),
            )
        )
    if invalid:
        skipped["invalid_readings"] = invalid.count
        logger.warning(
            "%s: %s dropped (0 or 65535: no measurement), first in %s",
            folder,
            counted(invalid.count, "invalid depth reading"),
            invalid.first,
        )
    main = most_common_sensor(scans)
    no_return = NoReturn(None, beyond, main.free_length) if beyond and main else None
    return Log(
        scans=scans,
        source=str(folder),
        format="depth",
        sensor=main,
        skipped=dict(skipped),
        no_return=no_return,
    )
