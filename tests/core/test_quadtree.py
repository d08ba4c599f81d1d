"""Tiles split where the data are dense: weights, limits, and against the exact GP."""

import numpy as np
import pytest

from gpom.core.gp import LocalGP
from gpom.core.quadtree import CHILD_SIGNS, build_tile_tree, child_weights
from gpom.core.tiling import BLEND, stratified_subsample
from gpom.kernels import NeuralNetworkKernel

KERNEL = NeuralNetworkKernel(variance=5.0, bias=10.0, lengthscale=0.15)
NOISE = 0.3


def fit_gp(mean, cov, y):
    return LocalGP(KERNEL, NOISE).fit(mean, cov, y)


def wall_scene(n_wall=400, n_free=1400, seed=0):
    """A dense wall along y = 0.3 through a 2 m tile centred at (10, 20), free space below it,
    as many scans of the same wall leave: far more points than one GP's cap."""
    rng = np.random.default_rng(seed)
    centre = np.array([10.0, 20.0])
    hits = np.column_stack([rng.uniform(-2, 2, n_wall), 0.3 + rng.normal(0, 0.01, n_wall)])
    free = np.column_stack([rng.uniform(-2, 2, n_free), rng.uniform(-2, 0.25, n_free)])
    mean = np.vstack([hits, free]) + centre
    y = np.r_[np.ones(n_wall), -np.ones(n_free)]
    cov = np.zeros((len(y), 2, 2))
    priority = rng.exponential(size=len(y))
    return mean, cov, y, priority, centre


def tree_of(mean, cov, y, priority, centre, **kw):
    settings = dict(
        centre=centre,
        size=2.0,
        margin=1.0,
        kernel=KERNEL,
        fit_gp=fit_gp,
        max_points=300,
        max_hit_fraction=0.5,
        split_points=300,
        min_size=0.25,
    )
    return build_tile_tree(mean, cov, y, priority, **(settings | kw))


def test_child_weights_are_a_partition_of_unity_clamped_at_the_tile():
    rng = np.random.default_rng(1)
    X = rng.uniform(-1.5, 1.5, size=(2000, 2))  # past the tile's borders too
    w = child_weights(X, 2.0)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(w >= 0)
    # deep in a child's quarter (and beyond the tile's border) only that child weighs
    for k, sign in enumerate(CHILD_SIGNS):
        far = sign * np.array([[0.5 + BLEND + 0.01, 0.5 + BLEND + 0.01], [1.4, 1.2]]) * 0.9
        np.testing.assert_allclose(child_weights(far, 2.0)[:, k], 1.0)
    # on the centre lines the two sides weigh the same, and the band is 2 BLEND child widths
    np.testing.assert_allclose(child_weights(np.array([[0.0, -0.6]]), 2.0)[0, :2], 0.5)
    edge = BLEND * 1.0  # one child is 1 m wide
    assert child_weights(np.array([[edge, -0.6]]), 2.0)[0, 1] == pytest.approx(1.0)
    assert child_weights(np.array([[edge - 0.05, -0.6]]), 2.0)[0, 1] < 1.0


def test_a_tile_that_does_not_split_is_one_capped_gp():
    mean, cov, y, priority, centre = wall_scene()
    tree = tree_of(mean, cov, y, priority, centre, split_points=None)
    assert tree.n_leaves == 1 and tree.depth == 0
    keep = stratified_subsample(y, priority, 300, 0.5)
    gp = fit_gp(mean[keep] - centre, cov[keep], y[keep])
    X = np.random.default_rng(2).uniform(-1.2, 1.2, size=(50, 2))
    for a, b in zip(tree.predict(X), gp.predict(X), strict=True):
        np.testing.assert_array_equal(a, b)


def test_splitting_stops_at_the_smallest_side_and_where_data_are_sparse():
    mean, cov, y, priority, centre = wall_scene()
    deep = tree_of(mean, cov, y, priority, centre, min_size=0.25)
    shallow = tree_of(mean, cov, y, priority, centre, min_size=1.0)
    assert shallow.depth == 1 and deep.depth >= 2
    sparse = tree_of(mean[::20], cov[::20], y[::20], priority[::20], centre)
    assert sparse.n_leaves == 1  # 90 points: no split


def test_split_tile_is_closer_to_the_exact_gp_than_one_capped_gp():
    """The oracle: one exact GP on every point of the window (1,800 points, feasible here)."""
    mean, cov, y, priority, centre = wall_scene()
    window = np.all(np.abs(mean - centre) <= 2.0, axis=1)
    exact = fit_gp(mean[window] - centre, cov[window], y[window])
    capped = tree_of(mean, cov, y, priority, centre, split_points=None)
    split = tree_of(mean, cov, y, priority, centre)
    assert split.n_leaves >= 4
    # in front of and across the wall, where the data are, the latent mean's error against the
    # exact GP (behind the wall, unobserved, each GP extrapolates its own way)
    gx, gy = np.meshgrid(np.linspace(-0.95, 0.95, 39), np.linspace(-0.9, 0.4, 27))
    X = np.column_stack([gx.ravel(), gy.ravel()])
    m_exact, v_exact = exact.predict(X)
    err_split = np.abs(split.predict(X)[0] - m_exact)
    err_capped = np.abs(capped.predict(X)[0] - m_exact)
    assert err_split.mean() < 0.5 * err_capped.mean()
    assert np.percentile(err_split, 95) < 0.1
    # and the variance: the capped GP, seeing a sixth of the points, is far less sure
    v_split = split.predict(X)[1]
    assert np.abs(v_split - v_exact).mean() < 0.5 * np.abs(capped.predict(X)[1] - v_exact).mean()


def test_split_tile_is_continuous_across_its_children():
    mean, cov, y, priority, centre = wall_scene()
    tree = tree_of(mean, cov, y, priority, centre)
    t = np.linspace(-1.4, 1.4, 28_001)  # 0.1 mm apart, across both centre lines and past
    for X in (np.column_stack([t, np.full_like(t, 0.1)]), np.column_stack([np.zeros_like(t), t])):
        m, v = tree.predict(X)
        assert np.max(np.abs(np.diff(m))) < 0.01
        assert np.max(np.abs(np.diff(v))) < 0.01


def test_tiles_split_no_finer_than_the_inputs_resolve():
    from gpom.core.quadtree import SPLIT_SPREAD

    mean, cov, y, priority, centre = wall_scene()
    sd = 0.3  # inputs 0.3 m wide: children 1 m wide (1.2 m needed) are already too fine
    wide = np.broadcast_to(np.eye(2) * sd**2, cov.shape).copy()
    assert 1.0 < SPLIT_SPREAD * sd
    assert tree_of(mean, wide, y, priority, centre).n_leaves == 1
    narrow = wide * (0.05 / sd) ** 2  # 5 cm: children of 0.5 m (0.2 m needed), not of 0.25 m
    assert tree_of(mean, narrow, y, priority, centre).depth == 2


def test_a_tile_whose_gp_sees_every_point_does_not_split():
    mean, cov, y, priority, centre = wall_scene()
    # 1,800 points in the window: split where a 300-point cap thins them, not under a cap of
    # 2,000 (one GP takes them all; four would each take as many)
    assert tree_of(mean, cov, y, priority, centre).n_leaves > 1
    assert tree_of(mean, cov, y, priority, centre, max_points=2000).n_leaves == 1


def test_a_tree_built_for_some_points_fits_only_their_parts_and_predicts_them_exactly():
    mean, cov, y, priority, centre = wall_scene()
    full = tree_of(mean, cov, y, priority, centre)
    rng = np.random.default_rng(3)
    at = np.column_stack([rng.uniform(-1.0, -0.6, 20), rng.uniform(0.2, 0.4, 20)])  # one corner

    def fitted(node):
        if node.children:
            return sum(fitted(c) for c in node.children)
        return int(node.gp is not None and not node.pruned)

    part = tree_of(mean, cov, y, priority, centre, at=at)
    assert full.complete and not part.complete
    assert 0 < fitted(part) < fitted(full) // 2
    for got, want in zip(part.predict(at), full.predict(at), strict=True):
        np.testing.assert_array_equal(got, want)  # the same GPs, bit for bit
    assert part.serves(at) and not part.serves(np.array([[0.9, -0.9]]))
    with pytest.raises(RuntimeError, match="left out"):
        part.predict(np.array([[0.9, -0.9]]))  # a part no query point reached


def test_a_partial_tree_grows_the_parts_later_points_need_and_keeps_those_it_fitted():
    mean, cov, y, priority, centre = wall_scene()
    full = tree_of(mean, cov, y, priority, centre)
    a = np.array([[-0.9, 0.3], [-0.8, 0.1]])
    b = np.array([[0.8, 0.3], [0.9, -0.5]])
    part = tree_of(mean, cov, y, priority, centre, at=a)
    grown = tree_of(mean, cov, y, priority, centre, at=b, base=part)

    def leaves(node):
        return [x for c in node.children for x in leaves(c)] if node.children else [node]

    kept = {id(leaf.gp) for leaf in leaves(part) if leaf.gp is not None}
    assert kept and kept <= {id(leaf.gp) for leaf in leaves(grown)}  # reused, not refitted
    assert grown.serves(a) and grown.serves(b)
    for X in (a, b):
        for got, want in zip(grown.predict(X), full.predict(X), strict=True):
            np.testing.assert_array_equal(got, want)
    whole = tree_of(mean, cov, y, priority, centre, base=grown)
    assert whole.complete
    for got, want in zip(whole.predict(a), full.predict(a), strict=True):
        np.testing.assert_array_equal(got, want)
