"""g2o reader and writer: layout, edge classes, round trips, zip/gzip streams, precise errors."""

from __future__ import annotations

import gzip
import zipfile

import numpy as np
import pytest

from gpom.errors import InputError
from gpom.io import guess_format, read_g2o, read_log, write_g2o


def robotlaser(
    ranges, robot, laser=None, t=1.0, start=-np.pi / 2, step=np.pi / 180, max_range=50.0
):
    laser = robot if laser is None else laser
    n = len(ranges)
    return " ".join(
        map(
            str,
            [
                "ROBOTLASER1",
                0,
                start,
                n * step,
                step,
                max_range,
                0.1,
                0,
                n,
                *ranges,
                0,
                *laser,
                *robot,
                0,
                0,
                0,
                0,
                0,
                t,
                "host",
                t + 100,
            ],
        )
    )


TINY = "\n".join(
    [
        "VERTEX_SE2 0 0.0 0.0 0.0",
        robotlaser([1.0, 2.0, 51.0], (0.0, 0.0, 0.0), t=10.0),
        "VERTEX_SE2 1 1.0 0.0 0.1",
        robotlaser([1.5, 2.5, 3.5], (1.0, 0.0, 0.1), t=11.0),
        "VERTEX_SE2 2 2.0 0.1 0.2",
        robotlaser([0.5, 0.6, 0.7], (2.0, 0.1, 0.2), t=12.0),
        "EDGE_SE2 0 2 2.0 0.1 0.2 10 0 0 10 0 100",  # j != i+1 before any marker: a loop
        "#SEQUENTIAL EDGES",
        "EDGE_SE2 1 2 1.0 0.1 0.1 500 1 0 400 0 5000",
        "EDGE_SE2 0 1 1.0 0.0 0.1 500 0 0 500 0 5000",
        "#LOOP EDGES",
        "EDGE_SE2 1 2 1.0 0.1 0.1 36 0 0 36 0 1000",  # after #LOOP: a loop even if j == i+1
        "",
    ]
)


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.g2o"
    path.write_text(TINY)
    return path


def test_read_tiny(tiny):
    log = read_g2o(tiny)
    g = log.graph
    assert log.format == "g2o" and len(log) == 3 and g.n_vertices == 3
    assert [(e.i, e.j) for e in g.sequential] == [(0, 1), (1, 2)]  # sorted
    assert [(e.i, e.j) for e in g.loops] == [(0, 2), (1, 2)]
    np.testing.assert_array_equal(
        g.sequential[1].information, [[500, 1, 0], [1, 400, 0], [0, 0, 5000]]
    )
    np.testing.assert_array_equal(log.scan_vertex, [0, 1, 2])
    np.testing.assert_allclose(log.poses, g.vertices)
    s = log.scans[1]
    np.testing.assert_allclose(s.ranges, [1.5, 2.5, 3.5])
    np.testing.assert_allclose(s.bearings, -np.pi / 2 + np.pi / 180 * np.arange(3))
    assert s.timestamp == 11.0 and np.all(s.pose_cov == 0)
    assert log.sensor.max_range == 50.0 and log.sensor.range_std == 0.1
    assert log.sensor.mount == (0.0, 0.0, 0.0)
    assert log.scans[0].hit_mask().tolist() == [True, True, False]  # 51 m >= 50 m: no return
    assert guess_format(tiny) == "g2o"


def test_mount_from_laser_and_robot_pose(tmp_path):
    robot = (1.0, 2.0, np.pi / 2)
    laser = (1.0, 2.3, np.pi / 2)  # 0.3 m ahead of the robot, which faces +y
    path = tmp_path / "m.g2o"
    path.write_text(f"VERTEX_SE2 7 1 2 {np.pi / 2}\n{robotlaser([1.0], robot, laser)}\n")
    log = read_g2o(path)
    np.testing.assert_allclose(log.sensor.mount, (0.3, 0.0, 0.0), atol=1e-9)
    assert log.graph.vertex_ids.tolist() == [7]


def test_round_trip(tiny, tmp_path):
    log = read_g2o(tiny)
    out = tmp_path / "out.g2o"
    write_g2o(log, out)
    back = read_g2o(out)
    np.testing.assert_array_equal(back.graph.vertices, log.graph.vertices)
    for a, b in zip(back.graph.edges, log.graph.edges, strict=True):
        assert (a.i, a.j) == (b.i, b.j)
        np.testing.assert_array_equal(a.measurement, b.measurement)
        np.testing.assert_array_equal(a.information, b.information)
    for a, b in zip(back.scans, log.scans, strict=True):
        np.testing.assert_array_equal(a.ranges, b.ranges)
        np.testing.assert_allclose(a.bearings, b.bearings, atol=1e-12)
        assert a.timestamp == b.timestamp and a.sensor == b.sensor
    np.testing.assert_array_equal(back.scan_vertex, log.scan_vertex)


def test_zip_and_gzip(tiny, tmp_path):
    zpath = tmp_path / "tiny.g2o.zip"
    with zipfile.ZipFile(zpath, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("tiny.g2o", TINY)
        zf.writestr("__MACOSX/._tiny.g2o", "resource fork junk")
    gpath = tmp_path / "tiny.g2o.gz"
    gpath.write_bytes(gzip.compress(TINY.encode()))
    ref = read_g2o(tiny)
    for path in (zpath, gpath):
        assert guess_format(path) == "g2o"
        log = read_log(path)
        np.testing.assert_array_equal(log.poses, ref.poses)
        assert len(log.graph.loops) == 2


def test_truncated_zip(tmp_path):
    zpath = tmp_path / "tiny.g2o.zip"
    with zipfile.ZipFile(zpath, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("tiny.g2o", TINY * 50)
    data = zpath.read_bytes()
    cut = tmp_path / "cut.g2o.zip"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="corrupt or truncated zip"):
        read_g2o(cut)
    bad = bytearray(data)
    for k in range(200, 400):  # damage the compressed stream, keep the directory
        bad[k] ^= 0x5A
    damaged = tmp_path / "damaged.g2o.zip"
    damaged.write_bytes(bytes(bad))
    with pytest.raises(InputError):
        read_g2o(damaged)


def test_empty_file(tmp_path):
    path = tmp_path / "empty.g2o"
    path.write_text("")
    with pytest.raises(InputError, match="no VERTEX_SE2"):
        read_g2o(path)
    with pytest.raises(InputError, match="empty file"):
        guess_format(path)


def _with_line(tmp_path, lineno, text):
    lines = TINY.split("\n")
    lines[lineno - 1] = text
    path = tmp_path / "bad.g2o"
    path.write_text("\n".join(lines))
    return path


@pytest.mark.parametrize(
    ("lineno", "text", "message"),
    [
        (
            2,
            robotlaser([1.0], (0, 0, 0)).replace(" 0 1 1.0 ", " 0 abc 1.0 ", 1),
            r"bad\.g2o:2: ROBOTLASER1 field 'num_readings': expected an integer, got 'abc'",
        ),
        (
            2,
            robotlaser([1.0, 2.0, 3.0], (0, 0, 0)).replace(" 2.0 ", " 2.x ", 1),
            r":2: ROBOTLASER1 field 'range_readings\[1\]': expected a number, got '2.x'",
        ),
        (4, robotlaser([1.0, 2.0, 3.0], (0, 0, 0))[:60], r":4: ROBOTLASER1 line is truncated"),
        (
            3,
            "VERTEX_SE2 1 1.0 0.0",
            r":3: VERTEX_SE2 line is truncated: expected at least 5 fields",
        ),
        (
            3,
            "VERTEX_SE2 1 1.0 nan 0.0",
            r":3: VERTEX_SE2 field 'pose\[1\]': expected a finite number, got 'nan'",
        ),
        (
            9,
            "EDGE_SE2 1 2 1.0 0.1 0.1 500 0 0 500 0",
            r":9: EDGE_SE2 line is truncated: expected at least 12 fields",
        ),
        (
            9,
            "EDGE_SE2 1 9 1.0 0.1 0.1 500 0 0 500 0 5000",
            r":9: EDGE_SE2 field 'j': no VERTEX_SE2 with id 9",
        ),
        (
            9,
            "EDGE_SE2 1 2 1.0 0.1 0.1 500 0 0 -500 0 5000",
            r":9: EDGE_SE2 field 'information': not positive definite",
        ),
        (5, "VERTEX_SE2 1 2.0 0.1 0.2", r":5: VERTEX_SE2 field 'id': vertex 1 defined twice"),
    ],
)
def test_malformed_lines(tmp_path, lineno, text, message):
    with pytest.raises(InputError, match=message):
        read_g2o(_with_line(tmp_path, lineno, text))


def test_scan_before_vertex(tmp_path):
    path = tmp_path / "s.g2o"
    path.write_text(robotlaser([1.0], (0, 0, 0)) + "\n")
    with pytest.raises(InputError, match=r":1: ROBOTLASER1 comes before any VERTEX_SE2"):
        read_g2o(path)


def test_unknown_tags_skipped(tmp_path):
    path = tmp_path / "u.g2o"
    path.write_text(TINY + "FIX 0\nVERTEX_XY 9 1 2\nVERTEX_XY 10 1 2\n")
    assert read_g2o(path).skipped == {"FIX": 1, "VERTEX_XY": 2}


def test_registry_and_guessing(tmp_path):
    from gpom.io import READERS

    assert set(READERS) == {"g2o", "carmen", "rosbag"}
    text = tmp_path / "notes.txt"
    text.write_text("hello world\n")
    with pytest.raises(InputError, match="cannot tell the log format"):
        read_log(text)
    with pytest.raises(InputError, match="unknown format 'nope'"):
        read_log(text, format="nope")
    with pytest.raises(InputError, match="no such file"):
        read_log(tmp_path / "missing.g2o")
