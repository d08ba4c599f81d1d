"""Pose uncertainty relative to the map already there: first-visit anchors and conditional
covariances (against dead reckoning from the anchor and Monte Carlo)."""

from __future__ import annotations

import numpy as np
import pytest

from gpom.core.geometry import compose
from gpom.errors import InputError
from gpom.poses import (
    chain_conditional_covariances,
    conditional_covariances,
    dead_reckoning,
    first_visit_anchors,
    graph_dead_reckoning,
    optimize_pose_graph,
    proportional_covs,
)
from test_poses import rel_err, square_loop


def test_first_visit_anchors():
    poses = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [10, 0, 0], [1.5, 0.2, 1.0]], float)
    np.testing.assert_array_equal(first_visit_anchors(poses, 1.2), [0, 0, 1, 3, 1])
    np.testing.assert_array_equal(first_visit_anchors(poses, 0.5), [0, 1, 2, 3, 4])
    with pytest.raises(InputError):
        first_visit_anchors(poses, 0.0)
    with pytest.raises(InputError):
        first_visit_anchors(poses[:, :2], 1.0)


def test_chain_conditional_is_dead_reckoning_from_the_anchor():
    graph, _ = square_loop()
    dr, _ = graph_dead_reckoning(graph, start_cov=1e-6)
    anchors = np.r_[0, 0, 1, 1, 2, np.arange(5, dr.shape[0] - 2), 3, 3]
    covs = conditional_covariances(graph, dr, anchors, loops=False)
    assert np.all(covs[anchors == np.arange(len(anchors))] == 0.0)
    incs = np.array([e.measurement for e in graph.sequential])
    noise = np.array([np.linalg.inv(e.information) for e in graph.sequential])
    for k in (1, 2, 4, len(anchors) - 1):
        a = anchors[k]
        _, ref = dead_reckoning(incs[a:k], noise[a:k], start=dr[a])  # exact start
        assert rel_err(covs[k], ref[-1]) < 1e-9


def test_chain_conditional_without_a_graph():
    rng = np.random.default_rng(3)
    incs = np.c_[rng.uniform(0.2, 0.6, 40), rng.normal(0, 0.05, 40), rng.normal(0, 0.2, 40)]
    noise = proportional_covs(incs, 0.05, 0.05, 0.01)
    poses, covs = dead_reckoning(incs, noise, start_cov=0.01)
    anchors = np.minimum(np.arange(41), np.r_[np.zeros(10, int), np.arange(10, 41) - 7])
    out = chain_conditional_covariances(poses, covs, anchors)
    for k in (3, 12, 40):
        a = anchors[k]
        _, ref = dead_reckoning(incs[a:k], noise[a:k], start=poses[a])
        assert rel_err(out[k], ref[-1]) < 1e-9  # the start's covariance drops out
    assert np.all(out[anchors == np.arange(41)] == 0.0)
    with pytest.raises(InputError, match="earlier pose"):
        chain_conditional_covariances(poses, covs, np.arange(41)[::-1])


def test_conditional_matches_monte_carlo_and_gtsam():
    """Without loops GTSAM's joint marginals give the closed form; the conditional is the
    spread of pose k when pose a is held fixed (Monte Carlo of the odometry from a)."""
    pytest.importorskip("gtsam")
    graph, _ = square_loop(steps=3)
    dr, _ = graph_dead_reckoning(graph, start_cov=1e-6)
    n = dr.shape[0]
    anchors = np.r_[np.zeros(n // 2, int), np.full(n - n // 2, 2)]
    closed = conditional_covariances(graph, dr, anchors, loops=False)
    no_loops = type(graph)(graph.vertices, graph.vertex_ids, graph.sequential, [])
    joint = conditional_covariances(no_loops, dr, anchors, loops=True)
    for k in range(1, n):
        if anchors[k] != k:
            assert rel_err(joint[k], closed[k]) < 1e-5
    rng = np.random.default_rng(3)
    k, a = n - 1, 2
    x = np.tile(dr[a], (100_000, 1))
    for e in graph.sequential[a:k]:
        x = compose(
            x, rng.multivariate_normal(e.measurement, np.linalg.inv(e.information), 100_000)
        )
    assert rel_err(np.cov(x.T), closed[k]) < 0.05
    # with the loop closure, the pose it ties to vertex 0 is far more certain given vertex 0
    poses, _ = optimize_pose_graph(graph)
    zero = np.zeros(n, int)
    looped = conditional_covariances(graph, poses, zero)
    chain = conditional_covariances(graph, dr, zero, loops=False)
    assert np.trace(looped[-3]) < 0.05 * np.trace(chain[-3])
    for c in looped:
        assert np.allclose(c, c.T) and np.linalg.eigvalsh(c).min() >= -1e-12
