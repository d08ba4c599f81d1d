"""The compiled neural-network Gram matrix against numpy's (the C library's arcsine)."""

import numpy as np
import pytest

from gpom.kernels import _arcsine
from gpom.kernels._arcsine import arcsine_gram, arcsine_gram_gradient, arcsine_gram_numpy

pytestmark = pytest.mark.skipif(not _arcsine.COMPILED, reason="numba is not installed")


def test_compiled_arcsine_is_the_c_librarys_to_rounding():
    # K = asin(u) when a = (u, 0), b = (1, 0), no bias and unit normalisers
    u = np.concatenate(
        [np.linspace(-1.0, 1.0, 200_001), [0.5, -0.5, np.nextafter(0.5, 1), 1e-300, -0.0]]
    )
    a = np.column_stack([u, np.zeros_like(u)])
    K = arcsine_gram(a, np.array([[1.0, 0.0]]), 0.0, np.ones(len(u)), np.ones(1), 1.0)
    err = np.abs(K[:, 0] - np.arcsin(u))
    assert err.max() <= 4.5e-16  # two units in the last place of numbers near 1
    # beyond [-1, 1] (rounding in the normalisers) the argument is clipped, as numpy's path does
    out = arcsine_gram(
        np.array([[1.5, 0.0], [-2.0, 0.0]]),
        np.array([[1.0, 0.0]]),
        0.0,
        np.ones(2),
        np.ones(1),
        1.0,
    )
    np.testing.assert_array_equal(out[:, 0], [np.pi / 2, -np.pi / 2])


def test_compiled_gram_matches_numpy_and_mirrors_when_symmetric():
    rng = np.random.default_rng(0)
    a, b = rng.uniform(-13, 13, (57, 2)), rng.uniform(-10, 10, (31, 2))
    bias2 = 100.0
    ra = 2.0 / np.sqrt(1 + 2 * (bias2 + (a**2).sum(1)))
    rb = 1.0 / np.sqrt(1 + 2 * (bias2 + (b**2).sum(1)))
    K = arcsine_gram(a, b, bias2, ra, rb, 6.4)
    np.testing.assert_allclose(K, arcsine_gram_numpy(a, b, bias2, ra, rb, 6.4), rtol=1e-14)
    rs = 1.0 / np.sqrt(1 + 2 * (bias2 + (a**2).sum(1)))
    S = arcsine_gram(a, a, bias2, 2 * rs, rs, 6.4, symmetric=True)
    np.testing.assert_array_equal(S, S.T)
    np.testing.assert_allclose(S, arcsine_gram(a, a, bias2, 2 * rs, rs, 6.4), rtol=1e-15)


@pytest.mark.parametrize("per_axis", [False, True], ids=["one length scale", "one per axis"])
def test_compiled_gradient_matches_numpy(per_axis):
    from gpom.kernels.neural_network import _gradient_numpy

    rng = np.random.default_rng(1)
    a, b = rng.uniform(-13, 13, (40, 2)), rng.uniform(-10, 10, (23, 2))
    K, dK = arcsine_gram_gradient(a, b, 100.0, 3.0, per_axis, False)
    K_ref, dK_ref = _gradient_numpy(a, b, 100.0, 3.0, per_axis)
    assert dK.shape == dK_ref.shape == (40, 23, 4 if per_axis else 3)
    np.testing.assert_allclose(K, K_ref, rtol=1e-13)
    np.testing.assert_allclose(dK, dK_ref, rtol=1e-11, atol=1e-14 * np.abs(dK_ref).max())
    _, dS = arcsine_gram_gradient(a, a, 100.0, 3.0, per_axis, True)
    np.testing.assert_array_equal(dS, np.swapaxes(dS, 0, 1))
    np.testing.assert_allclose(
        dS,
        _gradient_numpy(a, a, 100.0, 3.0, per_axis)[1],
        rtol=1e-11,
        atol=1e-14 * np.abs(dS).max(),
    )


def test_the_kernel_without_numba_is_the_same(monkeypatch):
    from gpom.kernels import NeuralNetworkKernel, neural_network

    rng = np.random.default_rng(2)
    X, Y = rng.uniform(-2, 2, (30, 2)), rng.uniform(-2, 2, (17, 2))
    kernels = [NeuralNetworkKernel(4.0, 5.0, 0.2), NeuralNetworkKernel(4.0, 5.0, [0.2, 0.3])]
    compiled = [(k(X, Y), k(X), k(X, Y, eval_gradient=True)[1]) for k in kernels]
    monkeypatch.setattr(_arcsine, "COMPILED", False)
    monkeypatch.setattr(neural_network, "COMPILED", False)
    for k, (K, S, dK) in zip(kernels, compiled, strict=True):
        np.testing.assert_allclose(k(X, Y), K, rtol=1e-13)
        np.testing.assert_allclose(k(X), S, rtol=1e-13)
        np.testing.assert_allclose(
            k(X, Y, eval_gradient=True)[1], dK, rtol=1e-11, atol=1e-14 * np.abs(dK).max()
        )


def _spread_inputs(rng, n, dim, widths=(0.0, 0.01, 0.1, 0.4, 1.0)):
    """``n`` inputs in a tile's frame with spreads from points to 1 m, mixed in order."""
    mu = rng.uniform(-3, 3, (n, dim))
    A = rng.normal(size=(n, dim, dim)) * rng.choice(widths, (n, 1, 1))
    return mu, A @ A.swapaxes(1, 2)


@pytest.mark.parametrize("dim", [2, 3])
def test_compiled_node_sums_equal_the_grouped_sums(dim, monkeypatch):
    # the NN kernel summing its nodes in one compiled loop against the quadrature's grouped
    # sums (every pair of groups a block of the kernel at all their nodes): Gram with its
    # single-expectation diagonal, spread against spread, spread against test points, and the
    # nodes computed once and reused
    from gpom.kernels import GaussHermite, NeuralNetworkKernel, quadrature

    rng = np.random.default_rng(4)
    nn = NeuralNetworkKernel(1.3, 10.0, 0.2 if dim == 2 else np.array([0.2, 0.3, 0.25]))
    mu, S = _spread_inputs(rng, 90, dim)
    mu2, S2 = _spread_inputs(rng, 30, dim)
    X = rng.uniform(-3, 3, (70, dim))
    gh = GaussHermite(2)
    assert len(gh.groups(mu, S, nn.quadrature_scale())) > 4  # many groups, interleaved
    nodes = nn.nodes(mu, S, gh)
    fused = [
        nn.expected(mu, S, quadrature=gh),
        nn.expected(mu, S, mu2, S2, quadrature=gh),
        nn.expected(mu, S, X, quadrature=gh),
        nn.expected(mu, S, X, quadrature=gh, nodes=nodes),
        nn.expected(mu, S, quadrature=gh, nodes=nodes),
    ]
    monkeypatch.setattr(quadrature, "FUSED", False)
    grouped = [
        nn.expected(mu, S, quadrature=gh),
        nn.expected(mu, S, mu2, S2, quadrature=gh),
        nn.expected(mu, S, X, quadrature=gh),
    ]
    grouped += [grouped[2], grouped[0]]
    for f, g in zip(fused, grouped, strict=True):
        np.testing.assert_allclose(f, g, rtol=1e-13, atol=1e-14)
    np.testing.assert_array_equal(fused[0], fused[0].T)
    np.testing.assert_array_equal(fused[3], fused[2])  # reused nodes: the same bits


@pytest.mark.parametrize("scale", [1.0, None], ids=["spread against a scale", "no scale"])
@pytest.mark.parametrize("dim", [2, 3])
def test_compiled_nodes_equal_the_groups_nodes(dim, scale, monkeypatch):
    # one compiled loop lays each input's nodes in input order (in 2-D its axes and counts
    # too); the numpy fallback gathers the groups' nodes: the same nodes, weights and offsets
    from gpom.kernels import GaussHermite, _nodes, quadrature

    rng = np.random.default_rng(5)
    mu, S = _spread_inputs(rng, 60, dim)
    S[:3] = 0.0  # exact inputs among them
    gh = GaussHermite(2)
    A = gh.node_set(mu, S, scale)
    monkeypatch.setattr(quadrature, "build_nodes", lambda *args: None)
    monkeypatch.setattr(quadrature, "build_nodes_2", lambda *args: None)
    B = gh.node_set(mu, S, scale)
    assert _nodes.COMPILED
    np.testing.assert_array_equal(np.diff(B.offsets), np.prod(gh.node_counts(S, scale), axis=1))
    np.testing.assert_array_equal(A.offsets, B.offsets)
    np.testing.assert_allclose(A.X, B.X, rtol=0, atol=1e-14)
    np.testing.assert_allclose(A.w, B.w, rtol=1e-15)
    # each input's nodes carry its mean and covariance
    for i in range(len(mu)):
        rows = slice(A.offsets[i], A.offsets[i + 1])
        w, Xi = A.w[rows], A.X[rows]
        np.testing.assert_allclose(w.sum(), 1.0, rtol=1e-14)
        np.testing.assert_allclose(w @ Xi, mu[i], atol=1e-12)
        dev = Xi - mu[i]
        if len(w) > 1 and np.all(gh.node_counts(S[i : i + 1], scale) > 1):
            np.testing.assert_allclose((dev * w[:, None]).T @ dev, S[i], atol=1e-12)
