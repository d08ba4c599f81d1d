"""Growing a fitted map: update scan by scan, merge two maps, refresh the hyperparameters."""

import pickle

import numpy as np
import pytest

from gpom import GPOccupancyMap
from gpom.core.map_state import exponential_keys
from gpom.errors import InputError, NotFittedError
from scenes import room_scans

FAST = dict(quadrature_points=2, max_points=150, fit_points=80, n_restarts=0, free_spacing=0.6)
NOISY = dict(pose_std=(0.03, 0.03, 0.01), range_std=0.02)


@pytest.fixture(scope="module")
def scans():
    # 24 scans: enough for a PLSC on held-out scans; tiles capped (max_points) near the walls
    return room_scans(n_poses=24, n_beams=90, seed=3, **NOISY)


@pytest.fixture(scope="module")
def batch(scans):
    return GPOccupancyMap(**FAST).fit(scans)


def _same_fit(model, like):
    """``model`` with ``like``'s hyperparameters and PLSC (before any query)."""
    model.kernel_, model.noise_, model.classifier_ = like.kernel_, like.noise_, like.classifier_
    return model


def _by_key(model):
    order = np.argsort(model.state_.keys)
    return model.state_.keys[order], model.training_.subset(order), model.priority_[order]


def _assert_same_points(a, b):
    ka, ta, pa = _by_key(a)
    kb, tb, pb = _by_key(b)
    np.testing.assert_array_equal(ka, kb)
    np.testing.assert_array_equal(ta.weight, tb.weight)  # counts of observations: exact
    np.testing.assert_array_equal(ta.y, tb.y)
    np.testing.assert_allclose(ta.mean, tb.mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ta.cov, tb.cov, rtol=0, atol=1e-15)
    np.testing.assert_allclose(pa, pb, rtol=1e-12)


X = np.random.default_rng(0).uniform(-3.5, 3.5, size=(400, 2))


def test_fit_then_update_gives_the_batch_map(scans, batch):
    online = GPOccupancyMap(**FAST).fit(scans[:7])
    online.update(scans[7:8]).update(scans[8:15]).update(scans[15:])
    _same_fit(online, batch)
    _assert_same_points(online, batch)
    p_batch = batch.predict_proba(X)
    p_online = online.predict_proba(X)
    assert np.max(np.abs(p_online - p_batch)) <= 1e-9
    assert np.ptp(p_batch) > 0.5  # the map is not flat: the comparison means something
    assert online.n_scans_ == len(scans)
    assert online.updates_["fitted_scans"] == 7 and online.updates_["updated_scans"] == 17
    assert online.updates_["hyperparameters"] == "as fitted"


def test_updates_one_scan_at_a_time_in_any_grouping(scans, batch):
    online = GPOccupancyMap(**FAST).fit(scans[:3])
    for s in scans[3:]:
        online.update([s])
    _assert_same_points(online, batch)


def test_points_and_priorities_do_not_depend_on_the_scans_order(scans):
    # the lattices are anchored at the first scan: it stays first
    order = np.r_[0, 1 + np.random.default_rng(1).permutation(len(scans) - 1)]
    a = GPOccupancyMap(**FAST).fit(scans)
    b = GPOccupancyMap(**FAST).fit([scans[i] for i in order])
    ka, _, pa = _by_key(a)
    kb, _, pb = _by_key(b)
    assert np.array_equal(ka, kb)
    np.testing.assert_allclose(pa, pb, rtol=1e-12)


def test_exponential_keys_are_a_pure_function_of_key_and_seed():
    keys = np.arange(200_000, dtype=np.int64) * 7919
    e = exponential_keys(keys, 0)
    np.testing.assert_array_equal(e[::-1], exponential_keys(keys[::-1], 0))
    assert not np.array_equal(e, exponential_keys(keys, 1))
    assert abs(e.mean() - 1.0) < 0.01 and abs(e.var() - 1.0) < 0.02  # standard exponential
    assert e.min() >= 0 and np.isfinite(e).all()


def test_update_refits_only_the_tiles_whose_data_changed():
    near, far = room_scans(n_poses=4, seed=1), room_scans(n_poses=2, shift=(30.0, 0.0), seed=2)
    model = GPOccupancyMap(optimize=False, **FAST).fit(near + far[:1])
    model.grid((-4, -4, 4, 4), 0.25)  # fills the cache with the near room's tiles
    cached = list(model.state_._gps)
    assert cached
    model.update(far[1:])  # seen only near (30, 0)
    assert list(model.state_._gps) == cached  # nothing near the first room changed
    model.update(near[:1])  # the same room again
    assert not model.state_._gps
    fresh = _same_fit(GPOccupancyMap(optimize=False, **FAST).fit(near + far + near[:1]), model)
    np.testing.assert_allclose(model.predict_proba(X), fresh.predict_proba(X), atol=1e-9)


def test_the_tile_cache_gives_the_same_bits_and_is_not_pickled(batch):
    p1 = batch.predict_proba(X)
    assert batch.state_._gps
    p2 = batch.predict_proba(X)
    np.testing.assert_array_equal(p1, p2)
    copy = pickle.loads(pickle.dumps(batch))
    assert not copy.state_._gps
    np.testing.assert_array_equal(copy.predict_proba(X), p1)
    batch.state_.forget()
    assert pickle.dumps(batch) == pickle.dumps(copy)


def test_merging_two_maps_gives_the_map_of_one_fit_on_both(scans):
    a_scans = scans[:12]
    b_scans = room_scans(n_poses=20, n_beams=90, seed=5, shift=(4.0, 1.0), **NOISY)
    a = GPOccupancyMap(**FAST).fit(a_scans)
    b = GPOccupancyMap(**FAST).fit(b_scans)
    both = _same_fit(GPOccupancyMap(**FAST).fit(a_scans + b_scans), a)
    merged = a.merge(b)
    _assert_same_points(merged, both)
    Y = np.random.default_rng(2).uniform(-3.5, 7.5, size=(400, 2))
    assert np.max(np.abs(merged.predict_proba(Y) - both.predict_proba(Y))) <= 1e-9
    assert merged.n_scans_ == 32 and merged.updates_["merged_scans"] == 20


def test_merge_refuses_maps_of_other_settings(scans):
    a = GPOccupancyMap(**FAST).fit(scans[:4])
    b = GPOccupancyMap(**dict(FAST, tile_size=3.0)).fit(scans[4:8])
    with pytest.raises(InputError, match="tile_size"):
        a.merge(b)
    with pytest.raises(NotFittedError):
        a.merge(GPOccupancyMap())
    with pytest.raises(NotFittedError):
        GPOccupancyMap().update(scans)


def test_refresh_on_a_schedule_is_warm_started_and_recorded(scans):
    model = GPOccupancyMap(refresh_every=8, **FAST).fit(scans[:4])
    before = model.kernel_.theta.copy()
    model.update(scans[4:10])  # 6 new scans: not yet
    assert model.updates_["refreshed_at"] == []
    np.testing.assert_array_equal(model.kernel_.theta, before)
    model.update(scans[10:12])
    assert model.updates_["refreshed_at"] == [12]
    assert model.updates_["hyperparameters"] == "refreshed"
    assert model.calibration_ == "leave-one-out"  # two scans: too few to hold out
    model.update(scans[12:])
    assert model.updates_["refreshed_at"] == [12, 24]
    p = model.predict_proba(X)
    assert np.all((p >= 0) & (p <= 1)) and np.ptp(p) > 0.5
    model.refresh()  # an explicit refresh has no scans to hold out
    assert model.calibration_ == "leave-one-out" and model.updates_["refreshed_at"][-1] == 24


def test_a_scheduled_refresh_calibrates_on_the_scans_it_has_not_seen(scans):
    from gpom.core.classifier import PLSC
    from gpom.evaluation import uniform_held_out_points

    model = GPOccupancyMap(refresh_every=8, **FAST).fit(scans[:4])
    twin = GPOccupancyMap(refresh_every=8, **FAST).fit(scans[:4])
    model.update(scans[4:])  # 20 scans: held out, as fit would
    assert model.calibration_ == "held-out" and model.updates_["refreshed_at"] == [24]
    # the same hyperparameters on the map before the update, predicted at the new scans'
    # test points: the PLSC fitted on those predictions is the refreshed map's
    twin.kernel_, twin.noise_ = model.kernel_, model.noise_
    points = uniform_held_out_points(scans[4:], seed=twin.random_state)
    mean, var = twin.predict(points.points)
    informed = mean != 0.0
    y = np.where(points.occupied, 1.0, -1.0)[informed]
    plsc = PLSC().fit(mean[informed], var[informed], y)
    p_model = model.classifier_.predict_proba(mean[informed], var[informed])
    p_twin = plsc.predict_proba(mean[informed], var[informed])
    assert np.max(np.abs(p_model - p_twin)) < 0.02


def test_an_update_without_usable_beams_changes_nothing(scans, batch):
    model = GPOccupancyMap(**FAST).fit(scans)
    empty = scans[0].__class__(
        scans[0].pose, np.full(3, np.nan), np.zeros(3), scans[0].pose_cov, scans[0].sensor
    )
    model.update([empty])
    assert model.n_scans_ == len(scans) + 1
    _assert_same_points(model, batch)
    assert model.training_.counts["invalid_beams"] == 3 + batch.training_.counts["invalid_beams"]


def test_a_coarser_free_lattice_keeps_updates_and_merges_exact(scans):
    coarse = dict(FAST, free_merge_resolution=0.2)
    batch = GPOccupancyMap(**coarse).fit(scans)
    online = GPOccupancyMap(**coarse).fit(scans[:9]).update(scans[9:15]).update(scans[15:])
    _assert_same_points(_same_fit(online, batch), batch)
    assert np.max(np.abs(online.predict_proba(X) - batch.predict_proba(X))) <= 1e-9
    other = room_scans(n_poses=10, n_beams=90, seed=5, shift=(4.0, 1.0), **NOISY)
    both = GPOccupancyMap(**coarse).fit(scans + other)
    merged = GPOccupancyMap(**coarse).fit(scans).merge(GPOccupancyMap(**coarse).fit(other))
    _assert_same_points(merged, both)
    fine = GPOccupancyMap(**FAST).fit(scans).training_
    free = batch.training_.y < 0
    assert free.sum() < 0.5 * (fine.y < 0).sum()  # fewer free points...
    np.testing.assert_array_equal(batch.training_.mean[~free], fine.mean[fine.y > 0])  # same hits
    assert batch.training_.weight.sum() == fine.weight.sum()  # ...carrying every observation
    with pytest.raises(InputError, match="free_merge_resolution"):
        GPOccupancyMap(**dict(FAST, free_merge_resolution=0.07)).fit(scans[:4])


def test_repose_refits_only_the_tiles_whose_scans_moved():
    """A pose graph moved some scans: the map of the same scans at the new poses, the tiles far
    from them keeping their GPs, and the predictions those of a map refitted everywhere."""
    from dataclasses import replace

    near, far = room_scans(n_poses=4, seed=1), room_scans(n_poses=2, shift=(30.0, 0.0), seed=2)
    scans = near + far
    model = GPOccupancyMap(optimize=False, **FAST).fit(scans)
    model.grid((-4, -4, 4, 4), 0.25)
    model.grid((26, -4, 34, 4), 0.25)
    near_tiles = {t for t in model.state_._gps if t[0] < 8}
    far_tiles = {t for t in model.state_._gps if t[0] >= 8}
    assert near_tiles and far_tiles
    version = {t: model.state_.data_version(np.array(t)) for t in near_tiles | far_tiles}
    model.repose(scans)  # nothing moved: every GP stays
    assert set(model.state_._gps) == near_tiles | far_tiles
    moved = list(scans)
    moved[-1] = replace(scans[-1], pose=scans[-1].pose + np.array([0.1, -0.05, 0.02]))
    model.repose(moved)
    assert set(model.state_._gps) == near_tiles  # the far room's tiles are refitted
    assert all(model.state_.data_version(np.array(t)) == version[t] for t in near_tiles)
    assert all(model.state_.data_version(np.array(t)) != version[t] for t in far_tiles)
    Y = np.vstack([X, X + np.array([30.0, 0.0])])
    p = model.predict_proba(Y)
    fresh = _same_fit(GPOccupancyMap(optimize=False, **FAST).fit(moved), model)
    np.testing.assert_allclose(p, fresh.predict_proba(Y), atol=1e-9)
    before = _same_fit(GPOccupancyMap(optimize=False, **FAST).fit(scans), model)
    assert np.max(np.abs(p - before.predict_proba(Y))) > 0.05  # the move is seen
    with pytest.raises(InputError, match="expected the map's 6 scans"):
        model.repose(moved[:-1])
