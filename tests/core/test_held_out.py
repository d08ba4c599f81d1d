"""Held-out scoring of real logs: the split, the test points, and the scores of limiting maps."""

from dataclasses import replace

import numpy as np
import pytest

from gpom.baselines.log_odds import OccupancyGridMap
from gpom.core.geometry import beam_points
from gpom.core.scan import Scan, SensorModel
from gpom.errors import InputError
from gpom.evaluation import (
    HELD_OUT_FREE_OFFSET,
    HELD_OUT_FREE_SPACING,
    HOLD_OUT_BLOCK,
    HOLD_OUT_GAP,
    HeldOutPoints,
    brier_score,
    expected_calibration_error,
    held_out_points,
    hold_out,
    log_loss,
    score_held_out,
    score_points,
    split_held_out,
    uniform_held_out_points,
)

WALL = 5.0  # a wall along x = WALL, seen by a robot driving along y facing +x
SENSOR = SensorModel(range_std=0.05, bearing_std=0.01, max_range=8.0)


def _scans(n=25, noisy_pose=True):
    # nine beams on the wall, one along it (-90 degrees) that returns nothing
    bearings = np.deg2rad(np.r_[-90.0, np.linspace(-40, 40, 9)])
    out = []
    for k in range(n):
        pose = np.array([0.0, 0.2 * k, 0.0])
        ranges = np.r_[np.inf, WALL / np.cos(bearings[1:])]
        cov = np.diag([0.01, 0.01, 0.001]) if noisy_pose else np.zeros((3, 3))
        out.append(Scan(pose, ranges, bearings, cov, SENSOR, timestamp=float(k)))
    return out


def test_split_holds_out_every_nth_scan_in_order():
    scans = _scans(25)
    train, held = split_held_out(scans, every=10)
    assert [s.timestamp for s in held] == [0.0, 10.0, 20.0]
    assert [s.timestamp for s in train] == [float(k) for k in range(25) if k % 10]
    _, held = split_held_out(scans, every=10, start=5)
    assert [s.timestamp for s in held] == [5.0, 15.0]
    for bad in (dict(every=1), dict(every=10, start=10), dict(every=10, start=-1)):
        with pytest.raises(InputError):
            split_held_out(scans, **bad)


def test_held_out_points_are_exact_beam_geometry():
    held = _scans(3)  # pose covariance and sensor noise are ignored for test points
    pts = held_out_points(held)
    assert isinstance(pts, HeldOutPoints) and len(pts) == pts.points.shape[0]
    hits = pts.points[pts.occupied]
    assert hits.shape == (3 * 9, 2)  # 9 hits a scan, the max-range beam has none
    np.testing.assert_allclose(hits[:, 0], WALL, atol=1e-9)
    free = pts.points[~pts.occupied]
    # no free sample closer to the wall than the offset, along the most oblique beam (40 deg)
    assert free[:, 0].max() == pytest.approx(WALL - HELD_OUT_FREE_OFFSET * np.cos(np.deg2rad(40)))
    # along the central beam (bearing 0, along x) of scan 0: 4.75, 4.25, ... 0.25 m
    central = free[(np.abs(free[:, 1]) < 1e-9) & (pts.scan[~pts.occupied] == 0)]
    expect = WALL - HELD_OUT_FREE_OFFSET - HELD_OUT_FREE_SPACING * np.arange(10)
    np.testing.assert_allclose(np.sort(central[:, 0])[::-1], expect, atol=1e-9)
    # the max-range beam gives free samples out to max_range
    ends = np.hypot(*free.T)[pts.scan[~pts.occupied] == 0]
    assert ends.max() == pytest.approx(SENSOR.max_range)
    np.testing.assert_array_equal(np.unique(pts.scan), [0, 1, 2])
    with pytest.raises(InputError):
        held_out_points([])


def test_perfect_and_flat_maps():
    held = _scans(4)

    def perfect(p):
        return (p[:, 0] > WALL - 0.1).astype(float)

    result = score_held_out(perfect, held)
    assert result["auc"] == 1.0 and result["fpr_at_tpr95"] == 0.0
    assert result["n_occupied"] == 36 and result["n_free"] > result["n_occupied"]
    flat = score_held_out(lambda p: np.full(len(p), 0.5), held)
    assert flat["auc"] == 0.5 and flat["fpr_at_tpr95"] == pytest.approx(0.95)
    inverted = score_held_out(lambda p: 1.0 - perfect(p), held)
    assert inverted["auc"] == 0.0
    nan = score_held_out(lambda p: np.full(len(p), np.nan), held)  # NaN counts as unknown
    assert nan["auc"] == 0.5
    with pytest.raises(InputError):
        score_held_out(lambda p: np.zeros(3), held)


def test_grid_and_gp_see_the_same_points():
    train, held = split_held_out(_scans(30), every=5)
    pts = held_out_points(held)
    seen = []

    def recorder(model):
        def predict(p):
            seen.append(np.array(p))
            return model(p)

        return predict

    grid = OccupancyGridMap(resolution=0.2).fit(train)
    by_points = score_held_out(recorder(grid.predict_proba), pts)
    by_scans = score_held_out(recorder(grid.predict_proba), held)
    other = score_held_out(recorder(lambda p: p[:, 0] / WALL), pts)
    np.testing.assert_array_equal(seen[0], seen[1])
    np.testing.assert_array_equal(seen[0], seen[2])
    assert by_points == by_scans
    assert by_points["auc"] > 0.95  # the grid from the other scans knows this wall
    assert other["n_free"] == by_points["n_free"]
    assert score_points(pts, grid.predict_proba(pts.points)) == by_points


def test_score_points_carries_the_calibration_scores():
    train, held = split_held_out(_scans(30), every=5)
    pts = held_out_points(held)
    p = OccupancyGridMap(resolution=0.2).fit(train).predict_proba(pts.points)
    p[::4] = np.nan  # unknown: p = 0.5 for every score
    s = score_points(pts, p)
    assert set(s) == {
        "auc",
        "fpr_at_tpr95",
        "n_occupied",
        "n_free",
        "nll",
        "brier",
        "ece",
        "max_calibration_gap",
    }
    assert s["nll"] == log_loss(pts.occupied, p)
    assert s["brier"] == brier_score(pts.occupied, p)
    assert (s["ece"], s["max_calibration_gap"]) == expected_calibration_error(pts.occupied, p)
    assert score_held_out(lambda q: p, pts) == s
    # a flat map: log 2, 1/4, and the gap between 0.5 and the share of occupied points
    flat = score_points(pts, np.full(len(pts), 0.5))
    share = s["n_occupied"] / len(pts)
    assert flat["nll"] == pytest.approx(np.log(2)) and flat["brier"] == 0.25
    assert flat["ece"] == pytest.approx(abs(0.5 - share)) == flat["max_calibration_gap"]
    # scores that are not probabilities still rank, but calibration cannot judge them: NaN
    scores = score_points(pts, 3.0 * pts.points[:, 0] - 1.0)
    assert scores["auc"] == pytest.approx(score_points(pts, pts.points[:, 0] / WALL)["auc"])
    for key in ("nll", "brier", "ece", "max_calibration_gap"):
        assert np.isnan(scores[key]), key


def test_blocks_of_consecutive_scans_are_held_out():
    scans = _scans(25)
    train, held = split_held_out(scans, every=3, start=1, block=4)  # blocks 1, 4: scans 4-7, 16-19
    assert [s.timestamp for s in held] == [4.0, 5.0, 6.0, 7.0, 16.0, 17.0, 18.0, 19.0]
    assert len(train) + len(held) == 25
    with pytest.raises(InputError, match="block"):
        split_held_out(scans, every=3, block=0)
    # the literature's protocol: 40-scan blocks, the middle one of each ten; fewer in short logs
    many = _scans(1000)
    train, held, points = hold_out(many, 10)
    stamps = [s.timestamp for s in held]
    assert stamps[:2] == [5.0 * HOLD_OUT_BLOCK, 5.0 * HOLD_OUT_BLOCK + 1]
    assert len(held) == 2 * HOLD_OUT_BLOCK and len(train) == 1000 - len(held)  # blocks 5, 15
    assert len(points) == len(uniform_held_out_points(held))
    _, short, _ = hold_out(scans, 5)  # 25 scans: blocks of 5, the third held out
    assert [s.timestamp for s in short] == [10.0, 11.0, 12.0, 13.0, 14.0]
    train, held, points = hold_out(scans, 5, "every")
    assert [s.timestamp for s in held] == [0.0, 5.0, 10.0, 15.0, 20.0]
    assert len(points) == len(held_out_points(held))
    with pytest.raises(InputError, match="hold_out_protocol"):
        hold_out(scans, 5, "random")


def test_uniform_held_out_points_lie_on_the_beams_short_of_the_hit():
    held = _scans(4)
    pts = uniform_held_out_points(held, seed=1)
    hits = sum(int(s.hit_mask().sum()) for s in held)  # the no-return beams give nothing
    assert pts.occupied.sum() == hits and (~pts.occupied).sum() == hits
    occ, free = pts.points[pts.occupied], pts.points[~pts.occupied]
    np.testing.assert_allclose(occ[:, 0], WALL, atol=1e-9)  # the hits, exactly
    # free points between the sensor and HOLD_OUT_GAP short of the hit, along the same beam
    poses = np.array([held[k].pose for k in pts.scan[~pts.occupied]])
    d = free - poses[:, :2]
    dist, to_wall = np.hypot(d[:, 0], d[:, 1]), WALL / np.cos(np.arctan2(d[:, 1], d[:, 0]))
    assert np.all(dist > 0) and np.all(dist <= to_wall - HOLD_OUT_GAP + 1e-9)
    # uniform: spread over the whole beam, not bunched near the sensor or the wall
    share = dist / (to_wall - HOLD_OUT_GAP)
    assert 0.3 < np.mean(share) < 0.7 and share.min() < 0.2 and share.max() > 0.8
    again = uniform_held_out_points(held, seed=1)
    np.testing.assert_array_equal(again.points, pts.points)  # seeded: the same points


def test_calibration_scores_are_the_functions_values():
    from gpom.evaluation import (
        brier_score,
        calibration_scores,
        expected_calibration_error,
        log_loss,
    )

    rng = np.random.default_rng(4)
    p = rng.uniform(0, 1, 500)
    y = rng.random(500) < p
    got = calibration_scores(y, p)
    ece, gap = expected_calibration_error(y, p)
    assert got == {"nll": log_loss(y, p), "brier": brier_score(y, p), "ece": ece,
                   "max_calibration_gap": gap}  # fmt: skip
    with_nan = calibration_scores(y, np.where(np.arange(500) < 10, np.nan, p))
    assert with_nan["brier"] == brier_score(y, np.where(np.arange(500) < 10, 0.5, p))


def test_scans_protocol_holds_out_every_nth_scan_with_uniform_points():
    from gpom.evaluation import hold_out, uniform_held_out_points
    from scenes import room_scans

    scans = room_scans(n_poses=12, seed=5)
    train, held, points = hold_out(scans, 4, "scans")
    assert [scans.index(s) for s in held] == [3, 7, 11] and len(train) == 9
    want = uniform_held_out_points(held)
    np.testing.assert_array_equal(points.points, want.points)


def test_the_rays_protocol_scores_at_most_2000_random_rays_a_scan():
    from gpom.core.held_out import HOLD_OUT_RAYS, uniform_held_out_points
    from scenes import cube_room_scans

    scans = cube_room_scans(n_poses=8, n_azimuth=72, n_elevation=32)  # 2,304 rays a scan
    train, held, points = hold_out(scans, 4, "rays")
    assert len(train) == 6 and len(held) == 2
    hits = points.scan[points.occupied]
    assert np.bincount(hits).tolist() == [HOLD_OUT_RAYS, HOLD_OUT_RAYS]
    # the same draw again, and all rays without the cap (the "scans" protocol)
    again = hold_out(scans, 4, "rays")[2]
    np.testing.assert_array_equal(again.points, points.points)
    whole = hold_out(scans, 4, "scans")[2]
    assert int(whole.occupied.sum()) == 2 * 72 * 32
    # a capped scan's points are some of its rays' hits
    capped = uniform_held_out_points(held[:1], max_rays=10)
    assert int(capped.occupied.sum()) == 10
    all_hits = uniform_held_out_points(held[:1]).points[: 72 * 32]
    assert all(np.any(np.all(np.isclose(all_hits, p), axis=1)) for p in capped.points[:10])
    with pytest.raises(InputError, match="max_rays"):
        uniform_held_out_points(held, max_rays=0)


def test_the_points_protocol_holds_out_every_nth_beam_of_every_scan():
    from gpom.core.held_out import split_beams
    from scenes import room_scans

    scans = room_scans(n_poses=3, seed=5)
    labelled = [replace(s, labels=np.arange(s.n_beams) % 3) for s in scans]
    train, held, points = hold_out(labelled, 4, "points")
    assert len(train) == len(held) == 3  # every scan in both, by its beams
    for s, fit, out in zip(labelled, train, held, strict=True):
        beams = np.arange(s.n_beams)
        out_idx, fit_idx = beams[beams % 4 == 3], beams[beams % 4 != 3]
        np.testing.assert_array_equal(out.ranges, s.ranges[out_idx])
        np.testing.assert_array_equal(out.bearings, s.bearings[out_idx])
        np.testing.assert_array_equal(out.labels, s.labels[out_idx])
        np.testing.assert_array_equal(fit.ranges, s.ranges[fit_idx])
        np.testing.assert_array_equal(fit.labels, s.labels[fit_idx])
        np.testing.assert_array_equal(fit.pose, s.pose)
        np.testing.assert_array_equal(fit.pose_cov, s.pose_cov)
        assert fit.sensor is s.sensor and out.n_beams + fit.n_beams == s.n_beams
    # the test points: each held-out hit and one uniform free point along its beam
    np.testing.assert_array_equal(points.points, uniform_held_out_points(held).points)
    assert int(points.occupied.sum()) == sum(int(s.hit_mask().sum()) for s in held)
    # no held-out beam is fitted on: the fit scans' end points are not the held-out hits
    fit_hits = np.vstack([beam_points(s.pose, s.mount, s.ranges, s.bearings) for s in train])
    near = np.min(np.linalg.norm(points.points[points.occupied][:, None] - fit_hits, axis=2), 1)
    assert np.all(near > 1e-9)
    # one scan is enough; scans without labels too; a scan of fewer beams than every
    one = hold_out(scans[:1], 4, "points")
    assert len(one[0]) == len(one[1]) == 1 and one[1][0].labels is None
    short = replace(scans[0], ranges=scans[0].ranges[:2], bearings=scans[0].bearings[:2])
    fit_short, held_short = split_beams([short], 4)
    assert held_short == [] and fit_short[0].n_beams == 2
    with pytest.raises(InputError, match="every"):
        split_beams(scans, 1)
