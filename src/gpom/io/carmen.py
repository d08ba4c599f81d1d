"""CARMEN log files (``FLASER``, ``RLASER``, ``ROBOTLASER1``, ``ODOM``, and gpom's ``LABELS``):
reader and writer.

Message layouts (fields separated by whitespace; ``#`` starts a comment line)::

    FLASER n r_1 .. r_n  x y theta  odom_x odom_y odom_theta  timestamp hostname logger_timestamp
    RLASER  (as FLASER: the rear laser)
    ROBOTLASER1 laser_type start_angle field_of_view angular_resolution maximum_range accuracy
        remission_mode num_readings r_1 .. r_n num_remissions e_1 .. e_m
        laser_x laser_y laser_theta robot_x robot_y robot_theta
        tv rv forward_safety_dist side_safety_dist turn_axis timestamp hostname logger_timestamp
    ODOM x y theta tv rv accel timestamp hostname logger_timestamp
    LABELS n l_1 .. l_n  timestamp [hostname logger_timestamp]

Both laser messages give the laser's pose and the robot's pose in the world; gpom keeps the robot
pose as ``Scan.pose`` and the laser's pose relative to it as ``SensorModel.mount``. ``FLASER`` says
nothing of the laser's geometry: as CARMEN's own reader does (``carmen_laser_guess_fov`` and
``carmen_laser_guess_angle_increment``), the first beam is at -90 degrees and the beams are 1
degree apart for 180 or 181 readings, 0.5 degree for 360 or 361, 0.25 degree for 400 or 401, and
``pi / (n - 1)`` otherwise; the maximum range is CARMEN's assumed 80 m (``default_max_range``) and
the range accuracy CARMEN's 0.01 m. ``ROBOTLASER1`` gives all of these. Unknown message types
(``PARAM``, ``RAWLASER1``, ``TRUEPOS``...) are skipped and counted in ``Log.skipped``.

Class labels (gpom's ``LABELS`` message): the integer class id of each beam of the laser message
before it (the last ``FLASER``, ``RLASER`` or ``ROBOTLASERn`` line above it; other messages may
come between), as :attr:`~gpom.core.scan.Scan.labels`; ``n`` must be that message's
number of readings and ``timestamp`` its timestamp (within 1 ms). A laser message has at most one
``LABELS``; one whose scan is not read (``lasers=``, an absurd pose) has its ``LABELS`` skipped
too (counted in ``Log.skipped["LABELS"]``). CARMEN's own tools skip the message as unknown.
:func:`write_carmen` writes one after each labelled scan.

Bad values: a reading that is NaN, negative (``-inf`` too) or zero measures nothing; it is kept
in its scan as NaN (an invalid beam, :meth:`Scan.valid_mask`) and counted in
``Log.skipped["invalid_readings"]``. A message whose pose has ``|x|`` or ``|y|`` beyond
:data:`gpom.io._text.MAX_POSE_XY` is dropped and counted (``skipped["absurd_pose"]`` for scans,
``skipped["absurd_odom"]`` for ``ODOM``). Each kind gets one warning per log with the count and
the first file:line and field. A non-finite pose field is an :class:`InputError`.
"""

from __future__ import annotations

import logging
import re
from collections import Counter
from collections.abc import Collection
from dataclasses import replace
from pathlib import Path

import numpy as np

from gpom.core.geometry import compose, inverse
from gpom.core.scan import Scan, SensorModel
from gpom.errors import InputError
from gpom.io._text import (
    MAX_POSE_XY,
    AbsurdPose,
    Line,
    Tally,
    counted,
    invalid_readings,
    open_text,
    text_lines,
)
from gpom.io.log import NO_RETURN_RANGE, Log, mark_no_return, most_common_sensor

__all__ = ["read_carmen", "write_carmen"]

logger = logging.getLogger(__name__)

CARMEN_ACCURACY = 0.01
"""Range accuracy [m] CARMEN assumes for messages that do not give one (``FLASER``)."""

_ROBOTLASER = re.compile(r"ROBOTLASER\d\Z")
LASER_TAGS = ("FLASER", "RLASER", "ROBOTLASER1")


class SensorCache:
    """One :class:`SensorModel` per distinct (name, max range, accuracy, mount) seen in a file."""

    def __init__(self) -> None:
        self._models: dict[tuple, SensorModel] = {}

    def get(self, name: str, max_range: float, accuracy: float, mount: np.ndarray) -> SensorModel:
        """The model for these values; mounts equal to 6 decimals (the files' precision) share."""
        mount = np.asarray(mount, dtype=float)
        key = (name, float(max_range), float(accuracy), *(np.round(mount, 6) + 0.0).tolist())
        model = self._models.get(key)
        if model is None:
            model = SensorModel(
                range_std=accuracy if accuracy > 0 else CARMEN_ACCURACY,
                max_range=max_range,
                mount=tuple(mount.tolist()),
                name=name,
            )
            self._models[key] = model
        return model


def guess_bearings(n: int) -> np.ndarray:
    """``FLASER`` bearings ``[n]`` as CARMEN guesses them from the number of readings."""
    if n in (180, 181):
        step = np.pi / 180.0
    elif n in (360, 361):
        step = np.pi / 360.0
    elif n in (400, 401):
        step = np.pi / 720.0
    else:
        step = np.pi / max(n - 1, 1)
    return -np.pi / 2.0 + step * np.arange(n)


def _mount(robot: np.ndarray, laser: np.ndarray) -> np.ndarray:
    """The laser's pose in the robot frame, from both poses in the world frame."""
    if np.array_equal(robot, laser):  # the usual case, and the cheap one
        return np.zeros(3)
    return compose(inverse(robot), laser)


def parse_readings(line: Line, start: int, n: int, invalid: Tally | None) -> np.ndarray:
    """The ``n`` range readings from field ``start``, invalid ones (:func:`invalid_readings`)
    as NaN and counted in ``invalid``."""
    ranges = line.floats(start, n, "range_readings", finite=False)
    bad = invalid_readings(ranges)
    if bad.any():
        if invalid is not None:
            k = int(np.flatnonzero(bad)[0])
            invalid.add(line.where(f"range_readings[{k}]"), int(np.count_nonzero(bad)))
        ranges[bad] = np.nan
    return ranges


def warn_bad_values(
    log: logging.Logger, name: str, invalid: Tally, absurd: Tally, skipped: Counter[str]
) -> None:
    """One warning per kind of bad value in the log ``name``; counted in ``skipped``.

    ``skipped`` holds the dropped messages already (``absurd_pose``: scans, ``absurd_odom``:
    ``ODOM``); ``invalid`` and ``absurd`` the counts and first places.
    """
    if invalid:
        skipped["invalid_readings"] = invalid.count
        log.warning(
            "%s: %s dropped (NaN, negative or zero), first at %s",
            name,
            counted(invalid.count, "invalid reading"),
            invalid.first,
        )
    if absurd:
        kinds = [
            counted(skipped[key], what)
            for key, what in (("absurd_pose", "scan"), ("absurd_odom", "ODOM message"))
            if skipped[key]
        ]
        log.warning(
            "%s: %s with absurd poses dropped (|x| or |y| > %g m), first at %s",
            name,
            " and ".join(kinds),
            MAX_POSE_XY,
            absurd.first,
        )


def parse_flaser(
    line: Line, sensors: SensorCache, default_max_range: float, invalid: Tally | None = None
) -> Scan:
    """A ``FLASER``/``RLASER`` line as a :class:`Scan`; invalid readings NaN, counted in
    ``invalid``. Raises :class:`~gpom.io._text.AbsurdPose` for a pose beyond the bound."""
    line.need(2, "num_readings")
    n = line.int(1, "num_readings", minimum=0)
    line.need(n + 9, f"{n} readings, two poses and a timestamp")
    ranges = parse_readings(line, 2, n, invalid)
    laser = line.pose(n + 2, "laser_pose")
    robot = line.pose(n + 5, "odom_pose")
    timestamp = line.float(n + 8, "timestamp")
    sensor = sensors.get(line.tag, default_max_range, CARMEN_ACCURACY, _mount(robot, laser))
    return Scan(robot, ranges, guess_bearings(n), sensor=sensor, timestamp=timestamp)


def parse_robotlaser(
    line: Line,
    sensors: SensorCache,
    pose: np.ndarray | None = None,
    invalid: Tally | None = None,
) -> Scan:
    """A ``ROBOTLASERn`` line as a :class:`Scan` at ``pose`` (default: the line's robot pose);
    invalid readings NaN, counted in ``invalid``. Raises :class:`~gpom.io._text.AbsurdPose` for
    a laser or robot pose beyond the bound."""
    line.need(9, "laser configuration and num_readings")
    line.int(1, "laser_type")
    start = line.float(2, "start_angle")
    line.float(3, "field_of_view")
    step = line.float(4, "angular_resolution")
    max_range = line.float(5, "maximum_range")
    if max_range <= 0:
        raise line.error(f"field 'maximum_range': expected a positive number, got {max_range}")
    accuracy = line.float(6, "accuracy")
    line.int(7, "remission_mode")
    n = line.int(8, "num_readings", minimum=0)
    line.need(n + 10, f"{n} readings and num_remissions")
    ranges = parse_readings(line, 9, n, invalid)
    m = line.int(9 + n, "num_remissions", minimum=0)
    p = 10 + n + m
    line.need(p + 12, f"{n} readings, {m} remissions, two poses, velocities and a timestamp")
    line.floats(10 + n, m, "remissions", finite=False)
    laser = line.pose(p, "laser_pose")
    robot = line.pose(p + 3, "robot_pose")
    for k, name in enumerate(("laser_tv", "laser_rv", "forward_safety_dist", "side_safety_dist")):
        line.float(p + 6 + k, name)
    line.float(p + 10, "turn_axis")
    timestamp = line.float(p + 11, "timestamp")
    sensor = sensors.get(line.tag, max_range, accuracy, _mount(robot, laser))
    bearings = start + step * np.arange(n)
    pose = robot if pose is None else pose
    return Scan(pose, ranges, bearings, sensor=sensor, timestamp=timestamp)


def parse_odom(line: Line) -> tuple[np.ndarray, float]:
    """An ``ODOM`` line as ``(pose [3], timestamp)``."""
    line.need(8, "pose, velocities and a timestamp")
    pose = line.pose(1, "pose")
    for k, name in enumerate(("tv", "rv", "accel")):
        line.float(4 + k, name)
    return pose, line.float(7, "timestamp")


def parse_labels(line: Line, scan: Scan) -> Scan:
    """``scan`` with the class ids of a ``LABELS`` line (module notes) as its labels."""
    line.need(2, "num_labels")
    n = line.int(1, "num_labels", minimum=0)
    if n != scan.n_beams:
        raise line.error(
            f"field 'num_labels': {n} labels for the {scan.n_beams} readings of the laser "
            "message before it"
        )
    line.need(n + 3, f"{n} labels and a timestamp")
    tokens = line.tokens[2 : n + 2]
    try:
        labels = np.array(tokens, dtype=np.int64).reshape(n)
    except ValueError:
        k = next(k for k, t in enumerate(tokens) if not t.lstrip("+-").isdigit())
        raise line.error(
            f"field 'labels[{k}]': expected an integer class id, got {tokens[k]!r}"
        ) from None
    timestamp = line.float(n + 2, "timestamp")
    if scan.timestamp is not None and abs(timestamp - scan.timestamp) > 1e-3:
        raise line.error(
            f"field 'timestamp': {timestamp!r}, but the laser message before it has "
            f"{scan.timestamp!r}"
        )
    return replace(scan, labels=labels)


def read_carmen(
    path: str | Path,
    *,
    lasers: Collection[str] | None = None,
    default_max_range: float = 80.0,
    no_return_range: float | None = NO_RETURN_RANGE,
) -> Log:
    """Read a CARMEN log (plain, gzip or zip).

    Parameters
    ----------
    path : the log file.
    lasers : laser message types to read (e.g. ``{"FLASER"}`` when a log carries the same scans
        as both ``FLASER`` and ``ROBOTLASER1``); None reads every laser message.
    default_max_range : maximum range [m] for ``FLASER``/``RLASER``, which do not say (CARMEN
        assumes 80 m).
    no_return_range : how far a no-return reading is free space [m] (its sensor's
        ``no_return_range``; :data:`gpom.io.log.NO_RETURN_RANGE` by default, None: up to the
        maximum range). The no-return marker is found in the readings
        (:func:`gpom.io.log.detect_no_return`) and reported in ``Log.no_return``.

    Returns
    -------
    Log : scans at the robot (odometry) poses the file gives, with the class ids of their
        ``LABELS`` messages; ``odometry`` and ``odometry_times`` from the ``ODOM`` messages (None
        without any); ``skipped`` counts the messages not read and the bad values (module
        notes).
    """
    wanted = None if lasers is None else {s.upper() for s in lasers}
    sensors = SensorCache()
    scans: list[Scan] = []
    odom: list[np.ndarray] = []
    odom_times: list[float] = []
    skipped: Counter[str] = Counter()
    invalid, absurd = Tally(), Tally()
    last = None  # the last laser message: None (none yet), "read", "labelled" or "dropped"
    with open_text(path) as (name, stream):
        for lineno, text in text_lines(name, stream):
            tokens = text.split()
            if not tokens or tokens[0].startswith("#"):
                continue
            line = Line(name, lineno, tokens)
            tag = line.tag
            is_laser = tag in ("FLASER", "RLASER") or _ROBOTLASER.match(tag) is not None
            try:
                if is_laser and wanted is not None and tag not in wanted:
                    skipped[tag] += 1
                    last = "dropped"
                elif tag in ("FLASER", "RLASER"):
                    last = "dropped"
                    scans.append(parse_flaser(line, sensors, default_max_range, invalid))
                    last = "read"
                elif is_laser:
                    last = "dropped"
                    scans.append(parse_robotlaser(line, sensors, invalid=invalid))
                    last = "read"
                elif tag == "LABELS":
                    if last is None or last == "labelled":
                        raise line.error(
                            "has no laser message of its own: a LABELS message follows the "
                            "laser message it labels, one a laser message"
                        )
                    if last == "read":
                        scans[-1] = parse_labels(line, scans[-1])
                        last = "labelled"
                    else:
                        skipped[tag] += 1
                elif tag == "ODOM":
                    pose, t = parse_odom(line)
                    odom.append(pose)
                    odom_times.append(t)
                else:
                    skipped[tag] += 1
            except AbsurdPose as exc:
                absurd.add(exc.where)
                skipped["absurd_pose" if is_laser else "absurd_odom"] += 1
    if skipped:
        logger.info("%s: skipped messages %s", name, dict(skipped))
    warn_bad_values(logger, name, invalid, absurd, skipped)
    if not scans:
        dropped = f" ({skipped['absurd_pose']} dropped for absurd poses)" if absurd else ""
        raise InputError(f"{name}: no laser scans found{dropped} (empty file or not a CARMEN log)")
    logger.info("%s: %d scans, %d odometry messages", name, len(scans), len(odom))
    scans, no_return = mark_no_return(scans, no_return_range)
    return Log(
        scans=scans,
        source=str(path),
        format="carmen",
        no_return=no_return,
        sensor=most_common_sensor(scans),
        odometry=np.array(odom).reshape(-1, 3) if odom else None,
        odometry_times=np.array(odom_times) if odom else None,
        skipped=dict(skipped),
    )


def format_floats(values: np.ndarray | list[float]) -> str:
    """Shortest round-trip text of each value."""
    return " ".join(repr(float(v)) for v in np.asarray(values, dtype=float).ravel())


def format_robotlaser(scan: Scan, tag: str = "ROBOTLASER1") -> str:
    """A ``ROBOTLASER1`` line for ``scan`` (evenly spaced bearings required)."""
    n = scan.n_beams
    b = scan.bearings
    step = (b[-1] - b[0]) / (n - 1) if n > 1 else 0.0
    if n and not np.allclose(b, b[0] + step * np.arange(n), rtol=0.0, atol=1e-9):
        raise InputError(f"{tag}: bearings are not evenly spaced; the format cannot hold them")
    start = float(b[0]) if n else 0.0
    sensor = scan.sensor
    laser = compose(scan.pose, np.asarray(sensor.mount))
    t = 0.0 if scan.timestamp is None else scan.timestamp
    fields = [
        tag,
        "0",
        format_floats([start, step * max(n - 1, 0), step, sensor.max_range, sensor.range_std]),
        "0",
        str(n),
        format_floats(scan.ranges) if n else None,
        "0",
        format_floats(laser),
        format_floats(scan.pose),
        format_floats([0.0] * 5),
        format_floats([t]),
        "gpom",
        format_floats([t]),
    ]
    return " ".join(f for f in fields if f is not None)


def write_carmen(log: Log, path: str | Path) -> None:
    """Write ``log`` as a CARMEN log: ``ROBOTLASER1`` per scan (and ``LABELS`` after a scan
    with labels), ``ODOM`` per odometry pose.

    Messages are written in time order. Pose covariances and label probabilities are not part
    of the format.
    """
    events: list[tuple[float, int, str]] = []
    if log.odometry is not None:
        times = log.odometry_times
        for k, pose in enumerate(log.odometry):
            t = float(times[k]) if times is not None else 0.0
            events.append(
                (t, len(events), f"ODOM {format_floats(pose)} 0.0 0.0 0.0 {t!r} gpom {t!r}")
            )
    for scan in log.scans:
        t = 0.0 if scan.timestamp is None else scan.timestamp
        events.append((t, len(events), format_robotlaser(scan)))
        if scan.labels is not None:  # right after its laser message
            labels = " ".join(str(int(v)) for v in scan.labels)
            events.append((t, len(events), f"LABELS {scan.n_beams} {labels} {t!r} gpom {t!r}"))
    events.sort()
    with Path(path).open("w", encoding="utf-8") as fh:
        fh.write("# CARMEN Logfile written by gpom\n")
        for _, _, text in events:
            fh.write(text + "\n")
