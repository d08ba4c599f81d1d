"""What the sensor reached: hit cells, distances, coverage, the oracle bound, visible and
occluded cells, checked on scenes whose answers are known."""

import numpy as np
import pytest

from gpom import Scan, SensorModel
from gpom.errors import InputError
from gpom.sim import World, cast_rays, visibility


def _scan(pose, bearings, world, max_range=10.0):
    sensor = SensorModel(max_range=max_range)
    ranges = cast_rays(world, np.asarray(pose[:2], float), pose[2] + bearings, max_range)
    return Scan(pose=pose, ranges=ranges, bearings=bearings, sensor=sensor)


@pytest.fixture
def wall_world():
    """A 20 m x 10 m yard with a block at x in [8.2, 9], y in [3, 7]."""
    return World.empty((0, 0, 20, 10), 0.05).fill_rectangle(8.2, 3, 9, 7)


def test_hit_cells_mark_the_beams_ends(wall_world):
    scan = _scan([2.0, 5.0, 0.0], np.array([0.0, 0.2, -0.2, np.pi / 2]), wall_world)
    hits = visibility.hit_cells([scan], (0.0, 0.0), 0.5, (20, 40))
    # three beams end on the block's face x = 8.2 (column 16: x in [8, 8.5)); the beam to +y
    # runs out of range: no hit
    rows, cols = np.nonzero(hits)
    assert set(cols) == {16} and len(rows) == 3
    off = 6.2 * np.tan(0.2)
    assert set(rows) == {10, int((5 + off) / 0.5), int((5 - off) / 0.5)}


def test_distance_and_coverage():
    mask = np.zeros((5, 7), dtype=bool)
    mask[2, 3] = True
    d = visibility.distance_to(mask, 0.5)
    assert d[2, 3] == 0 and d[2, 6] == pytest.approx(1.5) and d[0, 1] == pytest.approx(np.sqrt(2))
    assert np.isinf(visibility.distance_to(np.zeros((2, 2), bool), 1.0)).all()
    truth = np.zeros((5, 7), dtype=bool)
    truth[2, :] = True  # 7 occupied cells at 0 .. 1.5 m from the hit
    assert visibility.coverage(truth, mask, 0.5, 1.0) == pytest.approx(5 / 7)
    with pytest.raises(InputError):
        visibility.coverage(truth, mask[:4], 0.5, 1.0)


def test_oracle_is_right_near_the_data_and_half_beyond():
    truth = np.array([[True, False, True, False]])
    observed = np.array([[True, False, False, False]])
    p = visibility.oracle_probability(truth, observed, 1.0, 1.0)
    assert p.tolist() == [[1.0, 0.0, 0.5, 0.5]]


def test_visible_cells_agree_with_a_sight_line_to_each_cell(wall_world):
    """Against an independent reference: one ray cast from the sensor to every cell's centre
    (visible: in the field of view, within range, the ray reaching the cell)."""
    pose = np.array([2.0, 5.0, 0.0])
    bearings = np.linspace(-np.pi / 2, np.pi / 2, 19)  # sparse beams; sight is dense
    scan = _scan(pose, bearings, wall_world, max_range=10.0)
    res, shape = 0.25, (40, 80)
    vis = visibility.visible_cells(wall_world, [scan], (0.0, 0.0), res, shape)
    xs = (np.arange(shape[1]) + 0.5) * res
    ys = (np.arange(shape[0]) + 0.5) * res
    gx, gy = np.meshgrid(xs, ys)
    dx, dy = gx - pose[0], gy - pose[1]
    dist = np.hypot(dx, dy)
    angle = np.arctan2(dy, dx)
    reach = cast_rays(wall_world, pose[:2], angle.ravel(), 10.0).reshape(shape)
    ref = (np.abs(angle) <= np.pi / 2) & (dist <= np.minimum(reach, 10.0) + res)
    assert np.mean(vis == ref) > 0.99
    # the definite cases: behind the block, behind the sensor, beyond range; in front
    at = lambda x, y: vis[int(y / res), int(x / res)]  # noqa: E731
    assert not at(10.0, 5.0) and not at(0.5, 5.0) and not at(15.0, 5.0)
    assert at(6.0, 5.0) and at(10.0, 9.5) and at(3.0, 0.5)
    # the block's face is seen, its inside not
    assert at(8.3, 5.0) and not at(8.6, 5.0)


def test_occluded_kinds_are_disjoint_and_in_order():
    w = World.empty((0, 0, 10, 10), 0.5)
    w.features = {
        "buildings": np.array([[0.0, 0.0, 4.0, 4.0]]),
        "side_streets": np.array([[3.0, 3.0, 6.0, 10.0]]),  # overlaps the building's corner
        "parked_cars": np.array([[7.0, 0.0, 8.0, 2.0]]),
    }
    occluded = np.ones((20, 20), dtype=bool)
    occluded[:, 19] = False  # the last column was seen
    kinds = visibility.occluded_kinds(w, (0.0, 0.0), 0.5, (20, 20), occluded, car_margin=1.0)
    assert list(kinds) == list(visibility.OCCLUDED_KINDS)
    total = sum(k.astype(int) for k in kinds.values())
    assert np.array_equal(total, occluded.astype(int))  # disjoint, and they cover it
    assert kinds["buildings"].sum() == 64  # 4 m x 4 m at 0.5 m
    assert kinds["side_streets"].sum() == 6 * 14 - 4  # less the corner the building holds
    assert kinds["behind_cars"].sum() == 6 * 6  # x in [6, 9), y in [0, 3)
    with pytest.raises(InputError):
        visibility.occluded_kinds(w, (0.0, 0.0), 0.5, (20, 19), occluded)
