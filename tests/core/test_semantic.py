"""The semantic GP map on hand-checkable scenes: two walls of two classes seen with exact poses,
in 2-D and 3-D."""

import numpy as np
import pytest
from scipy.special import ndtr

from gpom import Scan, SensorModel
from gpom.core.classifier import PLSC
from gpom.core.mapper import GPOccupancyMap
from gpom.core.semantic import (
    HitLabels,
    SemanticGPMap,
    hit_labels,
    merge_hits,
    occupancy_variance,
)
from gpom.errors import InputError, NotFittedError

FAST = dict(n_restarts=0, max_points=150)
A, B = 7, 9  # the two classes' ids: wall A at x = 3, wall B at x = -3


def two_walls(n_poses=6, labels=(A, B), probabilities=None):
    """Planar scans from poses near the origin, 30 beams onto each wall (|y| <= 0.8)."""
    sensor = SensorModel(range_std=0.01, max_range=10.0)
    bearings = np.concatenate([np.linspace(-0.25, 0.25, 30), np.pi + np.linspace(-0.25, 0.25, 30)])
    scans = []
    for k in range(n_poses):
        pose = np.array([0.0, 0.2 * k - 0.5, 0.0])
        ahead = np.cos(bearings) > 0
        wall = np.where(ahead, 3.0, -3.0)
        ranges = np.abs((wall - pose[0]) / np.cos(bearings))
        lab = np.where(ahead, labels[0], labels[1])
        probs = None
        if probabilities is not None:
            probs = np.where(ahead[:, None], probabilities, probabilities[::-1])
        scans.append(
            Scan(pose, ranges, bearings, sensor=sensor, labels=lab, label_probabilities=probs)
        )
    return scans


def two_walls_3d(n_poses=5):
    """3-D scans: a fan of beams onto the plane x = 3 (class A) and one onto x = -3 (B)."""
    sensor = SensorModel(range_std=0.01, max_range=10.0)
    az = np.concatenate([np.linspace(-0.2, 0.2, 12), np.pi + np.linspace(-0.2, 0.2, 12)])
    el = np.linspace(-0.15, 0.15, 5)
    angles = np.array([(a, e) for a in az for e in el])
    scans = []
    for k in range(n_poses):
        pose = np.array([0.0, 0.15 * k - 0.3, 1.0, 0.0, 0.0, 0.0])
        d = np.column_stack(
            [
                np.cos(angles[:, 1]) * np.cos(angles[:, 0]),
                np.cos(angles[:, 1]) * np.sin(angles[:, 0]),
            ]
        )
        ahead = d[:, 0] > 0
        ranges = np.abs(np.where(ahead, 3.0, -3.0) / d[:, 0])
        scans.append(Scan(pose, ranges, angles, sensor=sensor, labels=np.where(ahead, A, B)))
    return scans


@pytest.fixture(scope="module")
def walls():
    return two_walls()


@pytest.fixture(scope="module")
def fitted(walls):
    return SemanticGPMap(GPOccupancyMap(**FAST)).fit(walls)


AT_A, AT_B = np.array([[3.0, 0.0], [3.0, -0.4]]), np.array([[-3.0, 0.0], [-3.0, 0.3]])
FAR = np.array([[20.0, 20.0], [-15.0, 30.0]])


def test_each_wall_is_its_own_class_and_far_away_the_nearest_wall_s(fitted):
    assert fitted.classes_.tolist() == [A, B]
    np.testing.assert_allclose(fitted.prior_, [0.5, 0.5])  # as many hits of each
    q = fitted.predict_class_proba(np.vstack([AT_A, AT_B, FAR]))
    assert np.all(q[:2, 0] > 0.95) and np.all(q[2:4, 1] > 0.95)
    # beyond the class GP's reach: the nearest hits' class through the link (FAR[0] is nearer
    # wall A, FAR[1] wall B), not the prior; without the nearest hits, the prior
    near = fitted.predict_nearest_labels(FAR)
    np.testing.assert_allclose(near, [[1.0, 0.0], [0.0, 1.0]], atol=1 / 17 + 1e-12)
    sharp = np.exp(fitted.beta_ * near) / np.exp(fitted.beta_ * near).sum(axis=1, keepdims=True)
    np.testing.assert_allclose(q[4:], sharp, atol=1e-12)
    m_far, v_far = fitted.predict_class_latent(FAR)
    np.testing.assert_allclose(
        fitted.class_proba_from_latent(m_far, v_far), np.tile(fitted.prior_, (2, 1)), atol=1e-12
    )
    # where the class GP knows the point, the nearest hits change nothing
    m_at, v_at = fitted.predict_class_latent(AT_A)
    assert fitted._rho(v_at).min() > 0.1
    np.testing.assert_array_equal(q[:2], fitted.class_proba_from_latent(m_at, v_at))
    # the latent means are the label fractions: about 1 on each wall, and sum to 1 anywhere
    m, v = fitted.predict_class_latent(np.vstack([AT_A, AT_B, FAR]))
    np.testing.assert_allclose(m.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(np.abs(m[:2, 0] - 1.0) < 0.05) and np.all(np.abs(m[2:4, 1] - 1.0) < 0.05)
    assert v[:4].max() < v[4:].min()
    assert fitted.predict(np.vstack([AT_A, AT_B])).tolist() == [1, 1, 2, 2]
    assert fitted.predict(np.array([[0.0, 0.0]])).tolist() == [0]  # free between the walls


def test_columns_sum_to_the_occupancy_maps_probability(fitted):
    X = np.random.default_rng(0).uniform(-5, 5, size=(200, 2))
    X = np.vstack([X, AT_A, AT_B, FAR])
    proba, variance = fitted.predict_distribution(X)
    occupied = fitted.occupancy_.predict_proba(X)
    np.testing.assert_allclose(proba[:, 1:].sum(axis=1), occupied, rtol=0, atol=1e-12)
    np.testing.assert_allclose(proba.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(proba[:, 0], 1.0 - occupied, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(fitted.predict_proba(X), proba)
    np.testing.assert_array_equal(fitted.predict_variance(X), variance)
    assert np.all(variance >= 0) and np.all(variance <= 0.25)
    # far from every hit the classes know nothing: the Bernoulli's variance of their prior
    q = fitted.prior_
    prior = np.tile(q, (2, 1))
    far = fitted.class_variance(prior, np.full(2, 1e9))
    np.testing.assert_allclose(far, np.tile(q * (1 - q), (2, 1)))
    # and far away each class's probability is P(occupied) times the nearest hits' class
    q_far = fitted.predict_class_proba(FAR)
    np.testing.assert_allclose(proba[-2:, 1:], occupied[-2:, None] * q_far, atol=1e-12)


def test_a_point_query_is_the_same_point_in_a_batch(walls, fitted):
    X = np.vstack([AT_A, AT_B, FAR, np.random.default_rng(1).uniform(-4, 4, size=(50, 2))])
    batch = fitted.predict_distribution(X)
    fresh = SemanticGPMap(fitted.occupancy_).fit(walls)  # no tile kept from the batch
    for i in (0, 2, 4, 10):
        one = fresh.predict_distribution(X[i : i + 1])
        np.testing.assert_allclose(one[0][0], batch[0][i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(one[1][0], batch[1][i], rtol=0, atol=1e-12)
    order = np.random.default_rng(2).permutation(len(X))
    shuffled = fresh.predict_proba(X[order])
    np.testing.assert_allclose(shuffled, batch[0][order], rtol=0, atol=1e-12)
    # the scans in another order: the same hits, the same class GP (the link's calibration
    # depends on which scans are held out, and so on their order)
    again = SemanticGPMap(fitted.occupancy_).fit(walls[::-1])
    for got, want in zip(
        again.predict_class_latent(X), fitted.predict_class_latent(X), strict=True
    ):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_a_fitted_occupancy_map_is_used_as_it_is(walls, fitted):
    occ = fitted.occupancy_
    other = SemanticGPMap(occ).fit(walls)
    assert other.occupancy_ is occ
    unfitted = GPOccupancyMap(**FAST)
    m = SemanticGPMap(unfitted).fit(walls)
    assert not hasattr(unfitted, "classifier_") and hasattr(m.occupancy_, "classifier_")


def test_held_out_calibration_and_its_fallback(walls, fitted):
    assert fitted.calibration_ == "held-out"  # six scans: cross-fitted in folds
    assert fitted.beta_ > 0 and fitted.gamma_ > 0
    few = SemanticGPMap(GPOccupancyMap(**FAST)).fit(walls[:3])
    assert few.calibration_ == "leave-one-out"
    given = SemanticGPMap(fitted.occupancy_, calibrate=False, beta=3.0).fit(walls)
    assert (given.calibration_, given.beta_, given.gamma_) == ("given", 3.0, 1.0)
    np.testing.assert_array_equal(given.confusion_, np.eye(2))


def test_a_network_s_probabilities_are_the_label_vectors():
    scans = two_walls(probabilities=np.array([0.8, 0.2]))
    occ = GPOccupancyMap(**FAST).fit(scans)
    soft = SemanticGPMap(occ, classes=[A, B]).fit(scans)
    m, _ = soft.predict_class_latent(np.vstack([AT_A, AT_B]))
    np.testing.assert_allclose(m[:2, 0], 0.8, atol=0.05)  # the mean label vector
    np.testing.assert_allclose(m[2:, 1], 0.8, atol=0.05)
    np.testing.assert_allclose(soft.hits_.labels.sum(axis=1), 1.0)
    hard = SemanticGPMap(occ, classes=[A, B], use_probabilities=False).fit(scans)
    m, _ = hard.predict_class_latent(AT_A)
    np.testing.assert_allclose(m[:, 0], 1.0, atol=0.05)
    # probabilities alone (no labels) need the classes
    bare = [
        Scan(
            s.pose, s.ranges, s.bearings, sensor=s.sensor, label_probabilities=s.label_probabilities
        )
        for s in scans
    ]
    with pytest.raises(InputError, match="classes="):
        SemanticGPMap(occ).fit(bare)
    m2, _ = SemanticGPMap(occ, classes=[A, B]).fit(bare).predict_class_latent(AT_A)
    np.testing.assert_allclose(m2[:, 0], 0.8, atol=0.05)
    with pytest.raises(InputError, match="2 columns, the classes are 3"):
        SemanticGPMap(occ, classes=[A, B, 11]).fit(scans)


def test_an_unknown_label_id_is_named(walls, fitted):
    with pytest.raises(InputError, match=r"label ids \[9\] are not among the classes \[7\]"):
        SemanticGPMap(fitted.occupancy_, classes=[A]).fit(walls)
    with pytest.raises(InputError, match="no labels"):
        SemanticGPMap(fitted.occupancy_, classes=[A, B]).fit(
            [Scan(s.pose, s.ranges, s.bearings, sensor=s.sensor) for s in walls]
        )


def test_unlabelled_hits_are_left_out(walls):
    scans = [
        Scan(s.pose, s.ranges, s.bearings, sensor=s.sensor, labels=np.where(s.labels == B, -1, A))
        for s in walls
    ]
    m = SemanticGPMap(GPOccupancyMap(**FAST)).fit(scans)
    assert m.classes_.tolist() == [A]
    assert np.all(m.hits_.mean[:, 0] > 0)  # only wall A's hits


def test_errors_before_fit_and_on_bad_points(fitted):
    with pytest.raises(NotFittedError):
        SemanticGPMap().predict_proba(AT_A)
    with pytest.raises(InputError, match=r"shape \[M, 2\]"):
        fitted.predict_proba(np.zeros((3, 3)))
    with pytest.raises(InputError, match="link"):
        SemanticGPMap(link="dirichlet").fit([])


def test_a_3d_map_is_the_same_engine():
    scans = two_walls_3d()
    m = SemanticGPMap(GPOccupancyMap(**FAST)).fit(scans)
    assert m.dim_ == 3
    at = np.array([[3.0, 0.0, 1.0], [-3.0, 0.1, 1.0], [25.0, 25.0, 25.0]])
    q = m.predict_class_proba(at)
    assert q[0, 0] > 0.95 and q[1, 1] > 0.95
    assert q[2, 0] > 0.95  # far away: the nearest wall's class (A, at x = 3)
    mean, var = m.predict_class_latent(at[2:])
    np.testing.assert_allclose(m.class_proba_from_latent(mean, var)[0], m.prior_, atol=1e-12)
    proba = m.predict_proba(at)
    np.testing.assert_allclose(
        proba[:, 1:].sum(axis=1), m.occupancy_.predict_proba(at), rtol=0, atol=1e-12
    )
    np.testing.assert_allclose(proba.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    one = m.predict_proba(at[1:2])
    np.testing.assert_allclose(one[0], proba[1], rtol=0, atol=1e-12)


def test_merging_hits_is_a_weighted_mean_and_merging_again_changes_nothing(walls):
    (hits,) = hit_labels(walls, np.array([A, B]), merge_resolution=0.05, anchor=np.zeros(2))
    (raw,) = hit_labels(walls, np.array([A, B]), merge_resolution=None, anchor=np.zeros(2))
    assert len(raw) == sum(int(s.hit_mask().sum()) for s in walls)
    assert hits.weight.sum() == len(raw) and len(hits) < len(raw)
    assert np.all(np.diff(hits.key) > 0)  # one point a key, in key order
    group = np.arange(len(walls)) % 2  # two groups of scans, merged apart, then together
    parts = hit_labels(
        walls, np.array([A, B]), merge_resolution=0.05, anchor=np.zeros(2), group=group
    )
    again = merge_hits(parts, 0.05, np.zeros(2))
    np.testing.assert_allclose(again.mean, hits.mean, atol=1e-12)
    np.testing.assert_allclose(again.labels, hits.labels, atol=1e-12)
    np.testing.assert_array_equal(again.weight, hits.weight)
    two = HitLabels(
        np.array([[0.0, 0.0], [0.02, 0.0]]),
        np.zeros((2, 2, 2)),
        np.array([[1.0, 0.0], [0.0, 1.0]]),
        np.array([3.0, 1.0]),
        np.array([5, 5]),
        np.array([0, 1]),
    )
    one = merge_hits([two], 0.05, np.zeros(2))
    np.testing.assert_allclose(one.labels, [[0.75, 0.25]])
    np.testing.assert_allclose(one.mean, [[0.005, 0.0]])
    assert one.weight.tolist() == [4.0] and one.scan.tolist() == [0]


@pytest.mark.parametrize(("offset", "scale"), [(0.2, 0.5), (-0.3, 0.0), (0.0, 2.0)])
def test_the_occupancy_variance_is_the_probit_s_over_the_latent_gaussian(offset, scale):
    plsc = PLSC()
    plsc.offset_, plsc.scale_ = offset, scale
    rng = np.random.default_rng(0)
    mean, var = np.array([-1.0, 0.1, 0.8, 2.0]), np.array([0.5, 0.04, 1.0, 0.0])
    got = occupancy_variance(plsc, mean, var)
    f = mean + np.sqrt(var) * rng.standard_normal((400_000, 1))
    p = ndtr((f - offset) / scale) if scale > 0 else (f > offset).astype(float)
    np.testing.assert_allclose(p.mean(axis=0), plsc.predict_proba(mean, var), atol=3e-3)
    np.testing.assert_allclose(got, p.var(axis=0), atol=3e-3)


def test_the_class_gp_s_likelihood_sums_its_outputs():
    from gpom.core.gp import log_marginal_likelihood
    from gpom.core.semantic import _multi_output_lml
    from gpom.kernels import NeuralNetworkKernel

    kernel = NeuralNetworkKernel(0.3, 10.0, 0.2, (1e-3, 10.0), "fixed", "fixed")
    rng = np.random.default_rng(0)
    mu = rng.uniform(-1, 1, (25, 2))
    S = np.zeros((25, 2, 2))
    Y = rng.normal(size=(25, 3))
    lml, grad = _multi_output_lml(kernel, 0.2, mu, S, Y, None, True)
    parts = [log_marginal_likelihood(kernel, 0.2, mu, S, y, eval_gradient=True) for y in Y.T]
    np.testing.assert_allclose(lml, sum(p[0] for p in parts), rtol=1e-10)
    np.testing.assert_allclose(grad, sum(p[1] for p in parts), rtol=1e-8)


# -- growing a fitted map: update and merge ----------------------------------------------------
def _with_fit_of(model, like):
    """``model`` with ``like``'s fit: the occupancy map's hyperparameters and PLSC, the class
    GP's kernel, noise, link and confusion (its class GP made again with them)."""
    occ, src = model.occupancy_, like.occupancy_
    occ.kernel_, occ.noise_, occ.classifier_ = src.kernel_, src.noise_, src.classifier_
    for name in ("kernel_", "noise_", "beta_", "gamma_", "confusion_"):
        setattr(model, name, getattr(like, name))
    model.field_ = model._field(model.hits_, model.seed_)
    return model


def _assert_same_hits(a, b):
    oa, ob = np.argsort(a.hits_.key), np.argsort(b.hits_.key)
    np.testing.assert_array_equal(a.hits_.key[oa], b.hits_.key[ob])
    np.testing.assert_array_equal(a.hits_.weight[oa], b.hits_.weight[ob])
    np.testing.assert_allclose(a.hits_.mean[oa], b.hits_.mean[ob], rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.hits_.labels[oa], b.hits_.labels[ob], rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.prior_, b.prior_, rtol=1e-12)


GRID = np.vstack([AT_A, AT_B, FAR, np.random.default_rng(3).uniform(-4, 4, size=(200, 2))])


def test_fit_then_update_gives_the_map_of_one_fit_on_all_scans():
    scans = two_walls(n_poses=9)
    online = SemanticGPMap(GPOccupancyMap(**FAST)).fit(scans[:4])
    fitted = (online.kernel_, online.beta_, online.gamma_)
    online.update(scans[4:6]).update(scans[6:])
    assert (online.kernel_, online.beta_, online.gamma_) == fitted  # the fit kept
    assert online.n_scans_ == 9 and online.occupancy_.n_scans_ == 9
    batch = _with_fit_of(SemanticGPMap(GPOccupancyMap(**FAST)).fit(scans), online)
    _assert_same_hits(online, batch)
    got, want = online.predict_distribution(GRID), batch.predict_distribution(GRID)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-9)
    assert np.ptp(got[0][:, 1]) > 0.5  # a map, not a flat prior
    # the occupancy map updated elsewhere (e.g. with unlabelled scans too): occupancy=False
    alone = SemanticGPMap(GPOccupancyMap(**FAST)).fit(scans[:4])
    alone.occupancy_.update(scans[4:])
    alone.update(scans[4:], occupancy=False)
    np.testing.assert_allclose(alone.predict_proba(GRID), got[0], rtol=0, atol=1e-9)


def test_an_update_with_an_unknown_class_changes_nothing(walls, fitted):
    m = SemanticGPMap(GPOccupancyMap(**FAST)).fit(walls[:4])
    before, n = m.predict_proba(GRID), m.occupancy_.n_scans_
    with pytest.raises(InputError, match=r"label ids \[11\] are not among the classes \[7, 9\]"):
        m.update(two_walls(n_poses=2, labels=(A, 11)))
    assert m.occupancy_.n_scans_ == n and m.n_scans_ == 4
    np.testing.assert_array_equal(m.predict_proba(GRID), before)


def _noisy(scans, shift, seed):
    """``scans`` from poses moved by ``shift``, their ranges with a little noise (no hit on a
    window's edge, where the merged means' last bits would decide)."""
    rng = np.random.default_rng(seed)
    return [
        Scan(
            s.pose + shift,
            s.ranges + rng.normal(0.0, 0.01, s.n_beams),
            s.bearings,
            sensor=s.sensor,
            labels=s.labels,
        )
        for s in scans
    ]


def test_merging_two_maps_gives_the_map_of_one_fit_on_both():
    a_scans = _noisy(two_walls(n_poses=6), [0.0, 0.0, 0.0], 0)
    b_scans = _noisy(two_walls(n_poses=5), [0.1, 1.2, 0.0], 1)
    a = SemanticGPMap(GPOccupancyMap(**FAST)).fit(a_scans)
    b = SemanticGPMap(GPOccupancyMap(**FAST)).fit(b_scans)
    merged = a.merge(b)
    assert merged.n_scans_ == 11 and merged.occupancy_.updates_["merged_scans"] == 5
    both = _with_fit_of(SemanticGPMap(GPOccupancyMap(**FAST)).fit(a_scans + b_scans), merged)
    _assert_same_hits(merged, both)
    Y = np.vstack([GRID, [[3.0, 1.5], [-3.0, 1.8]]])
    for g, w in zip(merged.predict_distribution(Y), both.predict_distribution(Y), strict=True):
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-9)


def test_merge_refuses_other_classes_and_occupancy_maps(walls, fitted):
    a = SemanticGPMap(GPOccupancyMap(**FAST)).fit(walls[:3])
    other = SemanticGPMap(GPOccupancyMap(**FAST)).fit(two_walls(n_poses=3, labels=(A, 11)))
    before = a.predict_proba(GRID)
    with pytest.raises(InputError, match=r"classes differ \(\[7, 9\] and \[7, 11\]\)"):
        a.merge(other)
    with pytest.raises(InputError, match="a GPOccupancyMap, not a semantic map"):
        a.merge(other.occupancy_)
    assert a.occupancy_.n_scans_ == 3  # nothing merged
    np.testing.assert_array_equal(a.predict_proba(GRID), before)
    with pytest.raises(NotFittedError):
        SemanticGPMap().update(walls)


def test_a_rare_class_seen_by_a_handful_of_hits_is_predicted_at_them():
    """The end of wall A (y > 1.1) is a rare class C, a handful of hits of the 360: the class
    GP still decides C there, though its prior is a few per cent."""
    C = 11
    scans, hits = [], []
    for s in two_walls():
        y = s.pose[1] + s.ranges * np.sin(s.bearings)
        rare = (np.cos(s.bearings) > 0) & (y > 1.1)
        scans.append(
            Scan(s.pose, s.ranges, s.bearings, sensor=s.sensor, labels=np.where(rare, C, s.labels))
        )
        hits.append(np.column_stack([s.pose[0] + s.ranges * np.cos(s.bearings), y])[rare])
    hits = np.vstack(hits)
    assert 3 <= len(hits) <= 12
    model = SemanticGPMap(GPOccupancyMap(**FAST)).fit(scans)
    assert model.classes_.tolist() == [A, B, C]
    assert model.prior_[2] < 0.05
    q = model.predict_class_proba(hits)
    assert np.all(np.argmax(q, axis=1) == 2), q
    proba = model.predict_proba(hits)
    np.testing.assert_allclose(
        proba[:, 1:].sum(axis=1), model.occupancy_.predict_proba(hits), atol=1e-12
    )
