"""No-return readings: the marker found in a log's readings, and what the readers make of it."""

import numpy as np
import pytest

from gpom import Scan, SensorModel
from gpom.core.training import training_points
from gpom.io import read_log, write_carmen
from gpom.io.log import NO_RETURN_RANGE, Log, NoReturn, detect_no_return, mark_no_return


def _walls(rng, n=2000, far=20.0):
    return rng.uniform(0.5, far, n)


def test_a_repeated_largest_reading_is_the_marker():
    rng = np.random.default_rng(0)
    r = np.concatenate([_walls(rng), np.full(300, 50.0)])
    assert detect_no_return(r) == (50.0, 50.0)
    # SICK writes a few codes just below 32.767: all of them no-return
    sick = np.concatenate([_walls(rng), np.full(200, 32.767), np.full(190, 32.763), [32.759] * 9])
    assert detect_no_return(sick) == (32.767, 32.759)
    # inf and NaN are not readings of a marker; the finite ones decide
    assert detect_no_return(np.concatenate([r, [np.inf, np.nan]])) == (50.0, 50.0)


def test_a_far_wall_is_not_a_marker():
    rng = np.random.default_rng(1)
    # a robot standing still in front of a far wall: its readings repeat, but spread by noise
    wall = np.round(23.45 + rng.normal(0, 0.01, 400), 2)
    r = np.concatenate([_walls(rng), wall])
    assert detect_no_return(r) is None
    assert detect_no_return(np.concatenate([_walls(rng), [49.0, 49.0]])) is None  # twice only
    assert detect_no_return(np.full(100, 1.0)) is None  # every reading the same: no hits left
    assert detect_no_return(np.array([np.inf, np.nan])) is None


def test_readers_mark_the_logs_no_return_readings(tmp_path):
    rng = np.random.default_rng(2)
    bearings = np.linspace(-np.pi / 2, np.pi / 2, 180)
    sensor = SensorModel(range_std=0.01, max_range=80.0, name="FLASER")
    scans = []
    for k in range(10):
        r = rng.uniform(1.0, 8.0, 180)
        r[rng.random(180) < 0.1] = 32.767  # no echo, as a SICK writes it
        scans.append(Scan([k * 0.1, 0.0, 0.0], r, bearings, sensor=sensor, timestamp=k))
    path = tmp_path / "sick.log"
    write_carmen(Log(scans, "x", "carmen"), path)
    log = read_log(path)
    n = sum(int(np.sum(s.ranges == 32.767)) for s in scans)
    assert log.no_return == NoReturn(32.767, n, NO_RETURN_RANGE)
    assert log.sensor.max_range == 32.767 and log.sensor.no_return_range == NO_RETURN_RANGE
    assert all(int((~s.hit_mask()).sum()) == int(np.sum(s.ranges == 32.767)) for s in log.scans)
    # a no-return beam is free space up to NO_RETURN_RANGE, not to 32.767 m: nothing beyond
    t = training_points(log.scans)
    reach = np.hypot(t.mean[:, 0] - 0.45, t.mean[:, 1])
    assert reach.max() < 8.5 and t.counts["max_range_beams"] == n
    free_only = read_log(path, no_return_range=None)  # free to the maximum range
    assert free_only.no_return.free_to == pytest.approx(32.767)


def test_mark_no_return_without_any():
    scans = [Scan([0, 0, 0], [1.0, 2.0, 3.0], [0.0, 0.1, 0.2])]
    marked, found = mark_no_return(scans, 5.0)
    assert found is None and marked[0].sensor.no_return_range == 5.0
    inf = [Scan([0, 0, 0], [1.0, np.inf, 3.0], [0.0, 0.1, 0.2])]
    assert mark_no_return(inf, 2.0)[1] == NoReturn(None, 1, 2.0)
