"""gpom map on scans with class labels: the semantic outputs beside the occupancy map's."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from gpom.errors import InputError
from gpom.io import write_carmen
from gpom.io.outputs import load_npz
from gpom.io.semantic import FREE_RGB, SEMANTIC_PLY_DTYPE, UNSURE_RGB, load_semantic_npz
from gpom.pipeline import map_log
from tiny_logs import config_for, room_log

WALL_X, WALL_Y = 3, 5  # the class ids: the walls |x| = 3 and the walls |y| = 3
CLASS_FILE = """\
classes:
  0: {name: unlabeled, color: [0, 0, 0]}
  3: {name: side, color: [200, 30, 30]}
  5: {name: end, color: [30, 30, 200]}
ignore: 0
"""


def labelled_room_log(n_poses: int = 6):
    """The room of ``tiny_logs.room_log``, each beam labelled by the wall it hits."""
    log = room_log(n_poses=n_poses, n_beams=60)
    scans = []
    for scan in log.scans:
        angle = scan.pose[2] + scan.bearings
        hit = scan.pose[:2] + scan.ranges[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
        labels = np.where(np.abs(hit[:, 0]) >= np.abs(hit[:, 1]), WALL_X, WALL_Y)
        scans.append(replace(scan, labels=labels.astype(np.int64)))
    return replace(log, scans=scans)


@pytest.fixture(scope="module")
def labelled_map(tmp_path_factory):
    d = tmp_path_factory.mktemp("semantic")
    log = d / "room.log"
    write_carmen(labelled_room_log(), log)
    (d / "classes.yaml").write_text(CLASS_FILE)
    config = config_for(log, d / "out", classes=str(d / "classes.yaml"), outputs=["npz", "figures"])
    return map_log(config), d


def test_semantic_outputs_of_a_labelled_log(labelled_map):
    result, d = labelled_map
    out = d / "out"
    assert [p.name for p in result.files["semantic"]] == ["semantic.npz", "semantic.png"]
    assert (out / "semantic.png").stat().st_size > 0
    grid = load_npz(out / "map.npz")
    sem = load_semantic_npz(out / "semantic.npz")
    k = 2
    assert sem.class_ids.tolist() == [WALL_X, WALL_Y]
    assert sem.class_names == ("side", "end")
    assert sem.colors.tolist() == [[200, 30, 30], [30, 30, 200]]
    assert sem.label.shape == grid.shape and sem.proba.shape == (k + 1, *grid.shape)
    assert sem.variance.shape == sem.proba.shape and sem.proba.dtype == np.float32
    assert np.all(sem.variance >= 0)
    # probabilities: sum to 1, the classes' to the occupancy raster's probability
    np.testing.assert_allclose(sem.proba.sum(axis=0), 1.0, atol=1e-5)
    np.testing.assert_allclose(sem.proba[1:].sum(axis=0), grid.probability, atol=1e-5)
    # the label raster follows the occupancy classes
    np.testing.assert_array_equal(sem.label == 0, grid.classes == 0)
    np.testing.assert_array_equal(sem.label == k + 1, grid.classes == 2)
    occupied = grid.classes == 1
    assert occupied.any()
    np.testing.assert_array_equal(
        sem.label[occupied], 1 + np.argmax(sem.proba[1:, occupied], axis=0)
    )
    # the walls get their own class: at the side walls (x = +-3) side, at the ends end
    centres = grid.cell_centres().reshape(*grid.shape, 2)
    near_x = occupied & (np.abs(np.abs(centres[..., 0]) - 3.0) < 0.3)
    near_x &= np.abs(centres[..., 1]) < 1.5
    near_y = occupied & (np.abs(np.abs(centres[..., 1]) - 3.0) < 0.3)
    near_y &= np.abs(centres[..., 0]) < 1.5
    assert near_x.any() and near_y.any()
    assert np.mean(sem.label[near_x] == 1) > 0.8
    assert np.mean(sem.label[near_y] == 2) > 0.8
    # colours: free white, unsure grey, classes as the class file says
    rgb = sem.rgb()
    assert np.all(rgb[sem.label == 0] == FREE_RGB)
    assert np.all(rgb[sem.label == k + 1] == UNSURE_RGB)
    assert np.all(rgb[sem.label == 1] == [200, 30, 30])
    # summary: the class shares
    summary = json.loads((out / "summary.json").read_text())
    shares = summary["semantic"]["shares"]
    assert list(shares) == ["free", "side", "end", "unsure"]
    assert sum(shares.values()) == pytest.approx(1.0)
    assert shares["free"] == pytest.approx(summary["classes"]["free"])
    assert shares["unsure"] == pytest.approx(summary["classes"]["unsure"])
    assert shares["side"] + shares["end"] == pytest.approx(summary["classes"]["occupied"])
    assert summary["files"]["semantic"] == ["semantic.npz", "semantic.png"]
    assert summary["semantic"]["class_ids"] == [WALL_X, WALL_Y]


def test_unlabelled_log_writes_no_semantic_outputs(labelled_map, tmp_path):
    result, d = labelled_map
    log = tmp_path / "plain.log"
    write_carmen(room_log(n_poses=3), log)
    # into the folder of the labelled run: its semantic files are removed as stale
    out = tmp_path / "out"
    for p in result.files["semantic"]:
        out.mkdir(exist_ok=True)
        (out / p.name).write_bytes(p.read_bytes())
    (out / "summary.json").write_text((d / "out" / "summary.json").read_text())
    plain = map_log(config_for(log, out, outputs=["npz"]))
    assert "semantic" not in plain.files and plain.semantic is None
    assert "semantic" not in json.loads((out / "summary.json").read_text())
    assert not (out / "semantic.npz").exists() and not (out / "semantic.png").exists()
    with pytest.raises(InputError, match=r"semantic: on, but the scans .* carry no class labels"):
        map_log(config_for(log, tmp_path / "on", semantic="on"))


def test_semantic_off_and_a_bad_class_file(tmp_path):
    log = tmp_path / "room.log"
    write_carmen(labelled_room_log(n_poses=3), log)
    off = map_log(config_for(log, tmp_path / "off", semantic="off", outputs=["npz"]))
    assert "semantic" not in off.files
    (tmp_path / "bad.yaml").write_text("nothing: here\n")
    with pytest.raises(InputError, match=r"bad\.yaml: neither gpom's class file"):
        map_log(config_for(log, tmp_path / "bad", classes=str(tmp_path / "bad.yaml")))


def test_semantic_outputs_of_labelled_pcd_scans(tmp_path):
    """3-D: a folder of ASCII PCD scans with a ``label`` field (floor and ceiling 1, walls 2)."""
    from gpom.core.geometry import beam_points
    from gpom.io.pcd import rpy_quaternion
    from scenes import cube_room_scans

    folder = tmp_path / "room"
    folder.mkdir()
    for k, s in enumerate(cube_room_scans(n_poses=4, range_std=0.0, seed=4), start=1):
        world = beam_points(s.pose, s.mount, s.ranges, s.bearings)
        label = np.where((world[:, 2] < 0.05) | (world[:, 2] > 2.45), 1, 2)
        view = " ".join(f"{v:.9g}" for v in (*s.pose[:3], *rpy_quaternion(s.pose[3:])))
        head = (
            "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z label\nSIZE 4 4 4 4\nTYPE F F F U\n"
            f"COUNT 1 1 1 1\nWIDTH {len(world)}\nHEIGHT 1\nVIEWPOINT {view}\n"
            f"POINTS {len(world)}\nDATA ascii\n"
        )
        rows = "".join(
            f"{x:.6f} {y:.6f} {z:.6f} {c}\n" for (x, y, z), c in zip(world, label, strict=True)
        )
        (folder / f"room_{k}.pcd").write_text(head + rows)
    out = tmp_path / "map"
    config = config_for(folder, out, resolution=0.25, outputs=["npz", "ply", "figures"])
    config.model.tile_size = 2.0
    result = map_log(config)
    names = [p.name for p in result.files["semantic"]]
    assert names == ["semantic.npz", "semantic.png", "semantic.ply"]
    grid = load_npz(out / "map.npz")
    sem = load_semantic_npz(out / "semantic.npz")
    assert grid.dim == 3 and sem.label.shape == grid.shape
    np.testing.assert_allclose(sem.proba.sum(axis=0), 1.0, atol=1e-5)
    np.testing.assert_array_equal(sem.label == 0, grid.classes == 0)
    np.testing.assert_array_equal(sem.label == 3, grid.classes == 2)
    raw = (out / "semantic.ply").read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    assert b"property int label" in raw[:end] and b"property uchar red" in raw[:end]
    voxels = np.frombuffer(raw[end:], dtype=SEMANTIC_PLY_DTYPE)
    assert len(voxels) == int((grid.classes == 1).sum()) > 0
    assert np.all(voxels["occupancy"] >= grid.thresholds[1] - 1e-6)
    assert set(voxels["label"].tolist()) <= {1, 2}
    assert sem.class_ids.tolist() == [1, 2]  # so label id k is code k
    rgb = np.column_stack([voxels["red"], voxels["green"], voxels["blue"]])
    np.testing.assert_array_equal(rgb, sem.colors[voxels["label"] - 1])
    # the floor's voxels are mostly floor, the walls' mostly wall
    z = voxels["z"]
    assert np.mean(voxels["label"][z < 0.2] == 1) > 0.7
    assert np.mean(voxels["label"][(z > 0.8) & (z < 1.7)] == 2) > 0.7


# -- --hold-out: the semantic maps scored on the held-out scans ---------------------------------
def _check_semantic_block(sem, categories):
    from gpom.evaluation.semantic_scoring import BKI_SUPPORTS

    assert sem["categories"] == categories
    assert sem["n_hits"] > 0 and sem["n_free"] > 0
    assert set(sem) >= {"gp", "s_bki", "s_csm"} and "network" not in sem  # labels as given
    for key in ("gp", "s_bki", "s_csm"):
        r = sem[key]
        assert 0.0 <= r["miou"] <= 1.0 and 0.0 <= r["accuracy"] <= 1.0
        assert 0.0 <= r["ece"] <= 1.0 and np.isfinite(r["nll"]) and r["seconds"] >= 0
        assert list(r["iou"]) == categories
        assert all(v is None or 0.0 <= v <= 1.0 for v in r["iou"].values())
    assert sem["s_bki"]["ell"] in BKI_SUPPORTS
    assert sem["gp"]["nll"] < sem["s_csm"]["nll"]


def test_hold_out_scores_the_semantic_maps(tmp_path, capsys):
    from gpom.cli.common import print_summary

    log = tmp_path / "room.log"
    write_carmen(labelled_room_log(n_poses=8), log)
    (tmp_path / "classes.yaml").write_text(CLASS_FILE)
    config = config_for(
        log, tmp_path / "out", classes=str(tmp_path / "classes.yaml"), hold_out=4, resolution=0.25
    )
    result = map_log(config)
    score = json.loads((tmp_path / "out" / "score.json").read_text())
    sem = score["semantic"]
    assert sem["classes"] == [WALL_X, WALL_Y]
    _check_semantic_block(sem, ["free", "side", "end"])
    assert sem["gp"]["miou"] > 0.5
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["score"]["semantic"] == sem
    assert 0 < summary["seconds"]["score_semantic"] <= summary["seconds"]["score"]
    print_summary(result, "map")
    shown = capsys.readouterr().out
    assert "semantic, " in shown and "S-BKI (ell" in shown and "S-CSM" in shown
    # semantics off, and an unlabelled log: no semantic block
    off = tmp_path / "off"
    map_log(config_for(log, off, semantic="off", hold_out=4, resolution=0.25))
    assert "semantic" not in json.loads((off / "score.json").read_text())
    plain = tmp_path / "plain.log"
    write_carmen(room_log(n_poses=8), plain)
    map_log(config_for(plain, tmp_path / "plain", hold_out=4, resolution=0.25))
    assert "semantic" not in json.loads((tmp_path / "plain" / "score.json").read_text())


def write_labelled_rooms(folder, n_scans: int = 12, azimuths: int = 60, rings: int = 8):
    """``n_scans`` sparse labelled scans of :func:`gpom.sim.rooms3d.rooms` (``rings`` of
    ``azimuths`` beams, 20 m) as a folder of ASCII PCD files, in three classes: floor 1, wall 2,
    the rest 3."""
    from gpom.core.geometry import beam_points
    from gpom.io.pcd import rpy_quaternion
    from gpom.sim import rooms3d

    folder.mkdir()
    world = rooms3d.rooms(0)
    poses = rooms3d.path_poses(world, 0.8)[:n_scans]
    az, el = np.meshgrid(
        np.linspace(-np.pi, np.pi, azimuths, endpoint=False),
        np.radians(np.linspace(-15, 15, rings)),
    )
    angles = np.column_stack([az.ravel(), el.ravel()])
    pattern = rooms3d.BeamPattern(angles, rooms3d.LIDAR16.sensor, "sparse")
    for k, s in enumerate(rooms3d.simulate(world, poses, pattern, rng=0), start=1):
        hit = s.hit_mask()
        world_pts = beam_points(s.pose, s.mount, s.ranges[hit], s.bearings[hit])
        label = np.select([s.labels[hit] == 1, s.labels[hit] == 2], [1, 2], 3)
        view = " ".join(f"{v:.9g}" for v in (*s.pose[:3], *rpy_quaternion(s.pose[3:])))
        head = (
            "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z label\nSIZE 4 4 4 4\nTYPE F F F U\n"
            f"COUNT 1 1 1 1\nWIDTH {len(world_pts)}\nHEIGHT 1\nVIEWPOINT {view}\n"
            f"POINTS {len(world_pts)}\nDATA ascii\n"
        )
        rows = "".join(
            f"{x:.6f} {y:.6f} {z:.6f} {c}\n" for (x, y, z), c in zip(world_pts, label, strict=True)
        )
        (folder / f"rooms_{k:02d}.pcd").write_text(head + rows)
    return folder


def test_hold_out_scores_the_semantic_maps_of_sparse_3d_scans(tmp_path):
    """Twelve sparse simulated scans, three classes, every 4th held out (la3dm's protocol)."""
    folder = write_labelled_rooms(tmp_path / "rooms")
    out = tmp_path / "map"
    config = config_for(folder, out, hold_out=4, hold_out_protocol="scans", resolution=0.25)
    config.model.tile_size = 2.0
    map_log(config)
    score = json.loads((out / "score.json").read_text())
    assert score["n_held_out_scans"] == 3
    sem = score["semantic"]
    assert sem["classes"] == [1, 2, 3]
    _check_semantic_block(sem, ["free", "class 1", "class 2", "class 3"])
    assert sem["gp"]["miou"] > sem["s_csm"]["miou"]
