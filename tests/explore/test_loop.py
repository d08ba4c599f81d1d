"""The closed loop on a tiny world: covered, no collisions, scores rise, deterministic."""

import copy
import math
from dataclasses import replace

import numpy as np
import pytest

from gpom.baselines.log_odds import OccupancyGridMap
from gpom.core.classifier import Occupancy
from gpom.core.scan import Scan, SensorModel
from gpom.errors import InputError
from gpom.explore.loop import (
    POLICIES,
    IncrementalGrid,
    collides,
    explore,
    first_fit,
    gp_model,
    grow_map,
    load_world,
    odometry_covariance,
    start_pose,
)
from gpom.explore.metrics import checkpoints, metres_to, reachable_area, score_run
from gpom.sim.laser import simulate_scans
from gpom.sim.worlds import World

START = np.array([1.5, 2.0, 0.0])


def box() -> World:
    """A 6 m x 4 m box, split by a wall with a 1.2 m gap at the top."""
    w = World.empty((0.0, 0.0, 6.0, 4.0), 0.05, name="box")
    for r in [(0, 0, 6, 0.2), (0, 3.8, 6, 4), (0, 0, 0.2, 4), (5.8, 0, 6, 4), (3, 0, 3.2, 2.6)]:
        w.fill_rectangle(*r)
    return w


@pytest.fixture(scope="module")
def world():
    return box()


@pytest.fixture(scope="module")
def gp_run(world):
    # dead reckoning: the scans keep the odometry's poses and covariances (loops: test_slam.py)
    return explore(world, "gp-variance", start=START, seed=0, budget_m=30.0, loop_closure=False)


def _last_fit(n_scans: int, first: int = 4, growth: float = 1.5) -> int:
    """The scans of the map's last whole fit once it holds ``n_scans`` (:func:`grow_map`)."""
    fit = first
    while math.ceil(growth * fit - 1e-9) <= n_scans:
        fit = math.ceil(growth * fit - 1e-9)
    return fit


def test_the_previous_map_serves_until_the_new_fits_window_is_ready(world, gp_run):
    schedule = sorted({_last_fit(n) for n in range(4, 400)})
    for d in gp_run.decisions:  # never more than one fit behind the schedule of grow_map
        newest = schedule.index(_last_fit(d.step + 1))
        assert schedule[max(0, newest - 1)] <= d.fitted_scans <= d.step + 1
    # one tile a scan, a decision every other step: the old map serves for a while, and a fit
    # due meanwhile waits
    slow = explore(
        world, "gp-variance", start=START, seed=0, budget_m=10.0, warm_tiles=1, replan_every=2
    )
    fitted = [d.fitted_scans for d in slow.decisions]
    assert fitted == sorted(fitted) and fitted[-1] > fitted[0]
    assert any(f < _last_fit(d.step + 1) for f, d in zip(fitted, slow.decisions, strict=True))
    assert all(f <= d.step + 1 for f, d in zip(fitted, slow.decisions, strict=True))
    # a decision every step: tiles stale as fast as one a scan warms them, and the warm-up ends
    # once each of its tiles had its turn (before, the first map served the whole run)
    busy = explore(
        world, "gp-variance", start=START, seed=0, budget_m=10.0, warm_tiles=1, replan_every=1
    )
    assert busy.decisions[-1].fitted_scans > busy.decisions[0].fitted_scans
    grid = explore(world, "grid-frontier", start=START, seed=0, budget_m=3.0)
    assert all(d.fitted_scans is None for d in grid.decisions)


def test_a_copy_of_the_map_is_untouched_by_fitting_the_map_again(gp_run):
    scans = gp_run.scans
    X = np.random.default_rng(0).uniform([0.2, 0.2], [5.8, 3.8], size=(400, 2))
    fast = dict(optimize=False, max_points=100)  # the copy's behaviour, not the fit's
    model = gp_model(**fast).fit(scans[:8])
    p0 = model.predict_proba(X)
    serving = copy.copy(model)
    model.fit(scans[:20])
    np.testing.assert_array_equal(serving.predict_proba(X), p0)
    serving.update(scans[8:20])  # grown on its own, as the batch map of the same scans
    batch = gp_model(**fast).fit(scans[:8]).update(scans[8:20])
    np.testing.assert_allclose(serving.predict_proba(X), batch.predict_proba(X), atol=1e-12)
    assert not np.allclose(model.predict_proba(X), batch.predict_proba(X), atol=1e-3)


def test_first_fit_waits_for_a_hit():
    sensor = SensorModel(max_range=6.0)

    def scan(r: float) -> Scan:
        return Scan(np.zeros(3), np.full(3, r), np.array([-1.0, 0.0, 1.0]), sensor=sensor)

    none = [scan(6.0), scan(np.inf), scan(6.0)]
    assert first_fit(none, 2) is None
    assert first_fit([*none, scan(2.0)], 2) == 4  # up to the first scan with a hit
    assert first_fit([scan(2.0), *none], 2) == 2  # the first n_initial when one has a hit


def test_the_gp_explorer_decides_on_the_grid_until_a_scan_has_a_hit(world):
    """With a 1 m laser the scans on the spot see no wall: the GP map cannot be fitted yet, so
    the explorer decides on the log-odds grid of its scans until one has a hit."""
    run = explore(world, "gp-variance", start=START, seed=0, budget_m=6.0, max_range=1.0)
    first = first_fit(run.scans, run.config.n_initial)
    assert first is not None and first > run.config.n_initial
    assert run.decisions[0].fitted_scans is None  # the first decision: on the grid
    fitted = [d.fitted_scans for d in run.decisions if d.fitted_scans is not None]
    assert fitted and fitted[0] >= first and run.collisions == 0
    scores = score_run(run, world, every_m=1.0)["gp"]
    before = scores.scans < first  # no GP map yet: every cell unknown, none correct
    assert before.any() and np.all(scores.correct[before] == 0.0)
    assert scores.correct[-1] > 0.3


def test_collides():
    w = box()
    assert not collides(w, np.array([[1.5, 2.0]]), 0.2)[0]
    assert collides(w, np.array([[0.35, 2.0]]), 0.2)[0]  # 0.15 m from the wall's face
    assert not collides(w, np.array([[0.45, 2.0]]), 0.2)[0]


def test_incremental_grid_is_the_batch_grid(world):
    poses = np.array([[1.0 + 0.3 * k, 2.0, 0.1 * k] for k in range(12)])
    scans = simulate_scans(world, poses, SensorModel(max_range=6.0), 90, 2 * np.pi, rng=0)
    inc = IncrementalGrid(world.extent, 0.2).update(scans[:3]).update(scans[3:])
    batch = OccupancyGridMap(resolution=0.2).fit(scans, bounds=world.extent)
    assert np.allclose(inc.log_odds_, batch.log_odds_)


def test_gp_explorer_covers_the_box(world, gp_run):
    run = gp_run
    assert run.collisions == 0
    assert run.stop in ("explored", "unreachable", "budget")
    assert len(run.scans) == len(run.true_poses) == len(run.metres)
    assert np.all(np.diff(run.metres) >= 0) and run.distance <= 30.0 + 1e-9
    # it went through the gap into the right half
    assert run.true_poses[:, 0].max() > 3.5
    scores = score_run(run, world, every_m=5.0)
    for kind in ("gp", "grid"):
        s = scores[kind]
        assert s.correct[-1] > s.correct[0]
        assert len(s.metres) == len(s.correct) == len(s.auc)
    gp, grid = scores["gp"], scores["grid"]
    assert np.isfinite(gp.metres_to[0.9]) and gp.metres_to[0.9] <= run.distance
    assert gp.auc[-1] > 0.97
    # the same scans, drifted as they are: the GP map beats the grid
    assert gp.correct[-1] > grid.correct[-1] and gp.nll[-1] < grid.nll[-1]
    # the trajectory saw everything: its scans at their true poses map the box
    truth, _, area = reachable_area(world, START, 0.2)
    exact = [
        replace(s, pose=t, pose_cov=None) for s, t in zip(run.scans, run.true_poses, strict=True)
    ]
    g = gp_model().fit(exact).grid(world.extent, 0.2)
    right = np.where(truth, g.classes == Occupancy.OCCUPIED, g.classes == Occupancy.FREE)
    assert right[area].mean() >= 0.97


def test_scans_carry_their_dead_reckoned_covariance(world, gp_run):
    """The scans' pose covariance grows with the metres driven, and told it, the GP map of the
    drifted scans is more honest (lower NLL against the truth) than told the poses are exact."""
    run = gp_run
    # the heading's variance is rot^2 per metre driven, plus (rot / 10)^2 per turn on the spot
    trans, rot = run.config.odometry_noise
    turns = np.minimum(np.arange(len(run.scans)), run.config.n_initial - 1)
    heading = np.array([s.pose_cov[2, 2] for s in run.scans])
    assert np.allclose(heading, rot**2 * run.metres + turns * (0.1 * rot) ** 2, rtol=1e-9)
    position = np.array([s.pose_cov[0, 0] + s.pose_cov[1, 1] for s in run.scans])
    assert np.all(position[: run.config.n_initial] == 0.0)
    assert position[-1] >= 2 * trans**2 * run.metres[-1]  # at least the steps' own noise
    truth, _, area = reachable_area(world, START, 0.2)

    def nll(scans):
        p = np.clip(gp_model().fit(scans).grid(world.extent, 0.2).probability[area], 1e-6, 1 - 1e-6)
        return -np.mean(np.where(truth[area], np.log(p), np.log1p(-p)))

    told_exact = [replace(s, pose_cov=None) for s in run.scans]
    assert nll(run.scans) < nll(told_exact)


def test_scans_are_told_their_drift_since_the_first_visit_of_their_place():
    """``pose_covariance="relative"``: a scan's covariance given the first scan within
    ``anchor_radius`` of it, the dead-reckoned one less what the two share; ``"marginal"``
    the whole of it. A grid policy drives the same path either way."""
    hall = World.empty((0.0, 0.0, 16.0, 3.0), 0.05, name="hall")
    for r in [(0, 0, 16, 0.2), (0, 2.8, 16, 3), (0, 0, 0.2, 3), (15.8, 0, 16, 3)]:
        hall.fill_rectangle(*r)
    start = np.array([1.0, 1.5, 0.0])
    kw = dict(start=start, seed=0, budget_m=14.0, anchor_radius=3.0)
    rel = explore(hall, "grid-frontier", pose_covariance="relative", **kw)
    mar = explore(hall, "grid-frontier", pose_covariance="marginal", **kw)
    assert np.array_equal([s.pose for s in rel.scans], [s.pose for s in mar.scans])
    r = np.array([np.trace(s.pose_cov[:2, :2]) for s in rel.scans])
    m = np.array([np.trace(s.pose_cov[:2, :2]) for s in mar.scans])
    assert np.all(r <= m + 1e-15)
    far = np.hypot(*(np.array([s.pose[:2] for s in rel.scans]) - start[:2]).T) > 4.0
    assert far.any() and np.all(r[far] < m[far])  # only the drift since the first visit
    assert r[-1] < 0.5 * m[-1]
    with pytest.raises(InputError, match="pose_covariance"):
        explore(hall, "grid-frontier", pose_covariance="global", **kw)


def test_odometry_covariance_matches_monte_carlo():
    """The linearised covariance against the motion model simulated 20,000 times."""
    noise = (0.05, 0.02)
    steps = [(0.0, 0.0), (0.5, 0.3), (0.5, 0.3), (0.8, -1.0), (0.4, 2.0), (0.0, 0.7), (0.6, 0.0)]
    rng = np.random.default_rng(0)
    n = 20000
    true = np.zeros((n, 3))
    odom = np.zeros(3)
    cov = np.zeros((3, 3))
    for d, heading in steps:
        if d == 0.0:  # a turn on the spot
            dtheta = heading - odom[2]
            odom = np.array([odom[0], odom[1], heading])
            true[:, 2] += dtheta + rng.normal(0.0, 0.1 * noise[1], n)
            cov = odometry_covariance(cov, 0.0, heading, noise)
            continue
        dtheta = heading - odom[2]
        odom = odom + np.array([d * np.cos(heading), d * np.sin(heading), dtheta])
        th = true[:, 2] + dtheta
        along, across = rng.normal(0.0, noise[0] * np.sqrt(d), (2, n))
        true[:, 0] += np.cos(th) * (d + along) - np.sin(th) * across
        true[:, 1] += np.sin(th) * (d + along) + np.cos(th) * across
        true[:, 2] = th + rng.normal(0.0, noise[1] * np.sqrt(d), n)
        cov = odometry_covariance(cov, d, heading, noise)
    empirical = np.cov((true - odom).T)
    scale = np.sqrt(np.outer(np.diag(empirical), np.diag(empirical)))
    # within 0.03 of the diagonal's scale: four Monte Carlo standard errors (1 / sqrt(n))
    assert np.all(np.abs(cov - empirical) / scale < 0.03)
    assert np.allclose(np.diag(cov), np.diag(empirical), rtol=0.05)


@pytest.mark.parametrize("policy", ["grid-frontier", "grid-mi", "random-frontier"])
def test_grid_baselines_cover_the_box(world, policy):
    run = explore(world, policy, start=START, seed=0, budget_m=30.0)
    assert run.collisions == 0
    assert run.true_poses[:, 0].max() > 3.5
    s = score_run(run, world, maps=("grid",), every_m=1.0)["grid"]
    assert s.correct[-1] > s.correct[0] + 0.2


def test_deterministic(world, gp_run):
    # the same seed drives the same way: a shorter run is the longer one's first part (all but
    # its last step, which the budget cuts short)
    a = explore(world, "gp-variance", start=START, seed=0, budget_m=6.0)
    n = len(a.true_poses) - 1
    assert n > 10 and np.array_equal(a.true_poses[:n], gp_run.true_poses[:n])
    assert len(a.decisions) > 1
    assert [d.goal.tolist() for d in a.decisions] == [
        d.goal.tolist() for d in gp_run.decisions[: len(a.decisions)]
    ]
    a = explore(world, "random-frontier", start=START, seed=3, budget_m=20.0)
    b = explore(world, "random-frontier", start=START, seed=3, budget_m=20.0)
    assert np.array_equal(a.true_poses, b.true_poses)


def test_metres_to_and_checkpoints():
    assert metres_to(np.array([0.0, 2.0, 4.0]), np.array([0.5, 0.8, 1.0]), 0.9) == 3.0
    assert metres_to(np.array([0.0, 2.0]), np.array([0.5, 0.8]), 0.9) == np.inf
    m = np.array([0, 0, 0, 0.5, 1.0, 1.5, 2.0, 2.5])
    assert checkpoints(m, 1.0, first=2).tolist() == [2, 4, 6, 7]


def test_reachable_area(world):
    truth, reach, area = reachable_area(world, START, 0.2)
    assert reach[10, 7] and not truth[10, 7]
    assert not reach[0, 0] and area[0, 0] is not None
    assert area[truth].any() and not (reach & truth).any()
    # every occupied cell of the box borders the free space except the outer corners
    assert area.sum() > reach.sum()


def test_inputs(world):
    with pytest.raises(InputError):
        explore(world, "nope", start=START)
    with pytest.raises(InputError):
        explore(world, "grid-frontier", start=np.array([0.1, 0.1, 0.0]))
    assert set(POLICIES) >= {"gp-variance", "gp-mi", "grid-frontier", "grid-mi", "random-frontier"}
    assert load_world("floorplan:2").name == "floorplan:2"
    with pytest.raises(InputError):
        load_world("mars")


class _Recorder:
    """A stand-in map that records how it was grown."""

    def __init__(self):
        self.calls = []

    def fit(self, scans):
        self.calls.append(("fit", len(scans)))

    def update(self, scans):
        self.calls.append(("update", len(scans)))


def test_grow_map_refits_whenever_the_scans_double():
    scans = list(range(40))
    model = _Recorder()
    last = 4
    for n in range(5, 41):  # one scan at a time, as the explorer adds them
        last = grow_map(model, scans, n - 1, n, last, 2.0)
    fits = [n for kind, n in model.calls if kind == "fit"]
    assert fits == [8, 16, 32] and last == 32
    assert sum(n for kind, n in model.calls if kind == "update") == 36 - 3
    # in chunks (the scores' checkpoints) the same fits, and every scan added once
    chunked, last = _Recorder(), 4
    for lo, hi in ((4, 11), (11, 30), (30, 40)):
        last = grow_map(chunked, scans, lo, hi, last, 2.0)
    assert [n for kind, n in chunked.calls if kind == "fit"] == [8, 16, 32] and last == 32
    assert sum(n for kind, n in chunked.calls if kind == "update") == 36 - 3
    assert chunked.calls[:2] == [("update", 3), ("fit", 8)]
    plain = _Recorder()
    assert grow_map(plain, scans, 4, 40, 4, None) == 4 and plain.calls == [("update", 36)]


# ---------------------------------------------------------------------------- stop rules
def two_rooms(width: float) -> World:
    """Two rooms (3.8 m x 3.6 m) joined by a passage 2 m long and ``width`` metres wide."""
    w = World.empty((0.0, 0.0, 10.0, 4.0), 0.05, name="two-rooms")
    for r in [(0, 0, 10, 0.2), (0, 3.8, 10, 4), (0, 0, 0.2, 4), (9.8, 0, 10, 4)]:
        w.fill_rectangle(*r)
    w.fill_rectangle(4.0, 0.2, 6.0, 2.0 - width / 2)
    w.fill_rectangle(4.0, 2.0 + width / 2, 6.0, 3.8)
    return w


@pytest.mark.parametrize("policy", ["grid-frontier", "grid-mi"])
def test_a_room_behind_a_narrow_passage_is_explored(policy):
    # the planner through the passage, on dead reckoning (loops closed change the path drawn)
    run = explore(two_rooms(0.8), policy, start=START, seed=0, budget_m=60.0, loop_closure=False)
    assert run.collisions == 0
    assert run.true_poses[:, 0].max() > 7.0  # through the passage, well into the far room
    assert run.stop in ("explored", "budget")


def test_a_room_seen_through_a_slit_too_narrow_ends_unreachable():
    """The far room is seen through a 0.3 m slit the robot (0.4 m across) cannot pass: its
    frontiers are left, the robot looks from the slit's mouth, then stops with "unreachable"
    (not "explored", not at the budget)."""
    last = {}
    run = explore(
        two_rooms(0.3),
        "grid-frontier",
        start=START,
        seed=0,
        budget_m=60.0,
        callback=lambda d, r: last.update(goal=d.goal, fronts=len(d.nbv.frontiers)),
    )
    assert run.stop == "unreachable" and run.distance < 60.0 and run.collisions == 0
    assert run.true_poses[:, 0].max() < 4.0
    assert last["goal"] is None and last["fronts"] >= 1
    # the frontier's goal, a cell near the slit the robot could reach, was reached, and not
    # chosen again
    assert len(run.excluded) >= 1 and np.any(run.excluded[:, 0] > 3.0)
    assert run.summary()["excluded_goals"] == len(run.excluded)


def test_a_robot_stopped_at_the_same_spot_again_and_again_ends_unreachable():
    """With no inflation the planner takes the robot into the 0.8 m passage; the local check
    (0.35 m clearance) stops it at the mouth every time. What blocked it is forgotten once the
    far room is out of reach, and again only after the robot has been two steps away: it stops
    with "unreachable" and budget left, rather than blocking and clearing the same cells until
    its budget is spent (before: 11 recoveries, the 30 m driven at the mouth)."""
    run = explore(
        two_rooms(0.8),
        "grid-frontier",
        start=START,
        seed=0,
        budget_m=30.0,
        inflation=0.0,
        clearance=0.35,
    )
    assert run.collisions == 0 and run.blocked >= 1 and run.true_poses[:, 0].max() < 4.0
    assert run.stop == "unreachable" and run.distance < 20.0
    assert 1 <= run.recoveries <= 2


def test_gains_that_tell_no_view_apart_send_the_robot_to_the_nearest_frontier():
    # min_gain so high that every gain after the first decision's is below it: the robot goes
    # to the nearest reachable frontier each time, and on through the passage, instead of
    # stopping
    run = explore(two_rooms(0.8), "grid-mi", start=START, seed=0, budget_m=60.0, min_gain=1e9)
    assert not run.decisions[0].fallback
    assert all(d.fallback for d in run.decisions[1:] if d.goal is not None)
    assert run.stop in ("explored", "unreachable", "budget")
    assert run.true_poses[:, 0].max() > 7.0
    assert run.decisions[1].record()["fallback"] is True


def test_a_gp_explorer_with_nothing_left_to_see_stops_explored(world, gp_run):
    """No frontier left and every view's gain under ``min_gain`` of the first decision's: the
    run ends "explored" with budget left, rather than driving on and seeing the walls again from
    poses that have drifted further (on the floor plans that lowers the GP map's share
    correct, docs/explore.md)."""
    assert gp_run.stop == "explored" and gp_run.distance < 0.5 * gp_run.config.budget_m
    assert gp_run.decisions[-1].goal is None and not gp_run.decisions[-1].fallback
    # the gain decides: with a threshold it never falls below, the robot drives on
    on = explore(world, "gp-variance", start=START, seed=0, budget_m=15.0, min_gain=0.0)
    assert on.stop == "budget" and on.collisions == 0
    assert on.distance > gp_run.distance


def test_a_speckled_map_server_floor_plan(tmp_path):
    """The two rooms as a map_server file with 0.1 m specks of clutter, as a real map has: the
    explorer gets into the far room and stops for a reason."""
    from gpom.core.grid import grid_shape
    from gpom.io.map_server import write_map_server

    w = two_rooms(1.0)
    shape, origin = grid_shape(w.extent, 0.05)
    classes = w.truth_at(origin, 0.05, shape).astype(np.int8)
    rng = np.random.default_rng(0)
    rows, cols = np.nonzero(classes == 0)
    for k in rng.choice(rows.size, size=15, replace=False):
        x, y = origin[0] + cols[k] * 0.05, origin[1] + rows[k] * 0.05
        if np.hypot(x - START[0], y - START[1]) > 0.6:
            classes[rows[k] : rows[k] + 2, cols[k] : cols[k] + 2] = 1
    path, _ = write_map_server(tmp_path / "specks.yaml", classes, origin, 0.05)
    world = load_world(str(path))
    run = explore(world, "grid-mi", start=START, seed=0, budget_m=40.0, loop_closure=False)
    assert run.collisions == 0 and run.true_poses[:, 0].max() > 6.5
    assert run.stop in ("explored", "unreachable", "budget")


def test_load_world_sizes_and_a_start_clear_of_clutter():
    w = load_world("floorplan:2:24x16")
    assert w.name == "floorplan:2:24x16"
    assert w.extent[2] - w.extent[0] == pytest.approx(24.0, abs=0.1)
    with pytest.raises(InputError):
        load_world("floorplan:2:24")
    # a map whose middle is a closet 0.3 m across: the start is in the open room beside it
    m = World.empty((0.0, 0.0, 6.0, 4.0), 0.05, name="closet")
    for r in [(0, 0, 6, 0.2), (0, 3.8, 6, 4), (0, 0, 0.2, 4), (5.8, 0, 6, 4)]:
        m.fill_rectangle(*r)
    m.fill_rectangle(2.5, 1.5, 3.5, 2.5)
    m.occupied[40:42, 58:62] = False  # a closet 0.1 m x 0.2 m in the block, at the middle
    start = start_pose(m)
    assert not collides(m, start[None, :2], 0.4)[0]


def test_a_budget_left_under_a_micrometre_ends_the_run():
    """Steps of 0.5 m down a hall and a budget 0.5 micrometres over six of them: the remainder
    is no step, and the run ends at the budget (it used to try that step forever)."""
    hall = World.empty((0.0, 0.0, 16.0, 3.0), 0.05, name="hall")
    for r in [(0, 0, 16, 0.2), (0, 2.8, 16, 3), (0, 0, 0.2, 3), (15.8, 0, 16, 3)]:
        hall.fill_rectangle(*r)
    run = explore(hall, "grid-frontier", start=np.array([1.0, 1.5, 0.0]), budget_m=3.0000005)
    assert run.stop == "budget" and abs(run.distance - 3.0) < 1e-9
