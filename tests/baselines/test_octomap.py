"""OctoMap baseline: free in front of a wall, occupied at it, unknown behind; no-return beams."""

import builtins

import numpy as np
import pytest

pytest.importorskip("octomap")

import gpom.baselines.octomap as ob
from gpom.baselines.log_odds import OccupancyGridMap
from gpom.baselines.octomap import OctoMapBaseline
from gpom.core.scan import Scan, SensorModel
from gpom.errors import GpomError, InputError, NotFittedError
from gpom.evaluation import score_against_truth
from gpom.sim import World, simulate_scans


def _scan(ranges, bearings, pose=(0.0, 0.0, 0.0), **sensor):
    return Scan(
        pose=np.array(pose, float),
        ranges=np.array(ranges, float),
        bearings=np.array(bearings, float),
        sensor=SensorModel(**sensor),
    )


def _row(x0, x1, y, step=0.1):
    """Voxel centres ``(x, y)`` for x in [x0, x1)."""
    xs = np.arange(x0, x1 - 1e-9, step)
    return np.column_stack([xs, np.full(xs.size, y)])


def _unit(angles):
    return np.column_stack([np.cos(angles), np.sin(angles)])


@pytest.fixture(scope="module")
def wall_scans():
    """A robot near the origin facing a wall at x = 5 (its face at 5.02, off the voxel edges)."""
    w = World.empty((0.0, -6.0, 14.0, 6.0), 0.02).fill_rectangle(5.02, -6.0, 5.5, 6.0)
    poses = np.column_stack([np.linspace(1.03, 2.03, 4), np.linspace(-0.5, 0.5, 4), np.zeros(4)])
    sensor = SensorModel(range_std=0.0, max_range=10.0)
    return w, simulate_scans(w, poses, sensor, n_beams=181, fov=np.pi / 2, rng=0)


def test_defaults_are_octomaps():
    import octomap

    m = OctoMapBaseline()
    tree = octomap.OcTree(0.1)
    assert m.resolution == 0.1
    assert m.prob_hit == pytest.approx(tree.getProbHit())
    assert m.prob_miss == pytest.approx(tree.getProbMiss())
    assert m.clamping_thres_min == pytest.approx(tree.getClampingThresMin())
    assert m.clamping_thres_max == pytest.approx(tree.getClampingThresMax())
    assert not [k for k in vars(m) if k.endswith("_")]  # the constructor only stores


def test_wall_free_in_front_occupied_at_unknown_behind(wall_scans):
    _, scans = wall_scans
    m = OctoMapBaseline().fit(scans)
    assert m.n_scans_ == 4 and m.n_beams_ == 4 * 181 and m.n_invalid_ == 0
    assert m.n_hits_ == m.n_beams_ and m.n_max_range_ == 0 and m.n_scratch_scans_ == 0
    front = m.predict_proba(_row(2.55, 4.9, 0.05))
    assert np.all(front < 0.5)
    wall = m.predict_proba(_row(-0.95, 1.0, 5.05)[:, ::-1])  # x = 5.05, |y| < 1
    assert np.all(wall > 0.5)
    # every hit ends in an occupied voxel
    hits = [s.pose[:2] + s.ranges[:, None] * _unit(s.bearings) for s in scans]
    assert np.all(m.predict_proba(np.vstack(hits)) > 0.5)
    behind = m.predict_proba(_row(5.15, 13.9, 0.05))
    np.testing.assert_array_equal(behind, 0.5)
    # outside the tree's reach, NaN and far outside the bounds: unknown
    far = np.array([[-50.0, 0.0], [0.05, 40.0], [np.nan, 0.0], [1e7, 0.0]])
    np.testing.assert_array_equal(m.predict_proba(far), 0.5)
    # probabilities are OctoMap's: one hit (0.7) or one to four misses, clamped
    p = m.predict_proba(_row(1.05, 5.1, 0.05))
    assert np.all((p >= 0.1192 - 1e-4) & (p <= 0.971 + 1e-4))


def test_no_return_free_up_to_free_length_only():
    # sensor at x = 0.03 so that beam ends fall inside voxels, not on their edges
    scan = _scan([np.inf, 7.0], [0.0, np.pi / 2], pose=(0.03, 0.03, 0.0), max_range=5.0)
    m = OctoMapBaseline().fit([scan])
    assert m.n_hits_ == 0 and m.n_max_range_ == 2
    along_x = m.predict_proba(_row(0.05, 8.0, 0.05))
    xs = _row(0.05, 8.0, 0.05)[:, 0]
    assert np.all(along_x[xs < 5.0] < 0.5)  # free up to the voxel before the end at 5.03
    np.testing.assert_array_equal(along_x[xs > 5.0], 0.5)  # nothing beyond, nothing occupied
    along_y = m.predict_proba(_row(0.05, 8.0, 0.05)[:, ::-1])
    np.testing.assert_array_equal(along_y, along_x)  # a reading >= max_range is a no-return


def test_no_return_range_shorter_than_hits():
    # free_length 2, a hit at 4: the hit stays a hit (scratch-tree path), the no-return stops at 2
    scan = _scan(
        [np.inf, 4.0], [0.0, np.pi / 2], pose=(0.03, 0.03, 0.0), max_range=6.0, no_return_range=2.0
    )
    m = OctoMapBaseline().fit([scan])
    assert m.n_scratch_scans_ == 1
    xs = _row(0.05, 8.0, 0.05)[:, 0]
    no_ret = m.predict_proba(_row(0.05, 8.0, 0.05))
    assert np.all(no_ret[xs < 2.0] < 0.5)
    np.testing.assert_array_equal(no_ret[xs > 2.0], 0.5)
    beam = m.predict_proba(_row(0.05, 8.0, 0.05)[:, ::-1])
    assert np.all(beam[xs < 4.0] < 0.5)
    assert beam[np.argmin(np.abs(xs - 4.05))] > 0.5
    np.testing.assert_array_equal(beam[xs > 4.1], 0.5)


def test_scratch_path_equals_direct_insertion(monkeypatch):
    # scans whose hits all lie within free_length: direct insertion; forcing the scratch path
    # must give the very same voxels and log-odds
    rng = np.random.default_rng(3)
    bearings = np.linspace(-np.pi, np.pi, 90, endpoint=False)
    scans = []
    for _ in range(6):
        r = rng.uniform(0.5, 3.5, bearings.size)
        r[rng.random(bearings.size) < 0.3] = np.inf
        pose = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-3, 3))
        scans.append(_scan(r, bearings, pose=pose, max_range=8.0, no_return_range=4.0))
    pts = np.random.default_rng(4).uniform(-5.0, 5.0, (20_000, 2))
    direct = OctoMapBaseline().fit(scans)
    assert direct.n_scratch_scans_ == 0
    monkeypatch.setattr(ob, "_MAXRANGE_MARGIN", 1.0)  # every scan with a hit takes the scratch path
    scratch = OctoMapBaseline().fit(scans)
    assert scratch.n_scratch_scans_ == 6
    assert scratch.tree_.getNumLeafNodes() == direct.tree_.getNumLeafNodes()
    lo = direct.predict_log_odds(pts)
    np.testing.assert_array_equal(scratch.predict_log_odds(pts), lo)
    assert np.mean(lo != 0) > 0.3 and np.any(lo > 0) and np.any(lo < 0)


def test_once_per_scan_and_clamping():
    # many beams of one scan cross the voxels near the sensor: one miss per scan
    bearings = np.linspace(-0.3, 0.3, 31)
    scan = _scan(np.full(31, 3.03), bearings, pose=(0.03, 0.03, 0.0), max_range=10.0)
    near = np.array([[0.55, 0.05]])
    miss = np.log(0.4 / 0.6)
    m = OctoMapBaseline().fit([scan])
    assert m.predict_log_odds(near)[0] == pytest.approx(miss, abs=1e-6)
    m = OctoMapBaseline().fit([scan] * 3)
    assert m.predict_log_odds(near)[0] == pytest.approx(3 * miss, abs=1e-5)
    m = OctoMapBaseline().fit([scan] * 20)
    assert m.predict_log_odds(near)[0] == pytest.approx(np.log(0.1192 / 0.8808), abs=1e-3)
    end = np.array([[3.05, 0.05]])
    assert m.predict_log_odds(end)[0] == pytest.approx(np.log(0.971 / 0.029), abs=1e-3)


def test_mount_and_invalid_beams():
    # a sensor mounted 1 m ahead, turned to +y, on a robot at (1, 0) facing +x
    scan = _scan(
        [2.02, np.nan, -1.0, 0.01],
        [0.0, 0.0, 0.0, 0.0],
        pose=(1.03, 0.03, 0.0),
        max_range=5.0,
        min_range=0.05,
        mount=(1.0, 0.0, np.pi / 2),
    )
    m = OctoMapBaseline().fit([scan])
    assert m.n_invalid_ == 3 and m.n_hits_ == 1
    assert m.predict_proba(np.array([[2.05, 2.05]]))[0] > 0.5  # hit at (2.03, 2.05)
    assert m.predict_proba(np.array([[2.05, 1.05]]))[0] < 0.5
    assert m.predict_proba(np.array([[1.55, 0.05]]))[0] == 0.5  # robot to sensor: no ray


def test_agrees_with_occupancy_grid_and_auc_high():
    w = World.empty((0.0, 0.0, 10.0, 10.0), 0.05)
    for rect in [(0, 0, 10, 0.2), (0, 9.8, 10, 10), (0, 0, 0.2, 10), (9.8, 0, 10, 10)]:
        w = w.fill_rectangle(*rect)
    w = w.fill_rectangle(4.0, 4.0, 5.0, 5.5)
    rng = np.random.default_rng(1)
    poses = np.column_stack(
        [rng.uniform(1.5, 8.5, 12), rng.uniform(1.5, 3.5, 12), rng.uniform(-3, 3, 12)]
    )
    scans = simulate_scans(w, poses, SensorModel(range_std=0.0, max_range=12.0), 240, 2 * np.pi)
    octo = OctoMapBaseline().fit(scans, bounds=w.extent)
    grid = OccupancyGridMap().fit(scans, bounds=w.extent)
    assert octo.bounds_ == w.extent
    pts = rng.uniform(0.0, 10.0, (20_000, 2))
    po, pg = octo.predict_proba(pts), grid.predict_proba(pts)
    both = (po != 0.5) & (pg != 0.5)
    assert both.mean() > 0.8
    assert np.mean((po[both] > 0.5) == (pg[both] > 0.5)) > 0.95
    for m in (octo, grid):
        g = m.probability_grid()
        assert g.probability.shape == (100, 100) and g.origin == (0.0, 0.0)
        assert score_against_truth(w, *g)["auc"] > 0.95


def test_bounds_crop_predictions(wall_scans):
    _, scans = wall_scans
    m = OctoMapBaseline().fit(scans, bounds=(0.0, -1.0, 3.0, 1.0))
    p = m.predict_proba(np.array([[2.55, 0.05], [4.05, 0.05], [5.05, 0.05]]))
    assert p[0] < 0.5 and p[1] == 0.5 and p[2] == 0.5


def test_errors(monkeypatch):
    with pytest.raises(NotFittedError):
        OctoMapBaseline().predict_proba(np.zeros((1, 2)))
    with pytest.raises(InputError):
        OctoMapBaseline().fit([])
    with pytest.raises(InputError):
        OctoMapBaseline(prob_hit=0.4).fit([_scan([1.0], [0.0])])
    with pytest.raises(InputError):
        OctoMapBaseline(resolution=0.0).fit([_scan([1.0], [0.0])])
    m = OctoMapBaseline().fit([_scan([1.0], [0.0])])
    with pytest.raises(InputError):
        m.predict_proba(np.zeros((3, 3)))

    real_import = builtins.__import__

    def no_octomap(name, *args, **kwargs):
        if name == "octomap":
            raise ImportError("No module named 'octomap'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_octomap)
    with pytest.raises(GpomError, match=r"pip install 'gpom\[octomap\]'") as info:
        OctoMapBaseline().fit([_scan([1.0], [0.0])])
    assert isinstance(info.value, ImportError)


def test_3d_scans_go_in_as_clouds():
    from scenes import cube_room_scans

    scans = cube_room_scans(n_poses=2)
    om = OctoMapBaseline(0.1).fit(scans)
    assert om.dim_ == 3 and len(om.bounds_) == 6
    # a voxel on a ray short of its hit is free, the hit's voxel occupied, one behind unknown
    s = scans[0]
    from gpom.core.geometry import beam_points

    hit = beam_points(s.pose, s.mount, s.ranges[:50], s.bearings[:50])
    mid = beam_points(s.pose, s.mount, 0.5 * s.ranges[:50], s.bearings[:50])
    assert np.mean(om.predict_proba(hit) > 0.5) > 0.9
    assert np.all(om.predict_proba(mid) < 0.5)
    np.testing.assert_array_equal(om.predict_proba(np.array([[30.0, 0.0, 0.0]])), 0.5)
    with pytest.raises(InputError, match=r"\[N, 3\]"):
        om.predict_proba(np.zeros((1, 2)))
    with pytest.raises(InputError, match="probability_grid"):
        om.probability_grid()
