"""The MIT Killian Court data set from rtb-data: its layout, read exactly; DR and loop closure."""

from __future__ import annotations

import numpy as np
import pytest

from gpom.errors import GpomError
from gpom.io import datasets


@pytest.fixture(scope="module")
def killian():
    pytest.importorskip("rtbdata")
    return datasets.killian()


def test_killian_layout(killian):
    log, g = killian, killian.graph
    assert (len(log), g.n_vertices, len(g.sequential), len(g.loops)) == (3873, 3873, 3872, 1115)
    assert log.skipped == {}
    np.testing.assert_array_equal(g.vertex_ids, np.arange(3873))
    np.testing.assert_array_equal(log.scan_vertex, np.arange(3873))  # one scan per vertex
    np.testing.assert_array_equal(log.poses, g.vertices)
    assert all(e.j == e.i + 1 for e in g.sequential)
    assert not any(e.j == e.i + 1 for e in g.loops)
    s = log.sensor
    assert (s.max_range, s.range_std, s.mount, s.name) == (
        50.0,
        0.1,
        (0.0, 0.0, 0.0),
        "ROBOTLASER1",
    )
    assert all(scan.sensor is s for scan in log.scans)
    scan = log.scans[0]
    assert scan.n_beams == 180
    # the file's angular_resolution is 0.017453 (pi/180 to 6 decimals): 5e-5 rad short at +89 deg
    np.testing.assert_allclose(scan.bearings[[0, 1, -1]], np.deg2rad([-90, -89, 89]), atol=6e-5)
    assert np.all(np.diff(log.timestamps) > 0)
    np.testing.assert_array_equal(g.sequential[0].information, np.diag([500.0, 500.0, 5000.0]))


def test_killian_selection():
    pytest.importorskip("rtbdata")
    log = datasets.killian(max_scans=100, stride=10)
    assert len(log) == 100 and log.graph.n_vertices == 3873
    np.testing.assert_array_equal(log.scan_vertex, np.arange(0, 1000, 10))
    np.testing.assert_array_equal(log.poses, log.graph.vertices[log.scan_vertex])


def test_killian_dead_reckoning_and_optimisation(killian):
    pytest.importorskip("gtsam")
    from gpom.poses import graph_dead_reckoning, optimize_pose_graph

    v = killian.graph.vertices
    dr, dr_covs = graph_dead_reckoning(killian, start_cov=1e-6)
    assert np.linalg.norm(dr[:, :2] - v[:, :2], axis=1).max() > 100  # it drifts over 100 m
    poses, covs = optimize_pose_graph(killian, prior_cov=1e-6)
    assert np.linalg.norm(poses[:, :2] - v[:, :2], axis=1).max() < 0.05  # back to the file's
    tr_dr, tr_opt = (np.trace(c[:, :2, :2], axis1=1, axis2=2) for c in (dr_covs, covs))
    assert bool(np.all(tr_opt <= tr_dr * (1 + 1e-6)))
    assert np.median(tr_opt / tr_dr) < 0.05
    closed = killian.with_poses(poses[killian.scan_vertex], covs[killian.scan_vertex])
    np.testing.assert_allclose(closed.pose_covs[100], covs[100], atol=1e-12)


def test_missing_rtb_data(monkeypatch):
    def missing(name):
        raise ModuleNotFoundError(name)

    monkeypatch.setattr(datasets.resources, "files", missing)
    with pytest.raises(GpomError, match=r"pip install gpom\[data\]"):
        datasets.killian()
