"""The confusion model of a segmentation network's labels: its swap rate against its target, the
rise with range and on class boundaries, the confusion neighbourhoods, seeding, and the class
probabilities (rows sum to 1, the noisy label on top)."""

import numpy as np
import pytest

from gpom.core.scan import Scan, SensorModel
from gpom.errors import InputError
from gpom.sim import (
    DENSE,
    FAMILIES,
    FLOORPLAN_CLASSES,
    FLOORPLAN_CONFUSION,
    STREET_CLASSES,
    SensingRegime,
    boundary_beams,
    floor_plan,
    noisy_labels,
    street,
    swap_probabilities,
)
from gpom.sim.rooms3d import LIDAR16, ROOMS_CLASSES, path_poses, rooms, simulate

RNG = np.random.default_rng(20240611)
SENSOR = SensorModel(range_std=0.0, max_range=20.0)


def _scans(labels: np.ndarray, ranges: np.ndarray, per_scan: int = 1000) -> list[Scan]:
    """Planar scans of ``per_scan`` beams each (a half circle of bearings)."""
    bearings = np.linspace(-np.pi / 2, np.pi / 2, per_scan)
    return [
        Scan(
            np.zeros(3),
            ranges[i : i + per_scan],
            bearings,
            sensor=SENSOR,
            labels=labels[i : i + per_scan],
        )
        for i in range(0, labels.size, per_scan)
    ]


def _within(measured: float, p: np.ndarray, sigmas: float = 4.0) -> bool:
    """``measured`` (the share of ``p.size`` Bernoulli(p) draws that came up) is within
    ``sigmas`` standard deviations of its expectation."""
    sd = np.sqrt(np.sum(p * (1 - p))) / p.size
    return abs(measured - p.mean()) <= sigmas * sd


def _stack(scans, attr="labels"):
    return np.concatenate([getattr(s, attr) for s in scans])


@pytest.fixture(scope="module")
def street_scans():
    return DENSE.simulate(street(0), "vehicle", rng=0)


@pytest.fixture(scope="module")
def floor_scans():
    w = floor_plan(0)
    c = w.regions["corridor"]
    path = np.array([[c[0] + 0.5, 0.5 * (c[1] + c[3])], [c[2] - 0.5, 0.5 * (c[1] + c[3])]])
    regime = SensingRegime("fp", spacing=0.25, n_beams=360, fov=2 * np.pi, max_range=8.0)
    return regime.simulate(w, path, rng=0)


@pytest.fixture(scope="module")
def room_scans():
    w = rooms(0)
    return simulate(w, path_poses(w, 1.0)[::2], LIDAR16, rng=0)


# ------------------------------------------------------------------ the swap rate
@pytest.mark.parametrize("family", ["street", "floorplan", "rooms"])
def test_swap_rate_is_its_target(family, street_scans, floor_scans, room_scans):
    scans = {"street": street_scans, "floorplan": floor_scans, "rooms": room_scans}[family]
    noisy = noisy_labels(scans, family, rng=1)
    hit = np.concatenate([s.hit_mask() for s in scans])
    swapped = (_stack(scans) != _stack(noisy))[hit]
    p = np.concatenate(swap_probabilities(scans))[hit]
    assert hit.sum() > 20_000
    assert 0.1 <= p.mean() <= 0.35
    assert _within(swapped.mean(), p)
    # only hits are touched, and no-returns keep -1
    np.testing.assert_array_equal(_stack(noisy)[~hit], _stack(scans)[~hit])
    assert np.all(_stack(noisy)[~hit] == -1)


def test_swap_rate_grows_with_range_from_base_to_base_plus_slope():
    n = 200_000
    ranges = RNG.uniform(0.0, SENSOR.max_range * 0.999, n)
    labels = np.ones(n, dtype=np.int64)  # one class: no boundaries
    scans = _scans(labels, ranges)
    noisy = noisy_labels(scans, FLOORPLAN_CLASSES, rng=2)
    swapped = _stack(noisy) != 1
    frac = ranges / SENSOR.max_range
    p = 0.1 + 0.1 * frac
    np.testing.assert_allclose(np.concatenate(swap_probabilities(scans)), p)
    rates = []
    for lo, hi in ((0.0, 0.1), (0.45, 0.55), (0.9, 1.0)):
        sel = (frac >= lo) & (frac < hi)
        assert _within(swapped[sel].mean(), p[sel])
        rates.append(swapped[sel].mean())
    assert rates[0] < rates[1] < rates[2]
    assert rates[0] == pytest.approx(0.105, abs=0.01)
    assert rates[2] == pytest.approx(0.195, abs=0.01)
    # beyond the sensor's range (no-returns) nothing changes; the slope and base are settable
    flat = noisy_labels(scans, FLOORPLAN_CLASSES, rng=2, base=0.3, range_slope=0.0)
    assert _within(np.mean(_stack(flat) != 1), np.full(n, 0.3))


def test_boundaries_raise_the_swap_rate():
    n = 100_000
    ranges = np.full(n, 5.0)
    alternating = np.where(np.arange(n) % 2 == 0, 1, 2).astype(np.int64)  # every beam on one
    blocks = np.where((np.arange(n) // 500) % 2 == 0, 1, 2).astype(np.int64)  # few are
    a, b = _scans(alternating, ranges), _scans(blocks, ranges)
    on = np.concatenate([boundary_beams(s) for s in a])
    assert on.all()
    few = np.concatenate([boundary_beams(s) for s in b])
    assert 0 < few.mean() < 0.01
    p_on = 0.1 + 0.1 * 0.25 + 0.15
    rate_on = np.mean(_stack(noisy_labels(a, STREET_CLASSES, rng=3)) != alternating)
    rate_off = np.mean(_stack(noisy_labels(b, STREET_CLASSES, rng=3)) != blocks)
    assert _within(rate_on, np.full(n, p_on))
    assert rate_off < rate_on - 0.1
    # a no-return between two hits is no boundary; a full circle wraps round
    s = Scan(
        np.zeros(3),
        np.array([1.0, np.inf, 1.0, 1.0]),
        np.linspace(-np.pi, np.pi, 4, endpoint=False),
        sensor=SENSOR,
        labels=np.array([1, -1, 1, 2]),
    )
    assert boundary_beams(s).tolist() == [True, False, True, True]


def test_the_wrong_label_comes_from_the_confusion_neighbourhood(floor_scans):
    n = 200_000
    for true, hood in FLOORPLAN_CONFUSION.items():
        scans = _scans(np.full(n, true, dtype=np.int64), np.full(n, 4.0))
        got = _stack(noisy_labels(scans, "floorplan", rng=true))
        wrong = got[got != true]
        assert set(np.unique(wrong)) <= set(hood)
        total = sum(hood.values())
        for other, weight in hood.items():
            share = np.mean(wrong == other)
            sd = np.sqrt(weight / total * (1 - weight / total) / wrong.size)
            assert abs(share - weight / total) < 5 * sd + 1e-12, (true, other)
    # on the simulated floor plan too: every swap is to a confusable class
    truth, noisy = _stack(floor_scans), _stack(noisy_labels(floor_scans, "floorplan", rng=4))
    for t, g in zip(truth[truth != noisy], noisy[truth != noisy], strict=True):
        assert g in FLOORPLAN_CONFUSION[int(t)]
    # a table of one's own: a confusion mapping or list, or every other class equally
    one = _scans(np.full(n, 1, dtype=np.int64), np.full(n, 4.0))
    got = _stack(noisy_labels(one, {1: "a", 2: "b", 3: "c"}, rng=5))
    assert set(np.unique(got)) == {1, 2, 3}
    assert np.mean(got == 2) == pytest.approx(np.mean(got == 3), abs=0.01)
    got = _stack(noisy_labels(one, {1: "a", 2: "b", 3: "c"}, rng=5, confusion={1: [3]}))
    assert set(np.unique(got)) == {1, 3}
    got = _stack(noisy_labels(one, {1: "a", 2: "b"}, rng=5, confusion={2: {1: 1.0}}))
    assert np.all(got == 1)  # a class with no neighbourhood is never swapped


# ------------------------------------------------------------------ seeding and purity
def test_seeded_and_pure(street_scans):
    scans = street_scans[:40]
    before = [s.labels.copy() for s in scans]
    a = noisy_labels(scans, "street", rng=7, probabilities=True)
    b = noisy_labels(scans, "street", rng=np.random.default_rng(7), probabilities=True)
    c = noisy_labels(scans, "street", rng=8)
    for s, x, y, lab in zip(scans, a, b, before, strict=True):
        np.testing.assert_array_equal(x.labels, y.labels)
        np.testing.assert_array_equal(x.label_probabilities, y.label_probabilities)
        np.testing.assert_array_equal(s.labels, lab)  # the input is left alone
        assert x.ranges is s.ranges and x.pose is s.pose and x.sensor is s.sensor
        assert x.timestamp == s.timestamp and s.label_probabilities is None
    assert not np.array_equal(_stack(a), _stack(c))


# ------------------------------------------------------------------ probabilities
@pytest.mark.parametrize("family", ["street", "floorplan", "rooms"])
def test_probabilities_sum_to_one_with_the_noisy_label_on_top(
    family, street_scans, floor_scans, room_scans
):
    scans = {"street": street_scans, "floorplan": floor_scans, "rooms": room_scans}[family]
    classes = FAMILIES[family][0]
    ids = np.array(sorted(classes))
    noisy = noisy_labels(scans, family, rng=9, probabilities=True)
    chances = swap_probabilities(scans)
    for s, p in zip(noisy, chances, strict=True):
        probs = s.label_probabilities
        assert probs.shape == (s.n_beams, len(classes))
        np.testing.assert_allclose(probs.sum(axis=1), 1.0, atol=1e-12)
        assert np.all(probs > 0)
        hit = s.hit_mask()
        np.testing.assert_array_equal(ids[np.argmax(probs[hit], axis=1)], s.labels[hit])
        top = probs[hit].max(axis=1)
        np.testing.assert_allclose(top, 0.99 * (1 - p[hit]) + 0.01 / len(classes))
        np.testing.assert_allclose(probs[~hit], 1.0 / len(classes))


def test_probabilities_are_about_calibrated_where_swaps_balance():
    """Two classes in equal numbers, each mistaken for the other: the top probability is the
    chance the label is right."""
    n = 200_000
    ranges = RNG.uniform(0.0, SENSOR.max_range * 0.999, n)
    labels = np.where((np.arange(n) // 1000) % 2 == 0, 1, 2).astype(np.int64)
    scans = _scans(labels, ranges)
    noisy = noisy_labels(scans, STREET_CLASSES, rng=10, probabilities=True, floor=0.0)
    top = _stack(noisy, "label_probabilities").max(axis=1)
    right = _stack(noisy) == labels
    for lo, hi in ((0.8, 0.85), (0.85, 0.9)):
        sel = (top >= lo) & (top < hi)
        assert right[sel].mean() == pytest.approx(top[sel].mean(), abs=0.01)


def test_rooms_probabilities_cover_every_class(room_scans):
    s = noisy_labels(room_scans[:1], ROOMS_CLASSES, rng=0, probabilities=True)[0]
    assert s.label_probabilities.shape[1] == len(ROOMS_CLASSES) == 8


def test_rejects_bad_input(street_scans):
    bare = Scan(np.zeros(3), np.ones(3), np.zeros(3))
    with pytest.raises(InputError, match="labels"):
        noisy_labels([bare], "street")
    with pytest.raises(InputError, match="not one of"):
        noisy_labels(street_scans[:1], "forest")
    with pytest.raises(InputError, match="classes"):
        noisy_labels(street_scans, {1: "building"})  # vehicles hit, not in the table
    with pytest.raises(InputError, match="max_swap"):
        noisy_labels(street_scans[:1], "street", max_swap=0.6, probabilities=True)
    with pytest.raises(InputError, match="base"):
        noisy_labels(street_scans[:1], "street", base=-0.1)
    with pytest.raises(InputError, match="confusion"):
        noisy_labels(street_scans[:1], "street", confusion={1: {7: 1.0}})
