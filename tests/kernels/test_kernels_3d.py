"""Kernels and their expectations on 3-D inputs: eq. 4.29, the compiled Gram, gradients, and
Gauss-Hermite quadrature against Girard's closed form and Monte Carlo."""

import numpy as np
import pytest

from gpom.kernels import GaussHermite, NeuralNetworkKernel, SquaredExponentialKernel
from gpom.kernels._arcsine import arcsine_gram, arcsine_gram_numpy
from gpom.kernels.quadrature import spread
from reference import gram_naive, nn_kernel_naive, nn_pairs

rng = np.random.default_rng(7)
X = rng.normal(size=(8, 3)) * 2
Y = rng.normal(size=(5, 3)) * 2


def _gaussians(n, scale):
    mu = rng.normal(size=(n, 3))
    A = rng.normal(size=(n, 3, 3)) * scale
    return mu, A @ A.swapaxes(-1, -2)


@pytest.mark.parametrize("lengthscale", [0.7, np.array([0.5, 2.0, 1.1])])
def test_nn_kernel_3d_matches_eq_4_29(lengthscale):
    k = NeuralNetworkKernel(1.7, 0.6, lengthscale)
    ref = gram_naive(lambda a, b: nn_kernel_naive(a, b, 1.7, 0.6, lengthscale), X, Y)
    np.testing.assert_allclose(k(X, Y), ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(k.diag(X), np.diag(k(X)), rtol=1e-12)


def test_compiled_3d_gram_matches_numpy():
    a, b = rng.uniform(-13, 13, (41, 3)), rng.uniform(-10, 10, (23, 3))
    ra = 2.0 / np.sqrt(1 + 2 * (100.0 + (a**2).sum(1)))
    rb = 1.0 / np.sqrt(1 + 2 * (100.0 + (b**2).sum(1)))
    K = arcsine_gram(a, b, 100.0, ra, rb, 6.4)
    np.testing.assert_allclose(
        K, arcsine_gram_numpy(a, b, 100.0, ra, rb, 6.4), rtol=1e-14, atol=1e-14
    )
    S = arcsine_gram(a, a, 100.0, ra, ra / 2, 6.4, symmetric=True)
    np.testing.assert_array_equal(S, S.T)


KERNELS = [
    NeuralNetworkKernel(1.2, 0.7, 0.8),
    NeuralNetworkKernel(1.2, 0.7, np.array([0.8, 1.3, 0.6])),
    SquaredExponentialKernel(0.9, 0.6),
    SquaredExponentialKernel(0.9, np.array([0.6, 1.1, 0.8])),
]


@pytest.mark.parametrize("kernel", KERNELS, ids=repr)
def test_3d_gradients_match_finite_differences(kernel):
    _, dK = kernel(X, Y, eval_gradient=True)
    _, dd = kernel.diag(X, eval_gradient=True)
    eps = 1e-6
    for i in range(len(kernel.theta)):
        step = np.zeros_like(kernel.theta)
        step[i] = eps
        kp, km = kernel.with_theta(kernel.theta + step), kernel.with_theta(kernel.theta - step)
        np.testing.assert_allclose(dK[..., i], (kp(X, Y) - km(X, Y)) / (2 * eps), atol=1e-7)
        np.testing.assert_allclose(dd[..., i], (kp.diag(X) - km.diag(X)) / (2 * eps), atol=1e-7)


def test_3d_closed_form_se_matches_gauss_hermite_and_its_gradient():
    (mu, S), (mu2, S2) = _gaussians(5, 0.2), _gaussians(4, 0.2)
    se = SquaredExponentialKernel(1.3, np.array([0.9, 0.7, 1.2]))
    gh = GaussHermite(12)
    np.testing.assert_allclose(gh.expectation(se, mu, S), se.expected(mu, S), atol=1e-6)
    np.testing.assert_allclose(
        gh.expectation(se, mu, S, mu2, S2), se.expected(mu, S, mu2, S2), atol=1e-6
    )
    np.testing.assert_allclose(gh.expectation(se, mu, S, X), se.expected(mu, S, X), atol=1e-6)
    _, dK = se.expected(mu, S, eval_gradient=True)
    eps = 1e-6
    for i in range(len(se.theta)):
        step = np.zeros(len(se.theta))
        step[i] = eps
        fd = se.with_theta(se.theta + step).expected(mu, S) - se.with_theta(
            se.theta - step
        ).expected(mu, S)
        np.testing.assert_allclose(dK[..., i], fd / (2 * eps), atol=1e-7)


def test_generic_closed_form_is_the_2d_one():
    mu = rng.normal(size=(6, 2))
    A = rng.normal(size=(6, 2, 2)) * 0.4
    S = A @ A.swapaxes(-1, -2)
    se = SquaredExponentialKernel(1.1, np.array([0.7, 1.2]))
    K2, dK2 = se.expected(mu, S, eval_gradient=True)
    lam = se._lam(2)
    Kn, dKn = se._expected_nd(mu, S, mu, S, lam, True, True)
    np.testing.assert_allclose(Kn, K2, rtol=1e-12)
    np.testing.assert_allclose(dKn, dK2, rtol=1e-10, atol=1e-14)


def test_nn_expectation_3d_matches_monte_carlo():
    nn = NeuralNetworkKernel(1.0, 2.0, 0.8)
    mu = np.array([[0.3, -0.2, 0.5], [0.1, 0.4, -0.3]])
    A = np.array([np.diag([0.02, 0.03, 0.025]), np.diag([0.03, 0.02, 0.02])])
    S = A @ A.swapaxes(-1, -2)
    K = GaussHermite(4).expectation(nn, mu, S)
    draws = 400_000
    x = mu[0] + rng.standard_normal((draws, 3)) @ A[0].T
    y = mu[1] + rng.standard_normal((draws, 3)) @ A[1].T
    xs, ys = x / 0.8, y / 0.8
    num = 2 * (4.0 + np.einsum("nd,nd->n", xs, ys))
    den = np.sqrt((1 + 2 * (4.0 + (xs**2).sum(1))) * (1 + 2 * (4.0 + (ys**2).sum(1))))
    mc = (2 / np.pi) * np.arcsin(num / den)
    assert abs(K[0, 1] - mc.mean()) < 5 * mc.std() / np.sqrt(draws) + 1e-4
    d = (2 / np.pi) * np.arcsin(2 * (4.0 + (xs**2).sum(1)) / (1 + 2 * (4.0 + (xs**2).sum(1))))
    assert abs(K[0, 0] - d.mean()) < 5 * d.std() / np.sqrt(draws) + 1e-4


def test_3d_nodes_match_the_inputs_moments_and_spread():
    # each input's nodes carry its mean and covariance exactly (degree 3 of the rule), singular
    # covariances included; a thin axis takes one node
    mu, S = _gaussians(20, 0.5)
    S = S + 0.01 * np.eye(3)  # no axis thin enough for one node (whatever the draw)
    singular = np.zeros((2, 3, 3))
    singular[1, 2, 2] = 4.0
    mu = np.vstack([mu, np.zeros((2, 3))])
    S = np.concatenate([S, singular])
    for g in GaussHermite(2).groups(mu, S, scale=1.0):
        X = g.X.reshape(g.n, g.q, 3)
        mean = np.einsum("nqi,q->ni", X, g.w)
        dev = X - mean[:, None]
        np.testing.assert_allclose(mean, mu[g.index], atol=1e-12)
        np.testing.assert_allclose(
            np.einsum("nqi,nqj,q->nij", dev, dev, g.w), S[g.index], atol=1e-12
        )
    counts = GaussHermite(2).node_counts(singular, 1.0)
    np.testing.assert_array_equal(counts, [[1, 1, 1], [1, 1, 8]])
    np.testing.assert_allclose(spread(S), np.sqrt(np.linalg.eigvalsh(S)[:, -1]), rtol=1e-12)
    np.testing.assert_allclose(spread(singular), [0.0, 2.0])


def test_3d_spread_in_closed_form_matches_lapack_repeated_axes_included():
    # the largest eigenvalue by the cubic's trigonometric roots (no LAPACK call a matrix):
    # exact to rounding where the axes differ, to 1e-8 relative where the two widest coincide
    # (a round horizontal uncertainty, thin in height: the common 3-D pose)
    rng = np.random.default_rng(5)
    A = rng.normal(size=(2000, 3, 3))
    S = A @ A.transpose(0, 2, 1) * rng.uniform(1e-6, 1.0, (2000, 1, 1))
    np.testing.assert_allclose(spread(S), np.sqrt(np.linalg.eigvalsh(S)[:, -1]), rtol=1e-12)
    q, _ = np.linalg.qr(rng.normal(size=(500, 3, 3)))
    for axes in ([1.0, 1.0, 0.04], [1.0, 0.2, 0.2], [0.3, 0.3, 0.3], [4.0, 0.0, 0.0]):
        R = q @ np.diag(axes) @ q.transpose(0, 2, 1)
        np.testing.assert_allclose(spread(R), np.sqrt(max(axes)), rtol=1e-8)
    np.testing.assert_array_equal(spread(np.zeros((3, 3, 3))), 0.0)


@pytest.mark.parametrize("shape", ["round", "planar", "needle"])
def test_3d_rule_bounds_the_error_at_large_spread_with_few_nodes(shape):
    # a ground robot's points spread in the plane, barely in height: the rule gives each
    # principal axis its own count, and still errs below 1% of the kernel's variance against
    # Monte Carlo up to the last spread limit, with far fewer nodes than n^3
    gen = np.random.default_rng(11)
    nn = NeuralNetworkKernel(1.0, 10.0, 0.2)
    scale = nn.quadrature_scale()
    thin = {"round": (0.5, 1.0), "planar": (0.001, 0.01), "needle": (0.001, 0.01)}[shape]
    gh = GaussHermite(2)
    for rho in (0.1, 0.2, 0.4):
        sd = rho * scale
        mu = gen.uniform(-0.5, 0.5, (6, 3))
        mu[1] = mu[0] + 0.5 * sd
        lam = np.empty((6, 3))
        lam[:, 2] = sd**2
        lam[:, :2] = (sd * gen.uniform(*thin, (6, 2))) ** 2
        if shape == "planar":
            lam[:, 1] = (sd * gen.uniform(0.5, 1.0, 6)) ** 2
        Q = np.linalg.qr(gen.normal(size=(6, 3, 3)))[0]
        S = np.einsum("nij,nj,nkj->nik", Q, lam, Q)
        K = gh.expectation(nn, mu, S)
        draws = 200_000
        A = np.linalg.cholesky(S)
        for i, j in [(0, 1), (0, 2), (3, 4)]:
            x = mu[i] + gen.standard_normal((draws, 3)) @ A[i].T
            y = mu[j] + gen.standard_normal((draws, 3)) @ A[j].T
            k = nn_pairs(nn, x, y)
            assert abs(K[i, j] - k.mean()) < 0.01 * nn.variance + 3 * k.std() / np.sqrt(draws)
        nodes = np.prod(gh.node_counts(S, scale), axis=1)
        full = np.max(gh.node_counts(S, scale), axis=1) ** 3
        if shape != "round":  # one thin axis halves the nodes at least, two quarter them
            assert np.all(nodes <= full / (2 if shape == "planar" else 4))
