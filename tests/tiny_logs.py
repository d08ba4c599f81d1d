"""Tiny logs of the analytic room of ``scenes.py`` in every format gpom reads, for CLI tests.

``FAST`` mapper settings keep a run to about a second: few training points per tile, no
hyperparameter search.
"""

from __future__ import annotations

import numpy as np
import yaml

from gpom.config import MapConfig, resolve
from gpom.core.geometry import compose, inverse
from gpom.io import Edge, Log, PoseGraph, write_carmen, write_g2o
from scenes import room_scans

FAST_YAML = """\
model:
  optimize: false
  max_points: 60
  quadrature_points: 2
  n_restarts: 0
  free_spacing: 0.6
  tile_size: 2.0
resolution: 0.5
workers: 1
"""
"""A configuration file for quick runs (no hyperparameter search, 60 points per tile, one
process)."""

INFO = np.diag([400.0, 400.0, 2500.0])


def room_log(n_poses: int = 3, n_beams: int = 40) -> Log:
    """The room seen from ``n_poses`` poses, with a pose graph (odometry edges and one loop)."""
    scans = room_scans(n_poses=n_poses, n_beams=n_beams, max_range=20.0)
    scans = [
        type(s)(s.pose, s.ranges, s.bearings, s.pose_cov, s.sensor, timestamp=10.0 + k)
        for k, s in enumerate(scans)
    ]
    poses = np.array([s.pose for s in scans])
    seq = [
        Edge(k, k + 1, compose(inverse(poses[k]), poses[k + 1]), INFO) for k in range(n_poses - 1)
    ]
    loop = [Edge(n_poses - 1, 0, compose(inverse(poses[-1]), poses[0]), INFO)]
    graph = PoseGraph(poses, np.arange(n_poses), seq, loop)
    return Log(
        scans,
        source="room",
        format="g2o",
        sensor=scans[0].sensor,
        odometry=poses,
        odometry_times=np.array([s.timestamp for s in scans]),
        graph=graph,
        scan_vertex=np.arange(n_poses),
    )


def write_room_g2o(path, **kw):
    write_g2o(room_log(**kw), path)
    return path


def write_room_carmen(path, **kw):
    write_carmen(room_log(**kw), path)
    return path


def write_room_bag(path, ros1: bool, **kw):
    """The room as a ROS 1 (``.bag``) or ROS 2 (folder) bag: LaserScan + Odometry."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    log = room_log(**kw)
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    writer = Writer1(path) if ros1 else Writer2(path, version=9)

    def header(t, frame):
        stamp = T["builtin_interfaces/msg/Time"](sec=int(t), nanosec=round((t % 1) * 1e9))
        extra = {"seq": 0} if ros1 else {}
        return T["std_msgs/msg/Header"](**extra, stamp=stamp, frame_id=frame)

    def odom(t, p):
        q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=np.sin(p[2] / 2), w=np.cos(p[2] / 2))
        pose = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=0.0), orientation=q
        )
        zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        return T["nav_msgs/msg/Odometry"](
            header=header(t, "odom"),
            child_frame_id="base_link",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
                covariance=np.zeros(36),
            ),
        )

    def scan(t, s):
        b = s.bearings
        return T["sensor_msgs/msg/LaserScan"](
            header=header(t, "base_link"),
            angle_min=float(b[0]),
            angle_max=float(b[-1]),
            angle_increment=float(b[1] - b[0]),
            time_increment=0.0,
            scan_time=0.1,
            range_min=0.05,
            range_max=float(s.sensor.max_range),
            ranges=s.ranges.astype(np.float32),
            intensities=np.zeros(0, np.float32),
        )

    with writer:
        c_odom = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
        c_scan = writer.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=ts)
        for s in log.scans:
            t = s.timestamp
            writer.write(c_odom, int(t * 1e9), ser(odom(t, s.pose), "nav_msgs/msg/Odometry"))
            writer.write(c_scan, int(t * 1e9), ser(scan(t, s), "sensor_msgs/msg/LaserScan"))
    return path


def config_for(log, out, **flags) -> MapConfig:
    """The ``gpom map`` settings of a quick run of ``log`` into ``out``: :data:`FAST_YAML`,
    then ``flags`` (keys as in the YAML file, dotted)."""
    fast = {k: (v, "FAST_YAML") for k, v in _flat(yaml.safe_load(FAST_YAML)).items()}
    layer = {k: (v, f"--{k}") for k, v in dict(log=str(log), out=str(out), **flags).items()}
    return resolve(MapConfig, fast, layer)


def _flat(data, prefix=""):
    out = {}
    for k, v in data.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v})
    return out
