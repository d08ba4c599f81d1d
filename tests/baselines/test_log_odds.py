"""Log-odds occupancy grid: free in front of a wall, occupied at it, unknown behind it."""

import itertools

import numpy as np
import pytest

from gpom.baselines.log_odds import GridProbability, OccupancyGridMap
from gpom.core.scan import Scan, SensorModel
from gpom.errors import InputError, NotFittedError
from gpom.sim import World, simulate_scans


@pytest.fixture(scope="module")
def wall_scans():
    w = World.empty((0.0, -6.0, 14.0, 6.0), 0.05).fill_rectangle(6.0, -6.0, 6.5, 6.0)
    poses = np.column_stack([np.linspace(1, 3, 5), np.linspace(-1, 1, 5), np.zeros(5)])
    sensor = SensorModel(range_std=0.0, max_range=10.0)
    return w, simulate_scans(w, poses, sensor, n_beams=181, fov=np.pi, rng=0)


def _probe(x0, x1, y0, y1, step=0.1):
    xs = np.arange(x0 + step / 2, x1, step)
    ys = np.arange(y0 + step / 2, y1, step)
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel()])


def test_one_wall_free_in_front_occupied_at_unknown_behind(wall_scans):
    _, scans = wall_scans
    m = OccupancyGridMap(resolution=0.1).fit(scans, bounds=(0.0, -6.0, 14.0, 6.0))
    assert m.shape_ == (120, 140)
    front = m.predict_proba(_probe(3.5, 5.8, -1.0, 1.0))
    assert np.all(front < 0.5)
    wall_face = m.predict_proba(_probe(6.0, 6.1, -1.0, 1.0))
    assert np.all(wall_face > 0.5)
    behind = m.predict_proba(_probe(6.2, 13.9, -5.9, 5.9))
    np.testing.assert_array_equal(behind, 0.5)
    # the never-observed part of the grid stays exactly 0.5; outside the grid too
    assert m.predict_proba(np.array([[100.0, 0.0]]))[0] == 0.5
    grid = m.probability_grid()
    assert isinstance(grid, GridProbability)
    assert grid.probability.shape == (120, 140) and grid.origin == (0.0, -6.0)
    assert grid.resolution == 0.1
    np.testing.assert_array_equal(grid.probability[~m.observed_], 0.5)
    assert m.n_scans_ == 5 and m.n_beams_ == 5 * 181 and m.n_invalid_ == 0
    assert m.n_hits_ + m.n_max_range_ == m.n_beams_


def test_default_bounds_cover_the_data(wall_scans):
    _, scans = wall_scans
    m = OccupancyGridMap(resolution=0.1).fit(scans)
    x0, _, x1, _ = m.bounds_
    assert x0 <= 1.0 and x1 >= 6.0  # sensors and wall hits inside
    assert m.predict_proba(np.array([[6.05, 0.0]]))[0] > 0.5
    assert np.allclose(np.array(m.origin_) / 0.1, np.round(np.array(m.origin_) / 0.1))


def _one_scan(ranges, bearings, pose=(0.0, 0.0, 0.0), **sensor):
    return Scan(
        pose=np.array(pose, float),
        ranges=np.array(ranges, float),
        bearings=np.array(bearings, float),
        sensor=SensorModel(**sensor),
    )


def test_max_range_returns_free_up_to_max_range_only():
    scan = _one_scan([np.inf, 7.0], [0.0, 0.0], max_range=5.0)  # 7 >= max_range: no hit
    m = OccupancyGridMap(resolution=0.1).fit([scan], bounds=(-1.0, -1.0, 9.0, 1.0))
    lo = m.predict_log_odds(
        np.array([[0.05, 0.05], [2.55, 0.05], [4.95, 0.05], [5.25, 0.05], [8.0, 0.05]])
    )
    np.testing.assert_allclose(lo, [-0.4, -0.4, -0.4, 0.0, 0.0])
    assert m.n_hits_ == 0 and m.n_max_range_ == 2


def test_once_per_scan_and_clamping():
    # many beams of one scan cross the cells near the sensor: one free update per scan
    bearings = np.linspace(-0.3, 0.3, 31)
    scan = _one_scan(np.full(31, 3.0), bearings, max_range=10.0)
    m = OccupancyGridMap(resolution=0.1, l_free=-0.4, l_occ=0.85).fit([scan], bounds=(-1, -2, 4, 2))
    assert m.predict_log_odds(np.array([[0.05, 0.05]]))[0] == pytest.approx(-0.4)
    # the hit cell of the straight-ahead beam: occupied wins over the neighbours' free passes
    assert m.predict_log_odds(np.array([[3.05, 0.05]]))[0] == pytest.approx(0.85)
    # a beam of the same scan passing through another's hit cell: occupied still wins
    crossing = _one_scan([2.05, 3.5], [0.0, 0.0], max_range=10.0)
    mc = OccupancyGridMap(resolution=0.1).fit([crossing], bounds=(-1, -2, 4, 2))
    lo = mc.predict_log_odds(np.array([[2.05, 0.05], [1.05, 0.05], [3.05, 0.05], [3.55, 0.05]]))
    np.testing.assert_allclose(lo, [0.85, -0.4, -0.4, 0.85])
    m2 = OccupancyGridMap(resolution=0.1).fit([scan, scan], bounds=(-1, -2, 4, 2))
    assert m2.predict_log_odds(np.array([[0.05, 0.05]]))[0] == pytest.approx(-0.8)
    m3 = OccupancyGridMap(resolution=0.1, l_min=-1.0, l_max=2.0).fit(
        [scan] * 20, bounds=(-1, -2, 4, 2)
    )
    lo = m3.predict_log_odds(np.array([[0.05, 0.05], [3.05, 0.05]]))
    np.testing.assert_allclose(lo, [-1.0, 2.0])


def test_invalid_beams_are_skipped_and_counted():
    scan = _one_scan([2.0, np.nan, -1.0, 0.1], [0.0, 0.5, 1.0, 1.5], min_range=0.2)
    m = OccupancyGridMap(resolution=0.1).fit([scan], bounds=(-3, -3, 3, 3))
    assert m.n_invalid_ == 3 and m.n_hits_ == 1
    assert m.predict_proba(np.array([[2.05, 0.05]]))[0] > 0.5


def test_uses_the_pose_mean_and_the_mount():
    scan = Scan(
        pose=np.array([1.0, 1.0, np.pi / 2]),
        ranges=np.array([2.0]),
        bearings=np.array([0.0]),
        pose_cov=np.eye(3) * 0.5,
        sensor=SensorModel(mount=(0.5, 0.0, 0.0), max_range=10.0),
    )
    m = OccupancyGridMap(resolution=0.1).fit([scan], bounds=(-2, -2, 4, 6))
    # sensor at (1, 1.5) looking +y: hit at (1, 3.5)
    p = m.predict_proba(np.array([[1.01, 3.55], [1.01, 1.55], [1.01, 1.2]]))
    assert p[0] > 0.5 and p[1] < 0.5 and p[2] == 0.5


def test_errors():
    with pytest.raises(NotFittedError):
        OccupancyGridMap().predict_proba(np.zeros((1, 2)))
    with pytest.raises(InputError, match="scans"):
        OccupancyGridMap().fit([])
    scan = _one_scan([1.0], [0.0])
    for kwargs, field in [
        ({"resolution": 0.0}, "resolution"),
        ({"l_occ": -1.0}, "l_occ"),
        ({"l_free": 0.5}, "l_free"),
        ({"l_min": 1.0}, "l_min"),
        ({"step": -1.0}, "step"),
    ]:
        with pytest.raises(InputError, match=field):
            OccupancyGridMap(**kwargs).fit([scan])
    with pytest.raises(InputError, match="bounds"):
        OccupancyGridMap().fit([scan], bounds=(1, 1, 0, 0))
    with pytest.raises(InputError, match="points"):
        OccupancyGridMap().fit([scan]).predict_proba(np.zeros(3))


def test_chunking_does_not_change_the_result(wall_scans):
    _, scans = wall_scans
    a = OccupancyGridMap(resolution=0.1).fit(scans, bounds=(0, -6, 14, 6))
    b = OccupancyGridMap(resolution=0.1, chunk_samples=1000).fit(scans, bounds=(0, -6, 14, 6))
    np.testing.assert_array_equal(a.log_odds_, b.log_odds_)


def test_town_dense_beats_sparse_and_leaves_side_streets_unseen():
    from gpom.evaluation import score_against_truth
    from gpom.sim import DENSE, SPARSE, town

    w = town(0)
    scores, maps = {}, {}
    for regime in (DENSE, SPARSE):
        scans = regime.simulate(w, "vehicle", rng=0)
        maps[regime.name] = m = OccupancyGridMap(resolution=0.2).fit(scans, bounds=w.extent)
        scores[regime.name] = score_against_truth(w, *m.probability_grid())
    assert scores["dense"]["auc"] > scores["sparse"]["auc"] > 0.5
    assert scores["dense"]["unknown_fraction"] < scores["sparse"]["unknown_fraction"] < 1.0
    # free cells right beside the path are observed free; some side street is mostly unseen
    path = w.paths["vehicle"]
    near = np.concatenate(
        [a + np.linspace(0, 1, 50)[:, None] * (b - a) for a, b in itertools.pairwise(path)]
    )
    near = near + np.array([0.0, 1.0])
    near = near[~w.is_occupied(near)]
    assert np.mean(maps["dense"].predict_proba(near) < 0.5) > 0.95
    unseen = []
    for rect in w.features["side_streets"]:
        pts = _probe(*rect[[0, 2, 1, 3]], step=0.2)
        pts = pts[~w.is_occupied(pts)]
        unseen.append(np.mean(maps["dense"].predict_proba(pts) == 0.5))
    assert max(unseen) > 0.5
