"""gpom map on scans with class labels: the semantic outputs beside the occupancy map's."""

from __future__ import annotations

import importlib.util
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


def write_labelled_pcd(path, pose, points, label):
    """An ASCII PCD of world ``points`` with a ``label`` field, its sensor at ``pose`` (the
    VIEWPOINT), as S-BKI's data sets write them."""
    from gpom.io.pcd import rpy_quaternion

    view = " ".join(f"{v:.9g}" for v in (*pose[:3], *rpy_quaternion(pose[3:])))
    head = (
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z label\nSIZE 4 4 4 4\nTYPE F F F U\n"
        f"COUNT 1 1 1 1\nWIDTH {len(points)}\nHEIGHT 1\nVIEWPOINT {view}\n"
        f"POINTS {len(points)}\nDATA ascii\n"
    )
    rows = "".join(
        f"{x:.6f} {y:.6f} {z:.6f} {c}\n" for (x, y, z), c in zip(points, label, strict=True)
    )
    path.write_text(head + rows)


def test_semantic_outputs_of_labelled_pcd_scans(tmp_path):
    """3-D: a folder of ASCII PCD scans with a ``label`` field (floor and ceiling 1, walls 2)."""
    from gpom.core.geometry import beam_points
    from scenes import cube_room_scans

    folder = tmp_path / "room"
    folder.mkdir()
    for k, s in enumerate(cube_room_scans(n_poses=4, range_std=0.0, seed=4), start=1):
        world = beam_points(s.pose, s.mount, s.ranges, s.bearings)
        label = np.where((world[:, 2] < 0.05) | (world[:, 2] > 2.45), 1, 2)
        write_labelled_pcd(folder / f"room_{k}.pcd", s.pose, world, label)
    out = tmp_path / "map"
    rerun = importlib.util.find_spec("rerun") is not None
    outputs = ["npz", "ply", "figures"] + (["rerun"] if rerun else [])
    config = config_for(folder, out, resolution=0.25, outputs=outputs)
    config.model.tile_size = 2.0
    result = map_log(config)
    names = [p.name for p in result.files["semantic"]]
    assert names == ["semantic.npz", "semantic.png", "semantic.ply"] + (
        ["semantic.rrd"] if rerun else []
    )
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
        write_labelled_pcd(folder / f"rooms_{k:02d}.pcd", s.pose, world_pts, label)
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


# -- a semantic model travels: saved, queried, merged, continued ----------------------------------
def _labelled_logs(d, n_poses=6):
    """The labelled room's scans in two logs (its first and last poses) and the class file."""
    from gpom.io.log import Log

    log = labelled_room_log(n_poses=n_poses)
    half = n_poses // 2
    paths = []
    for name, part in (("a", slice(0, half)), ("b", slice(half, n_poses))):
        scans = log.scans[part]
        write_carmen(
            Log(scans, source=name, format="carmen", sensor=scans[0].sensor), d / f"{name}.log"
        )
        paths.append(d / f"{name}.log")
    (d / "classes.yaml").write_text(CLASS_FILE)
    return paths


@pytest.fixture(scope="module")
def saved_models(tmp_path_factory):
    """The two halves of the labelled room mapped with --save-model, and both in one log."""
    d = tmp_path_factory.mktemp("models")
    a, b = _labelled_logs(d)
    write_carmen(labelled_room_log(), d / "both.log")
    classes = str(d / "classes.yaml")
    for log in (a, b):
        map_log(config_for(log, d / log.stem, classes=classes, outputs=["npz"], save_model=True))
    return d


def test_a_saved_semantic_model_is_queried_at_points_and_on_a_grid(saved_models):
    from gpom.config import QueryConfig
    from gpom.io.model import load_model
    from gpom.pipeline import query_model, query_points

    d = saved_models
    model = d / "a" / "model.gpom"
    saved = load_model(model)
    assert saved.semantic is not None and saved.semantic.occupancy_ is saved.model
    assert saved.info["class_table"] == {
        "ids": [WALL_X, WALL_Y],
        "names": ["side", "end"],
        "colors": [[200, 30, 30], [30, 30, 200]],
    }
    pts = np.vstack(
        [np.random.default_rng(0).uniform(-3.4, 3.4, (60, 2)), [[3.3, 0.0], [0.0, 3.3]]]
    )
    (d / "pts.csv").write_text("x,y\n" + "".join(f"{x!r},{y!r}\n" for x, y in pts.tolist()))
    result = query_points(model, d / "pts.csv", d / "p.csv", workers=1)
    lines = (d / "p.csv").read_text().splitlines()
    assert lines[0] == f"x,y,p,variance,class,p_free,p_{WALL_X},p_{WALL_Y},label,entropy"
    table = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    p, cls, proba, label, entropy = (
        table[:, 2],
        table[:, 4],
        table[:, 5:8],
        table[:, 8],
        table[:, 9],
    )
    np.testing.assert_allclose(proba.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    # the classes add up to the occupancy map's P(occupied) at the same points
    np.testing.assert_allclose(proba[:, 1:].sum(axis=1), p, rtol=0, atol=1e-12)
    np.testing.assert_allclose(p, saved.model.predict_proba(pts), rtol=0, atol=1e-12)
    np.testing.assert_allclose(proba, saved.semantic.predict_proba(pts), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(label == 0, cls == 0)
    np.testing.assert_array_equal(label == 3, cls == 2)
    occupied = cls == 1
    np.testing.assert_array_equal(label[occupied], 1 + np.argmax(proba[occupied, 1:], axis=1))
    assert label[-2] == 1 and label[-1] == 2  # the side wall, the end wall
    logs = np.log(np.where(proba > 0, proba, 1.0))
    np.testing.assert_allclose(entropy, -(proba * logs).sum(axis=1), rtol=1e-12, atol=1e-15)
    assert list(result["semantic"]["shares"]) == ["free", "side", "end", "unsure"]
    # the grid: the semantic outputs as gpom map wrote them, with the map's class names
    q = query_model(
        QueryConfig(model_file=str(model), out=str(d / "q"), outputs=["npz", "figures"], workers=1)
    )
    assert [f.name for f in q.files["semantic"]] == ["semantic.npz", "semantic.png"]
    got, want = (
        load_semantic_npz(d / "q" / "semantic.npz"),
        load_semantic_npz(d / "a" / "semantic.npz"),
    )
    assert got.class_names == ("side", "end") and got.colors.tolist() == want.colors.tolist()
    for name in ("label", "proba", "variance"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
    summary = json.loads((d / "q" / "summary.json").read_text())
    assert summary["semantic"]["class_names"] == ["side", "end"]


def test_merged_semantic_models_are_the_merge_of_their_maps(saved_models):
    from gpom.io.model import load_model
    from gpom.pipeline import merge_models

    d = saved_models
    paths = [d / "a" / "model.gpom", d / "b" / "model.gpom"]
    out, _ = merge_models(paths, d / "ab.gpom")
    merged = load_model(out)
    a, b = (load_model(p) for p in paths)
    expect = a.semantic.merge(b.semantic)
    assert merged.semantic.n_scans_ == 6 and merged.model.n_scans_ == 6
    assert merged.semantic.hits_.weight.sum() == a.semantic.hits_.weight.sum()
    assert merged.info["class_table"] == a.info["class_table"]
    X = np.random.default_rng(2).uniform(-3.5, 3.5, (300, 2))
    for got, want in zip(
        merged.semantic.predict_distribution(X), expect.predict_distribution(X), strict=True
    ):
        np.testing.assert_array_equal(got, want)


def test_a_semantic_prior_is_continued_with_a_labelled_log(saved_models):
    from gpom.io import read_log
    from gpom.io.model import load_model

    d = saved_models
    prior = d / "a" / "model.gpom"
    config = config_for(
        d / "b.log",
        d / "ab-prior",
        classes=str(d / "classes.yaml"),
        outputs=["npz"],
        save_model=True,
        prior=str(prior),
    )
    result = map_log(config)
    assert [p.name for p in result.files["semantic"]] == ["semantic.npz"]
    cont = load_model(d / "ab-prior" / "model.gpom")
    again = load_model(prior).semantic
    again.update(read_log(d / "b.log").scans)  # the occupancy map and the class GP
    assert cont.semantic.n_scans_ == again.n_scans_ == 6
    assert cont.semantic.beta_ == again.beta_ and cont.semantic.kernel_.theta == again.kernel_.theta
    X = np.random.default_rng(3).uniform(-3.5, 3.5, (300, 2))
    for got, want in zip(
        cont.semantic.predict_distribution(X), again.predict_distribution(X), strict=True
    ):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_semantic_and_occupancy_models_do_not_mix(saved_models, tmp_path):
    from gpom.pipeline import merge_models

    d = saved_models
    map_log(config_for(d / "b.log", tmp_path / "plain", semantic="off", save_model=True))
    plain, sem = tmp_path / "plain" / "model.gpom", d / "a" / "model.gpom"
    with pytest.raises(InputError, match=rf"^{plain}: not a semantic map, and {sem} is one"):
        merge_models([sem, plain], tmp_path / "x.gpom")
    with pytest.raises(InputError, match=rf"^{plain}: not a semantic map"):
        merge_models([plain, sem], tmp_path / "x.gpom")
    assert not (tmp_path / "x.gpom").exists()
    # other classes: the end walls labelled 7
    log = labelled_room_log(n_poses=3)
    log = replace(
        log, scans=[replace(s, labels=np.where(s.labels == WALL_Y, 7, s.labels)) for s in log.scans]
    )
    write_carmen(log, tmp_path / "other.log")
    map_log(config_for(tmp_path / "other.log", tmp_path / "other", save_model=True))
    other = tmp_path / "other" / "model.gpom"
    with pytest.raises(InputError, match=rf"^{other}: a semantic map of classes \[3, 7\]"):
        merge_models([sem, other], tmp_path / "x.gpom")
    # --prior: an occupancy model with a labelled log, a semantic one with an unlabelled log
    with pytest.raises(InputError, match=rf"^{plain}: not a semantic map .* carry labels"):
        map_log(config_for(d / "a.log", tmp_path / "p1", prior=str(plain)))
    unlabelled = tmp_path / "plain.log"
    write_carmen(room_log(n_poses=3), unlabelled)
    with pytest.raises(InputError, match=rf"^{unlabelled}: its scans carry no class labels"):
        map_log(config_for(unlabelled, tmp_path / "p2", prior=str(sem)))
    # a label the prior's classes do not hold: named with the prior
    with pytest.raises(InputError, match=rf"^{sem}: the semantic map of classes \[3, 5\]"):
        map_log(config_for(tmp_path / "other.log", tmp_path / "p3", prior=str(sem)))
    # semantics off: the occupancy map alone continued, no semantic part saved
    off = config_for(unlabelled, tmp_path / "p4", prior=str(sem), semantic="off", save_model=True)
    map_log(off)
    from gpom.io.model import load_model

    assert load_model(tmp_path / "p4" / "model.gpom").semantic is None


def test_a_block_map_writes_its_semantic_outputs(tmp_path, monkeypatch):
    """A 3-D map large enough to be kept as voxel blocks (here: any, the limit set to 0)."""
    import gpom.parallel.tile_query as tile_query
    from gpom.io.semantic import SemanticBlocks

    monkeypatch.setattr(tile_query, "DENSE_CELLS_3D", 0)
    folder = write_labelled_rooms(tmp_path / "rooms", n_scans=6)
    out = tmp_path / "map"
    config = config_for(folder, out, resolution=0.3, outputs=["npz", "ply"], save_model=True)
    config.model.tile_size = 2.0
    result = map_log(config)
    assert [p.name for p in result.files["semantic"]] == ["semantic.npz", "semantic.ply"]
    grid = load_npz(out / "map.npz")
    sem = load_semantic_npz(out / "semantic.npz")
    assert isinstance(sem, SemanticBlocks) and sem.blocks.tolist() == grid.blocks.tolist()
    np.testing.assert_allclose(sem.proba[1:].sum(axis=0), grid.probability, atol=1e-5)
    np.testing.assert_array_equal(sem.label == 0, grid.classes == 0)
    raw = (out / "semantic.ply").read_bytes()
    voxels = np.frombuffer(raw[raw.index(b"end_header\n") + 11 :], dtype=SEMANTIC_PLY_DTYPE)
    assert len(voxels) == len(grid.voxels((1,))[0]) > 0
    assert set(voxels["label"].tolist()) <= {1, 2, 3}
    summary = json.loads((out / "summary.json").read_text())
    assert sum(summary["semantic"]["shares"].values()) == pytest.approx(1.0)
    assert summary["semantic"]["shares"]["unsure"] == pytest.approx(summary["classes"]["unsure"])
