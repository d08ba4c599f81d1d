"""The PLSC's calibration on scans a map has not seen: which scans are held out, the folds of a
short log, the fallback to leave-one-out, and the second map built only where it is needed."""

import numpy as np

from gpom.core import calibration
from gpom.core.calibration import calibration_folds, calibration_scans, held_out_predictions
from gpom.core.held_out import uniform_held_out_points
from gpom.core.mapper import GPOccupancyMap
from scenes import room_scans

FAST = dict(quadrature_points=2, max_points=150, n_restarts=0, free_spacing=0.6)


def test_calibration_scans_are_every_tenth_block():

    assert calibration_scans(19) is None  # too few: leave-one-out
    np.testing.assert_array_equal(
        np.flatnonzero(calibration_scans(1000)), np.r_[0:40, 400:440, 800:840]
    )
    np.testing.assert_array_equal(np.flatnonzero(calibration_scans(25)), [0, 1, 20, 21])


def test_plsc_is_calibrated_on_scans_the_map_it_predicts_with_has_not_seen(monkeypatch):
    # scans 0-3 are the calibration block; 0 and 1 alone see a room 30 m away, so a map made
    # without them has no data there (those points cannot calibrate and are left out), while
    # the fitted map knows that room
    from gpom.core.classifier import PLSC

    far = room_scans(n_poses=2, shift=(30.0, 0.0), seed=1)
    near = room_scans(n_poses=38, seed=2)
    scans = far + near
    seen = {}

    class SpyPLSC(PLSC):
        def fit(self, mean, var, y):
            seen["plsc"] = (mean, var, y)
            return super().fit(mean, var, y)

    monkeypatch.setattr(calibration, "PLSC", SpyPLSC)
    m = GPOccupancyMap(**FAST).fit(scans)
    assert m.calibration_ == "held-out"
    points = uniform_held_out_points(scans[:4], seed=m.random_state)
    in_far = points.points[:, 0] > 20
    assert in_far.sum() > 100 and (~in_far).sum() > 100
    mean, var, y = seen["plsc"]
    np.testing.assert_array_equal(y, np.where(points.occupied[~in_far], 1.0, -1.0))
    assert np.all(mean != 0) and np.all(var > 0)
    # the map itself is made of every scan: it knows the far room
    assert set(range(4)) <= set(m.training_.scan.tolist())
    far_mean, _ = m.predict(points.points[in_far])
    assert np.all(far_mean != 0.0)


def test_calibration_falls_back_to_leave_one_out_when_held_out_scans_saw_only_new_places(
    caplog,
):
    import logging

    # 20 scans: the calibration block is scans 0 and 1, which alone see the far room
    scans = room_scans(n_poses=2, shift=(30.0, 0.0), seed=1) + room_scans(n_poses=18, seed=2)
    with caplog.at_level(logging.WARNING, logger="gpom.core.calibration"):
        m = GPOccupancyMap(**FAST).fit(scans)
    assert m.calibration_ == "leave-one-out"
    assert any("leave-one-out instead" in r.getMessage() for r in caplog.records)
    assert GPOccupancyMap(**FAST).fit(scans[2:5]).calibration_ == "leave-one-out"  # 3 scans


def test_short_logs_are_calibrated_by_cross_fitted_folds(monkeypatch):
    from gpom.core.classifier import PLSC

    np.testing.assert_array_equal(calibration_folds(9), [1, 2, 3, 4, 1, 2, 3, 4, 1])
    np.testing.assert_array_equal(calibration_folds(5), [1, 2, 1, 2, 1])
    assert calibration_folds(3) is None
    np.testing.assert_array_equal(calibration_folds(20), [1, 1] + [0] * 18)  # one block
    seen = {}

    class SpyPLSC(PLSC):
        def fit(self, mean, var, y):
            seen["n"] = len(y)
            return super().fit(mean, var, y)

    monkeypatch.setattr(calibration, "PLSC", SpyPLSC)
    scans = room_scans(n_poses=8, seed=3)
    m = GPOccupancyMap(**FAST).fit(scans)
    assert m.calibration_ == "held-out"
    # every scan was held out once: the PLSC saw points of all four folds, up to its budget
    assert seen["n"] > 4 * calibration.MIN_CALIBRATION_POINTS


def test_held_out_predictions_need_only_the_points_near_them():
    # the second map is built of the points the held-out points' tiles can see: the same
    # predictions as a map of all the points
    import copy

    from gpom.core.training import training_points

    far = room_scans(n_poses=2, shift=(30.0, 0.0), seed=1)
    near = room_scans(n_poses=38, seed=2, pose_std=(0.05, 0.05, 0.01))
    scans = far + near
    m = GPOccupancyMap(**FAST).fit(scans)
    rest = training_points(scans[4:], merge_resolution=m.merge_resolution, free_spacing=0.6)
    points = uniform_held_out_points(scans[:4], seed=0)
    mean, var, y = held_out_predictions(m, rest, points, np.random.default_rng(1))
    whole = copy.copy(m)
    whole.state_ = m._new_state(rest)
    all_mean, all_var, _ = whole._latent(points.points)
    informed = all_mean != 0
    np.testing.assert_array_equal(mean, all_mean[informed])
    np.testing.assert_array_equal(var, all_var[informed])
    np.testing.assert_array_equal(y, np.where(points.occupied[informed], 1.0, -1.0))


def test_the_variance_floor_is_the_calibrations_free_points_median(monkeypatch):
    from gpom.core.calibration import variance_floor

    assert (
        variance_floor(np.zeros(4), np.array([1.0, 2.0, 3.0, 9.0]), np.array([1, -1, -1, 1])) == 2.5
    )
    assert variance_floor(np.zeros(2), np.array([1.0, 3.0]), np.array([1, 1])) == 2.0  # none free
    seen = {}
    real = calibration.variance_floor

    def spy(mean, var, y):
        seen["free"] = np.asarray(var)[np.asarray(y) < 0]
        return real(mean, var, y)

    monkeypatch.setattr(calibration, "variance_floor", spy)
    m = GPOccupancyMap(**FAST).fit(room_scans(n_poses=8, seed=3))
    assert m.variance_floor_ == np.median(seen["free"]) and len(seen["free"]) > 100
    # a planar map keeps the thresholds alone, even far from every scan
    from gpom.core.classifier import classify

    far = np.array([[40.0, 40.0], [0.0, 0.0]])
    mean, var = m.predict(far)
    assert var[0] >= 5 * m.variance_floor_
    np.testing.assert_array_equal(
        m.classify(far), classify(m.proba_from_latent(mean, var), 0.3, 0.7)
    )
