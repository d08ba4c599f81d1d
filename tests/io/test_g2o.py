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

    assert set(READERS) == {"g2o", "carmen", "rosbag", "pcd", "clouds", "depth"}
    text = tmp_path / "notes.txt"
    text.write_text("hello world\n")
    with pytest.raises(InputError, match="cannot tell the log format"):
        read_log(text)
    with pytest.raises(InputError, match="unknown format 'nope'"):
        read_log(text, format="nope")
    with pytest.raises(InputError, match="no such file"):
        read_log(tmp_path / "missing.g2o")


def _warnings(caplog):
    return [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_invalid_readings_one_warning(tmp_path, caplog):
    path = _with_line(tmp_path, 2, robotlaser([1.0, "nan", -2.0], (0.0, 0.0, 0.0), t=10.0))
    lines = path.read_text().split("\n")
    lines[3] = robotlaser([0.0, 2.5, 3.5], (1.0, 0.0, 0.1), t=11.0)
    path.write_text("\n".join(lines))
    with caplog.at_level("WARNING"):
        log = read_g2o(path)
    assert _warnings(caplog) == [
        f"{path}: 3 invalid readings dropped (NaN, negative or zero), "
        f"first at {path}:2 field 'range_readings[1]'"
    ]
    assert log.skipped == {"invalid_readings": 3} and len(log) == 3
    assert log.scans[0].valid_mask().tolist() == [True, False, False]
    assert log.scans[1].valid_mask().tolist() == [False, True, True]


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_absurd_scan_pose_dropped_with_one_warning(tmp_path, caplog):
    path = _with_line(tmp_path, 4, robotlaser([1.5], (1.0, 0.0, 0.1), laser=(1.0, 1e300, 0.1)))
    with caplog.at_level("WARNING"):
        log = read_g2o(path)
    assert _warnings(caplog) == [
        f"{path}: 1 scan with absurd poses dropped (|x| or |y| > 1e+06 m), "
        f"first at {path}:4 field 'laser_pose[1]'"
    ]
    assert log.skipped == {"absurd_pose": 1}
    np.testing.assert_array_equal(log.scan_vertex, [0, 2])
    assert log.graph.n_vertices == 3 and [s.timestamp for s in log.scans] == [10.0, 12.0]


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize(
    ("lineno", "text", "message"),
    [
        (
            3,
            "VERTEX_SE2 1 1e300 0.0 0.1",
            r"bad\.g2o:3: VERTEX_SE2 field 'pose\[0\]': 1e300 is beyond 1e\+06 m \(an absurd",
        ),
        (
            3,
            "VERTEX_SE2 1 1.0 -inf 0.1",
            r"bad\.g2o:3: VERTEX_SE2 field 'pose\[1\]': expected a finite number, got '-inf'",
        ),
        (
            10,
            "EDGE_SE2 0 1 1.0 -2e6 0.1 500 0 0 500 0 5000",
            r"bad\.g2o:10: EDGE_SE2 field 'measurement\[1\]': -2e6 is beyond 1e\+06 m",
        ),
        (
            4,
            robotlaser([1.5], (1.0, "nan", 0.1), laser=(1.0, 0.0, 0.1)),
            r"bad\.g2o:4: ROBOTLASER1 field 'robot_pose\[1\]': expected a finite number",
        ),
    ],
)
def test_bad_graph_pose_is_an_error(tmp_path, lineno, text, message):
    with pytest.raises(InputError, match=message):
        read_g2o(_with_line(tmp_path, lineno, text))


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_mapping_a_graph_with_bad_values(tmp_path, caplog):
    from gpom.pipeline import map_log
    from tiny_logs import config_for, write_room_g2o

    path = write_room_g2o(tmp_path / "room.g2o", n_poses=4)
    lines = path.read_text().split("\n")
    scans = [k for k, text in enumerate(lines) if text.startswith("ROBOTLASER1")]
    tokens = lines[scans[1]].split()  # readings from field 9
    tokens[9], tokens[12] = "-1.0", "nan"
    lines[scans[1]] = " ".join(tokens)
    tokens = lines[scans[3]].split()
    tokens[10 + int(tokens[8])] = "-5e6"  # laser_pose[0]
    lines[scans[3]] = " ".join(tokens)
    path.write_text("\n".join(lines))

    with caplog.at_level("WARNING"):
        result = map_log(config_for(path, tmp_path / "out"))
    assert _warnings(caplog) == [
        f"{path}: 2 invalid readings dropped (NaN, negative or zero), "
        f"first at {path}:{scans[1] + 1} field 'range_readings[0]'",
        f"{path}: 1 scan with absurd poses dropped (|x| or |y| > 1e+06 m), "
        f"first at {path}:{scans[3] + 1} field 'laser_pose[0]'",
    ]
    assert result.counts["scans"] == 3
    assert np.isfinite(result.grid.probability).all()
