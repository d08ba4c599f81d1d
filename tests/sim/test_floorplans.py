"""Random floor plans: deterministic, every free cell reachable, rooms joined only by doors."""

import numpy as np
import pytest
from scipy import ndimage

from gpom.errors import InputError
from gpom.explore import path_costs
from gpom.sim.floorplans import floor_plan

FOUR = ndimage.generate_binary_structure(2, 1)


def _start_cell(world):
    s = world.regions["start"]
    iy, ix, inside = world.cell_index(np.array([0.5 * (s[0] + s[2]), 0.5 * (s[1] + s[3])]))
    assert inside
    return int(iy), int(ix)


def _free_cell_in(world, rect):
    """A free cell of ``world`` inside ``rect``."""
    ys = np.arange(rect[1] + 0.5 * world.resolution, rect[3], world.resolution)
    xs = np.arange(rect[0] + 0.5 * world.resolution, rect[2], world.resolution)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    free = pts[~world.is_occupied(pts)]
    iy, ix, _ = world.cell_index(free[len(free) // 2])
    return int(iy), int(ix)


@pytest.fixture(scope="module", params=[0, 1, 2])
def world(request):
    return floor_plan(request.param, size=(24.0, 16.0), resolution=0.1)


def test_deterministic():
    a, b = floor_plan(3, resolution=0.1), floor_plan(3, resolution=0.1)
    assert np.array_equal(a.occupied, b.occupied)
    assert not np.array_equal(a.occupied, floor_plan(4, resolution=0.1).occupied)


def test_every_free_cell_reachable_from_the_start(world):
    free = ~world.occupied
    labels, n = ndimage.label(free, structure=FOUR)
    start = _start_cell(world)
    assert n == 1 and labels[start] == 1
    # the same by path costs, and for a robot of radius 0.3 m every cell it may stand on
    pc = path_costs(free, start, resolution=world.resolution)
    assert np.all(np.isfinite(pc.costs[free]))
    robot = path_costs(free, start, robot_radius=0.3, resolution=world.resolution)
    assert np.all(np.isfinite(robot.costs[robot.traversable]))
    for room in world.features["rooms"]:  # every room has somewhere the robot can stand
        x0, y0, x1, y1 = room
        sub = robot.traversable[
            int(np.ceil(y0 / world.resolution)) : int(y1 / world.resolution),
            int(np.ceil(x0 / world.resolution)) : int(x1 / world.resolution),
        ]
        assert sub.any()


def test_rooms_connect_through_doors(world):
    rooms = world.features["rooms"]
    doors = world.features["doors"]
    assert len(rooms) >= 4 and len(doors) >= len(rooms)
    closed = world.occupied.copy()
    closed_world = type(world)(closed, world.origin, world.resolution)
    for d in doors:
        closed_world.fill_rectangle(*d)
    labels, _ = ndimage.label(~closed_world.occupied, structure=FOUR)
    start = _start_cell(world)
    room_labels = [labels[_free_cell_in(world, r)] for r in rooms]
    # with the doors shut no room is reachable from the corridor, and rooms are apart
    assert all(lab != labels[start] for lab in room_labels)
    assert len(set(room_labels)) == len(rooms)
    # open: every room is
    open_labels, _ = ndimage.label(~world.occupied, structure=FOUR)
    assert all(open_labels[_free_cell_in(world, r)] == open_labels[start] for r in rooms)


def test_layout_respects_its_sizes(world):
    rooms = world.features["rooms"]
    sides = np.minimum(rooms[:, 2] - rooms[:, 0], rooms[:, 3] - rooms[:, 1])
    assert np.all(sides >= 3.0 - 1e-9)
    x0, y0, x1, y1 = world.extent
    assert np.all(rooms[:, 0] >= x0) and np.all(rooms[:, 2] <= x1)
    assert np.all(rooms[:, 1] >= y0) and np.all(rooms[:, 3] <= y1)
    d = world.features["doors"]
    widths = np.maximum(d[:, 2] - d[:, 0], d[:, 3] - d[:, 1])
    assert np.allclose(widths, 1.0)


def test_bad_sizes():
    with pytest.raises(InputError):
        floor_plan(0, size=(8.0, 5.0))
    with pytest.raises(InputError):
        floor_plan(0, door=4.0)


# ------------------------------------------------------------------ semantic truth
#: The rasters before floor plans had classes (sha256 of the packed bits): labels change no
#: geometry.
DIGESTS = {0: "db7190fa5220eb2f", 1: "d3e8f52ab47c7573", 2: "8042cd53ae45b77a"}


def test_geometry_is_unchanged():
    import hashlib

    for seed, digest in DIGESTS.items():
        occ = floor_plan(seed, size=(24.0, 16.0), resolution=0.1).occupied
        assert hashlib.sha256(np.packbits(occ).tobytes()).hexdigest()[:16] == digest


def test_labels_agree_with_occupancy_and_kinds(world):
    from gpom.sim.floorplans import DOOR_FRAME, FLOORPLAN_CLASSES

    assert world.classes == FLOORPLAN_CLASSES
    np.testing.assert_array_equal(world.labels > 0, world.occupied)
    assert set(np.unique(world.labels)) <= {0, 1, 2, 3, 4}
    assert {1, 2} <= set(np.unique(world.labels))
    # clutter: boxes are furniture, pillars (square bounding boxes) pillars
    for x0, y0, x1, y1 in world.features["clutter"]:
        centre = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])
        assert world.label_at(centre) == (4 if np.isclose(x1 - x0, y1 - y0, rtol=1e-9) else 3)
    # the wall either side of every door is its frame, the wall beyond it wall
    r = world.resolution
    for x0, y0, x1, y1 in world.features["doors"]:
        if x1 - x0 < y1 - y0:  # in a vertical wall
            cx = 0.5 * (x0 + x1)
            beside = np.array([[cx, y0 - 0.5 * r], [cx, y1 + 0.5 * r]])
            beyond = np.array([[cx, y0 - DOOR_FRAME - 1.5 * r], [cx, y1 + DOOR_FRAME + 1.5 * r]])
        else:
            cy = 0.5 * (y0 + y1)
            beside = np.array([[x0 - 0.5 * r, cy], [x1 + 0.5 * r, cy]])
            beyond = np.array([[x0 - DOOR_FRAME - 1.5 * r, cy], [x1 + DOOR_FRAME + 1.5 * r, cy]])
        assert world.label_at(beside).tolist() == [2, 2]
        assert set(world.label_at(beyond).tolist()) <= {1, 2}
    assert (world.labels == 1).sum() > 10 * (world.labels == 2).sum()
