"""The closed loop on a tiny world: covered, no collisions, scores rise, deterministic."""

import numpy as np
import pytest

from gpom.baseline import OccupancyGridMap
from gpom.errors import InputError
from gpom.explore.loop import POLICIES, IncrementalGrid, collides, explore, load_world
from gpom.explore.metrics import checkpoints, metres_to, reachable_area, score_run
from gpom.scan import SensorModel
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
    return explore(world, "gp-variance", start=START, seed=0, budget_m=30.0)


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
    assert run.stop in ("explored", "no-gain", "budget")
    assert len(run.scans) == len(run.true_poses) == len(run.metres)
    assert np.all(np.diff(run.metres) >= 0) and run.distance <= 30.0 + 1e-9
    # it went through the gap into the right half
    assert run.true_poses[:, 0].max() > 3.5
    scores = score_run(run, world, every_m=1.0)
    for kind in ("gp", "grid"):
        s = scores[kind]
        assert s.correct[-1] > s.correct[0]
        assert len(s.metres) == len(s.correct) == len(s.auc)
    gp = scores["gp"]
    assert gp.correct[-1] >= 0.95
    assert np.isfinite(gp.metres_to[0.9]) and gp.metres_to[0.9] <= run.distance
    assert gp.auc[-1] > 0.95


@pytest.mark.parametrize("policy", ["grid-frontier", "grid-mi", "random-frontier"])
def test_grid_baselines_cover_the_box(world, policy):
    run = explore(world, policy, start=START, seed=0, budget_m=30.0)
    assert run.collisions == 0
    assert run.true_poses[:, 0].max() > 3.5
    s = score_run(run, world, maps=("grid",), every_m=1.0)["grid"]
    assert s.correct[-1] > s.correct[0] + 0.2


def test_deterministic(world, gp_run):
    again = explore(world, "gp-variance", start=START, seed=0, budget_m=30.0)
    assert np.array_equal(again.true_poses, gp_run.true_poses)
    assert [d.goal.tolist() for d in again.decisions if d.goal is not None] == [
        d.goal.tolist() for d in gp_run.decisions if d.goal is not None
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
