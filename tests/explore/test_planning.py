"""Path costs over the eroded free space, paths, and the next best view."""

import numpy as np
import pytest

from gpom.errors import InputError
from gpom.explore import (
    MapRaster,
    as_raster,
    next_best_view,
    path_costs,
    plan_path,
    traversable_mask,
)

SQRT2 = np.sqrt(2.0)


def _l_corridor(width: int, n: int = 30) -> np.ndarray:
    """Free: a horizontal arm (rows 2 .. 2+w-1, cols 2..25) and a vertical arm (cols 26-w..25,
    rows 2..25)."""
    free = np.zeros((n, n), dtype=bool)
    free[2 : 2 + width, 2:26] = True
    free[2:26, 26 - width : 26] = True
    return free


def test_l_corridor_one_cell_wide():
    free = _l_corridor(1)
    res = 0.1
    pc = path_costs(free, (2, 2), resolution=res)
    # 23 cells along, 23 up: no diagonal step past the wall at the corner
    assert pc.costs[25, 25] == pytest.approx(46 * res, abs=1e-12)
    cut = path_costs(free, (2, 2), resolution=res, corner_cutting=True)
    assert cut.costs[25, 25] == pytest.approx((44 + SQRT2) * res, abs=1e-12)
    assert np.all(np.isinf(pc.costs[~free]))


def test_l_corridor_wide_is_the_octile_length_round_the_inner_corner():
    w = 5
    free = _l_corridor(w)  # horizontal arm rows 2..6; vertical arm cols 21..25
    res = 0.2
    start, goal, corner = (4, 2), (25, 23), (6, 21)

    def octile(a, b):
        dr, dc = abs(a[0] - b[0]), abs(a[1] - b[1])
        return max(dr, dc) + (SQRT2 - 1.0) * min(dr, dc)

    want = (octile(start, corner) + octile(corner, goal)) * res  # 38 + 4 (sqrt 2 - 1) cells
    pc = path_costs(free, start, resolution=res)
    assert pc.costs[goal] == pytest.approx(want, abs=1e-9)
    # the taut string round the corner's cell centre is shorter, by less than octile's 8.3 %
    taut = (np.hypot(2, 19) + np.hypot(19, 2)) * res
    assert taut < pc.costs[goal] < 1.0824 * taut
    path = pc.path_to(goal)
    assert tuple(path.cells[0]) == start and tuple(path.cells[-1]) == goal
    steps = np.diff(path.cells, axis=0)
    assert np.all(np.abs(steps).max(axis=1) == 1)
    assert np.sum(np.hypot(*steps.T)) * res == pytest.approx(path.length, abs=1e-9)
    assert np.all(free[path.cells[:, 0], path.cells[:, 1]])
    assert plan_path(free, start, goal, resolution=res).length == pytest.approx(want)


def test_unreachable_cells_are_inf():
    free = _l_corridor(3)
    free[20:25, 5:10] = True  # a pocket of free space with no way in
    pc = path_costs(free, (3, 3), resolution=0.5)
    assert np.all(np.isinf(pc.costs[20:25, 5:10]))
    assert pc.path_to((22, 7)) is None
    assert np.isfinite(pc.costs[25, 24])
    assert pc.costs[3, 3] == 0.0 and pc.path_to((3, 3)).length == 0.0


def test_robot_radius_closes_a_narrow_corridor():
    free = _l_corridor(3)  # three cells wide: the middle cell's centre is 2 cells from a wall
    res = 0.1
    ok = path_costs(free, (3, 3), robot_radius=0.15, resolution=res)
    assert np.isfinite(ok.costs[24, 24])
    assert ok.traversable.sum() < free.sum()
    shut = path_costs(free, (3, 3), robot_radius=0.25, resolution=res)
    assert not shut.traversable.any() and np.all(np.isinf(shut.costs))
    # a start inside the inflated margin moves to the nearest traversable cell
    moved = path_costs(free, (2, 5), robot_radius=0.15, resolution=res)
    assert moved.start == (3, 5)
    # obstacles apart from the free mask: only they are inflated
    band = np.zeros((7, 12), dtype=bool)
    band[2:5, 2:11] = True  # rows 2-4, unknown (not free, no obstacle) beyond col 10
    walls = np.zeros_like(band)
    walls[[1, 5], :] = True
    assert not traversable_mask(band, 0.15, res)[3, 10]
    assert traversable_mask(band, 0.15, res, obstacles=walls)[3, 10]
    assert not traversable_mask(band, 0.15, res, obstacles=walls)[2, 10]
    with pytest.raises(InputError):
        path_costs(free, (40, 3))
    with pytest.raises(InputError):
        path_costs(free, (3, 3), robot_radius=-1.0)


def _corridor_between_unknowns() -> MapRaster:
    """A corridor (rows 5-9, cols 5-54) walled above and below, unknown space at both ends."""
    p = np.full((15, 60), 0.95)
    p[5:10, 5:55] = 0.05
    p[:, :5] = 0.5
    p[:, 55:] = 0.5
    return MapRaster(p, (0.0, 0.0), 0.25)


def test_nearer_of_two_equal_frontiers_wins():
    room = _corridor_between_unknowns()
    robot = room.centre(7, 20)  # 15 cells from the left frontier, 34 from the right
    nbv = next_best_view(room, robot, lambda_=0.1, n_beams=32, max_range=4.0)
    t = nbv.table
    assert len(t.gain) == 2 and set(t.source) == {"frontier"}
    assert t.gain[0] == pytest.approx(t.gain[1], rel=1e-6)
    left = int(np.argmin(t.poses[:, 0]))
    assert nbv.index == left
    assert tuple(t.cells[left]) == (7, 5)
    assert t.cost[left] == pytest.approx(15 * 0.25) and t.cost[1 - left] == pytest.approx(34 * 0.25)
    assert nbv.utility == pytest.approx(t.gain[left] - 0.1 * t.cost[left])
    assert tuple(nbv.path.cells[0]) == (7, 20) and tuple(nbv.path.cells[-1]) == (7, 5)
    assert nbv.path.length == pytest.approx(t.cost[left])
    # with the robot nearer the right end, the right frontier wins
    other = next_best_view(room, room.centre(7, 45), lambda_=0.1, n_beams=32, max_range=4.0)
    assert other.pose[0] > 40 * 0.25
    # the exponential weighting agrees
    exp = next_best_view(room, robot, utility="exponential", lambda_=0.1, n_beams=32)
    assert exp.index == left
    # a narrow field of view turns to the unknown
    fan = next_best_view(room, robot, fov=np.pi / 2, n_beams=9, max_range=4.0)
    assert np.cos(fan.pose[2]) < -0.5


def _room_and_nook(p_known: float = 0.05) -> MapRaster:
    """A corridor (rows 18-22, cols 20-58) between a big unexplored room (cols 0-19) and a small
    unexplored nook (cols 59-60, rows 18-22) walled in."""
    p = np.full((40, 80), 0.95)
    var = np.full(p.shape, 0.01)
    p[:, :20] = 0.5
    var[:, :20] = 1.0
    p[18:23, 20:59] = p_known
    p[18:23, 59:61] = 0.5
    var[18:23, 59:61] = 1.0
    return MapRaster(p, (0.0, 0.0), 0.25, variance=var)


@pytest.mark.parametrize("gain", ["mi", "variance", "entropy"])
def test_a_big_unexplored_room_beats_a_small_nook(gain):
    room = _room_and_nook()
    robot = room.centre(20, 39)  # 19 cells from either frontier
    nbv = next_best_view(room, robot, gain=gain, lambda_=0.1, n_beams=32, max_range=5.0)
    t = nbv.table
    assert len(t.gain) == 2
    assert t.cost[0] == pytest.approx(t.cost[1])
    assert nbv.pose[0] < 10.0  # the room's side
    assert t.gain[nbv.index] > t.gain[1 - nbv.index]
    # explore_lite's gain, the frontier's size, cannot tell them apart
    lite = next_best_view(room, robot, gain="frontier_size", utility="explore_lite")
    assert lite.table.gain[0] == lite.table.gain[1] == 5 * 0.25
    assert lite.table.utility[0] == pytest.approx(1.25 - 3.0 * lite.table.cost[0])


def test_given_candidates_samples_and_unreachable():
    room = _room_and_nook()
    robot = room.centre(20, 39)
    inside_wall = room.centre(30, 40)  # deep in the wall: nowhere to snap to
    cands = np.array([robot[:2] + [1.0, 0.0], inside_wall])
    nbv = next_best_view(room, robot, cands, lambda_=0.0, n_beams=8, max_range=2.0)
    assert list(nbv.table.source) == ["given", "given"]
    assert np.isinf(nbv.table.cost[1]) and nbv.table.utility[1] == -np.inf
    assert nbv.index == 0
    a = next_best_view(room, robot, n_samples=5, seed=1, n_beams=8, max_range=2.0)
    b = next_best_view(room, robot, n_samples=5, seed=1, n_beams=8, max_range=2.0)
    assert list(a.table.source).count("sample") == 5
    assert np.array_equal(a.table.cells, b.table.cells)
    assert np.array_equal(a.table.utility, b.table.utility)
    none = next_best_view(room, robot, np.atleast_2d(inside_wall), n_beams=8)
    assert none.pose is None and none.index == -1 and none.path is None
    with pytest.raises(InputError):
        next_best_view(room, robot, gain="bogus")


def test_gp_map_and_log_odds_grid_of_the_same_scans():
    """Both maps of a few simulated scans in a floor plan: frontiers, a reachable next view."""
    from gpom.baselines.log_odds import OccupancyGridMap
    from gpom.core.mapper import GPOccupancyMap
    from gpom.core.scan import SensorModel
    from gpom.sim import floor_plan, simulate_scans

    world = floor_plan(0, size=(16.0, 12.0), resolution=0.05, clutter=0)
    s = world.regions["start"]
    x, y = 0.5 * (s[0] + s[2]), 0.5 * (s[1] + s[3])
    poses = np.array([[x - 2.0, y, 0.0], [x, y, 0.0], [x + 2.0, y, 0.0]])
    scans = simulate_scans(world, poses, SensorModel(max_range=6.0), 120, 2 * np.pi, rng=0)
    bounds = world.extent
    log_odds = OccupancyGridMap(resolution=0.1).fit(scans)
    gp = GPOccupancyMap().fit(scans).grid(bounds, 0.1)
    for map_, gain in [(log_odds, "mi"), (log_odds, "entropy"), (gp, "mi"), (gp, "variance")]:
        nbv = next_best_view(
            map_,
            poses[1],
            gain=gain,
            n_beams=24,
            max_range=6.0,
            robot_radius=0.2,
            min_frontier_size=3,
        )
        assert len(nbv.frontiers) >= 1 and nbv.pose is not None
        raster = as_raster(map_)
        r, c = nbv.path.cells[-1]
        assert raster.free[r, c]
        assert np.all(raster.free[nbv.path.cells[:, 0], nbv.path.cells[:, 1]])
        assert np.all(np.isfinite(nbv.table.gain))


def test_keep_open_opens_the_way_the_robot_came():
    free = _l_corridor(3)
    res = 0.1
    assert np.all(np.isinf(path_costs(free, (3, 3), robot_radius=0.25, resolution=res).costs))
    track = np.zeros_like(free)
    track[3, 3:25] = True
    track[3:25, 24] = True
    pc = path_costs(free, (3, 3), robot_radius=0.25, resolution=res, keep_open=track)
    assert np.isfinite(pc.costs[24, 24]) and not np.isfinite(pc.costs[2, 10])
    path = pc.path_to((24, 24))
    assert np.all(track[path.cells[:, 0], path.cells[:, 1]])
    # an obstacle on the track stays one
    blocked = free.copy()
    blocked[3, 12] = False
    pc = path_costs(blocked, (3, 3), robot_radius=0.25, resolution=res, keep_open=track)
    assert np.isinf(pc.costs[24, 24])
    with pytest.raises(InputError):
        path_costs(free, (3, 3), keep_open=track[:5])


def _room_with_a_slit() -> MapRaster:
    """A room (rows 3-15, cols 3-20) walled in; a slit one cell wide (row 9) through its
    five-cell right wall to unknown space (cols 26-36); above its top wall (rows 16-17) a strip
    of free cells (row 18) next to unknown space (row 19), seen but with no way round."""
    p = np.full((20, 40), 0.95)
    p[3:16, 3:21] = 0.05
    p[9, 21:26] = 0.05
    p[3:16, 26:37] = 0.5
    p[18, 5:16] = 0.05
    p[19, 5:16] = 0.5
    return MapRaster(p, (0.0, 0.0), 0.1)


def test_a_frontier_beyond_the_eroded_space_takes_a_reachable_cell_near_it():
    room = _room_with_a_slit()
    robot = room.centre(9, 10)
    nbv = next_best_view(
        room, robot, gain="frontier_size", robot_radius=0.25, snap_distance=1.0, n_beams=8
    )
    t = nbv.table
    slit = [k for k, f in enumerate(t.frontier) if tuple(nbv.frontiers[f].goal_cell) == (9, 25)]
    strip = [k for k, f in enumerate(t.frontier) if nbv.frontiers[f].goal_cell[0] == 18]
    assert len(slit) == 1 and len(strip) == 1
    # the slit's frontier lies in the margin the radius erodes: the robot stands where the
    # slit opens into the room, the nearest cell it can reach through free space
    k = slit[0]
    assert np.isfinite(t.cost[k]) and tuple(t.cells[k]) == (9, 18)
    assert np.isfinite(nbv.costs.costs[tuple(t.cells[k])]) and nbv.index == k
    # the strip is 0.5 m from the room in a straight line, through the wall: unreachable
    assert np.isinf(t.cost[strip[0]]) and t.utility[strip[0]] == -np.inf
    # within the default snap distance (the radius and two cells) the slit is too far
    near = next_best_view(room, robot, gain="frontier_size", robot_radius=0.25, n_beams=8)
    assert near.pose is None
    # a goal excluded (failed or reached before) is not chosen again
    ex = next_best_view(
        room,
        robot,
        gain="frontier_size",
        robot_radius=0.25,
        snap_distance=1.0,
        exclude=t.poses[k : k + 1, :2] + 0.1,
        exclude_radius=0.5,
    )
    assert ex.table.excluded[k] and ex.table.utility[k] == -np.inf and ex.pose is None
