"""``gpom map`` on a folder of PCD scans: a 3-D map, its outputs and its hold-out score."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gpom.config import MapConfig, ModelSettings
from gpom.core.geometry import beam_points
from gpom.errors import InputError
from gpom.io.mesh import surface_mesh
from gpom.io.outputs import load_npz
from gpom.io.ply import read_ply
from gpom.pipeline import map_log
from scenes import cube_room_scans

pypcd4 = pytest.importorskip("pypcd4")
pytest.importorskip("octomap")
pytest.importorskip("rerun")
pytest.importorskip("skimage")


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
        outputs=["npz", "ply", "figures", "octomap", "mesh", "rerun"],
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
    # the surface mesh: its vertices inside the map, each at P(occupied) = the occupied threshold
    # (space no ray reached held below it)
    assert (out / "mesh.png").stat().st_size > 0
    mesh = surface_mesh(grid)
    assert not mesh.empty and (out / "mesh.ply").read_bytes().count(b"element face") == 1
    lo, hi = np.reshape(grid.extent, (2, 3))
    assert np.all((mesh.vertices >= lo) & (mesh.vertices <= hi))
    from scipy.ndimage import map_coordinates

    index = ((mesh.vertices - grid.origin) / grid.resolution - 0.5)[:, ::-1]  # z, y, x
    from gpom.io.mesh import seen_field

    field = seen_field(grid.probability, grid.classes, grid.thresholds, grid.thresholds[1])
    p = map_coordinates(field, index.T, order=1)
    np.testing.assert_allclose(p, grid.thresholds[1], atol=1e-5)  # float32 vertices
    # the Rerun recording: one box an occupied voxel
    from rerun.chunk import RrdReader

    boxes = sum(
        len(ch.to_record_batch().column("Boxes3D:centers")[0].values)
        for ch in RrdReader(out / "map.rrd").stream()
        if str(ch.entity_path) == "/world/map/occupied"
    )
    assert boxes == len(voxels)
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


def test_scans_with_a_poses_file_map_as_their_pcd_folder_does(pcd_folder, tmp_path):
    # the same scans as KITTI Velodyne files in the sensor's frame beside a poses.txt: the
    # reader is guessed and the map is the PCD folder's (up to the float32 rounding of points)
    from gpom.core.geometry import rotation_matrix
    from gpom.io import read_log

    folder = tmp_path / "kitti"
    (folder / "velodyne").mkdir(parents=True)
    rows = []
    for k, s in enumerate(read_log(pcd_folder).scans):
        R = rotation_matrix(s.pose[3:])
        local = (beam_points(s.pose, s.mount, s.ranges, s.bearings) - s.pose[:3]) @ R
        np.column_stack([local, np.zeros(len(local))]).astype("<f4").tofile(
            folder / "velodyne" / f"{k:06d}.bin"
        )
        rows.append(" ".join(f"{v:.17g}" for v in np.column_stack([R, s.pose[:3]]).ravel()))
    (folder / "poses.txt").write_text("\n".join(rows) + "\n")
    maps = {}
    for name, log in [("pcd", pcd_folder), ("kitti", folder)]:
        config = MapConfig(
            log=str(log),
            out=str(tmp_path / name),
            resolution=0.2,
            outputs=["npz"],
            workers=1,
            # the hyperparameters learnt, as gpom map does: the unfitted default kernel (1 m
            # length scale, bias 10) has a nearly singular Gram, on which the points' float32
            # rounding alone moves 1 % of the voxels by more than 1e-3
        )
        maps[name] = map_log(config).grid
    assert maps["kitti"].shape == maps["pcd"].shape
    diff = np.abs(maps["kitti"].probability - maps["pcd"].probability)
    # a training point that float32 rounding moves across a tile's edge changes that tile, or
    # across the edge of the raster's reach (a voxel computed in one map is the prior in the
    # other, unsure in both): nearly every voxel is the same, none far off where it is classified
    assert np.quantile(diff, 0.99) < 1e-3
    off = diff > 0.05
    assert off.mean() < 0.01
    assert np.all(maps["kitti"].classes[off] == 2) and np.all(maps["pcd"].classes[off] == 2)


def test_a_folder_reads_only_the_scans_stride_and_max_scans_take(pcd_folder, monkeypatch):
    """With the log's own poses, ``--stride`` and ``--max-scans`` reach the folder reader: the
    other scans' files are never read, and the log is the whole one's subset."""
    import gpom.io.pcd as pcd
    from gpom.io import read_log
    from gpom.pipeline import prepared_log

    whole = read_log(pcd_folder)
    read = []
    real = pcd.read_pcd
    monkeypatch.setattr(pcd, "read_pcd", lambda p, *a, **k: read.append(p) or real(p, *a, **k))
    config = MapConfig(log=str(pcd_folder), stride=2, max_scans=2)
    log = prepared_log(config, None, {})
    assert len(read) == 2 == len(log)
    assert read == sorted(pcd_folder.glob("*.pcd"), key=lambda p: int(p.stem.split("_")[1]))[0:4:2]
    for a, b in zip(log.scans, whole.scans[0:4:2], strict=True):
        np.testing.assert_array_equal(a.ranges, b.ranges)
        np.testing.assert_array_equal(a.pose, b.pose)


def test_a_large_3d_map_is_kept_as_blocks_and_written_as_the_dense_one(
    pcd_folder, tmp_path, monkeypatch
):
    """Past ``DENSE_CELLS_3D`` voxels the map is kept as blocks; its outputs are those of the
    same map kept dense: the npz's blocks make its arrays, the PLY, the OctoMap trees, the
    mesh, the summary's shares; a planar grid that large is warned of before it is computed."""
    import octomap

    import gpom.parallel.tile_query as tile_query
    from gpom.core.grid import BlockGrid, OccupancyGrid

    outputs = ["npz", "ply", "figures", "octomap", "mesh"]
    config = MapConfig(log=str(pcd_folder), out=str(tmp_path / "dense"), outputs=outputs)
    config.model = ModelSettings(optimize=False, max_points=60, n_restarts=0)
    config.workers = 1
    dense = map_log(config)
    monkeypatch.setattr(tile_query, "DENSE_CELLS_3D", dense.grid.cells - 1)
    config.out = str(tmp_path / "blocks")
    blocks = map_log(config)
    assert isinstance(dense.grid, OccupancyGrid) and isinstance(blocks.grid, BlockGrid)
    a, b = tmp_path / "dense", tmp_path / "blocks"
    stored = load_npz(b / "map.npz")
    assert isinstance(stored, BlockGrid) and stored.cells == dense.grid.cells
    back, want = stored.to_dense(), load_npz(a / "map.npz")
    for name in ("probability", "variance", "mean"):  # float32 blocks
        np.testing.assert_allclose(getattr(back, name), getattr(want, name), rtol=2e-7, atol=1e-12)
    np.testing.assert_array_equal(back.classes, want.classes)
    assert (b / "slices.png").stat().st_size > 0 and (b / "voxels.png").stat().st_size > 0
    pa, pb = read_ply(a / "occupied.ply"), read_ply(b / "occupied.ply")  # float32 fields
    assert len(pb) == len(pa) > 0
    pa, pb = np.sort(pa, order=["x", "y", "z"]), np.sort(pb, order=["x", "y", "z"])
    for name in pa.dtype.names:
        np.testing.assert_allclose(pb[name], pa[name], rtol=2e-7)
    ma, mb = surface_mesh(want), surface_mesh(stored)
    assert len(mb.faces) == len(ma.faces) > 0 and mb.area == pytest.approx(ma.area, rel=1e-6)
    ta, tb = (octomap.OcTree.read(str(d / "map.ot").encode()) for d in (a, b))
    assert ta.size() == tb.size() > 0
    sa, sb = dense.summary(), blocks.summary()
    assert sa["classes"] == sb["classes"] and sa["grid"]["cells"] == sb["grid"]["cells"]
    assert sb["grid"]["stored_cells"] == blocks.grid.stored_cells > 0
