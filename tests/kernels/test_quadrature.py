"""Gauss-Hermite expectations against the closed-form expected squared-exponential kernel."""

import numpy as np
import pytest

from gpom.kernels import GaussHermite, NeuralNetworkKernel, SquaredExponentialKernel
from reference import nn_pairs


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
    gh = GaussHermite(24, scale=1e-6)  # every axis wide against the scale: 24 nodes each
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


def _own_rule(mu, S, counts):
    """Each input's own tensor Gauss-Hermite nodes ``[N, Q, d]`` and weights ``[Q]``, made here:
    ``counts[k]`` nodes along the k-th principal axis (ascending spread) of every input."""
    from numpy.polynomial.hermite_e import hermegauss

    rules = [hermegauss(n) if n > 1 else (np.zeros(1), np.ones(1)) for n in counts]
    grid = np.stack(np.meshgrid(*(xi for xi, _ in rules), indexing="ij"), -1)
    grid = grid.reshape(-1, len(counts))
    w = np.ones(1)
    for _, wk in rules:
        w = np.outer(w, wk / wk.sum()).ravel()
    lam, V = np.linalg.eigh(S)
    L = V * np.sqrt(np.clip(lam, 0.0, None))[:, None, :]
    return mu[:, None, :] + np.einsum("kij,qj->kqi", L, grid), w


def test_diagonal_is_the_single_expectation(data):
    (mu, S), _, _ = data
    nn = NeuralNetworkKernel(1.0, 0.8, 0.6)
    K = GaussHermite(8, max_points=8).expectation(nn, mu, S)
    counts = GaussHermite(8, max_points=8).node_counts(S, nn.quadrature_scale())
    single = []
    for m, s, c in zip(mu, S, counts, strict=True):
        X, w = _own_rule(m[None], s[None], c)
        single.append(w @ nn.diag(X[0]))
    single = np.array(single)
    double = np.diag(GaussHermite(8, max_points=8).expectation(nn, mu, S, mu, S))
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
    exact = GaussHermite(30, scale=1e-9).expectation(nn, mu, S, Xq)  # every axis 30 nodes
    fixed = [GaussHermite(n, max_points=n) for n in (2, 3, 5)]
    errors = [np.abs(gh.expectation(nn, mu, S, Xq) - exact).max() for gh in fixed]
    assert errors[0] > errors[1] > errors[2]
    assert errors[1] < 1e-2


def test_expected_gram_is_psd(data):
    (mu, S), _, _ = data
    for kernel in (NeuralNetworkKernel(1.0, 2.0, 0.4), SquaredExponentialKernel(1.0, 0.4)):
        K = kernel.expected(mu, S, quadrature=GaussHermite(3))
        assert np.linalg.eigvalsh(K).min() > -1e-10


def _spread_inputs(rng, n, sd, centre=2.0):
    """n Gaussians in a tile's frame, widest std ``sd`` each, random shape and heading."""
    mu = rng.uniform(-centre, centre, (n, 2))
    ang = rng.uniform(0, np.pi, n)
    c, s = np.cos(ang), np.sin(ang)
    R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    D = np.zeros((n, 2, 2))
    D[:, 0, 0] = sd**2
    D[:, 1, 1] = (sd * rng.uniform(0.1, 1.0, n)) ** 2
    return mu, R @ D @ R.swapaxes(1, 2)


def test_node_counts_follow_the_spread_against_the_length_scale():
    from gpom.kernels.quadrature import POINT_SPREAD, SPREAD_LIMITS

    nn = NeuralNetworkKernel(1.0, 10.0, 0.05)  # quadrature scale 0.71 m
    scale = nn.quadrature_scale()
    np.testing.assert_allclose(scale, 0.05 * np.sqrt(201))
    rho = np.array([0.0, POINT_SPREAD, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.7])
    S = np.zeros((len(rho), 2, 2))
    S[:, 0, 0] = (rho * scale) ** 2
    S[:, 1, 1] = 0.25 * S[:, 0, 0]
    # one count per principal axis, the thin axis (half the spread) first
    counts = GaussHermite(2).node_counts(S, scale)
    np.testing.assert_array_equal(counts[:, 1], [1, 1, 2, 2, 4, 4, 6, 8, 8])
    np.testing.assert_array_equal(counts[:, 0], [1, 1, 2, 2, 2, 2, 4, 4, 8])
    assert sorted(SPREAD_LIMITS) == [2, 4, 6, 8]
    np.testing.assert_array_equal(
        GaussHermite(3).node_counts(S, scale)[:, 1], [1, 1, 3, 3, 4, 4, 6, 8, 8]
    )
    np.testing.assert_array_equal(GaussHermite(2, max_points=2).node_counts(S, scale)[2:], 2)
    np.testing.assert_array_equal(GaussHermite(2).node_counts(S, None), [[1, 1]] + [[2, 2]] * 8)


@pytest.mark.parametrize("lengthscale, bias", [(0.05, 10.0), (0.2, 10.0), (0.5, 1.0)])
def test_chosen_rule_bounds_the_error_at_large_spread(lengthscale, bias):
    # dead-reckoned inputs reach 0.5 m; against a Monte Carlo estimate of E[k(x_i, x_j)] the
    # chosen rule errs below 1% of the kernel's variance up to the last spread limit, where a
    # fixed 2 x 2 rule errs by several per cent
    rng = np.random.default_rng(7)
    nn = NeuralNetworkKernel(1.0, bias, lengthscale)
    scale = nn.quadrature_scale()
    fixed_errors = []
    for rho in (0.1, 0.2, 0.3, 0.4):
        mu, S = _spread_inputs(rng, 6, rho * scale, centre=0.5)
        mu[1] = mu[0] + 0.5 * rho * scale  # overlapping inputs: where the kink costs most
        draws = 200_000
        xa = mu[:, None] + np.einsum(
            "nij,mj->nmi", np.linalg.cholesky(S), rng.normal(size=(draws, 2))
        )
        xb = mu[:, None] + np.einsum(
            "nij,mj->nmi", np.linalg.cholesky(S), rng.normal(size=(draws, 2))
        )
        pairs = [(0, 1), (0, 2), (2, 3), (4, 5)]
        mc = np.array([nn_pairs(nn, xa[i], xb[j]).mean() for i, j in pairs])
        chosen = GaussHermite(2).expectation(nn, mu, S)
        two = GaussHermite(2, max_points=2).expectation(nn, mu, S)
        got = np.array([chosen[i, j] for i, j in pairs])
        np.testing.assert_allclose(got, mc, atol=0.01 * nn.variance)
        fixed_errors.append(np.abs(np.array([two[i, j] for i, j in pairs]) - mc).max())
    assert max(fixed_errors) > 0.01 * nn.variance


def test_point_like_inputs_take_one_node_with_bounded_error(data):
    from gpom.kernels.quadrature import POINT_SPREAD

    rng = np.random.default_rng(2)
    nn = NeuralNetworkKernel(1.0, 10.0, 0.26)  # a real log's fit
    scale = nn.quadrature_scale()
    mu, S = _spread_inputs(rng, 12, POINT_SPREAD * scale)
    S[::2] *= 10.0  # half of them spread beyond the point limit
    counts = GaussHermite(2).node_counts(S, scale)
    np.testing.assert_array_equal(counts[:, -1], np.tile([2, 1], 6))
    Xq = rng.uniform(-2, 2, (5, 2))
    for args in [(mu, S), (mu, S, Xq)]:
        np.testing.assert_allclose(
            GaussHermite(2).expectation(nn, *args),
            GaussHermite(30, scale=1e-9).expectation(nn, *args),
            atol=0.002 * nn.variance,
        )


@pytest.mark.parametrize("symmetric", [True, False])
def test_mixed_node_counts_equal_each_pairs_own_double_sum(symmetric):
    # groups of inputs with 1, 2, 4, 6 and 8 nodes per axis against a loop over pairs, each
    # with its own rule, gradients included
    rng = np.random.default_rng(3)
    nn = NeuralNetworkKernel(1.3, 2.0, 0.4)
    scale = nn.quadrature_scale()
    rho = np.repeat([0.005, 0.05, 0.15, 0.25, 0.35], 4)
    mu, S = _spread_inputs(rng, len(rho), 1.0, centre=1.0)
    S *= ((rho * scale) ** 2)[:, None, None]
    gh = GaussHermite(2)
    counts = gh.node_counts(S, scale)
    np.testing.assert_array_equal(np.unique(counts), [1, 2, 4, 6, 8])
    perm = rng.permutation(len(rho))  # groups interleaved in the input order
    mu, S, counts = mu[perm], S[perm], counts[perm]
    if symmetric:
        mu2, S2, counts2 = mu, S, counts
    else:
        mu2, S2 = _spread_inputs(rng, 7, 0.1 * scale)
        counts2 = gh.node_counts(S2, scale)
    rules = [_own_rule(m[None], s[None], c) for m, s, c in zip(mu, S, counts, strict=True)]
    rules2 = [_own_rule(m[None], s[None], c) for m, s, c in zip(mu2, S2, counts2, strict=True)]
    P = len(nn.theta)
    ref, dref = np.zeros((len(mu), len(mu2))), np.zeros((len(mu), len(mu2), P))
    for i, (Xa, wa) in enumerate(rules):
        for j, (Xb, wb) in enumerate(rules2):
            if symmetric and i == j:  # the single expectation
                d, dd = nn.diag(Xa[0], eval_gradient=True)
                ref[i, j], dref[i, j] = wa @ d, wa @ dd
                continue
            k, dk = nn(Xa[0], Xb[0], eval_gradient=True)
            ref[i, j], dref[i, j] = wa @ k @ wb, np.einsum("a,abp,b->p", wa, dk, wb)
    args = (mu, S) if symmetric else (mu, S, mu2, S2)
    K, dK = gh.expectation(nn, *args, eval_gradient=True)
    np.testing.assert_allclose(K, ref, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(dK, dref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(gh.expectation(nn, *args), ref, rtol=1e-11, atol=1e-13)


def test_principal_axes_in_closed_form_match_lapack():
    # 2 x 2 covariances: round, thin, singular, axis-aligned, zero
    from gpom.kernels.quadrature import _axes_2, principal_axes

    rng = np.random.default_rng(6)
    A = rng.normal(size=(200, 2, 2)) * rng.choice([1e-4, 0.1, 1.0], (200, 1, 1))
    S = A @ A.swapaxes(1, 2)
    S[:20, 1] *= 1e-5  # thin
    S[:20, :, 1] *= 1e-5
    S[20:30] = np.diag([0.3, 0.1])  # axis-aligned
    S[30:35] = np.eye(2) * 0.2  # round: any axes
    S[35:40] = 0.0
    S[40:45] = [[0.25, 0.5], [0.5, 1.0]]  # singular
    sd, V = _axes_2(S)
    lam, W = np.linalg.eigh(S)
    np.testing.assert_allclose(sd, np.sqrt(np.clip(lam, 0, None)), rtol=1e-9, atol=1e-12)
    # the axes carry the covariance back, and are orthonormal
    np.testing.assert_allclose((V * sd[:, None] ** 2) @ V.swapaxes(1, 2), S, atol=1e-14)
    eye = np.broadcast_to(np.eye(2), S.shape)
    np.testing.assert_allclose(V.swapaxes(1, 2) @ V, eye, atol=1e-14)
    # the major axis is LAPACK's up to its sign, wherever the two differ
    distinct = lam[:, 1] - lam[:, 0] > 1e-9 * lam[:, 1]
    np.testing.assert_allclose(
        np.abs(np.einsum("ni,ni->n", V[distinct, :, 1], W[distinct, :, 1])), 1.0, atol=1e-9
    )
    assert principal_axes(S)[0] is not None  # 2-D inputs take the closed form
