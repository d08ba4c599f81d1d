"""Street scenes: the Fig. 1 street (every building facing a driven road, occlusion behind cars
and in side streets, coverage near the data) and the harder town block."""

import numpy as np
import pytest

from gpom.baselines.log_odds import OccupancyGridMap
from gpom.core.grid import grid_shape
from gpom.demos.common import score
from gpom.sim import DENSE, REGIMES, World, poses_along, street, visibility
from gpom.sim import town as town_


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


def _outline(rect, step: float = 0.25) -> np.ndarray:
    """Points along a rectangle's edges."""
    x0, y0, x1, y1 = rect
    xs, ys = np.arange(x0, x1 + 1e-9, step), np.arange(y0, y1 + 1e-9, step)
    return np.concatenate(
        [
            np.column_stack([xs, np.full_like(xs, y0)]),
            np.column_stack([xs, np.full_like(xs, y1)]),
            np.column_stack([np.full_like(ys, x0), ys]),
            np.column_stack([np.full_like(ys, x1), ys]),
        ]
    )


@pytest.fixture(scope="module", params=[0, 5])
def seed(request) -> int:
    return request.param


@pytest.fixture(scope="module")
def town(seed) -> World:
    return town_(seed)


@pytest.fixture(scope="module")
def fig1(seed) -> World:
    return street(seed)


# ------------------------------------------------------------------ street
def test_street_is_deterministic_and_seed_dependent(fig1, seed):
    again = street(seed)
    assert np.array_equal(fig1.occupied, again.occupied)
    assert np.array_equal(fig1.paths["vehicle"], again.paths["vehicle"])
    other = street(11)
    assert fig1.shape != other.shape or np.mean(fig1.occupied != other.occupied) > 0.05


def test_street_size_and_content(fig1):
    x0, y0, x1, y1 = fig1.extent
    assert 130 <= x1 - x0 <= 155 and 55 <= y1 - y0 <= 72
    assert 0.25 < fig1.occupied.mean() < 0.5
    assert len(fig1.features["roads"]) == 4
    assert len(fig1.features["side_streets"]) == 5
    assert len(fig1.features["buildings"]) >= 30
    for b in fig1.features["buildings"]:  # solid buildings (an L-shape fills most of its box)
        assert fig1.is_occupied(_cells_in(fig1, b, 0.25)).mean() > 0.6
    cars = fig1.features["parked_cars"]
    assert len(cars) >= 30
    lanes = np.concatenate([fig1.features["roads"], fig1.features["side_streets"]])
    for car in cars:
        dims = sorted([car[2] - car[0], car[3] - car[1]])
        assert 1.6 < dims[0] < 2.0 and 4.1 < dims[1] < 4.9
        on_lane = (lanes[:, :2] <= car[:2]).all(axis=1) & (lanes[:, 2:] >= car[2:]).all(axis=1)
        assert on_lane.any()
    # cars park in the side streets too: what lies behind them there is hidden from the roads
    in_side = [
        any((s[:2] <= c[:2]).all() and (s[2:] >= c[2:]).all() for c in cars)
        for s in fig1.features["side_streets"]
    ]
    assert sum(in_side) >= 2


def test_street_path_drives_the_roads_and_never_a_side_street(fig1):
    path = fig1.paths["vehicle"]
    poses = poses_along(path, 0.5)
    assert not fig1.is_occupied(poses[:, :2]).any()
    ring = 1.5 * np.stack(
        [np.cos(np.linspace(0, 2 * np.pi, 16)), np.sin(np.linspace(0, 2 * np.pi, 16))], 1
    )
    assert not fig1.is_occupied((poses[:, None, :2] + ring[None]).reshape(-1, 2)).any()
    roads = fig1.features["roads"]
    xy = poses[:, None, :2]
    on_road = (xy >= roads[None, :, :2]) & (xy <= roads[None, :, 2:])
    assert on_road.all(axis=2).any(axis=1).all()
    for s in fig1.features["side_streets"]:
        inside = (poses[:, :2] > s[:2]).all(axis=1) & (poses[:, :2] < s[2:]).all(axis=1)
        assert not inside.any()
        # ... but passes its mouth: some point of the side street within 8 m of the path
        assert _distance_to_polyline(_outline(s), path).min() < 8.0


def test_street_every_building_faces_a_driven_road(fig1):
    path = fig1.paths["vehicle"]
    for b in fig1.features["buildings"]:
        # a face of the building within a road's half width, its sidewalk and a setback
        assert _distance_to_polyline(_outline(b), path).min() < 9.0, b


def _sensed(world: World, regime: str, resolution: float, seed: int = 0):
    shape, origin = grid_shape(world.extent, resolution)
    truth = world.truth_at(origin, resolution, shape)
    scans = REGIMES[regime].simulate(world, "vehicle", rng=seed)
    grid = OccupancyGridMap(resolution=resolution).fit(scans, bounds=world.extent)
    hits = visibility.hit_cells(scans, origin, resolution, shape)
    return truth, scans, grid.observed_, hits, shape, origin


@pytest.mark.parametrize("seed", [0, 1])
def test_street_is_covered_near_its_data_and_still_hides_space(seed):
    """Occupied cells within 8 m of a hit: >= 90% dense, >= 80% sparse; a map perfect within
    8 m of the data and p = 0.5 beyond scores FPR <= 0.02 at TPR 0.95 (dense); and yet the
    inside of buildings, some pavement behind cars and side streets' depths stay hidden."""
    world = street(seed, resolution=0.1)
    res = 0.5
    # regime, least coverage, least hidden free area [m^2] behind cars and in side streets
    for regime, least, cars, sides in (("dense", 0.90, 40.0, 1.0), ("sparse", 0.80, 150.0, 20.0)):
        truth, scans, observed, hits, shape, origin = _sensed(world, regime, res, seed)
        assert visibility.coverage(truth, hits, res, 8.0) >= least, regime
        visible = visibility.visible_cells(world, scans, origin, res, shape)
        kinds = visibility.occluded_kinds(world, origin, res, shape, ~visible & ~observed)
        assert kinds["buildings"].sum() * res**2 > 3000.0  # m^2 inside buildings
        assert kinds["behind_cars"][~truth].sum() * res**2 > cars, regime
        assert kinds["side_streets"][~truth].sum() * res**2 > sides, regime
        if regime == "dense":
            oracle = visibility.oracle_probability(truth, observed, res, 8.0)
            assert score(truth, oracle)[0]["fpr_at_tpr95"] <= 0.02


def test_town_is_not_covered_near_its_data():
    """The same measure on the town block: much of it lies far from any hit (the test above
    can fail)."""
    world = town_(0, resolution=0.1)
    truth, _, observed, hits, *_ = _sensed(world, "dense", 0.5)
    assert visibility.coverage(truth, hits, 0.5, 8.0) < 0.8
    oracle = visibility.oracle_probability(truth, observed, 0.5, 8.0)
    assert score(truth, oracle)[0]["fpr_at_tpr95"] > 0.05


# ------------------------------------------------------------------ town
def test_town_is_deterministic_and_seed_dependent(town, seed):
    again = town_(seed)
    assert np.array_equal(town.occupied, again.occupied)
    assert np.array_equal(town.paths["vehicle"], again.paths["vehicle"])
    other = town_(11)
    assert not np.array_equal(town.occupied, other.occupied)
    assert np.mean(town.occupied != other.occupied) > 0.05


def test_town_size_and_content(town):
    x0, y0, x1, y1 = town.extent
    assert x1 - x0 >= 100 and y1 - y0 >= 100
    assert 0.15 < town.occupied.mean() < 0.6
    assert len(town.features["buildings"]) >= 20
    assert len(town.features["side_streets"]) >= 2
    for b in town.features["buildings"]:  # solid buildings: interiors are occupied
        inside = town.is_occupied(_cells_in(town, b, 0.25))
        assert inside.mean() > 0.6


def test_town_has_parked_cars_on_roads(town):
    cars = town.features["parked_cars"]
    assert len(cars) >= 20
    lanes = np.concatenate([town.features["roads"], town.features["side_streets"]])
    for car in cars:
        dims = sorted([car[2] - car[0], car[3] - car[1]])
        assert 1.6 < dims[0] < 2.0 and 4.1 < dims[1] < 4.9
        inner = (car[0] + 0.05, car[1] + 0.05, car[2] - 0.05, car[3] - 0.05)  # one fine cell in
        assert town.is_occupied(_cells_in(town, inner, 0.2)).all()
        on_road = (
            (lanes[:, 0] <= car[0])
            & (lanes[:, 1] <= car[1])
            & (lanes[:, 2] >= car[2])
            & (lanes[:, 3] >= car[3])
        )
        assert on_road.any()


def test_town_path_runs_in_free_space(town):
    path = town.paths["vehicle"]
    poses = poses_along(path, 0.5)
    assert not town.is_occupied(poses[:, :2]).any()
    # at least 1 m of clearance all along
    ring = 1.0 * np.stack(
        [np.cos(np.linspace(0, 2 * np.pi, 16)), np.sin(np.linspace(0, 2 * np.pi, 16))], 1
    )
    around = (poses[:, None, :2] + ring[None]).reshape(-1, 2)
    assert not town.is_occupied(around).any()


def test_town_leaves_free_road_cells_out_of_sensor_range(town):
    path = town.paths["vehicle"]
    road_pts = np.concatenate([_cells_in(town, r, 1.0) for r in town.features["roads"]])
    road_pts = road_pts[~town.is_occupied(road_pts)]
    dist = _distance_to_polyline(road_pts, path)
    far = dist > DENSE.max_range
    assert far.sum() > 100  # many free road cells are never within 30 m of the path
    assert (dist < 10).sum() > 100  # ... and many are close to it
    south = _cells_in(town, town.regions["south"], 2.0)
    assert _distance_to_polyline(south, path).min() > DENSE.max_range


# ------------------------------------------------------------------ semantic truth
#: The rasters before street scenes had classes (sha256 of the packed bits): labels change no
#: geometry.
DIGESTS = {
    ("street", 0): "fbdceb70549183a7",
    ("street", 5): "b49da8e5e17d4fdd",
    ("town", 0): "d51031a224c96859",
    ("town", 5): "9560aae993755aec",
}


def _digest(occupied: np.ndarray) -> str:
    import hashlib

    return hashlib.sha256(np.packbits(np.ascontiguousarray(occupied)).tobytes()).hexdigest()[:16]


@pytest.mark.parametrize("kind", ["street", "town"])
def test_labels_are_buildings_and_vehicles(kind, fig1, town, seed):
    from gpom.sim import STREET_CLASSES

    world = fig1 if kind == "street" else town
    assert _digest(world.occupied) == DIGESTS[(kind, seed)]
    assert world.classes == STREET_CLASSES == {1: "building", 2: "vehicle"}
    np.testing.assert_array_equal(world.labels > 0, world.occupied)
    assert set(np.unique(world.labels)) == {0, 1, 2}
    cars = world.features["parked_cars"]
    centres = np.column_stack([0.5 * (cars[:, 0] + cars[:, 2]), 0.5 * (cars[:, 1] + cars[:, 3])])
    assert np.all(world.label_at(centres) == 2)
    # every vehicle cell lies in a parked car, every other occupied cell is a building's
    ys, xs = np.nonzero(world.labels == 2)
    px = world.origin[0] + (xs + 0.5) * world.resolution
    py = world.origin[1] + (ys + 0.5) * world.resolution
    in_car = np.zeros(px.size, dtype=bool)
    for x0, y0, x1, y1 in cars:
        in_car |= (px >= x0 - 1e-9) & (px < x1) & (py >= y0 - 1e-9) & (py < y1)
    assert in_car.all()
    b = world.features["buildings"]
    centres = np.column_stack([0.5 * (b[:, 0] + b[:, 2]), 0.5 * (b[:, 1] + b[:, 3])])
    got = world.label_at(centres)
    assert np.all(got[got > 0] == 1) and (got == 1).mean() > 0.8  # (an L-shape's notch is free)
