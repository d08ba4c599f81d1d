"""ROS 1 and ROS 2 bags: ``sensor_msgs/LaserScan`` (2-D) or ``sensor_msgs/PointCloud2`` (3-D)
with poses from ``nav_msgs/Odometry`` or ``/tf``.

Read with the pure-Python ``rosbags`` package (``pip install gpom[ros]``); no ROS install needed.
A ROS 1 bag is a ``.bag`` file; a ROS 2 bag is its directory (or its ``.db3``/``.mcap`` file).

Each scan is stamped with its header time (the bag's receive time when the header stamp is 0) and
gets the robot pose at that time: the Odometry pose, or the ``/tf`` chain ``frames[0] ->
frames[1]`` (default ``odom -> base_link``, through any intermediate frames), linearly
interpolated between the two samples around the scan (or the nearest sample). A scan whose nearest
pose sample is more than ``tolerance`` seconds away is dropped and counted in ``Log.skipped``. The
laser's mount on the robot is the tf chain from the robot frame to the scan's ``frame_id`` (from
``/tf_static`` or ``/tf``) when the bag has it, zero otherwise. Ranges keep ``inf`` and NaN (gpom
reads ``inf`` or ``>= range_max`` as a max-range return, NaN as invalid). A nonzero Odometry pose
covariance (its x, y, yaw entries; world frame) becomes the scan's ``pose_cov``.

A bag with a ``PointCloud2`` topic and no ``LaserScan`` one (or ``cloud_topic=``) reads as 3-D
scans: each cloud's ``x y z`` points (float or integer fields, either byte order, organised or
not) in its ``frame_id``, the robot's 6-DoF pose from Odometry or tf (rotations interpolated
along the great circle), the sensor's 6-DoF mount from tf, the Odometry's full 6 x 6 pose
covariance. Points with NaN or inf are dropped with one warning a cloud (as drivers mark
no-returns); the sensor's ``max_range`` is ``max_range=`` or, by default, just beyond the
farthest point (every point a hit). A ``label`` field (any integer type, or a float holding
whole numbers) becomes the scans' class ids, :attr:`~gpom.core.scan.Scan.labels`.

Bad poses: a non-finite Odometry or ``/tf`` pose is an :class:`InputError`; a pose sample with
``|x|`` or ``|y|`` beyond :data:`gpom.io._text.MAX_POSE_XY` is dropped, counted in
``Log.skipped["absurd_pose"]`` (pose messages, or transforms) with one warning naming the
first; scans then take their poses from the other samples.
"""

from __future__ import annotations

import logging
from collections import Counter, defaultdict, deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from gpom.core.geometry import (
    compose,
    inverse,
    quaternion_rpy,
    rotation_matrix,
    rotation_rpy,
    wrap_angle,
)
from gpom.core.scan import Scan, SensorModel
from gpom.errors import GpomError, InputError
from gpom.io._text import MAX_POSE_XY, AbsurdPose, Tally, counted
from gpom.io.log import NO_RETURN_RANGE, Log, mark_no_return, most_common_sensor

__all__ = ["read_rosbag"]

logger = logging.getLogger(__name__)

LASER_SCAN = "sensor_msgs/msg/LaserScan"
POINT_CLOUD = "sensor_msgs/msg/PointCloud2"
ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
_COV_INDEX = np.ix_([0, 1, 5], [0, 1, 5])  # x, y, yaw of ROS's (x, y, z, roll, pitch, yaw)
_PC2_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def _import_rosbags() -> tuple[Any, Any, Any, Any]:
    try:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise GpomError(
            "reading ROS bags needs the 'rosbags' package: pip install gpom[ros]"
        ) from None
    return AnyReader, AnyReaderError, Stores, get_typestore


def _stamp(msg: Any, bag_ns: int) -> float:
    stamp = msg.header.stamp
    t = stamp.sec + 1e-9 * stamp.nanosec
    return t if t > 0 else 1e-9 * bag_ns


def _frame(name: str) -> str:
    return name.lstrip("/")


def _yaw(q: Any) -> float:
    return float(np.arctan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z)))


def _pose(position: Any, q: Any, size: int) -> np.ndarray:
    """A ROS position and quaternion as a pose ``(x, y, yaw)`` or ``(x, y, z, roll, pitch,
    yaw)``."""
    if size == 3:
        return np.array([position.x, position.y, _yaw(q)])
    quat = np.array([q.w, q.x, q.y, q.z], dtype=float)
    rpy = quaternion_rpy(quat) if np.linalg.norm(quat) > 0 else np.full(3, np.nan)
    return np.array([position.x, position.y, position.z, *rpy])


def match_times(
    times: np.ndarray, query: np.ndarray, tolerance: float, interpolate: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Match query times to sorted sample times.

    Returns ``(left [N], right [N], w [N], ok [N])``: the value at ``query[n]`` is
    ``(1 - w) v[left] + w v[right]`` (``w`` in {0, 1} picks the nearest sample unless
    ``interpolate`` and the query lies between two samples); ``ok`` where the nearest sample is
    within ``tolerance`` seconds.
    """
    k = times.size
    right = np.searchsorted(times, query)
    left = right - 1
    r = np.clip(right, 0, k - 1)
    l = np.clip(left, 0, k - 1)
    d_right = np.where(right < k, times[r] - query, np.inf)
    d_left = np.where(left >= 0, query - times[l], np.inf)
    ok = np.minimum(d_left, d_right) <= tolerance
    nearest = np.where(d_right < d_left, 1.0, 0.0)
    if interpolate:
        gap = times[r] - times[l]
        between = (left >= 0) & (right < k) & (gap > 0)
        w = np.where(between, d_left / np.where(between, gap, 1.0), nearest)
    else:
        w = nearest
    return l, r, w, ok


def interpolate_poses(poses: np.ndarray, l: np.ndarray, r: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Poses ``[N, 3]`` (or ``[N, 6]``) between ``poses[l]`` and ``poses[r]`` at fractions ``w``:
    positions linearly, a heading wrapped, a 3-D rotation along the great circle (slerp)."""
    a, b = poses[l], poses[r]
    out = a + w[:, None] * (b - a)
    if poses.shape[1] == 6:
        from scipy.spatial.transform import Rotation

        ra = Rotation.from_matrix(rotation_matrix(a[:, 3:]))
        step = (ra.inv() * Rotation.from_matrix(rotation_matrix(b[:, 3:]))).as_rotvec()
        between = ra * Rotation.from_rotvec(w[:, None] * step)
        out[:, 3:] = rotation_rpy(between.as_matrix())
        return out
    out[:, 2] = wrap_angle(a[:, 2] + w * wrap_angle(b[:, 2] - a[:, 2]))
    return out


class TfTree:
    """Transforms from ``/tf`` (time series) and ``/tf_static`` (constant), by frame pair, as
    poses of ``size`` 3 (2-D: ``x, y, yaw``) or 6 (3-D)."""

    def __init__(self, size: int = 3) -> None:
        self.size = size
        self.samples: dict[tuple[str, str], list[tuple[float, np.ndarray]]] = defaultdict(list)
        self.static: dict[tuple[str, str], np.ndarray] = {}

    def add(self, parent: str, child: str, t: float, pose: np.ndarray, static: bool) -> None:
        if static:
            self.static[(parent, child)] = pose
        else:
            self.samples[(parent, child)].append((t, pose))

    def frames(self) -> set[str]:
        return {f for pair in (*self.samples, *self.static) for f in pair}

    def path(self, source: str, target: str) -> list[tuple[str, str, bool]] | None:
        """Hops ``(parent, child, forward)`` from ``source`` to ``target``; None if unconnected."""
        neighbours: dict[str, list[tuple[str, tuple[str, str, bool]]]] = defaultdict(list)
        for parent, child in {*self.samples, *self.static}:
            neighbours[parent].append((child, (parent, child, True)))
            neighbours[child].append((parent, (parent, child, False)))
        previous: dict[str, tuple[str, tuple[str, str, bool]] | None] = {source: None}
        queue = deque([source])
        while queue:
            frame = queue.popleft()
            if frame == target:
                hops = []
                while previous[frame] is not None:
                    frame, hop = previous[frame]
                    hops.append(hop)
                return hops[::-1]
            for nxt, hop in neighbours[frame]:
                if nxt not in previous:
                    previous[nxt] = (frame, hop)
                    queue.append(nxt)
        return None

    def lookup(
        self, source: str, target: str, query: np.ndarray, tolerance: float, interpolate: bool
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Pose of ``target`` in ``source`` at each query time: ``(poses [N, size], ok [N])``."""
        hops = self.path(source, target)
        if hops is None:
            return None
        poses = np.zeros((query.size, self.size))
        ok = np.ones(query.size, dtype=bool)
        for parent, child, forward in hops:
            if (parent, child) in self.static:
                hop = np.broadcast_to(self.static[(parent, child)], (query.size, self.size))
            else:
                series = sorted(self.samples[(parent, child)], key=lambda s: s[0])
                times = np.array([s[0] for s in series])
                values = np.array([s[1] for s in series])
                l, r, w, hop_ok = match_times(times, query, tolerance, interpolate)
                hop = interpolate_poses(values, l, r, w)
                ok &= hop_ok
            poses = compose(poses, hop if forward else inverse(hop))
        return poses, ok

    def sample_times(self, source: str, target: str) -> np.ndarray:
        """The times of every dynamic sample on the chain ``source -> target``, sorted."""
        hops = self.path(source, target) or []
        times = [
            t for p, c, _ in hops if (p, c) not in self.static for t, _ in self.samples[(p, c)]
        ]
        return np.unique(np.array(times, dtype=float))


def _pick_topic(
    topics: dict[str, str], msgtype: str, wanted: str | None, path: Path, what: str
) -> str | None:
    """The topic of type ``msgtype`` to read: ``wanted`` if given, else the only one."""
    names = sorted(t for t, typ in topics.items() if typ == msgtype)
    if wanted is not None:
        if topics.get(wanted) != msgtype:
            raise InputError(
                f"{path}: {what} topic {wanted!r} with type {msgtype} not in the bag; "
                f"topics of that type: {names}"
            )
        return wanted
    if len(names) > 1:
        raise InputError(f"{path}: several {msgtype} topics {names}; choose one with {what}_topic=")
    return names[0] if names else None


@dataclass
class _BagMessages:
    """What :func:`read_rosbag` keeps of a bag's messages."""

    laser_topic: str
    source: str  # "odom" or "tf"
    size: int = 3  # pose size: 3 (LaserScan, 2-D) or 6 (PointCloud2, 3-D)
    scans: list[dict[str, Any]] = field(default_factory=list)
    odom_t: list[float] = field(default_factory=list)
    odom_pose: list[np.ndarray] = field(default_factory=list)
    odom_cov: list[np.ndarray] = field(default_factory=list)
    odom_child: set[str] = field(default_factory=set)
    tf: TfTree = field(default_factory=TfTree)
    absurd: Tally = field(default_factory=Tally)

    def __post_init__(self) -> None:
        self.tf = TfTree(self.size)


def read_rosbag(
    path: str | Path,
    *,
    scan_topic: str | None = None,
    odom_topic: str | None = None,
    pose_source: Literal["auto", "odom", "tf"] = "auto",
    frames: tuple[str, str] = ("odom", "base_link"),
    tolerance: float = 0.1,
    interpolate: bool = True,
    odom_covariance: bool = True,
    no_return_range: float | None = NO_RETURN_RANGE,
    cloud_topic: str | None = None,
    max_range: float | None = None,
) -> Log:
    """Read laser scans (or point clouds) and their poses from a ROS 1 or ROS 2 bag.

    Parameters
    ----------
    path : a ROS 1 ``.bag`` file, or a ROS 2 bag directory (or its ``.db3``/``.mcap`` file).
    scan_topic : the ``LaserScan`` topic; None takes the only one.
    cloud_topic : the ``PointCloud2`` topic of a 3-D log; None takes the only one when the bag
        has no ``LaserScan`` topic.
    odom_topic : the ``Odometry`` topic; None takes the only one.
    pose_source : ``"odom"`` (Odometry messages), ``"tf"`` (the ``frames`` chain on ``/tf``), or
        ``"auto"``: Odometry if the bag has it, else tf.
    frames : ``(parent, child)`` frames of the tf chain giving the robot pose.
    tolerance : largest time [s] between a scan and its nearest pose sample.
    interpolate : interpolate between the pose samples around each scan (else the nearest).
    odom_covariance : carry a nonzero Odometry pose covariance into ``Scan.pose_cov``.
    no_return_range : how far a no-return reading is free space [m] (its sensor's
        ``no_return_range``; :data:`gpom.io.log.NO_RETURN_RANGE` by default, None: up to the
        maximum range). The no-return marker is found in the readings
        (:func:`gpom.io.log.detect_no_return`) and reported in ``Log.no_return``. 2-D only.
    max_range : the clouds' sensor range [m]; None: just beyond their farthest point. 3-D only.

    Returns
    -------
    Log : scans at the robot pose, ``odometry``/``odometry_times`` the pose samples used;
        ``skipped["no_pose"]`` counts scans dropped for want of a pose within ``tolerance``,
        ``skipped["absurd_pose"]`` the pose samples dropped (module notes).
    """
    path = Path(path)
    if pose_source not in ("auto", "odom", "tf"):
        raise InputError(
            f"read_rosbag: pose_source must be 'auto', 'odom' or 'tf', got {pose_source!r}"
        )
    bag = _read_messages(path, scan_topic, cloud_topic, odom_topic, pose_source, odom_covariance)
    if bag.absurd:
        logger.warning(
            "%s: %s with absurd poses dropped (|x| or |y| > %g m), first at %s",
            path,
            counted(bag.absurd.count, "pose sample"),
            MAX_POSE_XY,
            bag.absurd.first,
        )
    raw = sorted(bag.scans, key=lambda s: s["t"])
    t_scan = np.array([s["t"] for s in raw])

    covs = None
    if bag.source == "odom":
        o = np.argsort(bag.odom_t, kind="stable")
        times = np.array(bag.odom_t)[o]
        samples = np.array(bag.odom_pose)[o]
        l, r, w, ok = match_times(times, t_scan, tolerance, interpolate)
        poses = interpolate_poses(samples, l, r, w)
        cov_samples = np.array(bag.odom_cov)[o]
        if np.any(cov_samples):
            covs = (1.0 - w)[:, None, None] * cov_samples[l] + w[:, None, None] * cov_samples[r]
        robot_frame = bag.odom_child.pop() if len(bag.odom_child) == 1 else frames[1]
    else:
        found = bag.tf.lookup(frames[0], frames[1], t_scan, tolerance, interpolate)
        if found is None:
            raise InputError(
                f"{path}: no tf chain from {frames[0]!r} to {frames[1]!r}; frames in the bag: "
                f"{sorted(bag.tf.frames())}; choose them with frames=(parent, child)"
            )
        poses, ok = found
        times = bag.tf.sample_times(*frames)
        chain_poses, chain_ok = bag.tf.lookup(frames[0], frames[1], times, tolerance, interpolate)
        samples, times = chain_poses[chain_ok], times[chain_ok]
        robot_frame = frames[1]

    skipped = {"no_pose": int((~ok).sum())} if not ok.all() else {}
    if bag.absurd:
        skipped["absurd_pose"] = bag.absurd.count
    if not ok.any():
        raise InputError(
            f"{path}: no scan has a {bag.source} pose within {tolerance} s (raise tolerance=?)"
        )
    if "no_pose" in skipped:
        logger.warning(
            "%s: %d of %d scans dropped: no %s pose within %.3g s",
            path,
            skipped["no_pose"],
            len(raw),
            bag.source,
            tolerance,
        )
    mounts: dict[str, np.ndarray] = {}
    for k in np.flatnonzero(ok):
        frame = raw[k]["frame"]
        if frame not in mounts:  # a mount is static: taken at the frame's first scan
            mounts[frame] = _mount(bag.tf, robot_frame, frame, t_scan[k])
    if bag.size == 6:
        scans = _clouds(bag, raw, ok, poses, covs, t_scan, mounts, max_range)
        return Log(
            scans=scans,
            source=str(path),
            format="rosbag",
            sensor=most_common_sensor(scans),
            odometry=samples,
            odometry_times=times,
            skipped=skipped,
        )
    models: dict[tuple, SensorModel] = {}
    scans: list[Scan] = []
    for k in np.flatnonzero(ok):
        s = raw[k]
        mount = mounts[s["frame"]]
        key = (s["frame"], s["range_min"], s["range_max"], *mount.tolist())
        if key not in models:
            try:
                models[key] = SensorModel(
                    max_range=s["range_max"],
                    min_range=s["range_min"],
                    mount=tuple(mount),
                    name=s["frame"] or bag.laser_topic,
                )
            except InputError as exc:
                raise InputError(f"{s['where']}: LaserScan range_min/range_max: {exc}") from None
        cov = np.zeros((3, 3)) if covs is None else covs[k]
        scans.append(
            Scan(poses[k], s["ranges"], s["bearings"], cov, models[key], timestamp=t_scan[k])
        )
    scans, no_return = mark_no_return(scans, no_return_range)
    return Log(
        scans=scans,
        source=str(path),
        format="rosbag",
        no_return=no_return,
        sensor=most_common_sensor(scans),
        odometry=samples,
        odometry_times=times,
        skipped=skipped,
    )


def _clouds(bag, raw, ok, poses, covs, t_scan, mounts, max_range) -> list[Scan]:
    """The 3-D scans of the clouds that have a pose."""
    from gpom.io.pcd import cloud_scan

    keep = np.flatnonzero(ok)
    if max_range is None:  # just beyond the farthest point: every point a hit
        far = []
        for k in keep:
            pts = raw[k]["points"]
            r = np.linalg.norm(pts[np.all(np.isfinite(pts), axis=1)], axis=1)
            far.append(float(r.max(initial=0.0)))
        max_range = max(far, default=1.0) * (1 + 1e-6) + 1e-6
    models: dict[str, SensorModel] = {}
    scans = []
    for k in keep:
        s = raw[k]
        if s["frame"] not in models:
            models[s["frame"]] = SensorModel(
                max_range=max_range,
                mount=tuple(mounts[s["frame"]]),
                name=s["frame"] or bag.laser_topic,
            )
        scans.append(
            cloud_scan(
                s["points"],
                poses[k],
                models[s["frame"]],
                pose_cov=None if covs is None else covs[k],
                points_frame="sensor",
                timestamp=float(t_scan[k]),
                source=s["where"],
                labels=s["labels"],
            )
        )
    return scans


def _read_messages(
    path: Path,
    scan_topic: str | None,
    cloud_topic: str | None,
    odom_topic: str | None,
    pose_source: str,
    odom_covariance: bool,
) -> _BagMessages:
    """Stream the bag's scan, pose and tf messages, keeping what the scans need."""
    any_reader, any_reader_error, stores, get_typestore = _import_rosbags()
    if not path.exists():
        raise InputError(f"{path}: no such file or directory")
    default_store = get_typestore(stores.ROS1_NOETIC if path.suffix == ".bag" else stores.LATEST)
    try:
        with any_reader([path], default_typestore=default_store) as reader:
            topics = {name: info.msgtype for name, info in reader.topics.items()}
            clouds = cloud_topic is not None or (
                scan_topic is None and LASER_SCAN not in topics.values()
            )
            if clouds:
                laser_topic = _pick_topic(topics, POINT_CLOUD, cloud_topic, path, "cloud")
            else:
                laser_topic = _pick_topic(topics, LASER_SCAN, scan_topic, path, "scan")
            if laser_topic is None:
                raise InputError(
                    f"{path}: no {LASER_SCAN} or {POINT_CLOUD} topic in the bag; topics: {topics}"
                )
            tf_topics = sorted(t for t, typ in topics.items() if typ == TF_MESSAGE)
            odom_name = None
            if pose_source in ("auto", "odom"):
                odom_name = _pick_topic(topics, ODOMETRY, odom_topic, path, "odom")
                if odom_name is None and pose_source == "odom":
                    raise InputError(f"{path}: no {ODOMETRY} topic in the bag; topics: {topics}")
            size = 6 if clouds else 3
            bag = _BagMessages(laser_topic, "odom" if odom_name is not None else "tf", size)
            if bag.source == "tf" and not tf_topics:
                raise InputError(
                    f"{path}: no pose source: neither {ODOMETRY} nor {TF_MESSAGE} topics; "
                    f"topics: {topics}"
                )
            wanted = {laser_topic, odom_name, *tf_topics}
            connections = [c for c in reader.connections if c.topic in wanted]
            index: Counter[str] = Counter()
            for conn, bag_ns, rawdata in reader.messages(connections=connections):
                where = f"{path}: message {index[conn.topic]} on {conn.topic}"
                index[conn.topic] += 1
                try:
                    msg = reader.deserialize(rawdata, conn.msgtype)
                except any_reader_error as exc:
                    raise InputError(f"{where}: cannot deserialize {conn.msgtype}: {exc}") from None
                if conn.topic == laser_topic:
                    fields = _cloud_fields if clouds else _laser_fields
                    bag.scans.append(fields(msg, bag_ns, where))
                elif conn.topic == odom_name:
                    try:
                        pose, cov = _odom_fields(msg, where, odom_covariance, size)
                    except AbsurdPose as exc:
                        bag.absurd.add(exc.where)
                        continue
                    bag.odom_t.append(_stamp(msg, bag_ns))
                    bag.odom_pose.append(pose)
                    bag.odom_cov.append(cov)
                    if msg.child_frame_id:
                        bag.odom_child.add(_frame(msg.child_frame_id))
                else:
                    static = conn.topic.endswith("tf_static")
                    for k, tr in enumerate(msg.transforms):
                        pose = _pose(tr.transform.translation, tr.transform.rotation, size)
                        try:
                            _check_pose(pose, f"{where}: TFMessage field 'transforms[{k}]'")
                        except AbsurdPose as exc:
                            bag.absurd.add(exc.where)
                            continue
                        bag.tf.add(
                            _frame(tr.header.frame_id),
                            _frame(tr.child_frame_id),
                            _stamp(tr, bag_ns),
                            pose,
                            static,
                        )
    except any_reader_error as exc:
        raise InputError(f"{path}: cannot read the bag: {exc}") from None
    if not bag.scans:
        raise InputError(f"{path}: no messages on the scan topic {laser_topic!r}")
    if bag.source == "odom" and not bag.odom_t:
        dropped = f" ({bag.absurd.count} dropped for absurd poses)" if bag.absurd else ""
        raise InputError(f"{path}: no messages on the odometry topic {odom_name!r}{dropped}")
    return bag


def _laser_fields(msg: Any, bag_ns: int, where: str) -> dict[str, Any]:
    """What a scan needs from a ``LaserScan`` message."""
    ranges = np.asarray(msg.ranges, dtype=float)
    step = float(msg.angle_increment)
    if not np.isfinite(msg.angle_min) or not np.isfinite(step):
        raise InputError(f"{where}: LaserScan field 'angle_min'/'angle_increment': not finite")
    return {
        "t": _stamp(msg, bag_ns),
        "ranges": ranges,
        "bearings": float(msg.angle_min) + step * np.arange(ranges.size),
        "range_min": float(msg.range_min),
        "range_max": float(msg.range_max),
        "frame": _frame(msg.header.frame_id),
        "where": where,
    }


def _cloud_fields(msg: Any, bag_ns: int, where: str) -> dict[str, Any]:
    """What a 3-D scan needs from a ``PointCloud2`` message: its ``x y z`` points ``[N, 3]``
    and, with a ``label`` field, their class ids ``[N]``."""
    fields = {f.name: f for f in msg.fields}
    missing = [n for n in ("x", "y", "z") if n not in fields]
    if missing:
        raise InputError(
            f"{where}: PointCloud2 field 'fields' lacks {', '.join(missing)} (has {list(fields)})"
        )
    names = ["x", "y", "z", *(["label"] if "label" in fields else [])]
    kinds = [int(fields[n].datatype) for n in names]
    if any(k not in _PC2_TYPES for k in kinds):
        raise InputError(f"{where}: PointCloud2 field 'fields': unknown datatype in {kinds}")
    order = ">" if msg.is_bigendian else "<"
    step, width, height, row = (
        int(msg.point_step),
        int(msg.width),
        int(msg.height),
        int(msg.row_step),
    )
    data = np.asarray(msg.data, dtype=np.uint8)
    if width * step > row or row * height > data.size:
        raise InputError(
            f"{where}: PointCloud2 field 'data': {data.size} bytes, short of {height} rows of "
            f"{row} bytes holding {width} points of {step}"
        )
    dtype = np.dtype(
        {
            "names": names,
            "formats": [order + _PC2_TYPES[k] for k in kinds],
            "offsets": [int(fields[n].offset) for n in names],
            "itemsize": step,
        }
    )
    rows = data[: row * height].reshape(height, row)[:, : width * step]
    pts = np.frombuffer(np.ascontiguousarray(rows).tobytes(), dtype=dtype)
    points = np.column_stack([pts["x"], pts["y"], pts["z"]]).astype(float)
    labels = None
    if "label" in fields:
        labels = pts["label"]
        if labels.dtype.kind == "f":
            finite = np.all(np.isfinite(points), axis=1)  # a dropped point's label is not read
            with np.errstate(invalid="ignore"):
                bad = finite & ~(np.isfinite(labels) & (labels == np.round(labels)))
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise InputError(
                    f"{where}: PointCloud2 field 'label': point {k}: expected a class id (a whole "
                    f"number), got {labels[k]:g}"
                )
            labels = np.where(finite, labels, 0)
        labels = labels.astype(np.int64)
    return {
        "t": _stamp(msg, bag_ns),
        "points": points,
        "labels": labels,
        "frame": _frame(msg.header.frame_id),
        "where": where,
    }


def _check_pose(pose: np.ndarray, where: str) -> None:
    """Raise :class:`InputError` for a non-finite ``pose`` and :class:`AbsurdPose` for one
    beyond :data:`MAX_POSE_XY`; ``where`` names the message and the field."""
    if not np.all(np.isfinite(pose)):
        raise InputError(f"{where}: not finite: {pose}")
    if np.any(np.abs(pose[:2]) > MAX_POSE_XY):
        raise AbsurdPose(f"{where}: beyond {MAX_POSE_XY:g} m (an absurd pose): {pose}", where)


def _odom_fields(
    msg: Any, where: str, use_cov: bool, size: int = 3
) -> tuple[np.ndarray, np.ndarray]:
    """Pose ``[size]`` and its covariance ``[size, size]`` (zeros if absent) of an Odometry
    message: x, y, yaw (2-D), or all of ROS's x, y, z, roll, pitch, yaw (3-D).

    Raises :class:`InputError` for a non-finite pose, :class:`AbsurdPose` for an absurd one.
    """
    pose = _pose(msg.pose.pose.position, msg.pose.pose.orientation, size)
    _check_pose(pose, f"{where}: Odometry field 'pose.pose'")
    cov = np.zeros((size, size))
    block = "x, y, yaw block" if size == 3 else "6 x 6 matrix"
    if use_cov:
        full = np.asarray(msg.pose.covariance, dtype=float).reshape(6, 6)
        cov = full[_COV_INDEX] if size == 3 else full
        if np.any(cov):
            scale = max(1.0, float(np.abs(cov).max()))
            if (
                not np.all(np.isfinite(cov))
                or not np.allclose(cov, cov.T, atol=1e-12 * scale)
                or np.linalg.eigvalsh(0.5 * (cov + cov.T)).min() < -1e-10 * scale
            ):
                raise InputError(
                    f"{where}: Odometry field 'pose.covariance': its {block} is not a "
                    f"covariance (symmetric, positive semi-definite): {cov.tolist()}; "
                    "pass odom_covariance=False to ignore it"
                )
            cov = 0.5 * (cov + cov.T)
    return pose, cov


def _mount(tf: TfTree, robot_frame: str, laser_frame: str, t: float) -> np.ndarray:
    """The laser frame's pose in the robot frame (zero when the bag does not connect them)."""
    if not laser_frame or laser_frame == robot_frame:
        return np.zeros(tf.size)
    found = tf.lookup(robot_frame, laser_frame, np.array([t]), np.inf, True)
    if found is None:
        logger.info("no tf from %r to %r: laser mount taken as zero", robot_frame, laser_frame)
        return np.zeros(tf.size)
    return np.round(found[0][0], 9) + 0.0
