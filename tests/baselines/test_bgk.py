"""The BGKOctoMap baseline against hand-computed Beta counts, la3dm's sampling, 2-D and 3-D."""

import numpy as np
import pytest

from gpom.baselines.bgk import BGKBaseline, sparse_kernel
from gpom.core.scan import Scan, SensorModel
from gpom.errors import InputError, NotFittedError
from scenes import cube_room_scans


def test_sparse_kernel_by_hand():
    # k(0) = sf2 (2 + 1) / 3 = sf2; k(ell / 2) = sf2 (2 - 1) (1/2) / 3 = sf2 / 6
    np.testing.assert_allclose(sparse_kernel([0.0, 0.1, 0.2, 0.3], 0.2, 2.0), [2.0, 1 / 3, 0, 0])
    r = np.linspace(0, 1, 101)
    k = sparse_kernel(r, 1.0)
    assert np.all(np.diff(k) <= 1e-12) and np.all(k >= 0)  # falls from sf2 to 0
    # beyond the support la3dm's formula is never positive (its clip is the cut at ell)
    rr = np.linspace(1.0, 4.0, 3001)
    raw = (2 + np.cos(2 * np.pi * rr)) * (1 - rr) / 3 + np.sin(2 * np.pi * rr) / (2 * np.pi)
    assert raw.max() <= 1e-12


def test_one_beam_by_hand():
    # a 3-D sensor at the origin, one point 1.23 m along x: free points at the origin, every
    # 0.5 m short of the hit and 0.5 m short of it (0.73 m), the hit itself
    scan = Scan(np.zeros(6), np.array([1.23]), np.zeros((1, 2)), sensor=SensorModel(max_range=8.0))
    bgk = BGKBaseline(resolution=0.1, ell=0.2, ds_resolution=0.0).fit([scan])
    X, y = bgk.training_points([scan])
    np.testing.assert_allclose(X[:, 0], [1.23, 0.0, 0.5, 1.0, 0.73], atol=1e-12)
    np.testing.assert_array_equal(y, [1, 0, 0, 0, 0])
    # the voxel [1.2, 1.3) x [0, 0.1)^2: centre (1.25, .05, .05); the hit at 0.0316 m, the free
    # point at 1.0 too far (0.2549 m)
    centre = np.array([1.25, 0.05, 0.05])
    d_hit = np.linalg.norm(centre - [1.23, 0, 0])
    alpha, beta = bgk.counts(np.array([[1.21, 0.01, 0.09]]))
    np.testing.assert_allclose(alpha, 0.001 + sparse_kernel(d_hit, 0.2))
    np.testing.assert_allclose(beta, 0.001)
    # the voxel around 0.75: the free points at 0.73 and (farther) 1.0 and 0.5 are within ell
    c = np.array([0.75, 0.05, 0.05])
    want = sum(sparse_kernel(np.linalg.norm(c - [x, 0, 0]), 0.2) for x in (0.5, 0.73, 1.0))
    a, b = bgk.counts(np.array([[0.71, 0.02, 0.03]]))
    np.testing.assert_allclose(
        [a[0], b[0]], [0.001 + sparse_kernel(np.linalg.norm(c - [1.23, 0, 0]), 0.2), 0.001 + want]
    )
    # far from every point: the prior, p = 0.5
    np.testing.assert_allclose(bgk.predict_proba(np.array([[5.0, 5.0, 5.0]])), 0.5)


def test_points_beyond_max_range_are_dropped_and_downsampling_takes_centroids():
    r = np.array([1.0, 1.02, 9.0])
    scan = Scan(np.zeros(6), r, np.zeros((3, 2)), sensor=SensorModel(max_range=8.0))
    X, y = BGKBaseline(ds_resolution=0.1).training_points([scan])
    hits = X[y == 1]
    np.testing.assert_allclose(hits, [[1.01, 0, 0]])  # the two in one voxel, their centroid
    assert X[:, 0].max() <= 1.02  # nothing of the 9 m ray


def test_2d_and_3d_maps_rank_walls_above_free_space():
    from gpom.evaluation import roc_auc_score

    scans = cube_room_scans(n_poses=3)
    bgk = BGKBaseline(ell=0.5).fit(scans)
    rng = np.random.default_rng(0)
    inside = rng.uniform([-1.2, -1.2, 0.6], [1.2, 1.2, 1.8], (200, 3))
    wall = np.column_stack(
        [np.full(200, 1.99), rng.uniform(-1.5, 1.5, 200), rng.uniform(0.3, 2.2, 200)]
    )
    p = bgk.predict_proba(np.vstack([inside, wall]))
    assert roc_auc_score(np.r_[np.zeros(200), np.ones(200)], p) > 0.9
    v = bgk.predict_variance(np.array([[0.0, 0.0, 1.0], [30.0, 0.0, 0.0]]))
    np.testing.assert_allclose(v[1], 0.25 / 1.002)  # the prior's: a = b = 0.001
    assert v[0] < 0.01
    # planar scans too
    from scenes import room_scans

    flat = BGKBaseline(ell=0.5).fit(room_scans())
    assert (
        flat.predict_proba(np.array([[2.99, 0.0]]))[0]
        > flat.predict_proba(np.array([[0.0, 0.5]]))[0]
    )


def test_bad_use():
    with pytest.raises(NotFittedError):
        BGKBaseline().predict_proba(np.zeros((1, 3)))
    with pytest.raises(InputError, match="ell"):
        BGKBaseline(ell=0.0).fit(cube_room_scans(n_poses=1))
    bgk = BGKBaseline().fit(cube_room_scans(n_poses=1))
    with pytest.raises(InputError, match=r"\[M, 3\]"):
        bgk.predict_proba(np.zeros((2, 2)))
