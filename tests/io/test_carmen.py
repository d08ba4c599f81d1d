"""CARMEN reader and writer: each message type, mounts, bearings, round trip, precise errors."""

from __future__ import annotations

import gzip

import numpy as np
import pytest

from gpom.core.geometry import compose, wrap_angle
from gpom.errors import InputError
from gpom.io import guess_format, read_carmen, read_log, write_carmen


def assert_pose_close(a, b, atol=1e-9):
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    d[2] = wrap_angle(d[2])
    np.testing.assert_allclose(d, 0.0, atol=atol)


def fmt(*values):
    return " ".join(str(v) for v in values)


ROBOT = (1.0, 2.0, 0.5)
FRONT = tuple(compose(np.array(ROBOT), np.array([0.2, 0.0, 0.0])))
REAR = tuple(compose(np.array(ROBOT), np.array([-0.2, 0.0, np.pi])))
RL_LASER = tuple(compose(np.array(ROBOT), np.array([0.1, 0.05, 0.0])))

LOG = "\n".join(
    [
        "# CARMEN Logfile",
        "# file format is one message per line",
        "PARAM robot_front_laser_max 50.0 nohost 0.0",
        fmt("ODOM", 0.9, 2.0, 0.5, 0.3, 0.0, 0.0, 99.5, "host", 0.1),
        fmt("FLASER", 181, *([2.0] * 180), 81.9, *FRONT, *ROBOT, 100.0, "host", 0.2),
        fmt("RLASER", 180, *([1.0] * 180), *REAR, *ROBOT, 100.1, "host", 0.3),
        fmt(
            "ROBOTLASER1",
            0,
            -1.0,
            2.0,
            1.0,
            30.0,
            0.02,
            0,
            3,
            1.0,
            "inf",
            31.0,
            2,
            5,
            6,
            *RL_LASER,
            *ROBOT,
            0.3,
            0.0,
            0.0,
            0.0,
            0.0,
            100.2,
            "host",
            0.4,
        ),
        fmt("ODOM", 1.0, 2.0, 0.5, 0.3, 0.0, 0.0, 100.5, "host", 0.5),
        fmt("RAWLASER1", 0, -1.0, 2.0, 1.0, 30.0, 0.02, 0, 1, 1.0, 0, 100.3, "host", 0.6),
        "",
    ]
)


@pytest.fixture
def carmen(tmp_path):
    path = tmp_path / "tiny.log"
    path.write_text(LOG)
    return path


def test_read_each_message(carmen):
    log = read_carmen(carmen)
    assert log.format == "carmen" and len(log) == 3
    assert log.skipped == {"PARAM": 1, "RAWLASER1": 1}
    np.testing.assert_allclose(log.odometry, [[0.9, 2.0, 0.5], [1.0, 2.0, 0.5]])
    np.testing.assert_allclose(log.odometry_times, [99.5, 100.5])
    front, rear, robot = log.scans
    for s in log.scans:
        np.testing.assert_allclose(s.pose, ROBOT)
    assert [s.timestamp for s in log.scans] == [100.0, 100.1, 100.2]
    # FLASER: CARMEN's guess: 181 beams 1 degree apart from -90 to +90 degrees, 80 m max range
    np.testing.assert_allclose(front.bearings, np.deg2rad(np.arange(-90, 91)), atol=1e-12)
    assert front.sensor.max_range == 80.0 and front.sensor.name == "FLASER"
    assert_pose_close(front.sensor.mount, (0.2, 0.0, 0.0))
    assert not front.hit_mask()[-1]  # 81.9 m: no return
    # 180 beams: 1 degree apart from -90, the last at +89
    np.testing.assert_allclose(rear.bearings[[0, -1]], np.deg2rad([-90, 89]), atol=1e-12)
    assert_pose_close(rear.sensor.mount, (-0.2, 0.0, np.pi))
    # ROBOTLASER1 gives its own geometry
    np.testing.assert_allclose(robot.bearings, [-1.0, 0.0, 1.0])
    np.testing.assert_array_equal(robot.ranges, [1.0, np.inf, 31.0])
    assert robot.sensor.max_range == 30.0 and robot.sensor.range_std == 0.02
    assert_pose_close(robot.sensor.mount, (0.1, 0.05, 0.0))
    assert robot.hit_mask().tolist() == [True, False, False]
    assert guess_format(carmen) == "carmen"


def test_laser_selection(carmen):
    log = read_carmen(carmen, lasers={"flaser"})
    assert len(log) == 1 and log.scans[0].sensor.name == "FLASER"
    assert log.skipped["RLASER"] == 1 and log.skipped["ROBOTLASER1"] == 1
    assert read_carmen(carmen, default_max_range=40.0).scans[0].sensor.max_range == 40.0


def test_round_trip(carmen, tmp_path):
    log = read_carmen(carmen)
    out = tmp_path / "out.log"
    write_carmen(log, out)
    back = read_log(out)
    assert back.format == "carmen"
    np.testing.assert_array_equal(back.odometry, log.odometry)
    np.testing.assert_array_equal(back.odometry_times, log.odometry_times)
    for a, b in zip(back.scans, log.scans, strict=True):
        np.testing.assert_allclose(a.pose, b.pose, atol=1e-12)
        np.testing.assert_array_equal(a.ranges, b.ranges)
        np.testing.assert_allclose(a.bearings, b.bearings, atol=1e-12)
        assert_pose_close(a.sensor.mount, b.sensor.mount, atol=1e-9)
        assert a.sensor.max_range == b.sensor.max_range
        assert a.sensor.range_std == b.sensor.range_std
        assert a.timestamp == b.timestamp


def test_gzip(carmen, tmp_path):
    path = tmp_path / "tiny.log.gz"
    path.write_bytes(gzip.compress(LOG.encode()))
    assert guess_format(path) == "carmen"
    assert len(read_log(path)) == 3


def _with_line(tmp_path, lineno, text):
    lines = LOG.split("\n")
    lines[lineno - 1] = text
    path = tmp_path / "bad.log"
    path.write_text("\n".join(lines))
    return path


@pytest.mark.parametrize(
    ("lineno", "text", "message"),
    [
        (
            4,
            "ODOM 0.9 abc 0.5 0.3 0.0 0.0 99.5 host 0.1",
            r"bad\.log:4: ODOM field 'pose\[1\]': expected a number, got 'abc'",
        ),
        (4, "ODOM 0.9 2.0 0.5 0.3", r":4: ODOM line is truncated: expected at least 8 fields"),
        (
            5,
            fmt("FLASER", "x", 1.0),
            r":5: FLASER field 'num_readings': expected an integer, got 'x'",
        ),
        (5, fmt("FLASER", 181, *([2.0] * 100)), r":5: FLASER line is truncated"),
        (5, fmt("FLASER", -3, 1.0), r":5: FLASER field 'num_readings': expected an integer >= 0"),
        (
            6,
            fmt("RLASER", 2, 1.0, 2.0, *REAR, *ROBOT, "t"),
            r":6: RLASER field 'timestamp': expected a number, got 't'",
        ),
        (
            7,
            fmt("ROBOTLASER1", 0, -1.0, 2.0, 1.0, 30.0, 0.02, 0, 3, 1.0, 2.0, 3.0, "two"),
            r":7: ROBOTLASER1 field 'num_remissions': expected an integer, got 'two'",
        ),
        (
            7,
            fmt(
                "ROBOTLASER1",
                0,
                -1.0,
                2.0,
                1.0,
                -30.0,
                0.02,
                0,
                1,
                1.0,
                0,
                *RL_LASER,
                *ROBOT,
                0,
                0,
                0,
                0,
                0,
                1.0,
            ),
            r":7: ROBOTLASER1 field 'maximum_range': expected a positive number",
        ),
    ],
)
def test_malformed_lines(tmp_path, lineno, text, message):
    with pytest.raises(InputError, match=message):
        read_carmen(_with_line(tmp_path, lineno, text))


def test_no_scans(tmp_path):
    path = tmp_path / "empty.log"
    path.write_text("# only comments\nODOM 0 0 0 0 0 0 1.0 host 1.0\n")
    with pytest.raises(InputError, match="no laser scans"):
        read_carmen(path)


def test_truncated_gzip(tmp_path):
    data = gzip.compress((LOG * 20).encode())
    path = tmp_path / "cut.log.gz"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(
        InputError, match=r"cut\.log\.gz: file is truncated or corrupt after line \d+"
    ):
        read_carmen(path)


def _warnings(caplog, name="gpom.io.carmen"):
    return [r.getMessage() for r in caplog.records if r.levelname == "WARNING" and r.name == name]


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_invalid_readings_one_warning(tmp_path, caplog):
    flaser = [2.0] * 181
    flaser[3], flaser[7], flaser[8] = "nan", -1.0, 0.0
    rlaser = [1.0] * 180
    rlaser[0] = "-inf"
    path = _with_line(tmp_path, 5, fmt("FLASER", 181, *flaser, *FRONT, *ROBOT, 100.0, "h", 0.2))
    lines = path.read_text().split("\n")
    lines[5] = fmt("RLASER", 180, *rlaser, *REAR, *ROBOT, 100.1, "host", 0.3)
    path.write_text("\n".join(lines))
    with caplog.at_level("WARNING"):
        log = read_carmen(path)
    assert _warnings(caplog) == [
        f"{path}: 4 invalid readings dropped (NaN, negative or zero), "
        f"first at {path}:5 field 'range_readings[3]'"
    ]
    assert log.skipped["invalid_readings"] == 4 and len(log) == 3
    front, rear, _ = log.scans
    assert np.isnan(front.ranges[[3, 7, 8]]).all() and np.isnan(rear.ranges[0])
    assert (~front.valid_mask()).sum() == 3 and (~rear.valid_mask()).sum() == 1
    caplog.clear()
    with caplog.at_level("WARNING"):
        clean = read_carmen(_with_line(tmp_path, 1, "# clean"))
    assert _warnings(caplog) == [] and "invalid_readings" not in clean.skipped


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_absurd_poses_dropped_with_one_warning(tmp_path, caplog):
    far = (1e300, 2.0, 0.5)
    path = _with_line(tmp_path, 6, fmt("RLASER", 180, *([1.0] * 180), *REAR, *far, 100.1, "h", 0))
    lines = path.read_text().split("\n")
    lines[7] = fmt("ODOM", 1.0, -2e6, 0.5, 0.3, 0.0, 0.0, 100.5, "host", 0.5)
    lines[6] = lines[6].replace(fmt(*RL_LASER), fmt(RL_LASER[0], 3e6, RL_LASER[2]))
    path.write_text("\n".join(lines))
    with caplog.at_level("WARNING"):
        log = read_carmen(path)
    assert _warnings(caplog) == [
        f"{path}: 2 scans and 1 ODOM message with absurd poses dropped (|x| or |y| > 1e+06 m), "
        f"first at {path}:6 field 'odom_pose[0]'"
    ]
    assert [s.sensor.name for s in log.scans] == ["FLASER"]
    assert log.skipped["absurd_pose"] == 2 and log.skipped["absurd_odom"] == 1
    np.testing.assert_allclose(log.odometry, [[0.9, 2.0, 0.5]])
    only = tmp_path / "only.log"
    only.write_text(fmt("FLASER", 2, 1.0, 1.0, *far, *far, 1.0, "h", 1.0) + "\n")
    with pytest.raises(InputError, match=r"only\.log: no laser scans found \(1 dropped"):
        read_carmen(only)


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize(
    ("lineno", "text", "message"),
    [
        (
            4,
            "ODOM 0.9 2.0 nan 0.3 0.0 0.0 99.5 host 0.1",
            r"bad\.log:4: ODOM field 'pose\[2\]': expected a finite number, got 'nan'",
        ),
        (
            5,
            fmt("FLASER", 2, 1.0, 1.0, *FRONT, "inf", 2.0, 0.5, 100.0, "h", 0.2),
            r"bad\.log:5: FLASER field 'odom_pose\[0\]': expected a finite number, got 'inf'",
        ),
        (
            5,
            fmt("FLASER", 2, 1.0, 1.0, 1.0, "1e400", 0.5, *ROBOT, 100.0, "h", 0.2),
            r"bad\.log:5: FLASER field 'laser_pose\[1\]': expected a finite number, got '1e400'",
        ),
        (
            7,
            LOG.split("\n")[6].replace(fmt(*ROBOT), fmt(1.0, "NaN", 0.5)),
            r"bad\.log:7: ROBOTLASER1 field 'robot_pose\[1\]': expected a finite number",
        ),
    ],
)
def test_non_finite_pose_is_an_error(tmp_path, lineno, text, message):
    with pytest.raises(InputError, match=message):
        read_carmen(_with_line(tmp_path, lineno, text))


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_mapping_a_log_with_bad_values(tmp_path, caplog):
    from gpom.pipeline import map_log
    from tiny_logs import config_for, write_room_carmen

    path = write_room_carmen(tmp_path / "room.log", n_poses=4)
    lines = path.read_text().split("\n")
    scans = [k for k, text in enumerate(lines) if text.startswith("ROBOTLASER1")]
    tokens = lines[scans[0]].split()  # readings from field 9
    tokens[9], tokens[10], tokens[11] = "nan", "-0.5", "0.0"
    lines[scans[0]] = " ".join(tokens)
    tokens = lines[scans[2]].split()
    n = int(tokens[8])
    tokens[13 + n] = "1e300"  # robot_pose[0]
    lines[scans[2]] = " ".join(tokens)
    path.write_text("\n".join(lines))

    with caplog.at_level("WARNING"):
        result = map_log(config_for(path, tmp_path / "out"))
    assert _warnings(caplog) == [
        f"{path}: 3 invalid readings dropped (NaN, negative or zero), "
        f"first at {path}:{scans[0] + 1} field 'range_readings[0]'",
        f"{path}: 1 scan with absurd poses dropped (|x| or |y| > 1e+06 m), "
        f"first at {path}:{scans[2] + 1} field 'robot_pose[0]'",
    ]
    assert result.counts["scans"] == 3
    assert np.isfinite(result.grid.probability).all()


# -- LABELS: a class id a beam -------------------------------------------------------------------
def _robotlaser(ranges, t, pose=ROBOT):
    n = len(ranges)
    head = ["ROBOTLASER1", 0, -1.0, 2.0 / max(n - 1, 1) * (n - 1), 2.0 / max(n - 1, 1), 30.0]
    return fmt(*head, 0.02, 0, n, *ranges, 0, *pose, *pose, 0, 0, 0, 0, 0, t, "host", t)


def _labelled_log(tmp_path, *lines):
    path = tmp_path / "labels.log"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_labels_messages_label_the_laser_message_before_them(tmp_path):
    path = _labelled_log(
        tmp_path,
        _robotlaser([1.0, 2.0, 3.0], 10.0),
        fmt("ODOM", *ROBOT, 0, 0, 0, 10.0, "host", 10.0),  # other messages may come between
        fmt("LABELS", 3, 4, 0, 17, 10.0, "host", 10.0),
        _robotlaser([1.0, 2.0, 3.0], 11.0),  # unlabelled
        fmt("FLASER", 2, 1.0, 2.0, *ROBOT, *ROBOT, 12.0, "host", 12.0),
        fmt("LABELS", 2, 9, 9, 12.0),
    )
    log = read_carmen(path)
    assert [None if s.labels is None else s.labels.tolist() for s in log.scans] == [
        [4, 0, 17],
        None,
        [9, 9],
    ]
    assert "LABELS" not in log.skipped
    only = read_carmen(path, lasers={"ROBOTLASER1"})  # the FLASER's LABELS goes with it
    assert len(only) == 2 and only.skipped == {"FLASER": 1, "LABELS": 1}
    assert only.scans[0].labels.tolist() == [4, 0, 17]
    out = tmp_path / "out.log"
    write_carmen(log, out)
    back = read_carmen(out)
    for a, b in zip(back.scans, log.scans, strict=True):
        assert (a.labels is None and b.labels is None) or a.labels.tolist() == b.labels.tolist()


@pytest.mark.parametrize(
    ("labels", "message"),
    [
        (
            fmt("LABELS", 2, 4, 0, 10.0),
            r"labels\.log:2: LABELS field 'num_labels': 2 labels for the 3",
        ),
        (
            fmt("LABELS", 3, 4, 0.5, 1, 10.0),
            r"labels\.log:2: LABELS field 'labels\[1\]': expected an",
        ),
        (fmt("LABELS", 3, 4, 0, 1), r"labels\.log:2: LABELS line is truncated"),
        (fmt("LABELS", 3, 4, 0, 1, 99.0), r"labels\.log:2: LABELS field 'timestamp': 99\.0, but"),
    ],
)
def test_bad_labels_messages_name_the_line_and_field(tmp_path, labels, message):
    path = _labelled_log(tmp_path, _robotlaser([1.0, 2.0, 3.0], 10.0), labels)
    with pytest.raises(InputError, match=message):
        read_carmen(path)


def test_labels_without_a_laser_message_of_their_own(tmp_path):
    first = _labelled_log(tmp_path, fmt("LABELS", 1, 4, 10.0), _robotlaser([1.0], 10.0))
    with pytest.raises(InputError, match=r"labels\.log:1: LABELS has no laser message of its own"):
        read_carmen(first)
    twice = _labelled_log(
        tmp_path, _robotlaser([1.0], 10.0), fmt("LABELS", 1, 4, 10.0), fmt("LABELS", 1, 5, 10.0)
    )
    with pytest.raises(InputError, match=r"labels\.log:3: LABELS has no laser message of its own"):
        read_carmen(twice)
