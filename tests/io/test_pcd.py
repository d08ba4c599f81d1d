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


# -- class labels --------------------------------------------------------------------------------
HEADER = """# .PCD v0.7 - Point Cloud Data file format
VERSION 0.7
FIELDS x y z label
SIZE 4 4 4 4
TYPE F F F {label_type}
COUNT 1 1 1 1
WIDTH {n}
HEIGHT 1
VIEWPOINT 1 2 0.5 1 0 0 0
POINTS {n}
DATA ascii
"""


def _ascii(path, rows, label_type="U", n=None):
    n = len(rows) if n is None else n
    path.write_text(HEADER.format(label_type=label_type, n=n) + "\n".join(rows) + "\n")
    return path


def test_semantic_bki_ascii_rows_with_a_trailing_extra_value(tmp_path):
    """S-BKI's files: a label of TYPE U, SIZE 4, and one more value a row than FIELDS says."""
    rows = ["1.5 1.0 0.2 3 -1", "2.0 1.0 0.2 1 -1", "nan nan nan 0 -1", "1.0 3.0 0.5 7 -1"]
    path = _ascii(tmp_path / "sim_unstructured_annotated_1.pcd", rows)
    scan = read_pcd(path, SensorModel(max_range=8.0))
    assert scan.n_beams == 3 and scan.labels.tolist() == [3, 1, 7]  # the NaN point's label too
    np.testing.assert_allclose(scan.pose, [1, 2, 0.5, 0, 0, 0])
    ends = beam_points(scan.pose, scan.mount, scan.ranges, scan.bearings)
    np.testing.assert_allclose(ends, [[1.5, 1.0, 0.2], [2.0, 1.0, 0.2], [1.0, 3.0, 0.5]])
    assert read_pcd(path, label_field=None).labels is None


def test_la3dm_style_x_y_z_label_and_plain_x_y_z(tmp_path):
    path = _ascii(tmp_path / "a.pcd", ["1 0 0 2", "0 1 0 5"], label_type="F")
    assert read_pcd(path).labels.tolist() == [2, 5]
    plain = tmp_path / "plain.pcd"
    text = HEADER.format(label_type="U", n=2).replace("FIELDS x y z label", "FIELDS x y z")
    text = text.replace("SIZE 4 4 4 4", "SIZE 4 4 4").replace("TYPE F F F U", "TYPE F F F")
    plain.write_text(text.replace("COUNT 1 1 1 1", "COUNT 1 1 1") + "1 0 0\n0 1 0\n")
    scan = read_pcd(plain)
    assert scan.n_beams == 2 and scan.labels is None


def test_binary_pcds_with_a_label_field(tmp_path):
    pts = np.array([[1, 0, 0], [0, 2, 0], [np.nan, 0, 0], [0, 0, 3]], dtype=np.float32)
    labels = np.array([4, 9, 0, 70000], dtype=np.uint32)
    cloud = pypcd4.PointCloud.from_points(
        [pts[:, 0], pts[:, 1], pts[:, 2], labels],
        ("x", "y", "z", "label"),
        (np.float32, np.float32, np.float32, np.uint32),
    )
    for encoding in ("binary", "binary_compressed"):
        cloud.save(tmp_path / f"{encoding}.pcd", encoding=pypcd4.Encoding(encoding))
    (tmp_path / "more").mkdir()
    cloud.save(tmp_path / "more" / "scan_1.pcd")
    for path in (tmp_path / "binary.pcd", tmp_path / "binary_compressed.pcd"):
        scan = read_pcd(path, SensorModel(max_range=10.0))
        assert scan.labels.tolist() == [4, 9, 70000] and scan.n_beams == 3
    log = read_log(tmp_path / "more")
    assert log.scans[0].labels.tolist() == [4, 9, 70000]


@pytest.mark.parametrize(
    ("rows", "label_type", "n", "match"),
    [
        (["1 0 0 2", "0 1 0"], "U", None, r"bad\.pcd:13: field label: the row ends after 3 values"),
        (["1 0 0 2", "0 1"], "U", None, r"bad\.pcd:13: field z: the row ends after 2 values"),
        (["1 0 0 2", "0 x 0 1"], "U", None, r"bad\.pcd:13: field y: expected a number, got 'x'"),
        (["1 0 0 2", "0 1 0 q"], "U", None, r"bad\.pcd:13: field label: expected a number"),
        (["1 0 0 2.5", "0 1 0 1"], "F", None, r"bad\.pcd:12: field label: expected a class id"),
        (["1 0 0 2", "0 1 0 -1"], "U", None, r"bad\.pcd:13: field label: expected a class id >= 0"),
        (
            ["1 0 0 2", "0 1 0 1"],
            "U",
            3,
            r"bad\.pcd:10: field POINTS: 3 points, but the data has 2",
        ),
    ],
)
def test_bad_label_rows_name_the_file_line_and_field(tmp_path, rows, label_type, n, match):
    path = _ascii(tmp_path / "bad.pcd", rows, label_type, n)
    with pytest.raises(InputError, match=match):
        read_pcd(path)


def test_a_label_count_mismatch_in_cloud_scan_is_an_error():
    with pytest.raises(InputError, match=r"x\.pcd: 2 labels for 3 points"):
        cloud_scan(np.eye(3), np.zeros(6), labels=np.array([1, 2]), source="x.pcd")
