"""A floor plan as a user hands it over: the map_server files ``gpom map`` writes of a real
building (a dev log's laser scans), speckled as real maps are. Skipped without the logs."""

from pathlib import Path

import numpy as np
import pytest

from gpom.cli import main
from gpom.explore.loop import collides, explore, load_world, start_pose

LOG = (
    Path(__file__).resolve().parents[2].parent
    / "shared"
    / "data"
    / "logs"
    / "csail-corrected.log.gz"
)


@pytest.mark.skipif(not LOG.is_file(), reason="the dev logs are not here")
def test_the_explorers_go_on_on_a_real_floor_plan(tmp_path):
    out = tmp_path / "csail"
    argv = ["map", str(LOG), "--stride", "4", "--outputs", "map_server", "--out", str(out), "-q"]
    assert main(argv) == 0
    world = load_world(str(out / "map.yaml"))
    # the middle of this map is clutter: the start is in the open, clear of it
    start = start_pose(world)
    assert not collides(world, start[None, :2], 0.4)[0]
    for policy in ("grid-frontier", "random-frontier"):
        run = explore(world, policy, seed=0, budget_m=40.0)
        assert run.collisions == 0
        assert run.stop == "budget", (policy, run.stop, run.distance)
        assert np.hypot(*(run.true_poses[:, :2].max(0) - run.true_poses[:, :2].min(0))) > 5.0
