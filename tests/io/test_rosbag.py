"""ROS bag reader: ROS 2 and ROS 1 bags written with rosbags, poses from Odometry and /tf."""

from __future__ import annotations

import re

import numpy as np
import pytest

from gpom.core.geometry import wrap_angle
from gpom.errors import InputError
from gpom.io import guess_format, read_log, read_rosbag

rosbags = pytest.importorskip("rosbags")
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402

LASER = "sensor_msgs/msg/LaserScan"
ODOM = "nav_msgs/msg/Odometry"
TF = "tf2_msgs/msg/TFMessage"
MOUNT = (0.25, -0.05, 0.1)  # base_link -> laser


def robot_pose(t):
    """The robot drives a circle: pose at time t [s]."""
    return np.array([np.cos(0.5 * t), np.sin(0.5 * t), wrap_angle(0.5 * t + np.pi / 2)])


class Messages:
    def __init__(self, ts, ros1):
        self.ts, self.ros1 = ts, ros1
        self.T = ts.types

    def header(self, t, frame):
        stamp = self.T["builtin_interfaces/msg/Time"](sec=int(t), nanosec=round((t % 1) * 1e9))
        extra = {"seq": 0} if self.ros1 else {}
        return self.T["std_msgs/msg/Header"](**extra, stamp=stamp, frame_id=frame)

    def quat(self, yaw):
        return self.T["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=np.sin(yaw / 2), w=np.cos(yaw / 2)
        )

    def scan(self, t, ranges):
        return self.T[LASER](
            header=self.header(t, "laser"),
            angle_min=-1.0,
            angle_max=1.0,
            angle_increment=1.0,
            time_increment=0.0,
            scan_time=0.1,
            range_min=0.1,
            range_max=20.0,
            ranges=np.asarray(ranges, dtype=np.float32),
            intensities=np.zeros(0, np.float32),
        )

    def odom(self, t, cov=None, p=None):
        T = self.T
        p = robot_pose(t) if p is None else p
        full = np.zeros(36)
        if cov is not None:
            full.reshape(6, 6)[np.ix_([0, 1, 5], [0, 1, 5])] = cov
        pose = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=0.0),
            orientation=self.quat(p[2]),
        )
        zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        return T[ODOM](
            header=self.header(t, "odom"),
            child_frame_id="base_link",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=full),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
                covariance=np.zeros(36),
            ),
        )

    def tf(self, t, parent, child, p):
        T = self.T
        tr = T["geometry_msgs/msg/TransformStamped"](
            header=self.header(t, parent),
            child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=0.0),
                rotation=self.quat(p[2]),
            ),
        )
        return T[TF](transforms=[tr])


SCAN_TIMES = [1.04, 1.57, 2.03, 9.0]  # the last has no pose within 0.1 s
POSE_TIMES = np.arange(1.0, 3.01, 0.1)
RANGES = [1.0, np.inf, np.nan]


def _typestore(ros1):
    if not ros1:
        return get_typestore(Stores.ROS2_HUMBLE)
    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF))
    return ts


def _write_events(path, ros1, ts, events):
    """Write ``(t, topic, type, message)`` events into a ROS 1 or ROS 2 bag at ``path``."""
    writer = Writer1(path) if ros1 else Writer2(path, version=9)
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    with writer:
        conns = {}
        for t, topic, typ, msg in sorted(events, key=lambda e: e[0]):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, typ, typestore=ts)
            writer.write(conns[topic], int(t * 1e9), ser(msg, typ))
    return path


def write_bag(path, ros1, cov=None, second_scan_topic=False, odom=True, poses=None):
    """A bag of SCAN_TIMES scans and POSE_TIMES poses (``poses``: {index: pose} replaced)."""
    poses = poses or {}
    ts = _typestore(ros1)
    m = Messages(ts, ros1)
    events = [(t, "/scan", LASER, m.scan(t, RANGES)) for t in SCAN_TIMES]
    if second_scan_topic:
        events += [(t, "/scan2", LASER, m.scan(t, RANGES)) for t in SCAN_TIMES]
    if odom:
        events += [
            (t, "/odom", ODOM, m.odom(t, cov, poses.get(k))) for k, t in enumerate(POSE_TIMES)
        ]
    events += [
        (t, "/tf", TF, m.tf(t, "odom", "base_link", poses.get(k, robot_pose(t))))
        for k, t in enumerate(POSE_TIMES)
    ]
    events += [(0.5, "/tf_static", TF, m.tf(0.5, "base_link", "laser", MOUNT))]
    return _write_events(path, ros1, ts, events)


@pytest.fixture(params=["ros2", "ros1"])
def bag(request, tmp_path):
    ros1 = request.param == "ros1"
    return write_bag(tmp_path / ("test.bag" if ros1 else "test_bag"), ros1)


def check_poses(log, atol):
    assert len(log) == 3 and log.skipped == {"no_pose": 1}
    for s, t in zip(log.scans, SCAN_TIMES, strict=False):
        assert s.timestamp == pytest.approx(t)
        d = s.pose - robot_pose(t)
        d[2] = wrap_angle(d[2])
        np.testing.assert_allclose(d, 0.0, atol=atol)  # linear interpolation on a circle


@pytest.mark.parametrize("source", ["odom", "tf"])
def test_read_bag(bag, source):
    assert guess_format(bag) == "rosbag"
    log = read_log(bag, pose_source=source)
    assert log.format == "rosbag"
    check_poses(log, atol=2e-3)
    s = log.scans[0]
    np.testing.assert_array_equal(s.ranges[:2], [1.0, np.inf])
    assert np.isnan(s.ranges[2])
    assert s.valid_mask().tolist() == [True, True, False]
    assert s.hit_mask().tolist() == [True, False, False]
    np.testing.assert_allclose(s.bearings, [-1.0, 0.0, 1.0])
    sensor = log.sensor
    assert (sensor.max_range, sensor.min_range, sensor.name) == (20.0, pytest.approx(0.1), "laser")
    np.testing.assert_allclose(sensor.mount, MOUNT, atol=1e-6)
    assert log.odometry.shape == (POSE_TIMES.size, 3)
    np.testing.assert_allclose(log.odometry_times, POSE_TIMES, atol=1e-6)
    assert np.all(log.pose_covs == 0)


def test_nearest_and_tolerance(bag):
    log = read_rosbag(bag, interpolate=False)
    check_poses(log, atol=0.03)  # the nearest sample is up to 0.04 s away
    np.testing.assert_allclose(log.scans[0].pose, robot_pose(1.0), atol=1e-6)
    assert len(read_rosbag(bag, tolerance=10.0)) == 4
    with pytest.raises(InputError, match=r"no scan has a tf pose within 0\.01"):
        read_rosbag(bag, pose_source="tf", tolerance=0.01, interpolate=False)


def test_odometry_covariance(tmp_path):
    cov = np.array([[0.04, 0.01, 0.0], [0.01, 0.09, 0.002], [0.0, 0.002, 0.01]])
    path = write_bag(tmp_path / "cov_bag", ros1=False, cov=cov)
    log = read_rosbag(path)
    np.testing.assert_allclose(log.scans[0].pose_cov, cov, atol=1e-12)
    assert np.all(read_rosbag(path, odom_covariance=False).pose_covs == 0)
    bad = write_bag(tmp_path / "bad_bag", ros1=False, cov=-cov)
    with pytest.raises(InputError, match=r"message 0 on /odom: Odometry field 'pose.covariance'"):
        read_rosbag(bad)


def test_topic_choice(tmp_path):
    path = write_bag(tmp_path / "two_bag", ros1=False, second_scan_topic=True)
    with pytest.raises(
        InputError, match=r"several sensor_msgs/msg/LaserScan topics \['/scan', '/scan2'\]"
    ):
        read_rosbag(path)
    assert len(read_rosbag(path, scan_topic="/scan2")) == 3
    with pytest.raises(InputError, match="scan topic '/nope'"):
        read_rosbag(path, scan_topic="/nope")
    with pytest.raises(InputError, match="no tf chain from 'map' to 'base_link'"):
        read_rosbag(path, scan_topic="/scan", pose_source="tf", frames=("map", "base_link"))


def test_tf_only_bag(tmp_path):
    path = write_bag(tmp_path / "tf_bag", ros1=False, odom=False)
    log = read_rosbag(path)  # auto: no Odometry topic, so /tf
    check_poses(log, atol=2e-3)
    with pytest.raises(InputError, match="no nav_msgs/msg/Odometry topic"):
        read_rosbag(path, pose_source="odom")


def test_not_a_bag(tmp_path):
    path = tmp_path / "broken.bag"
    path.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 64)
    with pytest.raises(InputError, match=r"broken\.bag"):
        read_rosbag(path)
    with pytest.raises(InputError, match="no such file"):
        read_rosbag(tmp_path / "missing.bag")


def test_tf_chain_through_frames_and_inverse_hops():
    from gpom.core.geometry import compose, inverse
    from gpom.io.rosbag import TfTree

    tf = TfTree()
    for t in (0.0, 1.0):
        tf.add("odom", "base_footprint", t, np.array([t, 0.0, 0.0]), static=False)
    tf.add("base_link", "base_footprint", 0.0, np.array([0.1, 0.0, 0.5]), static=True)
    poses, ok = tf.lookup("odom", "base_link", np.array([0.5, 5.0]), 0.6, interpolate=True)
    np.testing.assert_allclose(poses[0], compose([0.5, 0.0, 0.0], inverse([0.1, 0.0, 0.5])))
    assert ok.tolist() == [True, False]
    assert tf.lookup("odom", "map", np.array([0.5]), 1.0, True) is None


def test_6dof_poses_interpolate_as_scipys_slerp():
    from scipy.spatial.transform import Rotation, Slerp

    from gpom.core.geometry import rotation_matrix
    from gpom.io.rosbag import interpolate_poses

    a = np.array([0.0, 1.0, 2.0, 0.3, -0.4, 2.9])
    b = np.array([1.0, 3.0, 2.5, -0.2, 0.1, -2.9])  # yaw across +-pi
    w = np.array([0.0, 0.25, 0.5, 1.0])
    got = interpolate_poses(np.stack([a, b]), np.zeros(4, int), np.ones(4, int), w)
    np.testing.assert_allclose(got[:, :3], a[:3] + w[:, None] * (b[:3] - a[:3]))
    ends = Rotation.from_matrix(rotation_matrix(np.stack([a[3:], b[3:]])))
    want = Slerp([0.0, 1.0], ends)(w).as_matrix()
    np.testing.assert_allclose(rotation_matrix(got[:, 3:]), want, atol=1e-12)


def test_missing_rosbags(monkeypatch, tmp_path):
    import sys

    from gpom.errors import GpomError

    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)
    with pytest.raises(GpomError, match=r"pip install gpom\[ros\]"):
        read_rosbag(tmp_path)


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize(
    ("source", "field"),
    [("odom", "Odometry field 'pose.pose'"), ("tf", "TFMessage field 'transforms[0]'")],
)
def test_absurd_pose_samples_dropped_with_one_warning(tmp_path, caplog, source, field):
    path = write_bag(tmp_path / "far_bag", ros1=False, poses={5: (1.0, 1e300, 0.0), 7: (3e6, 0, 0)})
    with caplog.at_level("WARNING", logger="gpom.io.rosbag"):
        log = read_rosbag(path, pose_source=source)
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    dropped = 4 if source == "odom" else 2  # the odom source reads /tf too (for the mount)
    assert warnings[0] == (
        f"{path}: {dropped} pose samples with absurd poses dropped (|x| or |y| > 1e+06 m), "
        f"first at {path}: message 5 on /{source}: {field}"
    )
    assert warnings[1:] == [f"{path}: 1 of 4 scans dropped: no {source} pose within 0.1 s"]
    assert log.skipped == {"no_pose": 1, "absurd_pose": dropped} and len(log) == 3
    assert np.abs(log.poses[:, :2]).max() < 2.0 and np.abs(log.odometry[:, :2]).max() < 2.0
    # the scan at 1.57 s is interpolated between the samples at 1.4 and 1.6 s
    np.testing.assert_allclose(log.scans[1].pose[:2], robot_pose(1.57)[:2], atol=0.02)


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize(
    ("source", "field"),
    [("odom", "Odometry field 'pose.pose'"), ("tf", "TFMessage field 'transforms[0]'")],
)
def test_non_finite_pose_is_an_error(tmp_path, source, field):
    path = write_bag(tmp_path / "nan_bag", ros1=False, poses={3: (1.0, np.nan, 0.0)})
    with pytest.raises(
        InputError, match=rf"message 3 on /{source}: {re.escape(field)}: not finite"
    ):
        read_rosbag(path, pose_source=source)


# -- 3-D: PointCloud2 with 6-DoF poses -----------------------------------------------------------
CLOUD = "sensor_msgs/msg/PointCloud2"
MOUNT_6 = np.array([0.2, 0.0, 0.8, 0.0, 0.15, 0.05])  # base_link -> lidar: up and pitched down
CLOUD_TIMES = [1.04, 1.57, 2.03]


def robot_pose_6(t):
    """A robot driving up a ramp while it turns: x, y, z, roll, pitch, yaw at time t [s]."""
    return np.array([np.cos(0.5 * t), np.sin(0.5 * t), 0.1 * t, 0.02, -0.05 * t, 0.5 * t])


def world_points(t):
    rng = np.random.default_rng(int(t * 100))
    return rng.uniform(-8, 8, (40, 3))


def _msg_pose_6(m, p):
    from gpom.io.pcd import rpy_quaternion

    w, x, y, z = rpy_quaternion(p[3:])
    T = m.T
    return (
        T["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=p[2]),
        T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
    )


def write_cloud_bag(
    path, ros1, source="odom", float64=False, organised=False, bad=None, labels=False
):
    """A bag of CLOUD_TIMES clouds (sensor frame 'lidar') and 6-DoF poses; ``bad``: "no_z"
    (a cloud without a z field) or "short" (its data cut short); ``labels``: the fourth field a
    ``uint32`` ``label`` (the point's index + 100) instead of ``intensity``."""
    from gpom.core.geometry import compose, inverse, rotation_matrix

    ts = _typestore(ros1)
    m = Messages(ts, ros1)
    T = m.T
    events = []
    for t in CLOUD_TIMES:
        sensor = compose(robot_pose_6(t), MOUNT_6)
        local = (world_points(t) - sensor[:3]) @ rotation_matrix(sensor[3:])
        local[3] = np.nan  # a no-return as drivers write it
        kind, size = (8, 8) if float64 else (7, 4)
        raw = np.zeros((len(local), 4), dtype="<f8" if float64 else "<f4")
        raw[:, :3] = local
        raw[:, 3] = 7.0  # intensity
        fourth = "intensity"
        if labels:  # float32 clouds only
            raw.view("<u4")[:, 3] = 100 + np.arange(len(local))
            fourth = "label"
        fields = [
            T["sensor_msgs/msg/PointField"](
                name=n, offset=k * size, datatype=6 if n == "label" else kind, count=1
            )
            for k, n in enumerate(("x", "y", "z", fourth))
        ]
        if bad == "no_z":
            fields = fields[:2]
        height, width = (4, 10) if organised else (1, len(local))
        data = np.frombuffer(raw.tobytes(), dtype=np.uint8)
        if bad == "short":
            data = data[:-5]
        msg = T[CLOUD](
            header=m.header(t, "lidar"),
            height=height,
            width=width,
            fields=fields,
            is_bigendian=False,
            point_step=4 * size,
            row_step=4 * size * width,
            data=data,
            is_dense=False,
        )
        events.append((t, "/points", CLOUD, msg))
    for t in POSE_TIMES:
        p = robot_pose_6(t)
        if source == "odom":
            pos, q = _msg_pose_6(m, p)
            pose = T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=pos.x, y=pos.y, z=pos.z), orientation=q
            )
            cov = np.diag([0.01, 0.02, 0.001, 1e-4, 2e-4, 3e-3]).ravel()
            zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
            msg = T[ODOM](
                header=m.header(t, "odom"),
                child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
                    covariance=np.zeros(36),
                ),
            )
            events.append((t, "/odom", ODOM, msg))
        else:  # tf: map -> odom fixed, odom -> base_link the motion
            offset = np.array([1.0, -2.0, 0.0, 0.0, 0.0, 0.3])
            events.append(
                (t, "/tf", TF, _tf6(m, t, "odom", "base_link", compose(inverse(offset), p)))
            )
            events.append((t, "/tf", TF, _tf6(m, t, "map", "odom", offset)))
    events.append((0.5, "/tf_static", TF, _tf6(m, 0.5, "base_link", "lidar", MOUNT_6)))
    return _write_events(path, ros1, ts, events)


def _tf6(m, t, parent, child, p):
    T = m.T
    translation, rotation = _msg_pose_6(m, p)
    tr = T["geometry_msgs/msg/TransformStamped"](
        header=m.header(t, parent),
        child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](translation=translation, rotation=rotation),
    )
    return T[TF](transforms=[tr])


@pytest.mark.parametrize("ros1", [False, True])
@pytest.mark.parametrize("source, float64, organised", [("odom", False, False), ("tf", True, True)])
def test_point_cloud_bag_reads_3d_scans_at_their_6dof_poses(
    tmp_path, caplog, ros1, source, float64, organised
):
    import logging

    from gpom.core.geometry import beam_points

    path = write_cloud_bag(
        tmp_path / ("c.bag" if ros1 else "c_bag"), ros1, source, float64, organised
    )
    assert guess_format(path) == "rosbag"
    options = {"frames": ("map", "base_link")} if source == "tf" else {}
    with caplog.at_level(logging.WARNING):
        log = read_log(path, **options)
    assert len(log.scans) == 3 and "1 points with NaN or inf dropped" in caplog.text
    for scan, t in zip(log.scans, CLOUD_TIMES, strict=True):
        assert scan.dim == 3 and scan.n_beams == 39
        np.testing.assert_allclose(scan.mount, MOUNT_6, atol=1e-9)
        # interpolated between the pose samples 0.1 s apart: within the motion's curvature
        np.testing.assert_allclose(scan.pose, robot_pose_6(t), atol=2e-3)
        ends = beam_points(scan.pose, scan.mount, scan.ranges, scan.bearings)
        want = np.delete(world_points(t), 3, axis=0)
        np.testing.assert_allclose(ends, want, atol=0.03)
        assert scan.sensor.max_range > np.max(scan.ranges)  # every point a hit
    if source == "odom":
        np.testing.assert_allclose(
            np.diag(log.scans[0].pose_cov), [0.01, 0.02, 0.001, 1e-4, 2e-4, 3e-3]
        )


@pytest.mark.parametrize(
    "bad, match",
    [
        ("no_z", r"message 0 on /points: PointCloud2 field 'fields' lacks z"),
        ("short", r"message 0 on /points: PointCloud2 field 'data': \d+ bytes, short of"),
    ],
)
def test_point_cloud_errors_name_the_message_and_field(tmp_path, bad, match):
    path = write_cloud_bag(tmp_path / "c_bag", False, bad=bad)
    with pytest.raises(InputError, match=match):
        read_rosbag(path)


def test_point_cloud_topic_choice(tmp_path):
    path = write_cloud_bag(tmp_path / "c_bag", False)
    with pytest.raises(InputError, match=r"cloud topic '/nope' with type .*PointCloud2 not in"):
        read_rosbag(path, cloud_topic="/nope")
    laser = write_bag(tmp_path / "laser_bag", False)
    with pytest.raises(InputError, match=r"cloud topic '/points' .* not in the bag"):
        read_rosbag(laser, cloud_topic="/points")
    assert read_rosbag(laser).scans[0].dim == 2  # a LaserScan bag stays 2-D


def test_point_cloud_label_field_becomes_the_scans_labels(tmp_path):
    path = write_cloud_bag(tmp_path / "c_bag", False, labels=True)
    log = read_rosbag(path)
    want = np.delete(100 + np.arange(40), 3)  # the NaN point (index 3) drops its label
    for scan in log.scans:
        assert scan.labels is not None and scan.labels.tolist() == want.tolist()
    assert read_rosbag(write_cloud_bag(tmp_path / "plain", False)).scans[0].labels is None
