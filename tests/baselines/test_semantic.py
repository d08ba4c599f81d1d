"""The semantic baselines (S-CSM, S-BKI) against hand-computed counts and kernel values: the free
points laid along rays, the Dirichlet's mean and variance, the prior where nothing reaches, 2-D
and 3-D, and chunked kernel sums equal to one chunk."""

import math

import numpy as np
import pytest

from gpom.baselines import SemanticBKIBaseline, SemanticCSMBaseline
from gpom.errors import InputError, NotFittedError

# the sparse kernel by hand, sf2 = 10, ell = 0.3: at d = ell / 3, 2 pi d / ell = 2 pi / 3
# (cos -1/2, sin sqrt(3)/2): 10 ((2 - 1/2)(2/3) / 3 + sqrt(3) / (4 pi)) = 10 (1/3 + sqrt(3)/(4 pi));
# at d = 2 ell / 3 (cos -1/2, sin -sqrt(3)/2): 10 ((3/2)(1/3) / 3 - sqrt(3)/(4 pi)); at 0: 10
K_TENTH = 10 * (1 / 3 + math.sqrt(3) / (4 * math.pi))  # d = 0.1
K_FIFTH = 10 * (1 / 6 - math.sqrt(3) / (4 * math.pi))  # d = 0.2
PRIOR = 0.001


def test_the_hand_kernel_values():
    assert K_TENTH == pytest.approx(4.711656, abs=1e-6)
    assert K_FIFTH == pytest.approx(0.288344, abs=1e-6)


def _line(dim: int):
    """A free point at x = 0.05, a hit of class 7 at 0.15 and one of class 9 at 0.35, on the
    line y (= z) = 0.05: each at a voxel centre of the 0.1 m grid."""
    pad = [0.05] * (dim - 1)
    free = np.array([[0.05, *pad]])
    hits = np.array([[0.15, *pad], [0.35, *pad]])
    return hits, np.array([7, 9]), free


@pytest.mark.parametrize("dim", [2, 3])
def test_bki_three_points_on_a_line_by_hand(dim):
    hits, labels, free = _line(dim)
    bki = SemanticBKIBaseline().fit(hits, labels, free=free)
    np.testing.assert_array_equal(bki.classes_, [7, 9])
    assert bki.n_categories_ == 3 and bki.dim_ == dim
    pad = [0.05] * (dim - 1)
    queries = np.array(
        [
            [0.12, *pad],  # voxel centre 0.15: free 0.1 away, class 7 at 0, class 9 0.2 away
            [0.18, *[0.01] * (dim - 1)],  # the same voxel
            [0.41, *pad],  # centre 0.45: free 0.4 (out), class 7 0.3 (= ell: 0), class 9 0.1
            [5.0, *[5.0] * (dim - 1)],  # nothing within ell
        ]
    )
    alpha = bki.counts(queries)
    a1 = np.array([PRIOR + K_TENTH, PRIOR + 10.0, PRIOR + K_FIFTH])  # 4.712656, 10.001, 0.289344
    a2 = np.array([PRIOR, PRIOR, PRIOR + K_TENTH])
    np.testing.assert_allclose(alpha[0], a1, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(alpha[1], a1, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(alpha[2], a2, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(alpha[3], [PRIOR] * 3)
    p = bki.predict_proba(queries)
    # 4.712656 / 15.003 etc.
    np.testing.assert_allclose(p[0], [0.3141143, 0.6666000, 0.0192858], atol=1e-6)
    np.testing.assert_allclose(p[2], [0.00021211, 0.00021211, 0.99957579], atol=1e-7)
    np.testing.assert_allclose(p[3], [1 / 3] * 3)
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    # the Dirichlet variance alpha_k (a0 - alpha_k) / (a0^2 (a0 + 1)): a0 = 15.003 at the first
    v = bki.predict_variance(queries)
    a0 = PRIOR * 3 + K_TENTH + 10.0 + K_FIFTH
    np.testing.assert_allclose(v[0], [a * (a0 - a) / (a0**2 * (a0 + 1)) for a in a1], rtol=1e-9)
    assert v[0][1] == pytest.approx(10.001 * 5.002 / (15.003**2 * 16.003), rel=1e-6)
    # unobserved: alpha = 0.001 each, a0 = 0.003: (1/3)(2/3) / 1.003
    np.testing.assert_allclose(v[3], [(1 / 3) * (2 / 3) / 1.003] * 3)
    # the most probable category: 1 (class 7), 2 (class 9), and 0 where all tie at the prior
    np.testing.assert_array_equal(bki.predict(queries), [1, 1, 2, 0])


def test_bki_2d_equals_3d_on_a_plane():
    hits2, labels, free2 = _line(2)
    hits3, _, free3 = _line(3)
    rng = np.random.default_rng(1)
    q2 = rng.uniform(-0.2, 0.6, (50, 2))
    q3 = np.column_stack([q2, np.full(50, 0.07)])  # the voxel layer of the points
    p2 = SemanticBKIBaseline().fit(hits2, labels, free=free2).predict_proba(q2)
    p3 = SemanticBKIBaseline().fit(hits3, labels, free=free3).predict_proba(q3)
    np.testing.assert_allclose(p2, p3, rtol=1e-12)


def _two_rays():
    """Two scans of one ray each, both hitting (1.25, 0.05): class 3 from (0.05, 0.05) (1.2 m),
    class 5 from (2.25, 0.05) (1.0 m)."""
    hits = np.array([[1.25, 0.05], [1.25, 0.05]])
    origins = np.array([[0.05, 0.05], [2.25, 0.05]])
    return hits, np.array([3, 5]), origins


def test_the_free_points_of_two_rays_by_hand():
    hits, labels, origins = _two_rays()
    X, y = SemanticCSMBaseline().training_points(hits, labels, origins)
    # the scans' origins; ray 1 (1.2 m): 0.5 and 1.0 from its origin, and 0.5 m short of the hit
    # (0.7 from the origin); ray 2 (1.0 m): 0.5 from its origin, and 0.5 short of the hit: the
    # same point; then the hits with their categories (class 3 -> 1, class 5 -> 2)
    want_x = [0.05, 2.25, 0.55, 1.05, 1.75, 0.75, 1.75, 1.25, 1.25]
    np.testing.assert_allclose(X[:, 0], want_x, atol=1e-12)
    np.testing.assert_allclose(X[:, 1], 0.05)
    np.testing.assert_array_equal(y, [0, 0, 0, 0, 0, 0, 0, 1, 2])


def test_csm_counts_of_two_rays_by_hand():
    hits, labels, origins = _two_rays()
    csm = SemanticCSMBaseline().fit(hits, labels, origins)
    y = 0.05
    # voxels (0.1 m) by x: 0.0-0.1 origin, 0.5-0.6, 0.7-0.8, 1.0-1.1 free once; 1.2-1.3 one hit
    # of each class; 1.7-1.8 free twice; 2.2-2.3 the second origin
    at = np.array([[x, y] for x in (0.02, 0.51, 0.79, 1.01, 1.22, 1.77, 2.21, 0.35, 3.0)])
    want = np.array(
        [[1, 0, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0], [0, 1, 1], [2, 0, 0], [1, 0, 0], [0, 0, 0]]
        + [[0, 0, 0]]
    )
    np.testing.assert_allclose(csm.counts(at), PRIOR + want)
    p = csm.predict_proba(at)
    np.testing.assert_allclose(p[4], [0.001 / 2.003, 1.001 / 2.003, 1.001 / 2.003])
    np.testing.assert_allclose(p[5], [2.001 / 2.003, 0.001 / 2.003, 0.001 / 2.003])
    np.testing.assert_allclose(p[7:], 1 / 3)  # never observed: the uniform prior
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    np.testing.assert_array_equal(csm.predict(at), [0, 0, 0, 0, 1, 0, 0, 0, 0])  # tie: lowest
    v = csm.predict_variance(at[5:6])
    a = np.array([2.001, 0.001, 0.001])
    np.testing.assert_allclose(v[0], a * (2.003 - a) / (2.003**2 * 3.003))


def test_csm_in_3d_and_one_origin_for_all():
    # three hits 0.37 m from one origin along the axes: one scan, its origin laid once
    hits = np.array([[0.42, 0.05, 0.05], [0.05, 0.42, 0.05], [0.05, 0.05, 0.42]])
    csm = SemanticCSMBaseline(free_resolution=0.2).fit(hits, ["a", "b", "a"], [0.05, 0.05, 0.05])
    np.testing.assert_array_equal(csm.classes_, ["a", "b"])
    # each ray: free 0.2 from the origin (at 0.25) and 0.2 short of the hit (at 0.22), both in
    # the voxel [0.2, 0.3) along its axis
    np.testing.assert_allclose(
        csm.counts(np.array([[0.0, 0.0, 0.0], [0.25, 0.05, 0.05], [0.41, 0.0, 0.0]])),
        PRIOR + np.array([[1, 0, 0], [2, 0, 0], [0, 1, 0]]),
    )
    np.testing.assert_array_equal(
        csm.encode_labels(["b", "a", "free"], free_label="free"), [2, 1, 0]
    )


def test_rays_equal_their_training_points():
    rng = np.random.default_rng(2)
    hits = rng.uniform(-3, 3, (300, 3))
    labels = rng.integers(0, 4, 300)
    origins = np.repeat(rng.uniform(-0.5, 0.5, (3, 3)), 100, axis=0)
    queries = rng.uniform(-3, 3, (400, 3))
    for cls in (SemanticCSMBaseline, SemanticBKIBaseline):
        by_rays = cls().fit(hits, labels, origins)
        X, y = by_rays.training_points(hits, labels, origins)
        ready = cls().fit(X[y > 0], by_rays.classes_[y[y > 0] - 1], free=X[y == 0])
        np.testing.assert_allclose(by_rays.predict_proba(queries), ready.predict_proba(queries))
        assert by_rays.n_training_ == len(X) and np.sum(y > 0) == 300


def test_chunks_give_the_result_of_one():
    rng = np.random.default_rng(3)
    hits = rng.uniform(0, 2, (2000, 3))
    labels = rng.integers(0, 5, 2000)
    free = rng.uniform(0, 2, (1000, 3))
    queries = rng.uniform(-0.5, 2.5, (3000, 3))
    one = SemanticBKIBaseline(chunk_pairs=10**9).fit(hits, labels, free=free)
    want = one.predict_proba(queries)
    pairs = one.tree_.query_ball_point(queries, one.ell, return_length=True).sum()
    assert pairs > 10 * 2_000  # many chunks below
    for chunk in (2_000, 1):  # 1: a voxel a chunk (each over the limit alone)
        got = SemanticBKIBaseline(chunk_pairs=chunk).fit(hits, labels, free=free)
        np.testing.assert_allclose(got.predict_proba(queries), want, rtol=1e-12, atol=0)


def test_max_range_and_downsampling():
    origin = np.array([0.0, 0.0])
    # three hits in the voxel [1.0, 1.1) x [0, 0.1) (classes 5, 3, 3), one 9 m away (dropped)
    hits = np.array([[1.01, 0.01], [1.03, 0.03], [1.05, 0.02], [9.0, 0.0]])
    csm = SemanticCSMBaseline(ds_resolution=0.1, max_range=8.0, free_resolution=0.5)
    X, y = csm.training_points(hits, [5, 3, 3, 7], origin)
    hit = y > 0
    np.testing.assert_allclose(X[hit], [[1.03, 0.02]])  # their centroid
    np.testing.assert_array_equal(y[hit], [1])  # class 3 (of classes 3, 5, 7): two votes to one
    assert X[:, 0].max() < 1.1  # nothing of the 9 m ray
    # the free points, one centroid a voxel: the origin; 0.5 and 1.0 along each ray (x just
    # under 0.5 and 1.0, the rays slanting up: the voxels [0.4, 0.5) and [0.9, 1.0)); 0.5 short
    # of each hit (x 0.51-0.55: [0.5, 0.6))
    free = X[~hit]
    np.testing.assert_array_equal(np.floor(free[:, 0] / 0.1), [0, 4, 5, 9])
    # a tie goes to the first class
    X, y = csm.training_points(hits[:2], [5, 3], origin)
    np.testing.assert_array_equal(y[y > 0], [1])
    csm = SemanticCSMBaseline(ds_resolution=0.1, classes=[5, 3]).fit(hits[:2], [5, 3], origin)
    np.testing.assert_array_equal(csm.classes_, [5, 3])
    assert csm.predict(hits[:1])[0] == 1  # class 5, the first of classes


def test_given_classes_keep_their_order_and_unseen_ones():
    hits, labels, free = _line(2)
    bki = SemanticBKIBaseline(classes=[9, 7, 11]).fit(hits, labels, free=free)
    p = bki.predict_proba(np.array([[0.15, 0.05]]))[0]
    assert p.shape == (4,)
    # class 7 is category 2 now; class 11, never seen, keeps the prior
    np.testing.assert_allclose(
        p * (4 * PRIOR + K_TENTH + 10 + K_FIFTH),
        [PRIOR + K_TENTH, PRIOR + K_FIFTH, PRIOR + 10, PRIOR],
    )
    np.testing.assert_array_equal(bki.encode_labels([11, 7, 9]), [3, 2, 1])


def test_bad_use():
    with pytest.raises(NotFittedError):
        SemanticBKIBaseline().predict_proba(np.zeros((1, 3)))
    with pytest.raises(NotFittedError):
        SemanticCSMBaseline().encode_labels([1])
    hits, labels, free = _line(2)
    with pytest.raises(InputError, match="ell"):
        SemanticBKIBaseline(ell=0.0).fit(hits, labels)
    with pytest.raises(InputError, match="prior"):
        SemanticCSMBaseline(prior=-1.0).fit(hits, labels)
    with pytest.raises(InputError, match="not among the classes"):
        SemanticCSMBaseline(classes=[7]).fit(hits, labels)
    with pytest.raises(InputError, match="labels"):
        SemanticCSMBaseline().fit(hits, labels[:1])
    with pytest.raises(InputError, match="origins"):
        SemanticCSMBaseline().fit(hits, labels, np.zeros(3))
    with pytest.raises(InputError, match="no training points"):
        SemanticCSMBaseline(max_range=0.01).fit(hits, labels, np.array([5.0, 5.0]))
    bki = SemanticBKIBaseline().fit(hits, labels, free=free)
    with pytest.raises(InputError, match=r"\[N, 2\]"):
        bki.predict_proba(np.zeros((2, 3)))
    with pytest.raises(InputError, match="not among the classes"):
        bki.encode_labels([8])
