"""The joint expected Gram of inputs that share pose errors (:mod:`gpom.kernels.shared`): the
squared exponential against its closed form and Monte Carlo, the NN kernel against Monte Carlo
over joint pose draws, the independent Gram when nothing is shared, and a shared translation
cancelling."""

import numpy as np
import pytest

from gpom.core.geometry import beam_points
from gpom.core.uncertainty import beam_jacobians
from gpom.kernels import NeuralNetworkKernel, SquaredExponentialKernel
from gpom.kernels.shared import (
    chain_pose_covariance,
    joint_expected_gram,
    marginal_covariance,
    pose_sigma_points,
)
from gpom.poses import compose_jacobians, dead_reckoning

N_SCANS, PER_SCAN = 3, 6


def _chain(step_std=(0.05, 0.05, 0.02), seed=0):
    """A dead-reckoned chain of 3 poses after 8 steps of 0.5 m (first pose exact), 6 beam points
    each in a corridor, in a frame near the points: means, own covariances, Jacobians, scans and
    the joint pose covariance."""
    rng = np.random.default_rng(seed)
    inc = np.tile([0.5, 0.0, 0.02], (10, 1))
    poses, covs = dead_reckoning(inc, np.tile(np.diag(np.square(step_std)), (10, 1, 1)))
    F, _ = compose_jacobians(poses[:-1], inc)
    P = chain_pose_covariance(F, covs)[8:, 8:]  # the last three poses
    pose = poses[8:]
    scan = np.repeat(np.arange(N_SCANS), PER_SCAN)
    bearing = rng.uniform(-2.0, 2.0, scan.size)
    rng_ = rng.uniform(0.8, 2.5, scan.size)
    mount = np.zeros((N_SCANS, 3))
    mean = beam_points(pose[scan], mount[scan], rng_, bearing)
    J = beam_jacobians(pose, P[np.arange(N_SCANS), np.arange(N_SCANS)], mount, rng_, bearing, scan)
    own = np.einsum("n,ij->nij", rng.uniform(0.01, 0.03, scan.size) ** 2, np.eye(2))
    centre = mean.mean(axis=0)
    return mean - centre, own, J, scan, P


def _draws(mean, own, J, scan, P, n, rng):
    """``n`` joint draws ``[n, N, d]`` of the inputs ``mu + J e_s + eps``."""
    p = J.shape[-1]
    big = np.block([[P[s, t] for t in range(N_SCANS)] for s in range(N_SCANS)])
    e = (rng.normal(size=(n, len(big))) @ np.linalg.cholesky(big).T).reshape(n, N_SCANS, p)
    eps = np.einsum("nij,mnj->mni", np.linalg.cholesky(own), rng.normal(size=(n, *mean.shape)))
    return mean + np.einsum("nij,mnj->mni", J, e[:, scan]) + eps


def _monte_carlo(kernel, x):
    """The mean and standard error ``[N, N]`` of ``k(x_i, x_j)`` over draws ``x [M, N, d]``
    (R&W eq. 4.29 for the NN kernel, written out here; the SE kernel's own formula)."""
    if isinstance(kernel, NeuralNetworkKernel):
        xs = x / kernel.lengthscale
        b = 1.0 + 2.0 * (kernel.bias**2 + np.einsum("mnd,mnd->mn", xs, xs))
        u = 2.0 * (kernel.bias**2 + xs @ xs.swapaxes(1, 2)) / np.sqrt(b[:, :, None] * b[:, None])
        k = kernel.variance * 2.0 / np.pi * np.arcsin(np.clip(u, -1.0, 1.0))
    else:
        d2 = ((x[:, :, None] - x[:, None]) ** 2).sum(-1)
        k = kernel.variance * np.exp(-0.5 * d2 / kernel.lengthscale**2)
    return k.mean(axis=0), k.std(axis=0) / np.sqrt(len(x))


def test_chain_pose_covariance_is_the_chains_joint_covariance():
    rng = np.random.default_rng(3)
    F = rng.normal(size=(3, 3, 3)) * 0.5 + np.eye(3)
    U = [np.diag(rng.uniform(0.1, 1.0, 3)) for _ in range(4)]
    # e_0 = u_0, e_{k+1} = F_k e_k + u_{k+1}: the stacked linear map of the u's
    A = np.zeros((12, 12))
    for k in range(4):
        block = np.eye(3)
        for t in range(k, 4):
            A[3 * t : 3 * t + 3, 3 * k : 3 * k + 3] = block
            if t < 3:
                block = F[t] @ block
    big = A @ np.kron(np.eye(4), np.eye(3)) @ np.diag(np.concatenate([np.diag(u) for u in U])) @ A.T
    covs = np.stack([big[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] for k in range(4)])
    P = chain_pose_covariance(F, covs)
    np.testing.assert_allclose(P.transpose(0, 2, 1, 3).reshape(12, 12), big, atol=1e-12)


def test_se_matches_the_closed_form_of_jointly_gaussian_inputs():
    mean, own, J, scan, P = _chain()
    kernel = SquaredExponentialKernel(1.3, 0.4)
    K = joint_expected_gram(kernel, mean, own, J, scan, P)
    total = marginal_covariance(own, J, scan, P)
    lam = 0.4**2 * np.eye(2)
    for i in range(len(mean)):
        for j in range(len(mean)):
            if i == j:
                assert K[i, j] == pytest.approx(1.3)
                continue
            C = J[i] @ P[scan[i], scan[j]] @ J[j].T
            D = total[i] + total[j] - C - C.T  # the covariance of x_i - x_j
            m = mean[i] - mean[j]
            ref = 1.3 / np.sqrt(np.linalg.det(np.eye(2) + np.linalg.solve(lam, D)))
            ref *= np.exp(-0.5 * m @ np.linalg.solve(lam + D, m))
            assert K[i, j] == pytest.approx(ref, rel=1e-10)
    # and Monte Carlo over joint pose draws agrees within 4 standard errors
    mc, se = _monte_carlo(kernel, _draws(mean, own, J, scan, P, 10_000, np.random.default_rng(4)))
    off = ~np.eye(len(mean), dtype=bool)
    assert np.all(np.abs(K - mc)[off] <= 4 * se[off] + 1e-4)


def test_se_shared_translation_cancels():
    """Every point moved by one rigid translation: the joint Gram is the Gram of the own errors
    alone (off the diagonal), whatever the translation's spread."""
    mean, own, _, scan, _ = _chain()
    J = np.zeros((len(mean), 2, 3))
    J[:, 0, 0] = J[:, 1, 1] = 1.0  # the translation only
    T = np.diag([0.3, 0.5, 0.1])
    P = np.tile(T, (N_SCANS, N_SCANS, 1, 1))  # one translation, shared by all scans
    kernel = SquaredExponentialKernel(0.8, 0.3)
    K = joint_expected_gram(kernel, mean, own, J, scan, P)
    np.testing.assert_allclose(K, kernel.expected(mean, own), rtol=1e-12, atol=1e-14)
    # while the independent rule smears every pair by twice the translation's spread
    assert (
        np.max(np.abs(joint_expected_gram(kernel, mean, own, J, scan, P, rule="independent") - K))
        > 0.1
    )


@pytest.mark.parametrize("rule", ["conditional", "difference"])
@pytest.mark.parametrize(
    "kernel",
    [NeuralNetworkKernel(1.0, 10.0, 0.1), SquaredExponentialKernel(1.0, 0.3)],
    ids=["nn", "se"],
)
def test_nothing_shared_is_the_independent_gram(kernel, rule):
    mean, own, J, scan, P = _chain()
    total = marginal_covariance(own, J, scan, P)
    # the shared part as independent: its covariance folded into each input's own
    K = joint_expected_gram(kernel, mean, total, np.zeros_like(J), scan, P, rule=rule)
    np.testing.assert_allclose(K, kernel.expected(mean, total), rtol=1e-10, atol=1e-12)
    # no pose error at all
    K = joint_expected_gram(kernel, mean, own, J, scan, np.zeros_like(P), rule=rule)
    np.testing.assert_allclose(K, kernel.expected(mean, own), rtol=1e-10, atol=1e-12)
    # the diagonal is the single expectation over each input's marginal, as now
    K = joint_expected_gram(kernel, mean, own, J, scan, P, rule=rule)
    np.testing.assert_allclose(np.diag(K), np.diag(kernel.expected(mean, total)), rtol=1e-12)


def test_nn_matches_monte_carlo_over_joint_pose_draws():
    """Bias 10, length scale 0.1 m (``quadrature_scale`` 1.4 m), poses spread by 0.14-0.23 m and
    0.06 rad: the conditional rule errs by at most 0.002 of the kernel's variance beyond 4
    standard errors of 20,000 draws (measured with 40,000: 0.0009, within 4 standard errors),
    where the independent expected Gram errs by more than 0.03 (measured 0.061)."""
    mean, own, J, scan, P = _chain()
    kernel = NeuralNetworkKernel(1.0, 10.0, 0.1)
    x = _draws(mean, own, J, scan, P, 20_000, np.random.default_rng(5))
    mc, se = _monte_carlo(kernel, x)
    off = ~np.eye(len(mean), dtype=bool)
    err = np.abs(joint_expected_gram(kernel, mean, own, J, scan, P) - mc)[off]
    assert np.all(err <= 4 * se[off] + 0.002)
    # the per-scan form (no correlation between scans) is the chain without its cross blocks
    per_scan = P[np.arange(N_SCANS), np.arange(N_SCANS)]
    x = _draws(
        mean, own, J, scan, P * np.eye(N_SCANS)[:, :, None, None], 20_000, np.random.default_rng(6)
    )
    mc_scan, se_scan = _monte_carlo(kernel, x)
    err = np.abs(joint_expected_gram(kernel, mean, own, J, scan, per_scan) - mc_scan)[off]
    assert np.all(err <= 4 * se_scan[off] + 0.002)
    independent = joint_expected_gram(kernel, mean, own, J, scan, P, rule="independent")
    assert np.max(np.abs(independent - mc)[off]) > 0.03


def test_pose_sigma_points_carry_the_covariance():
    P = np.array([[0.04, 0.01, 0.0], [0.01, 0.09, 0.002], [0.0, 0.002, 0.0025]])
    for kind in ("unscented", "gauss-hermite"):
        e, w = pose_sigma_points(P, kind)
        assert w.sum() == pytest.approx(1.0)
        np.testing.assert_allclose(w @ e, 0.0, atol=1e-15)
        np.testing.assert_allclose((e * w[:, None]).T @ e, P, atol=1e-14)
    e, w = pose_sigma_points(P, "mean")
    assert e.shape == (1, 3) and w[0] == 1.0
