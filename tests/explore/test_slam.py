"""The explorer's SLAM: scan matching, the pose graph, loops closed in the closed loop."""

from dataclasses import replace

import numpy as np
import pytest

from gpom.core.geometry import compose, inverse
from gpom.core.scan import SensorModel
from gpom.explore.loop import _hits_robot_frame, explore
from gpom.explore.metrics import score_run
from gpom.explore.slam import ScanGraph, match_scan, to_frame
from gpom.poses import dead_reckoning
from gpom.sim.floorplans import floor_plan
from gpom.sim.laser import simulate_scans
from gpom.sim.worlds import World

SENSOR = SensorModel(range_std=0.02, max_range=6.0, name="sim")


@pytest.fixture(scope="module")
def plan():
    return floor_plan(0)


def _hits(world, poses, seed=1):
    scans = simulate_scans(world, np.asarray(poses), SENSOR, 180, 2 * np.pi, rng=seed)
    return [_hits_robot_frame(s) for s in scans]


def test_to_frame_is_composition():
    a, b = np.array([1.0, 2.0, 0.3]), np.array([-0.5, 1.5, -1.1])
    p = np.array([[0.4, -0.2], [2.0, 1.0]])
    world = to_frame(np.zeros(3), b, p)
    expected = compose(b[None], np.column_stack([p, np.zeros(2)]))[:, :2]
    np.testing.assert_allclose(world, expected, atol=1e-12)
    np.testing.assert_allclose(to_frame(a, a, p), p, atol=1e-12)


@pytest.mark.parametrize("error", [(0.0, 0.0, 0.0), (0.25, -0.2, 0.1), (-0.3, 0.15, -0.15)])
def test_icp_recovers_the_relative_pose_of_two_scans(plan, error):
    p0 = np.array([5.0, 5.0, 0.0])  # in a room (the start is in the corridor: see below)
    poses = np.array([p0, p0 + np.array([0.4, 0.15, 0.3])])
    ref, scan = _hits(plan, poses)
    truth = compose(inverse(poses[0]), poses[1])
    m = match_scan(ref, scan, truth + np.array(error))
    assert np.hypot(*(m.pose[:2] - truth[:2])) < 0.02 and abs(m.pose[2] - truth[2]) < 0.005
    assert m.inliers > 0.9 and m.rmse < 0.05 and m.min_eigenvalue > 0.1
    sd = np.sqrt(np.diag(m.covariance))
    assert np.all(sd >= [0.02, 0.02, 0.005]) and np.all(sd < [0.1, 0.1, 0.02])


def test_a_corridor_leaves_the_motion_along_it_free():
    world = World.empty((0.0, 0.0, 40.0, 3.0), 0.05, name="corridor")
    world.fill_rectangle(0, 0, 40, 0.2)
    world.fill_rectangle(0, 2.8, 40, 3.0)
    poses = np.array([[20.0, 1.5, 0.0], [20.5, 1.5, 0.0]])
    ref, scan = _hits(world, poses)
    truth = compose(inverse(poses[0]), poses[1])
    m = match_scan(ref, scan, truth + np.array([0.3, 0.05, 0.02]))
    assert abs(m.pose[1] - truth[1]) < 0.02 and abs(m.pose[2] - truth[2]) < 0.01  # across: held
    assert m.min_eigenvalue < 0.01  # along: free, so such a match is not kept
    assert ScanGraph(np.zeros(3)).min_eigenvalue > m.min_eigenvalue


def test_a_loop_edge_pulls_a_drifted_chain_back():
    """A square driven with a heading bias: the chain's end is off by metres; one loop edge to
    the start (the truth's relative pose) brings every pose back, the start stays fixed."""
    side, n = 5.0, 10
    truth = [np.zeros(3)]
    step = np.array([side / n, 0.0, 0.0])
    turn = np.array([0.0, 0.0, np.pi / 2])
    incs = []
    for k in range(4 * n):
        incs.append(step + (turn if (k + 1) % n == 0 else 0.0))
        truth.append(compose(truth[-1], incs[-1]))
    truth = np.array(truth)
    graph = ScanGraph(truth[0], min_gap=5)
    cov = np.diag([0.02**2, 0.02**2, 0.01**2])
    for u in incs:
        graph.add_odometry(u + np.array([0.0, 0.0, 0.01]), cov)  # a heading bias
    before = np.hypot(*(graph.poses_[-1, :2] - truth[-1, :2]))
    assert before > 1.0
    assert len(graph.loop_candidates(4 * n)) == 0 or 0 in graph.loop_candidates(4 * n)

    class Exact:  # the match of the last scan to the first: the truth's relative pose
        pose = compose(inverse(truth[0]), truth[-1])
        covariance = np.diag([0.01**2, 0.01**2, 0.002**2])

    graph.add_loop(0, 4 * n, Exact)
    after = np.hypot(*(graph.poses_[:, :2] - truth[:, :2]).T)
    assert after[-1] < 0.05 and np.max(after) < 0.6 * before and after[0] < 1e-3
    # the marginal covariance of the last pose shrinks to about the loop edge's
    assert np.trace(graph.covs_[-1, :2, :2]) < 0.05 * before**2


def test_relative_covariance_is_the_chains_before_any_loop():
    graph = ScanGraph(np.zeros(3))
    cov = np.diag([0.01, 0.01, 0.001])
    for _ in range(5):
        graph.add_odometry(np.array([1.0, 0.0, 0.1]), cov)
    rel = graph.relative_covariance(2, 5)
    # the same chain started at pose 2: its covariance at pose 5
    alone = ScanGraph(graph.poses_[2])
    for _ in range(3):
        alone.add_odometry(np.array([1.0, 0.0, 0.1]), cov)
    np.testing.assert_allclose(rel, alone.covs_[-1], atol=1e-12)
    given = graph.conditional_covariances(np.r_[0, 0, 0, 2, 2, 2])
    np.testing.assert_allclose(given[5], rel, atol=1e-6)


def test_loops_close_while_exploring_and_the_pose_error_falls():
    """A drifting robot in a floor plan: with loop closure its pose estimate ends nearer the
    truth than dead reckoning, its map's scans follow the graph, and no loop is kept that the
    truth contradicts."""
    plan = floor_plan(2, size=(16.0, 12.0))
    kw = dict(seed=1, budget_m=60.0, odometry_noise=(0.02, 0.005))
    dead = explore(plan, "grid-frontier", loop_closure=False, **kw)
    slam = explore(plan, "grid-frontier", loop_closure=True, **kw)
    assert not dead.loops and slam.loops
    # along the same path, the graph's estimates against its odometry alone: where the robot
    # came back (scans 2 m apart or less, 20 or more scans apart) their relative poses, which
    # decide whether the map draws a place once
    reckoned, _ = dead_reckoning(np.array(slam.graph.increments_), start=slam.graph.start)
    np.testing.assert_allclose(slam.graph.poses_, slam.odom_poses, atol=1e-9)
    t = slam.true_poses
    i, j = np.triu_indices(len(t), k=20)
    back = np.hypot(*(t[i, :2] - t[j, :2]).T) <= 2.0
    i, j = i[back], j[back]
    assert len(i) > 50
    truth = compose(inverse(t[i]), t[j])

    def relative_error(p):
        return np.hypot(*(compose(inverse(p[i]), p[j])[:, :2] - truth[:, :2]).T)

    assert np.median(relative_error(slam.odom_poses)) < 0.5 * np.median(relative_error(reckoned))
    told = np.array([s.pose for s in slam.scans])
    np.testing.assert_allclose(told[:, :2], slam.odom_poses[:, :2], atol=0.011)
    for loop in slam.loops:  # a kept loop agrees with the truth's relative pose
        i, j = loop["to"], loop["scan"]
        est = compose(inverse(slam.odom_poses[i]), slam.odom_poses[j])
        true = compose(inverse(slam.true_poses[i]), slam.true_poses[j])
        assert np.hypot(*(est[:2] - true[:2])) < 0.15
    assert slam.summary()["loops"] == len(slam.loops)
    # the map follows: the grid of the scans at the graph's poses is right about more of the
    # world than the grid of the same scans at their poses by odometry alone
    covs = [s.pose_cov for s in slam.scans]
    alone = replace(
        slam,
        scans=[replace(s, pose=p) for s, p in zip(slam.scans, reckoned, strict=True)],
        odom_poses=reckoned,
    )
    assert all(np.array_equal(a.pose_cov, c) for a, c in zip(alone.scans, covs, strict=True))
    right = [
        score_run(r, plan, maps=("grid",), every_m=1000.0)["grid"].correct[-1]
        for r in (slam, alone)
    ]
    assert right[0] > right[1] + 0.01


def test_relative_covariance_after_a_loop_is_the_whole_graphs():
    """After a loop, the covariance of a later pose given an earlier one, carried on along the
    odometry from the solved graph's last pose, is the whole graph's joint marginal's."""
    graph = ScanGraph(np.zeros(3), min_gap=5)
    cov = np.diag([0.01**2, 0.01**2, 0.005**2])
    truth = [np.zeros(3)]
    for k in range(30):
        u = np.array([0.5, 0.0, 0.2 if k % 6 == 5 else 0.0])
        truth.append(compose(truth[-1], u))
        graph.add_odometry(u + np.array([0.0, 0.0, 0.004]), cov)

    class Exact:
        pose = compose(inverse(truth[2]), truth[-1])
        covariance = np.diag([0.01**2, 0.01**2, 0.002**2])

    graph.add_loop(2, 30, Exact)
    for _ in range(6):  # on along the odometry
        graph.add_odometry(np.array([0.5, 0.0, 0.05]), cov)
    for i, j in [(0, 33), (4, 36), (2, 30), (31, 35)]:
        anchors = np.arange(len(graph))
        anchors[j] = i
        whole = graph.conditional_covariances(anchors)[j]
        np.testing.assert_allclose(graph.relative_covariance(i, j), whole, atol=1e-9, rtol=1e-6)


def test_without_gtsam_the_default_explores_without_loops_and_says_so(monkeypatch, caplog):
    """The graph is solved by GTSAM, an extra: without it the default explores on odometry
    (one warning), and asking for loop closure is an error before the robot moves."""
    import logging
    import sys

    from gpom.errors import GpomError
    from gpom.explore import loop

    monkeypatch.setitem(sys.modules, "gtsam", None)
    monkeypatch.setattr(loop.importlib.util, "find_spec", lambda name: None)
    loop.loop_closure_available.cache_clear()
    try:
        plan = floor_plan(2, size=(16.0, 12.0))
        kw = dict(seed=1, budget_m=60.0, odometry_noise=(0.02, 0.005))
        with caplog.at_level(logging.WARNING, logger="gpom.explore.loop"):
            run = explore(plan, "grid-frontier", **kw)
        assert run.graph is None and not run.loops and not run.summary()["loop_closure"]
        assert "GTSAM is not installed" in caplog.text
        with pytest.raises(GpomError, match="pip install gpom\\[slam\\]"):
            explore(plan, "grid-frontier", loop_closure=True, **kw)
    finally:
        loop.loop_closure_available.cache_clear()
