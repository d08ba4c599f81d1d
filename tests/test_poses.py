"""Pose uncertainty: composition, first-order propagation against Monte Carlo, GTSAM marginals."""

from __future__ import annotations

import numpy as np
import pytest

from gpom.core.geometry import compose, inverse, wrap_angle
from gpom.errors import InputError
from gpom.io import Edge, PoseGraph
from gpom.poses import (
    body_to_world_cov,
    chain_conditional_covariances,
    compose_jacobians,
    dead_reckoning,
    edge_covariance,
    graph_dead_reckoning,
    optimize_pose_graph,
    proportional_covs,
    relative_increments,
)


def pose_diff(a, b):
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    d[..., 2] = wrap_angle(d[..., 2])
    return d


def test_dead_reckoning_by_hand():
    u = [[1.0, 0.0, np.pi / 2], [1.0, 0.0, np.pi / 2], [2.0, 0.5, 0.0]]
    poses, covs = dead_reckoning(u, start=(1.0, 1.0, 0.0))
    expected = [[1, 1, 0], [2, 1, np.pi / 2], [2, 2, np.pi], [0, 1.5, np.pi]]
    np.testing.assert_allclose(pose_diff(poses, expected), 0.0, atol=1e-12)
    assert np.all(covs == 0)
    np.testing.assert_allclose(pose_diff(relative_increments(poses), u), 0.0, atol=1e-12)


def test_relative_increments_inverts_composition():
    rng = np.random.default_rng(0)
    u = rng.normal(size=(20, 3))
    u[:, 2] = wrap_angle(u[:, 2])
    poses, _ = dead_reckoning(u, start=(3.0, -2.0, 1.0))
    np.testing.assert_allclose(pose_diff(relative_increments(poses), u), 0.0, atol=1e-10)


def test_compose_jacobians_finite_differences():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=3), rng.normal(size=3)
    j_a, j_b = compose_jacobians(a, b)
    h = 1e-6
    for jac, which in ((j_a, 0), (j_b, 1)):
        num = np.zeros((3, 3))
        for k in range(3):
            d = np.zeros(3)
            d[k] = h
            plus = compose(a + d, b) if which == 0 else compose(a, b + d)
            minus = compose(a - d, b) if which == 0 else compose(a, b - d)
            num[:, k] = pose_diff(plus, minus) / (2 * h)
        np.testing.assert_allclose(jac, num, atol=1e-8)


def sample_cov(samples):
    d = samples - samples.mean(axis=0)
    d[:, 2] = wrap_angle(samples[:, 2] - samples[0, 2])
    d[:, 2] -= d[:, 2].mean()
    return d.T @ d / (len(samples) - 1)


def rel_err(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


def test_dead_reckoning_covariance_matches_monte_carlo():
    rng = np.random.default_rng(2)
    k, n = 12, 100_000
    u = np.column_stack([np.full(k, 0.5), rng.normal(0, 0.05, k), rng.normal(0.15, 0.1, k)])
    q = np.zeros((k, 3, 3))
    q[:, 0, 0], q[:, 1, 1], q[:, 2, 2] = 0.02**2, 0.01**2, 0.01**2
    q[:, 0, 2] = q[:, 2, 0] = 0.5 * 0.02 * 0.01
    start_cov = np.diag([0.01**2, 0.02**2, 0.005**2])
    poses, covs = dead_reckoning(u, q, start=(1.0, 2.0, 0.3), start_cov=start_cov)
    x = rng.multivariate_normal(poses[0], start_cov, size=n)
    for step in range(k):
        x = compose(x, rng.multivariate_normal(u[step], q[step], size=n))
        if step in (2, k - 1):
            assert rel_err(sample_cov(x), covs[step + 1]) < 0.03
            np.testing.assert_allclose(pose_diff(x.mean(axis=0), poses[step + 1]), 0, atol=0.01)
    assert np.all(np.diff(np.trace(covs[:, :2, :2], axis1=1, axis2=2)) > 0)  # it grows


def test_edge_covariance_matches_monte_carlo():
    rng = np.random.default_rng(3)
    info = np.linalg.inv(np.array([[0.04, 0.0, 0.0], [0.0, 0.0025, 0.001], [0.0, 0.001, 0.002]]))
    z = np.array([0.5, 0.1, 1.2])
    e = rng.multivariate_normal(np.zeros(3), np.linalg.inv(info), size=100_000)
    u = compose(z, e)  # x_i^-1 x_j = z (+) e
    assert rel_err(sample_cov(u), edge_covariance(Edge(0, 1, z, info))) < 0.03


def test_body_to_world_by_hand():
    body = np.diag([4.0, 1.0, 0.1])
    np.testing.assert_allclose(
        body_to_world_cov(np.array([5.0, 5.0, np.pi / 2]), body),
        np.diag([1.0, 4.0, 0.1]),
        atol=1e-12,
    )


def test_body_to_world_matches_gtsam_retract():
    gtsam = pytest.importorskip("gtsam")
    rng = np.random.default_rng(4)
    pose = np.array([2.0, -1.0, 2.3])
    body = np.array([[0.04, 0.01, 0.002], [0.01, 0.01, -0.001], [0.002, -0.001, 0.003]])
    p = gtsam.Pose2(*pose)
    xi = rng.multivariate_normal(np.zeros(3), body, size=20_000)
    world = np.array([[q.x(), q.y(), q.theta()] for q in (p.retract(v) for v in xi)])
    assert rel_err(sample_cov(world), body_to_world_cov(pose, body)) < 0.05
    assert rel_err(sample_cov(world), body) > 0.5  # the rotation matters here


def test_proportional_covs():
    covs = proportional_covs(np.array([[1.0, 0.0, 0.0], [0.0, 0.0, np.pi / 2]]))
    np.testing.assert_allclose(
        np.sqrt(np.diagonal(covs, axis1=1, axis2=2)),
        [[0.055, 0.055, 0.012], [0.005, 0.005, 0.05 * np.pi / 2 + 0.002]],
    )


def square_loop(seed=5, sides=4, steps=5):
    """A square of 1 m steps with noisy odometry and one accurate loop closure, last -> first."""
    rng = np.random.default_rng(seed)
    true_u = np.tile([1.0, 0.0, 0.0], (sides * steps, 1))
    true_u[steps - 1 :: steps, 2] = np.pi / 2  # turn at each corner
    truth, _ = dead_reckoning(true_u)
    cov = np.diag([0.05**2, 0.05**2, 0.03**2])
    info = np.linalg.inv(cov)
    noisy = true_u + rng.multivariate_normal(np.zeros(3), cov, size=len(true_u))
    seq = [Edge(k, k + 1, noisy[k], info) for k in range(len(true_u))]
    closing = len(truth) - 3  # two steps before the end: the last poses stay unconstrained
    loop = [Edge(closing, 0, compose(inverse(truth[closing]), truth[0]), np.diag([1e4, 1e4, 1e4]))]
    graph = PoseGraph(
        vertices=truth.copy(), vertex_ids=np.arange(len(truth)), sequential=seq, loops=loop
    )
    return graph, truth


def test_graph_dead_reckoning_and_chain_check():
    graph, truth = square_loop()
    poses, covs = graph_dead_reckoning(graph)
    np.testing.assert_allclose(poses[0], truth[0])
    np.testing.assert_allclose(covs[1], np.diag([0.05**2, 0.05**2, 0.03**2]), atol=1e-12)
    broken = PoseGraph(
        graph.vertices, graph.vertex_ids, graph.sequential[:3] + graph.sequential[4:]
    )
    with pytest.raises(InputError, match=r"missing e.g. \[\(3, 4\)\]"):
        graph_dead_reckoning(broken)


def test_gtsam_chain_marginals_equal_dead_reckoning():
    """No loops: GTSAM's marginals, rotated into the world frame, are the propagated covariance."""
    pytest.importorskip("gtsam")
    rng = np.random.default_rng(6)
    u = np.column_stack(
        [rng.uniform(0.3, 1.0, 15), rng.normal(0, 0.1, 15), rng.normal(0.3, 0.3, 15)]
    )
    a = rng.normal(size=(15, 3, 3)) * [0.05, 0.02, 0.02]
    covs = a @ np.swapaxes(a, 1, 2) + 1e-5 * np.eye(3)  # anisotropic, correlated
    dr_poses, _ = dead_reckoning(u)
    edges = [Edge(k, k + 1, u[k], np.eye(3)) for k in range(15)]  # information overridden
    graph = PoseGraph(dr_poses, np.arange(16), edges)
    poses, marg = optimize_pose_graph(graph, odometry_covs=covs, prior_cov=1e-6)
    ref_poses, ref_covs = dead_reckoning(u, covs, start=dr_poses[0], start_cov=1e-6)
    np.testing.assert_allclose(pose_diff(poses, ref_poses), 0.0, atol=1e-8)
    for k in range(16):
        assert rel_err(marg[k], ref_covs[k]) < 1e-5


def test_gtsam_edge_information_matches_edge_covariance():
    pytest.importorskip("gtsam")
    rng = np.random.default_rng(7)
    u = np.column_stack(
        [rng.uniform(0.3, 1.0, 10), rng.normal(0, 0.1, 10), rng.normal(0.5, 0.5, 10)]
    )
    info = np.linalg.inv(np.array([[0.01, 0.0, 0.0], [0.0, 0.0004, 0.0002], [0.0, 0.0002, 0.001]]))
    edges = [Edge(k, k + 1, u[k], info) for k in range(10)]
    graph = PoseGraph(dead_reckoning(u)[0], np.arange(11), edges)
    _, marg = optimize_pose_graph(graph, prior_cov=1e-8)
    _, ref = graph_dead_reckoning(graph, start_cov=1e-8)
    for k in range(1, 11):
        assert rel_err(marg[k], ref[k]) < 1e-5


def test_loop_closure_shrinks_covariance_and_error():
    pytest.importorskip("gtsam")
    graph, truth = square_loop()
    dr_poses, dr_covs = graph_dead_reckoning(graph, start_cov=1e-6)
    poses, covs = optimize_pose_graph(graph)
    err_dr = np.linalg.norm(dr_poses[:, :2] - truth[:, :2], axis=1)
    err_opt = np.linalg.norm(poses[:, :2] - truth[:, :2], axis=1)
    assert err_opt.mean() < 0.6 * err_dr.mean()
    assert err_opt[-3] < 0.05 < err_dr[-3]  # the loop-closed pose
    tr_dr = np.trace(dr_covs[:, :2, :2], axis1=1, axis2=2)
    tr_opt = np.trace(covs[:, :2, :2], axis1=1, axis2=2)
    assert np.all(tr_opt[1:] <= tr_dr[1:] * (1 + 1e-9))
    assert tr_opt[-3] < 0.01 * tr_dr[-3]
    for c in covs:
        assert np.allclose(c, c.T) and np.linalg.eigvalsh(c).min() > 0


def test_missing_gtsam(monkeypatch):
    import sys

    from gpom.errors import GpomError

    monkeypatch.setitem(sys.modules, "gtsam", None)
    graph, _ = square_loop()
    with pytest.raises(GpomError, match=r"pip install gpom\[slam\]"):
        optimize_pose_graph(graph)


# -- 6-DoF chains (3-D scans' poses) -------------------------------------------------------------
def _chain6(k=15, seed=0):
    rng = np.random.default_rng(seed)
    u = np.column_stack(
        [
            rng.uniform(0.3, 0.6, k),
            rng.normal(0, 0.05, k),
            rng.normal(0, 0.05, k),
            rng.normal(0, 0.05, k),
            rng.normal(0, 0.05, k),
            rng.normal(0, 0.3, k),
        ]
    )
    q = proportional_covs(u, trans=0.02, rot=0.02, rot_per_m=0.005, min_std=(0.002, 0.001))
    return u, q


def _sampled(u, q, start, n, rng):
    """Poses ``[n, K+1, 6]`` of ``n`` noisy drives: each increment plus its noise."""
    noise = np.einsum("kij,nkj->nki", np.linalg.cholesky(q), rng.standard_normal((n, *u.shape)))
    out = np.empty((n, len(u) + 1, 6))
    out[:, 0] = start
    for k in range(len(u)):
        out[:, k + 1] = compose(out[:, k], u[k] + noise[:, k])
    return out


def _sample_cov(x, mean):
    d = x - mean
    d[..., 3:] = wrap_angle(d[..., 3:])
    return np.einsum("ni,nj->ij", d, d) / len(d)


def test_6dof_dead_reckoning_covariance_against_monte_carlo():
    u, q = _chain6()
    start = np.array([1.0, -2.0, 0.5, 0.1, -0.05, 0.7])
    poses, covs = dead_reckoning(u, q, start=start)
    drives = _sampled(u, q, start, 20000, np.random.default_rng(1))
    for k in (5, 10, 15):
        mc = _sample_cov(drives[:, k], poses[k])
        scale = np.sqrt(np.outer(np.diag(mc), np.diag(mc)))
        assert np.max(np.abs(covs[k] - mc) / scale) < 0.05, k  # 20,000 draws: ~2 % noise


def test_6dof_chain_in_the_plane_is_the_planar_chain():
    u, q = _chain6()
    u[:, 2:5] = 0.0
    planar = u[:, [0, 1, 5]]
    q3 = q[:, [0, 1, 5]][:, :, [0, 1, 5]]
    p3, c3 = dead_reckoning(planar, q3)
    p6, c6 = dead_reckoning(u, q)
    np.testing.assert_allclose(p6[:, [0, 1, 5]], p3, atol=1e-12)
    np.testing.assert_allclose(c6[:, [0, 1, 5]][:, :, [0, 1, 5]], c3, atol=1e-9)


def test_6dof_conditional_covariance_against_monte_carlo():
    """Given pose 6 (drives from its estimate on), pose 14's spread is the chain formula's."""
    u, q = _chain6(seed=3)
    poses, covs = dead_reckoning(u, q)
    anchors = np.minimum(np.arange(len(poses)), 6)
    given = chain_conditional_covariances(poses, covs, anchors)
    drives = _sampled(u[6:], q[6:], poses[6], 20000, np.random.default_rng(2))
    mc = _sample_cov(drives[:, 14 - 6], poses[14])
    scale = np.sqrt(np.outer(np.diag(mc), np.diag(mc)))
    assert np.max(np.abs(given[14] - mc) / scale) < 0.05
    assert np.all(given[:7] == 0.0)
