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

Class labels: a ``label`` field (``label_field=``) becomes the scan's
:attr:`~gpom.core.scan.Scan.labels`, one class id a point (any integer type, or a float holding
a whole number). ASCII files are read by gpom itself (no ``pypcd4`` needed), with errors naming
the file, line and field; a data row may carry values beyond the ``FIELDS`` the header declares
(Semantic BKI's files end each row with one more value), which are ignored. Binary and
``binary_compressed`` files are read with ``pypcd4``.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from gpom.core.geometry import quaternion_rpy, rotation_matrix, rpy_quaternion
from gpom.core.scan import Scan, SensorModel
from gpom.errors import InputError
from gpom.io.log import Log

__all__ = [
    "PcdCloud",
    "cloud_scan",
    "numbered_files",
    "pcd_cloud",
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
    labels: np.ndarray | None = None,
    label_probabilities: np.ndarray | None = None,
) -> Scan:
    """The 3-D :class:`~gpom.core.scan.Scan` of a point cloud ``points [N, 3]`` taken by a sensor at
    ``pose`` ``(x, y, z, roll, pitch, yaw)`` (the robot's pose; the sensor's mount on it is
    ``sensor.mount``), points in the ``"world"`` or the ``"sensor"`` frame. Each point becomes
    a beam: its range from the sensor and its azimuth and elevation in the sensor's frame.
    ``labels [N]`` and ``label_probabilities [N, K]``: the points' class ids and class
    probabilities, or None. Non-finite points are dropped, with their labels, with a warning
    that names ``source``."""
    if points_frame not in FRAMES:
        raise InputError(f"points_frame: one of {FRAMES}, got {points_frame!r}")
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"{source}: expected points [N, 3], got shape {pts.shape}")
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (6,) or not np.all(np.isfinite(pose)):
        raise InputError(f"{source}: the sensor pose needs 6 finite numbers, got {pose}")
    per_point = {"labels": labels, "label_probabilities": label_probabilities}
    for name, values in per_point.items():
        if values is not None and len(values) != len(pts):
            raise InputError(f"{source}: {len(values)} {name} for {len(pts)} points")
    sensor = sensor or SensorModel()
    finite = np.all(np.isfinite(pts), axis=1)
    if not finite.all():
        log.warning("%s: %d points with NaN or inf dropped", source, int((~finite).sum()))
        pts = pts[finite]
        per_point = {k: None if v is None else np.asarray(v)[finite] for k, v in per_point.items()}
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
        **per_point,
    )


class PcdCloud(NamedTuple):
    """What gpom reads of a PCD file: ``points [N, 3]``, the points' class ids ``labels [N]``
    (``int64``; None without a label field) and the ``viewpoint`` ``[7]``
    (``tx ty tz qw qx qy qz``)."""

    points: np.ndarray
    labels: np.ndarray | None
    viewpoint: np.ndarray


class _Header(NamedTuple):
    fields: list[str]
    types: list[str]
    counts: list[int]
    points: int
    viewpoint: np.ndarray
    data: str
    lines: dict[str, int]  # header key -> its line number
    body: int  # byte offset of the data
    body_line: int  # line number of the first data line


_HEADER_KEYS = frozenset(
    ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")
)
_MAX_HEADER_LINES = 200


def _read_header(path: Path) -> _Header:
    """The header of a PCD file, up to its ``DATA`` line."""
    values: dict[str, list[str]] = {}
    lines: dict[str, int] = {}
    with path.open("rb") as fh:
        lineno = 0
        while "DATA" not in values:
            raw = fh.readline(4096)
            lineno += 1
            if not raw or lineno > _MAX_HEADER_LINES:
                raise InputError(f"{path}: not a readable PCD file (no DATA line in the header)")
            tokens = raw.decode("latin-1").split()
            if not tokens or tokens[0].startswith("#"):
                continue
            key = tokens[0].upper()
            if key in _HEADER_KEYS:  # other lines are ignored, as PCL does
                values[key], lines[key] = tokens[1:], lineno
        body = fh.tell()

    def where(key: str) -> str:
        return f"{path}:{lines[key]}: field {key}" if key in lines else f"{path}: field {key}"

    def integer(key: str, default: int | None = None) -> int:
        if key not in values:
            if default is None:
                raise InputError(f"{path}: not a readable PCD file (no {key} line)")
            return default
        try:
            value = int(values[key][0])
        except (ValueError, IndexError):
            raise InputError(f"{where(key)}: expected an integer, got {values[key]}") from None
        if value < 0:
            raise InputError(f"{where(key)}: expected an integer >= 0, got {value}")
        return value

    fields = values.get("FIELDS")
    if not fields:
        raise InputError(f"{path}: not a readable PCD file (no FIELDS)")
    n = len(fields)
    types = [t.upper() for t in values.get("TYPE", ["F"] * n)]
    if len(types) != n or not set(types) <= {"F", "U", "I"}:
        raise InputError(f"{where('TYPE')}: expected {n} of F, U, I, got {' '.join(types)}")
    if "SIZE" in values and len(values["SIZE"]) != n:
        raise InputError(f"{where('SIZE')}: expected {n} sizes, got {len(values['SIZE'])}")
    try:
        counts = [int(c) for c in values.get("COUNT", ["1"] * n)]
    except ValueError:
        raise InputError(f"{where('COUNT')}: expected integers, got {values['COUNT']}") from None
    if len(counts) != n or min(counts) < 1:
        raise InputError(f"{where('COUNT')}: expected {n} counts >= 1, got {counts}")
    width = integer("WIDTH")
    points = integer("POINTS", width * integer("HEIGHT", 1))
    try:
        viewpoint = np.array(values.get("VIEWPOINT", "0 0 0 1 0 0 0".split()), dtype=float)
    except ValueError:
        raise InputError(f"{where('VIEWPOINT')}: not a number in {values['VIEWPOINT']}") from None
    data = (values["DATA"] or [""])[0].lower()
    if data not in ("ascii", "binary", "binary_compressed"):
        raise InputError(f"{where('DATA')}: expected ascii, binary or binary_compressed")
    return _Header(fields, types, counts, points, viewpoint, data, lines, body, lineno + 1)


def _ascii_body(path: Path, header: _Header, names: list[str]) -> tuple[np.ndarray, list[int]]:
    """The values ``[N, len(names)]`` of the fields ``names`` in an ASCII PCD's rows, and the
    rows' line numbers. Values beyond the declared fields are ignored."""
    starts = np.cumsum([0, *header.counts])
    columns = [int(starts[header.fields.index(name)]) for name in names]
    width = int(starts[-1])
    rows, linenos = [], []
    with path.open("rb") as fh:
        fh.seek(header.body)
        for lineno, raw in enumerate(fh, header.body_line):
            tokens = raw.decode("latin-1").split()
            if not tokens:
                continue
            if len(tokens) < width:
                k = int(np.searchsorted(starts, len(tokens), side="right")) - 1
                raise InputError(
                    f"{path}:{lineno}: field {header.fields[k]}: the row ends after "
                    f"{len(tokens)} values, FIELDS {' '.join(header.fields)} need {width}"
                )
            rows.append([tokens[c] for c in columns])
            linenos.append(lineno)
    if len(rows) != header.points:
        raise InputError(
            f"{path}:{header.lines.get('POINTS', header.lines.get('WIDTH'))}: field POINTS: "
            f"{header.points} points, but the data has {len(rows)} rows"
        )
    try:
        values = np.array(rows, dtype=float).reshape(len(rows), len(names))
    except ValueError:
        for row, lineno in zip(rows, linenos, strict=True):
            for name, token in zip(names, row, strict=True):
                try:
                    float(token)
                except ValueError:
                    raise InputError(
                        f"{path}:{lineno}: field {name}: expected a number, got {token!r}"
                    ) from None
        raise  # pragma: no cover (np.array and float disagree)
    return values, linenos


def _class_ids(
    values: np.ndarray, kind: str, where: Callable[[int], str], field: str
) -> np.ndarray:
    """Class ids ``int64 [N]`` from a label field's ``values`` (``kind`` its PCD TYPE);
    ``where(k)`` names value ``k``'s place (``file:line``) for errors."""
    values = np.asarray(values)
    if values.dtype.kind in "iu":
        return values.astype(np.int64)
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(values) | (values != np.round(values)) | ((values < 0) & (kind == "U"))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        want = "a class id >= 0 (TYPE U)" if kind == "U" else "a class id (a whole number)"
        raise InputError(f"{where(k)}: field {field}: expected {want}, got {values[k]:g}")
    return values.astype(np.int64)


def pcd_cloud(path: str | Path, label_field: str | None = "label") -> PcdCloud:
    """The points, class ids (the field ``label_field``, when the file has it; None: none
    read) and viewpoint of a PCD file (:class:`PcdCloud`)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    header = _read_header(path)
    fields = header.fields
    missing = [f for f in ("x", "y", "z") if f not in fields]
    if missing:
        raise InputError(f"{path}: field FIELDS lacks {', '.join(missing)} (has {fields})")
    names = ["x", "y", "z"]
    if label_field is not None and label_field in fields:
        names.append(label_field)
    for name in names:
        if header.counts[fields.index(name)] != 1:
            raise InputError(f"{path}: field COUNT: {name} has {header.counts[fields.index(name)]}")
    linenos, raw_labels = None, None
    if header.data == "ascii":
        values, linenos = _ascii_body(path, header, names)
        points = values[:, :3]
        if len(names) == 4:
            raw_labels = values[:, 3]
    else:
        cloud = _pypcd4(path)
        points = cloud.numpy(("x", "y", "z")).astype(float)
        if len(names) == 4:
            raw_labels = np.asarray(cloud.pc_data[label_field])
    labels = None
    if raw_labels is not None:
        finite = np.all(np.isfinite(points), axis=1)  # a dropped point's label is not read
        kind = header.types[fields.index(label_field)]
        keep = np.flatnonzero(finite)

        def where(k: int) -> str:
            return f"{path}: point {keep[k]}" if linenos is None else f"{path}:{linenos[keep[k]]}"

        labels = np.zeros(len(points), dtype=np.int64)
        labels[keep] = _class_ids(raw_labels[keep], kind, where, label_field)
    return PcdCloud(points, labels, header.viewpoint)


def _pypcd4(path: Path):
    try:
        from pypcd4 import PointCloud
    except ImportError as err:
        raise InputError(
            f"{path}: reading binary PCD files needs pypcd4 (pip install 'gpom[pcd]')"
        ) from err
    try:
        return PointCloud.from_path(path)
    except Exception as err:  # pypcd4 raises many kinds on a bad header or body
        raise InputError(f"{path}: not a readable PCD file ({err})") from err


def pcd_points(path: str | Path) -> np.ndarray:
    """The ``x y z`` points ``[N, 3]`` of a PCD file."""
    return pcd_cloud(path, label_field=None).points


def read_pcd(
    path: str | Path,
    sensor: SensorModel | None = None,
    points_frame: str = "world",
    *,
    label_field: str | None = "label",
) -> Scan:
    """The :class:`~gpom.core.scan.Scan` of one PCD file: its ``x y z`` points seen from its
    ``VIEWPOINT``, and the class ids of its ``label_field`` (if it has one; None: none read)
    as the scan's labels (see the module notes)."""
    path = Path(path)
    cloud = pcd_cloud(path, label_field)
    viewpoint = cloud.viewpoint
    if viewpoint.shape != (7,) or not np.all(np.isfinite(viewpoint)):
        raise InputError(f"{path}: field VIEWPOINT: need 7 finite numbers, got {viewpoint}")
    if not np.linalg.norm(viewpoint[3:]) > 0:
        raise InputError(f"{path}: field VIEWPOINT: the quaternion is zero")
    pose = np.concatenate([viewpoint[:3], quaternion_rpy(viewpoint[3:])])
    return cloud_scan(
        cloud.points,
        pose,
        sensor,
        points_frame=points_frame,
        source=str(path),
        labels=cloud.labels,
    )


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
    label_field: str | None = "label",
) -> Log:
    """Every PCD file of ``folder`` (:func:`pcd_files`' order) as the scans of one
    :class:`~gpom.io.log.Log`; a single ``.pcd`` file is a log of one scan. ``select``: which
    files to read, in order (None: all; as ``log.subset(select)`` of them all);
    ``label_field``: as for :func:`read_pcd`."""
    folder = Path(folder)
    files = [folder] if folder.is_file() else pcd_files(folder)
    files = files[select or slice(None)]
    sensor = sensor or SensorModel()
    scans = [read_pcd(p, sensor, points_frame, label_field=label_field) for p in files]
    return Log(scans=scans, source=str(folder), format="pcd", sensor=sensor)
