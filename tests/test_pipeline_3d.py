"""``gpom map`` on a folder of PCD scans: a 3-D map, its outputs and its hold-out score."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gpom.config import MapConfig
from gpom.errors import InputError
from gpom.geometry import beam_points
from gpom.io.outputs import load_npz
from gpom.io.ply import read_ply
from gpom.pipeline import map_log
from scenes import cube_room_scans

pypcd4 = pytest.importorskip("pypcd4")
pytest.importorskip("octomap")


@pytest.fixture(scope="module")
def pcd_folder(tmp_path_factory):
    from gpom.io.pcd import rpy_quaternion

    folder = tmp_path_factory.mktemp("room")
    for k, s in enumerate(cube_room_scans(n_poses=6, range_std=0.0, seed=4), start=1):
        world = beam_points(s.pose, s.mount, s.ranges, s.bearings).astype(np.float32)
        cloud = pypcd4.PointCloud.from_xyz_points(world)
        cloud.metadata.viewpoint = (*s.pose[:3], *rpy_quaternion(s.pose[3:]))
        cloud.save(folder / f"room_{k}.pcd")
    return folder


def test_gpom_map_of_pcd_scans_writes_voxels_and_scores_against_octomap_and_bgk(
    pcd_folder, tmp_path
):
    out = tmp_path / "map"
    config = MapConfig(
        log=str(pcd_folder),
        out=str(out),
        resolution=0.2,
        hold_out=3,
        hold_out_protocol="scans",
        outputs=["npz", "ply", "figures", "octomap"],
        workers=1,
    )
    result = map_log(config)
    grid = load_npz(out / "map.npz")
    assert grid.dim == 3 and grid.probability.shape == result.grid.shape
    assert len(result.config.region) == 6
    voxels = read_ply(out / "occupied.ply")
    assert len(voxels) == int((grid.classes == 1).sum()) > 0
    assert np.all(voxels["probability"] >= grid.thresholds[1])
    assert (out / "slices.png").stat().st_size > 0 and (out / "voxels.png").stat().st_size > 0
    # OctoMap reads the trees back: log-odds in map.ot, occupied or free in map.bt
    import octomap

    full, binary = (
        octomap.OcTree.read(str(out / "map.ot").encode()),
        octomap.OcTree(str(out / "map.bt").encode()),
    )
    known = np.argwhere(grid.classes != 2)[:: max(1, int((grid.classes != 2).sum()) // 200)]
    centres = grid.origin + (known[:, ::-1] + 0.5) * grid.resolution
    for (k, j, i), c in zip(known, centres, strict=True):
        p = np.clip(grid.probability[k, j, i], 1e-4, 1 - 1e-4)
        assert full.search(c).getLogOdds() == pytest.approx(np.log(p / (1 - p)), abs=1e-5)
        assert binary.isNodeOccupied(binary.search(c)) == (grid.classes[k, j, i] == 1)
    score = json.loads((out / "score.json").read_text())
    assert score["n_held_out_scans"] == 2 and score["protocol"] == "scans"
    assert {"gp_points", "gp_raster", "octomap", "bgk"} <= set(score)
    assert "grid" not in score  # the log-odds grid is a planar map's baseline
    assert score["baseline_settings"]["bgk"]["ell"] in (0.2, 0.5, 1.0)
    assert score["gp_points"]["auc"] > 0.9


def test_planar_outputs_of_a_3d_map_are_refused(pcd_folder, tmp_path):
    config = MapConfig(log=str(pcd_folder), out=str(tmp_path / "m"), outputs=["map_server"])
    with pytest.raises(InputError, match="'map_server' is not written for a 3-D map"):
        map_log(config)
