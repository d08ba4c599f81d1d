"""Simulated worlds: raster rules, determinism, and the features the experiments rely on."""

import numpy as np
import pytest

from gpom.errors import InputError
from gpom.sim import TWO_PLATFORM_REGIMES, World, poses_along, two_platform


def _distance_to_polyline(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    a, b = path[:-1], path[1:]
    ab = b - a
    ap = points[:, None, :] - a[None]
    u = np.clip(np.sum(ap * ab, axis=-1) / np.sum(ab * ab, axis=-1), 0.0, 1.0)
    closest = a[None] + u[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=-1).min(axis=1)


def _cells_in(world: World, rect, step: float = 0.5) -> np.ndarray:
    xs = np.arange(rect[0] + step / 2, rect[2], step)
    ys = np.arange(rect[1] + step / 2, rect[3], step)
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel()])


@pytest.fixture(scope="module", params=[0, 5])
def seed(request) -> int:
    return request.param


@pytest.fixture(scope="module")
def yard(seed) -> World:
    return two_platform(seed)


# ------------------------------------------------------------------ World basics
def test_fill_rectangle_uses_cell_centres():
    w = World.empty((0.0, 0.0, 1.0, 1.0), resolution=0.1)
    assert w.shape == (10, 10)
    w.fill_rectangle(0.2, 0.3, 0.5, 0.4)  # columns 2..4, row 3
    rows, cols = np.nonzero(w.occupied)
    assert set(rows) == {3}
    assert set(cols) == {2, 3, 4}
    # thinner than a cell: the cell under its middle
    w2 = World.empty((0.0, 0.0, 1.0, 1.0), resolution=0.1).fill_rectangle(0.52, 0.0, 0.54, 1.0)
    assert np.array_equal(np.unique(np.nonzero(w2.occupied)[1]), [5])


def test_is_occupied_and_outside_is_free():
    w = World.empty((-1.0, -1.0, 1.0, 1.0), resolution=0.05).fill_circle(0.0, 0.0, 0.5)
    pts = np.array([[0.0, 0.0], [0.45, 0.0], [0.6, 0.0], [5.0, 0.0], [-1.01, 0.0], [0.0, 0.99]])
    assert w.is_occupied(pts).tolist() == [True, True, False, False, False, False]
    assert w.extent == pytest.approx((-1.0, -1.0, 1.0, 1.0))
    # area of the rasterised disc within a few cells of pi r^2
    area = w.occupied.sum() * w.resolution**2
    assert area == pytest.approx(np.pi * 0.25, abs=0.02)


def test_truth_at_any_fine_cell_rule():
    w = World.empty((0.0, 0.0, 2.0, 2.0), resolution=0.05)
    w.occupied[13, 27] = True  # one fine cell: centre (1.375, 0.675)
    coarse = w.truth_at((0.0, 0.0), 0.5, (4, 4))
    assert coarse.sum() == 1 and coarse[1, 2]
    # a grid shifted by a quarter cell and reaching outside the world
    shifted = w.truth_at((-0.25, -0.25), 0.5, (6, 6))
    assert shifted.sum() == 1 and shifted[1, 3]
    # finer than the raster: sampled at the cell centres
    fine = w.truth_at((1.35, 0.65), 0.01, (5, 5))
    assert fine.all()
    # same resolution and origin: identity
    assert np.array_equal(w.truth_at(w.origin, w.resolution, w.shape), w.occupied)


def test_world_rejects_bad_input():
    with pytest.raises(InputError, match="occupied"):
        World(np.zeros(5, dtype=bool))
    with pytest.raises(InputError, match="resolution"):
        World(np.zeros((2, 2), dtype=bool), resolution=0.0)
    with pytest.raises(InputError, match="paths"):
        World(np.zeros((2, 2), dtype=bool), paths={"p": np.zeros((1, 2))})
    with pytest.raises(InputError, match="extent"):
        World.empty((0.0, 0.0, -1.0, 1.0))
    with pytest.raises(InputError, match="points"):
        World.empty((0.0, 0.0, 1.0, 1.0)).is_occupied(np.zeros((3, 3)))


# ------------------------------------------------------------------ two platforms
def test_two_platform_is_deterministic_and_seed_dependent(yard, seed):
    assert np.array_equal(yard.occupied, two_platform(seed).occupied)
    assert not np.array_equal(yard.occupied, two_platform(11).occupied)


def test_two_platform_layout(yard):
    x0, y0, x1, y1 = yard.extent
    assert 60 <= x1 - x0 <= 80 and 40 <= y1 - y0 <= 60
    assert set(yard.paths) == {"platform_1", "platform_2"}
    assert set(TWO_PLATFORM_REGIMES) == set(yard.paths)
    for name, path in yard.paths.items():
        poses = poses_along(path, 0.25)
        assert not yard.is_occupied(poses[:, :2]).any(), name
    # platform 1 stays on the left; platform 2 goes further right
    assert yard.paths["platform_1"][:, 0].max() < 30
    assert yard.paths["platform_2"][:, 0].max() > 60
    # the lower-right region is beyond both platforms' sensor range
    pts = _cells_in(yard, yard.regions["unscanned"], 0.5)
    for name, path in yard.paths.items():
        reach = TWO_PLATFORM_REGIMES[name].max_range
        assert _distance_to_polyline(pts, path).min() > reach, name
    # the right part is beyond platform 1's range
    right = _cells_in(yard, yard.regions["platform_2_only"], 0.5)
    assert _distance_to_polyline(right, yard.paths["platform_1"]).min() > 15.0
    # obstacles in every region
    for region in ("platform_1", "platform_2_only", "unscanned"):
        rx0, ry0, rx1, ry1 = yard.regions[region]
        inner = (rx0 + 1, ry0 + 1, rx1 - 1, ry1 - 1)
        assert yard.is_occupied(_cells_in(yard, inner, 0.1)).mean() > 0.01, region


# ------------------------------------------------------------------ semantic truth
def test_fills_carry_their_class():
    w = World.empty((0.0, 0.0, 2.0, 1.0), resolution=0.1)
    assert w.labels is None
    w.fill_rectangle(0.0, 0.0, 0.5, 1.0)  # before any class: reads class 1
    w.fill_rectangle(1.0, 0.0, 1.5, 0.5, label=3).fill_circle(1.5, 0.75, 0.2, label=2)
    assert w.labels.dtype == np.uint8
    assert w.label_at(np.array([[0.25, 0.5], [1.25, 0.25], [1.5, 0.75], [0.75, 0.5]])).tolist() == [
        1,
        3,
        2,
        0,
    ]
    w.fill_rectangle(1.0, 0.0, 1.2, 0.5, value=False)  # made free: loses its class
    assert w.label_at(np.array([1.05, 0.25])) == 0
    w.label_rectangle(0.0, 0.0, 2.0, 0.3, label=4)  # relabels only occupied cells
    assert w.label_at(np.array([[0.25, 0.05], [0.75, 0.05], [0.25, 0.5]])).tolist() == [4, 0, 1]
    assert w.label_at(np.array([[-1.0, 0.5], [5.0, 5.0]])).tolist() == [0, 0]  # outside: free
    np.testing.assert_array_equal(w.label_raster() > 0, w.occupied)
    # an unlabelled world, and cells edited through ``occupied``, read class 1
    plain = World.empty((0.0, 0.0, 1.0, 1.0), resolution=0.1).fill_rectangle(0.0, 0.0, 0.3, 0.3)
    np.testing.assert_array_equal(plain.label_raster(), plain.occupied.astype(np.uint8))
    w.occupied[9, 19] = True
    assert w.label_at(np.array([1.95, 0.95])) == 1
    w.occupied[0, 0] = False
    assert w.label_at(np.array([0.05, 0.05])) == 0
    np.testing.assert_array_equal(w.label_raster() > 0, w.occupied)


def test_labels_at_follows_truth_at_by_majority():
    w = World.empty((0.0, 0.0, 2.0, 2.0), resolution=0.05, classes={1: "a", 2: "b"})
    w.fill_rectangle(0.0, 0.0, 0.6, 1.0, label=1).fill_rectangle(0.6, 0.0, 1.0, 1.0, label=2)
    w.fill_rectangle(1.5, 1.5, 1.55, 1.55, label=2)  # one fine cell
    g = w.labels_at((0.0, 0.0), 1.0, (2, 2))
    assert g.tolist() == [[1, 0], [0, 2]]  # 12 columns of class 1 against 8 of class 2
    for res, shape in ((0.2, (10, 10)), (0.5, (5, 6)), (0.03, (70, 70))):
        np.testing.assert_array_equal(
            w.labels_at((-0.1, 0.0), res, shape) > 0, w.truth_at((-0.1, 0.0), res, shape)
        )
    ties = World.empty((0.0, 0.0, 0.1, 0.05), resolution=0.05)
    ties.fill_rectangle(0.0, 0.0, 0.05, 0.05, label=3).fill_rectangle(0.05, 0.0, 0.1, 0.05, label=2)
    assert ties.labels_at((0.0, 0.0), 0.1, (1, 1)).tolist() == [[2]]  # a tie: the smaller id


def test_labels_reject_bad_input():
    with pytest.raises(InputError, match="labels"):
        World(np.zeros((2, 2), dtype=bool), labels=np.zeros((3, 2), dtype=int))
    with pytest.raises(InputError, match="labels"):
        World(np.zeros((2, 2), dtype=bool), labels=np.full((2, 2), 300))
    with pytest.raises(InputError, match="classes"):
        World(np.zeros((2, 2), dtype=bool), classes={0: "free"})
    with pytest.raises(InputError, match="label"):
        World.empty((0.0, 0.0, 1.0, 1.0)).fill_rectangle(0.0, 0.0, 0.5, 0.5, label=0)


def test_two_platform_labels(yard):
    from gpom.sim import YARD_CLASSES

    assert yard.classes == YARD_CLASSES
    np.testing.assert_array_equal(yard.labels > 0, yard.occupied)
    assert set(np.unique(yard.labels)) == {0, 1, 2, 3, 4}
    assert yard.label_at(np.array([[0.1, 10.0], [71.9, 30.0]])).tolist() == [1, 1]  # outer walls
    # each obstacle's centre has the class of its kind: pillars are the square bounding boxes
    for x0, y0, x1, y1 in yard.features["obstacles"]:
        cls = int(yard.label_at(np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])))
        if np.isclose(x1 - x0, y1 - y0, rtol=1e-9):
            assert cls == 3
        elif min(x1 - x0, y1 - y0) == pytest.approx(0.4):
            assert cls == 1
        else:
            assert cls in (2, 4)


#: The rasters before worlds had classes (sha256 of the packed bits): labels change no geometry.
YARD_DIGESTS = {0: "f72d7af72a59b8a8", 5: "0af0b1b00fbad54b"}


def _digest(occupied: np.ndarray) -> str:
    import hashlib

    return hashlib.sha256(np.packbits(np.ascontiguousarray(occupied)).tobytes()).hexdigest()[:16]


def test_two_platform_geometry_is_unchanged(yard, seed):
    assert _digest(yard.occupied) == YARD_DIGESTS[seed]
