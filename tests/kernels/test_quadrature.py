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
    fixed = [GaussHermite(n, max_n_points=n) for n in (2, 3, 5)]  # the spread rule off
    errors = [np.abs(gh.expectation(nn, mu, S, Xq) - exact).max() for gh in fixed]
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


def _spread_set(rng, n, std, lengthscale):
    """``n`` inputs over +-(2.5 l + std) with isotropic covariances of standard deviation std."""
    mu = rng.uniform(-2.5 * lengthscale - std, 2.5 * lengthscale + std, (n, 2))
    return mu, np.tile(np.eye(2) * std**2, (n, 1, 1))


@pytest.mark.parametrize("lengthscale", [1.0, 0.3], ids=["default-l", "fitted-l"])
def test_large_input_spread_stays_accurate_with_the_default_rule(lengthscale):
    # dead-reckoned inputs of 0.5 m spread; the mapper's default of 2 nodes per axis, and the
    # rule's own default: the error against the closed form stays below 1e-2 of the variance
    rng = np.random.default_rng(4)
    se = SquaredExponentialKernel(1.0, lengthscale)
    mu, S = _spread_set(rng, 20, 0.5, lengthscale)
    Xq = rng.uniform(-1.0, 1.0, (15, 2))
    for gh in (GaussHermite(2), GaussHermite()):
        assert np.abs(gh.expectation(se, mu, S) - se.expected(mu, S)).max() < 1e-2
        assert np.abs(gh.expectation(se, mu, S, Xq) - se.expected(mu, S, Xq)).max() < 1e-2
        two_sets = gh.expectation(se, mu, S, mu[:7] + 0.1, S[:7] / 4)  # node counts differ
        assert np.abs(two_sets - se.expected(mu, S, mu[:7] + 0.1, S[:7] / 4)).max() < 1e-2
    # the fixed 2-point rule is what erred (by 0.02 and more at this spread)
    fixed = GaussHermite(2, max_n_points=2)
    assert np.abs(fixed.expectation(se, mu, S) - se.expected(mu, S)).max() > 1.5e-2


def test_small_input_spreads_keep_the_users_node_count():
    # SLAM-corrected inputs (1 cm) at the shortest fitted length scales: no extra nodes, so
    # the common case costs what it did
    rng = np.random.default_rng(5)
    for lengthscale in (0.1, 0.3, 1.0):
        mu, S = _spread_set(rng, 30, 0.01, lengthscale)
        for n in (2, 3):
            assert GaussHermite(n).nodes_of(mu, S, lengthscale).per_input == n * n
    assert GaussHermite(2).points_for(0.034, 0.1) == 2  # within the 2-node bound, r <= 0.35
    assert GaussHermite(2).points_for(0.036, 0.1) == 3
    assert GaussHermite(2).points_for(5.0, 0.1) == 8  # capped at max_n_points
    assert GaussHermite(5).points_for(0.05, 0.1) == 5  # never fewer than the user's
    assert GaussHermite(2).points_for(0.5, None) == 2  # no length scale: no rule
