"""Gauss-Hermite expectations against the closed-form expected squared-exponential kernel."""

import numpy as np
import pytest

from gpom.kernels import GaussHermite, NeuralNetworkKernel, SquaredExponentialKernel


def _gaussians(rng, n, scale):
    mu = rng.normal(size=(n, 2))
    A = rng.normal(size=(n, 2, 2)) * scale
    return mu, A @ A.swapaxes(-1, -2)


@pytest.fixture
def data():
    rng = np.random.default_rng(1)
    return _gaussians(rng, 7, 0.3), _gaussians(rng, 5, 0.3), rng.normal(size=(4, 2))


@pytest.mark.parametrize("lengthscale", [0.9, np.array([0.7, 1.4])])
def test_gauss_hermite_equals_closed_form_se(data, lengthscale):
    (mu, S), (mu2, S2), Xq = data
    se = SquaredExponentialKernel(1.3, lengthscale)
    gh = GaussHermite(24)
    # train-train (with the single-expectation diagonal), train-train cross, train-test
    np.testing.assert_allclose(gh.expectation(se, mu, S), se.expected(mu, S), atol=1e-6)
    np.testing.assert_allclose(
        gh.expectation(se, mu, S, mu2, S2), se.expected(mu, S, mu2, S2), atol=1e-6
    )
    np.testing.assert_allclose(gh.expectation(se, mu, S, Xq), se.expected(mu, S, Xq), atol=1e-6)
    # gradients as well
    _, dK_gh = gh.expectation(se, mu, S, eval_gradient=True)
    _, dK_cf = se.expected(mu, S, eval_gradient=True)
    np.testing.assert_allclose(dK_gh, dK_cf, atol=1e-6)


def test_diagonal_is_the_single_expectation(data):
    (mu, S), _, _ = data
    nn = NeuralNetworkKernel(1.0, 0.8, 0.6)
    gh = GaussHermite(8)
    K = gh.expectation(nn, mu, S)
    nodes = gh.nodes_of(mu, S)
    single = np.bincount(nodes.owner, nodes.w * nn.diag(nodes.X))
    double = np.diag(gh.expectation(nn, mu, S, mu, S))
    np.testing.assert_allclose(np.diag(K), single, rtol=1e-12)
    assert np.all(single > double + 1e-4)  # the double expectation is the classic bug
    np.testing.assert_allclose(np.diag(se_k := SquaredExponentialKernel().expected(mu, S)), 1.0)
    assert np.all(se_k[~np.eye(len(mu), dtype=bool)] < 1.0)


@pytest.mark.parametrize("kernel", [NeuralNetworkKernel(1.1, 0.7, 0.5), SquaredExponentialKernel()])
def test_zero_input_covariance_gives_the_plain_kernel(data, kernel):
    (mu, _), (mu2, _), _ = data
    Z1, Z2 = np.zeros((len(mu), 2, 2)), np.zeros((len(mu2), 2, 2))
    np.testing.assert_allclose(kernel.expected(mu, Z1), kernel(mu), atol=1e-12)
    np.testing.assert_allclose(kernel.expected(mu, Z1, mu2, Z2), kernel(mu, mu2), atol=1e-12)
    np.testing.assert_allclose(kernel.expected(mu, Z1, mu2), kernel(mu, mu2), atol=1e-12)


def test_quadrature_converges_for_the_nn_kernel(data):
    (mu, S), _, Xq = data
    nn = NeuralNetworkKernel(1.0, 0.5, 0.8)
    exact = GaussHermite(30).expectation(nn, mu, S, Xq)
    errors = [np.abs(GaussHermite(n).expectation(nn, mu, S, Xq) - exact).max() for n in (2, 3, 5)]
    assert errors[0] > errors[1] > errors[2]
    assert errors[1] < 1e-2


def test_expected_gram_is_psd(data):
    (mu, S), _, _ = data
    for kernel in (NeuralNetworkKernel(1.0, 2.0, 0.4), SquaredExponentialKernel(1.0, 0.4)):
        K = kernel.expected(mu, S, quadrature=GaussHermite(3))
        assert np.linalg.eigvalsh(K).min() > -1e-10


def test_near_point_inputs_take_one_node_with_bounded_error(data):
    (mu, S), _, Xq = data
    tiny = S * (0.9e-3**2 / np.linalg.eigvalsh(S).max(axis=1))[:, None, None]  # std < 1 mm
    mixed = S.copy()
    mixed[::2] = tiny[::2]
    nn = NeuralNetworkKernel(1.0, 0.8, 0.5)
    fast, full = GaussHermite(3), GaussHermite(3, point_std=0.0)
    assert len(fast.nodes_of(mu, mixed).w) == 4 * 1 + 3 * 9
    assert len(full.nodes_of(mu, mixed).w) == 7 * 9
    # treating a 1 mm input as a point errs by O((1 mm / l)^2) of the kernel's scale
    for args in [(mu, mixed), (mu, mixed, Xq)]:
        np.testing.assert_allclose(
            fast.expectation(nn, *args), full.expectation(nn, *args), atol=4 * (1e-3 / 0.5) ** 2
        )


@pytest.mark.parametrize("symmetric", [True, False])
def test_uniform_node_layout_equals_the_sparse_product(symmetric):
    # the reshape path (every input with the same nodes) against the general sparse product,
    # forced by laying the same nodes out in another order
    from gpom.kernels.quadrature import NodeSet

    rng = np.random.default_rng(3)
    mu = rng.uniform(-1, 1, (40, 2))
    A = rng.normal(size=(40, 2, 2)) * 0.1
    S = A @ A.swapaxes(1, 2)
    gh = GaussHermite(3)
    kernel = NeuralNetworkKernel(lengthscale=0.4)
    a = gh.nodes_of(mu, S)
    assert a.per_input == 9
    perm = rng.permutation(len(a.w))
    shuffled = NodeSet(a.X[perm], a.w[perm], a.owner[perm], a.n)
    assert shuffled.per_input == 0
    b = a if symmetric else NodeSet.points(rng.uniform(-1, 1, (25, 2)))
    b_shuffled = shuffled if symmetric else b
    for grad in (False, True):
        K, dK = GaussHermite._reduce(kernel, a, b, grad)
        K2, dK2 = GaussHermite._reduce(kernel, shuffled, b_shuffled, grad)
        np.testing.assert_allclose(K, K2, rtol=1e-12, atol=1e-13)
        if grad:
            np.testing.assert_allclose(dK, dK2, rtol=1e-12, atol=1e-13)
