"""PCD scans: written by pypcd4, read back as 3-D scans whose beams end at the points."""

import logging
from pathlib import Path

import numpy as np
import pytest

from gpom.core.geometry import beam_points
from gpom.core.scan import SensorModel
from gpom.errors import InputError
from gpom.io import guess_format, read_log
from gpom.io.pcd import cloud_scan, pcd_files, quaternion_rpy, read_pcd, rpy_quaternion

pypcd4 = pytest.importorskip("pypcd4")

LA3DM = Path(__file__).resolve().parents[3] / "shared" / "data" / "3d" / "sim_structured"


def _write(path, points, viewpoint):
    cloud = pypcd4.PointCloud.from_xyz_points(np.asarray(points, dtype=np.float32))
    cloud.metadata.viewpoint = tuple(float(v) for v in viewpoint)
    cloud.save(path)


def test_quaternions_round_trip_as_scipy_reads_them():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    rpy = rng.uniform(-1.2, 1.2, (30, 3))
    q = rpy_quaternion(rpy)
    np.testing.assert_allclose(quaternion_rpy(q), rpy, atol=1e-12)
    want = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_quat()  # x, y, z, w
    np.testing.assert_allclose(np.abs(q @ np.roll(want, 1, axis=1).T).diagonal(), 1.0)


@pytest.mark.parametrize("frame", ["world", "sensor"])
def test_a_pcd_scan_reproduces_its_points(tmp_path, frame):
    rng = np.random.default_rng(1)
    pts = rng.uniform(-5, 5, (200, 3)).astype(np.float32).astype(float)
    rpy = np.array([0.1, -0.2, 0.8])
    viewpoint = np.r_[1.0, 2.0, 0.5, rpy_quaternion(rpy)]
    _write(tmp_path / "a.pcd", pts, viewpoint)
    scan = read_pcd(tmp_path / "a.pcd", SensorModel(max_range=30.0), points_frame=frame)
    assert scan.dim == 3 and scan.n_beams == 200
    np.testing.assert_allclose(scan.pose[3:], rpy, atol=1e-6)
    ends = beam_points(scan.pose, scan.mount, scan.ranges, scan.bearings)
    if frame == "world":
        np.testing.assert_allclose(ends, pts, atol=1e-5)
    else:  # points in the sensor's frame, moved by the viewpoint
        from gpom.core.geometry import rotation_matrix

        np.testing.assert_allclose(
            ends, pts @ rotation_matrix(scan.pose[3:]).T + [1, 2, 0.5], atol=1e-5
        )


def test_points_beyond_max_range_are_no_returns_and_nan_points_are_dropped(tmp_path, caplog):
    pts = np.array([[1.0, 0, 0], [9.0, 0, 0], [np.nan, 0, 0], [0, 2.0, 0]])
    with caplog.at_level(logging.WARNING):
        scan = cloud_scan(pts, np.zeros(6), SensorModel(max_range=8.0), source="x.pcd")
    assert scan.n_beams == 3
    np.testing.assert_array_equal(scan.hit_mask(), [True, False, True])
    assert any("x.pcd: 1 points with NaN or inf dropped" in r.getMessage() for r in caplog.records)


def test_a_folder_reads_in_numeric_order_and_is_guessed(tmp_path):
    for k in (10, 2, 1):
        _write(tmp_path / f"scan_{k}.pcd", [[k, 0, 0], [0, k, 1]], [0, 0, 0, 1, 0, 0, 0])
    assert [p.name for p in pcd_files(tmp_path)] == ["scan_1.pcd", "scan_2.pcd", "scan_10.pcd"]
    assert guess_format(tmp_path) == "pcd" and guess_format(tmp_path / "scan_2.pcd") == "pcd"
    log = read_log(tmp_path, sensor=SensorModel(max_range=20.0))
    assert log.format == "pcd" and log.poses.shape == (3, 6)
    np.testing.assert_allclose([s.ranges[0] for s in log.scans], [1, 2, 10])


def test_bad_pcd_input_names_the_file_and_field(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_pcd(tmp_path / "missing.pcd")
    bad = tmp_path / "bad.pcd"
    bad.write_text("# .PCD v0.7\nVERSION 0.7\nFIELDS x y\n")
    with pytest.raises(InputError, match=r"bad\.pcd: not a readable PCD file"):
        read_pcd(bad)
    _write(tmp_path / "zero.pcd", [[1, 0, 0]], [0, 0, 0, 0, 0, 0, 0])
    with pytest.raises(InputError, match=r"zero\.pcd: field VIEWPOINT: the quaternion is zero"):
        read_pcd(tmp_path / "zero.pcd")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match=r"no \.pcd files"):
        pcd_files(tmp_path / "empty")


@pytest.mark.skipif(not LA3DM.is_dir(), reason="la3dm's scans are not here")
def test_la3dm_scan():
    scan = read_pcd(LA3DM / "sim_structured_1.pcd", SensorModel(max_range=8.0))
    assert scan.n_beams == 3500
    np.testing.assert_allclose(scan.pose[:3], [0.999982, 1.00002, 0.0997627], atol=1e-6)
    assert 3000 < scan.hit_mask().sum() < 3500  # a few points lie beyond 8 m
