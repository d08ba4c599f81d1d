"""Folders of 3-D scans with a poses file: KITTI's odometry layout and TUM poses, read back as
the world points they were written from."""

import logging

import numpy as np
import pytest

from gpom.core.geometry import beam_points, rotation_matrix, rotation_rpy
from gpom.core.scan import SensorModel
from gpom.errors import InputError
from gpom.io import guess_format, read_log
from gpom.io.clouds import read_kitti_calibration, read_poses_file, read_velodyne_bin
from gpom.io.pcd import rpy_quaternion

rng = np.random.default_rng(5)


def _transform(xyz, rpy):
    T = np.eye(4)
    T[:3, :3] = rotation_matrix(np.asarray(rpy, dtype=float))
    T[:3, 3] = xyz
    return T


def _world():
    poses = [_transform(rng.uniform(-3, 3, 3), rng.uniform(-0.4, 0.4, 3)) for _ in range(3)]
    points = [rng.uniform(-10, 10, (50, 3)) for _ in poses]
    return poses, points


def _sensor_frame(T, world):
    return (world - T[:3, 3]) @ T[:3, :3]


def _row(T):
    return " ".join(f"{v:.17g}" for v in T[:3].ravel())


def _ends(scan):
    return beam_points(scan.pose, scan.mount, scan.ranges, scan.bearings)


def test_kitti_sequence_reads_the_velodyne_poses_through_the_calibration(tmp_path):
    seq = tmp_path / "dataset" / "sequences" / "07"
    (seq / "velodyne").mkdir(parents=True)
    (tmp_path / "dataset" / "poses").mkdir()
    velo, world = _world()
    Tr = _transform([0.27, -0.08, -0.01], [-1.57, 0.01, -1.56])  # Velodyne -> camera
    cams = [Tr @ T @ np.linalg.inv(Tr) for T in velo]  # KITTI's left-camera poses
    (tmp_path / "dataset" / "poses" / "07.txt").write_text("\n".join(map(_row, cams)) + "\n")
    (seq / "calib.txt").write_text("P0: " + " ".join(["0"] * 12) + "\nTr: " + _row(Tr) + "\n")
    (seq / "times.txt").write_text("0.0\n0.1\n0.2\n")
    for k, (T, pts) in enumerate(zip(velo, world, strict=True)):
        local = _sensor_frame(T, pts)
        raw = np.column_stack([local, np.ones(len(local))]).astype("<f4")
        raw.tofile(seq / "velodyne" / f"{k:06d}.bin")
    assert guess_format(seq) == "clouds"
    log = read_log(seq, sensor=SensorModel(max_range=100.0))
    assert log.format == "clouds" and len(log.scans) == 3
    for scan, T, pts in zip(log.scans, velo, world, strict=True):
        assert scan.dim == 3
        np.testing.assert_allclose(scan.pose[:3], T[:3, 3], atol=1e-9)
        np.testing.assert_allclose(rotation_matrix(scan.pose[3:]), T[:3, :3], atol=1e-9)
        np.testing.assert_allclose(_ends(scan), pts, atol=1e-4)  # float32 points
    np.testing.assert_allclose([s.timestamp for s in log.scans], [0.0, 0.1, 0.2])
    np.testing.assert_allclose(read_kitti_calibration(seq / "calib.txt"), Tr, atol=1e-15)


def test_pcd_scans_beside_tum_poses_in_numeric_order(tmp_path):
    pypcd4 = pytest.importorskip("pypcd4")
    velo, world = _world()
    lines = ["# time x y z qx qy qz qw"]
    for k, (T, pts) in enumerate(zip(velo, world, strict=True)):
        cloud = pypcd4.PointCloud.from_xyz_points(_sensor_frame(T, pts).astype(np.float32))
        cloud.save(tmp_path / f"scan_{k * 5}.pcd")  # scan_0, scan_5, scan_10
        w, x, y, z = rpy_quaternion(rotation_rpy(T[:3, :3]))
        lines.append(f"{10 + k} {T[0, 3]} {T[1, 3]} {T[2, 3]} {x} {y} {z} {w}")
    (tmp_path / "poses.txt").write_text("\n".join(lines) + "\n")
    assert guess_format(tmp_path) == "clouds"
    log = read_log(tmp_path, sensor=SensorModel(max_range=100.0))
    for scan, pts in zip(log.scans, world, strict=True):
        np.testing.assert_allclose(_ends(scan), pts, atol=1e-4)
    assert [s.timestamp for s in log.scans] == [10.0, 11.0, 12.0]


def test_poses_file_errors_name_the_line(tmp_path):
    bad = tmp_path / "poses.txt"
    bad.write_text(_row(np.eye(4)) + "\n1 2 3\n")
    with pytest.raises(InputError, match=r"poses.txt:2: expected 12 numbers .* got 3"):
        read_poses_file(bad)
    bad.write_text(_row(np.eye(4)) + "\n" + _row(np.eye(4)).replace("1", "nan", 1) + "\n")
    with pytest.raises(InputError, match=r"poses.txt:2: NaN or inf"):
        read_poses_file(bad)
    bad.write_text(_row(2 * np.eye(4)) + "\n")
    with pytest.raises(InputError, match=r"poses.txt:1: the rotation is not orthonormal"):
        read_poses_file(bad)
    bad.write_text("0 1 2 3 0 0 0 0\n")
    with pytest.raises(InputError, match=r"poses.txt:1: .*quaternion is zero"):
        read_poses_file(bad)
    bad.write_text("0 1 2 3 0 0 0 1\n" + _row(np.eye(4)) + "\n")
    with pytest.raises(InputError, match=r"poses.txt:2: a KITTI line in a TUM poses file"):
        read_poses_file(bad)


def test_folder_errors_name_the_file(tmp_path, caplog):
    (tmp_path / "velodyne").mkdir()
    pts = np.array([[1.0, 2.0, 0.5, 1.0], [np.nan, 0.0, 0.0, 1.0], [3.0, 0.0, 0.0, 1.0]])
    pts.astype("<f4").tofile(tmp_path / "velodyne" / "000000.bin")
    with pytest.raises(InputError, match=r"no poses file"):
        read_log(tmp_path, format="clouds")
    (tmp_path / "poses.txt").write_text(_row(np.eye(4)) + "\n" + _row(np.eye(4)) + "\n")
    with pytest.raises(InputError, match=r"poses.txt: 2 poses for 1 scans"):
        read_log(tmp_path)
    (tmp_path / "poses.txt").write_text(_row(np.eye(4)) + "\n")
    (tmp_path / "calib.txt").write_text("P0: 1 2 3\n")
    with pytest.raises(InputError, match=r"calib.txt: field Tr"):
        read_log(tmp_path)
    (tmp_path / "calib.txt").unlink()
    with caplog.at_level(logging.WARNING):
        log = read_log(tmp_path, sensor=SensorModel(max_range=30.0))
    assert log.scans[0].n_beams == 2 and "1 points with NaN or inf dropped" in caplog.text
    (tmp_path / "velodyne" / "000000.bin").write_bytes(b"\x00" * 10)
    with pytest.raises(InputError, match=r"000000.bin: 10 bytes, not whole points"):
        read_velodyne_bin(tmp_path / "velodyne" / "000000.bin")
    (tmp_path / "velodyne" / "000000.bin").unlink()
    with pytest.raises(InputError, match=r"no scan files"):
        read_log(tmp_path, format="clouds")


# -- SemanticKITTI labels and class probabilities ------------------------------------------------
def _semantic_folder(tmp_path, n_scans=2):
    """A KITTI-like folder: velodyne/*.bin (the second point of each scan NaN), poses.txt."""
    (tmp_path / "velodyne").mkdir()
    for k in range(n_scans):
        pts = np.array([[1.0, 2.0, 0.5], [np.nan, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 4.0, 1.0]])
        raw = np.column_stack([pts + k, np.ones(len(pts))]).astype("<f4")
        raw.tofile(tmp_path / "velodyne" / f"{k:06d}.bin")
    (tmp_path / "poses.txt").write_text("".join(_row(np.eye(4)) + "\n" for _ in range(n_scans)))
    return tmp_path


def test_semantickitti_labels_drop_the_instance_and_follow_the_dropped_points(tmp_path):
    folder = _semantic_folder(tmp_path)
    (folder / "labels").mkdir()
    for k in range(2):
        semantic = np.array([40, 0, 10, 252]) + k
        instance = np.array([0, 0, 7, 3])
        (semantic | (instance << 16)).astype("<u4").tofile(folder / "labels" / f"{k:06d}.label")
    log = read_log(folder, sensor=SensorModel(max_range=30.0))
    assert [s.labels.tolist() for s in log.scans] == [[40, 10, 252], [41, 11, 253]]
    assert all(s.n_beams == 3 and s.label_probabilities is None for s in log.scans)
    assert read_log(folder, select=slice(1, None)).scans[0].labels.tolist() == [41, 11, 253]
    np.array([1, 2, 3], dtype="<u4").tofile(folder / "labels" / "000001.label")
    with pytest.raises(
        InputError, match=r"labels/000001\.label: 3 labels for the 4 points of .*000001\.bin"
    ):
        read_log(folder)
    (folder / "labels" / "000001.label").unlink()
    with pytest.raises(InputError, match=r"000001\.label: no such label file"):
        read_log(folder)
    (folder / "labels" / "000000.label").write_bytes(b"\x00" * 6)
    with pytest.raises(InputError, match=r"000000\.label: 6 bytes, not whole labels"):
        read_log(folder)


def test_class_probabilities_beside_the_scans(tmp_path):
    folder = _semantic_folder(tmp_path, 1)
    (folder / "probabilities").mkdir()
    p = np.array([[0.2, 0.8], [0.5, 0.5], [0.9995, 0.0], [0.0, 1.0]], dtype=np.float32)
    np.save(folder / "probabilities" / "000000.npy", p)
    scan = read_log(folder).scans[0]
    assert scan.labels is None and scan.label_probabilities.shape == (3, 2)
    np.testing.assert_allclose(scan.label_probabilities[1], [1.0, 0.0])  # normalised
    np.testing.assert_allclose(scan.label_probabilities.sum(axis=1), 1.0, atol=1e-12)
    np.save(folder / "probabilities" / "000000.npy", p * 0.9)
    with pytest.raises(InputError, match=r"000000\.npy: row 0 sums to 0\.9, not 1"):
        read_log(folder)
    np.save(folder / "probabilities" / "000000.npy", p[:3])
    with pytest.raises(InputError, match=r"000000\.npy: 3 rows of probabilities for the 4 points"):
        read_log(folder)
    np.save(folder / "probabilities" / "000000.npy", p[:, 0])
    with pytest.raises(InputError, match=r"000000\.npy: expected a \[points, classes\] array"):
        read_log(folder)


def test_pcd_scans_keep_their_label_field_unless_labels_are_given(tmp_path):
    pypcd4 = pytest.importorskip("pypcd4")
    pts = np.array([[1, 0, 0], [0, 2, 0]], dtype=np.float32)
    cloud = pypcd4.PointCloud.from_points(
        [pts[:, 0], pts[:, 1], pts[:, 2], np.array([5, 6], dtype=np.uint16)],
        ("x", "y", "z", "label"),
        (np.float32, np.float32, np.float32, np.uint16),
    )
    cloud.save(tmp_path / "scan_0.pcd")
    (tmp_path / "poses.txt").write_text(_row(np.eye(4)) + "\n")
    assert read_log(tmp_path, format="clouds").scans[0].labels.tolist() == [5, 6]
    (tmp_path / "labels").mkdir()
    np.array([1, 2], dtype="<u4").tofile(tmp_path / "labels" / "scan_0.label")
    assert read_log(tmp_path, format="clouds").scans[0].labels.tolist() == [1, 2]


def test_another_poses_file_by_name_and_dead_reckoning_in_6_dof(tmp_path):
    """``reader.poses`` names a second poses file in the folder (a LIO's odometry beside the
    loop-closed poses); ``--poses odometry`` dead-reckons the 6-DoF chain with covariances."""
    from gpom.poses import select_poses

    (tmp_path / "velodyne").mkdir()
    velo, world = _world()
    for k, (T, pts) in enumerate(zip(velo, world, strict=True)):
        raw = np.column_stack([_sensor_frame(T, pts), np.ones(len(pts))]).astype("<f4")
        raw.tofile(tmp_path / "velodyne" / f"{k:06d}.bin")
    (tmp_path / "poses.txt").write_text("\n".join(map(_row, velo)) + "\n")
    drifted = [_transform(T[:3, 3] + [0.1 * k, 0.0, 0.0], [0, 0, 0]) for k, T in enumerate(velo)]
    (tmp_path / "odom_poses.txt").write_text("\n".join(map(_row, drifted)) + "\n")
    sensor = SensorModel(max_range=100.0)
    log = read_log(tmp_path, sensor=sensor, poses="odom_poses.txt")
    np.testing.assert_allclose(log.scans[2].pose[:3], drifted[2][:3, 3], atol=1e-9)
    odo = select_poses(log, "odometry", covariance="marginal")
    np.testing.assert_allclose(odo.poses, log.poses, atol=1e-9)  # the chain of its own poses
    covs = odo.pose_covs
    assert covs.shape == (3, 6, 6) and np.allclose(covs[0], 0.0)
    assert np.all(np.linalg.eigvalsh(covs[1:]) > 0) and np.trace(covs[2]) > np.trace(covs[1])
    rel = select_poses(log, "odometry", covariance="relative", anchor_radius=100.0)
    assert np.allclose(rel.pose_covs, covs)  # every scan anchored at the first
