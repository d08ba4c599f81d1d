"""Semantic scores on held-out points: every 4th beam of a single labelled scan held out
(protocol ``points``), its test points, the scores of the GP, S-BKI and S-CSM, and the whole
``gpom map`` command on a SemanticKITTI-layout folder of one simulated scan."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gpom.core.geometry import beam_points
from gpom.core.scan import Scan
from gpom.evaluation import hold_out, semantic_scoring
from gpom.evaluation.semantic_scoring import BKI_SUPPORTS, score_semantic
from gpom.sim import rooms3d

#: SemanticKITTI's raw ids for the three classes of the simulated rooms: road, building, other.
RAW = {1: 40, 2: 50, 3: 99}


def _rooms_scan(step: int = 3):
    """One scan of the simulated rooms from the 16-ring LiDAR (every ``step``-th beam), labels in
    three classes: floor 1, wall 2, the rest 3."""
    world = rooms3d.rooms(0)
    pose = rooms3d.path_poses(world, 0.8)[2]
    pattern = rooms3d.BeamPattern(rooms3d.LIDAR16.angles[::step], rooms3d.LIDAR16.sensor, "l16")
    (scan,) = rooms3d.simulate(world, pose[None], pattern, rng=0)
    labels = np.select([scan.labels == 1, scan.labels == 2], [1, 2], 3)
    return Scan(scan.pose, scan.ranges, scan.bearings, scan.pose_cov, scan.sensor, labels=labels)


def test_the_points_protocol_scores_a_single_labelled_scan():
    from gpom.core.mapper import GPOccupancyMap
    from gpom.core.semantic import SemanticGPMap

    scan = _rooms_scan()
    train, held, _ = hold_out([scan], 4, "points")
    assert len(train) == len(held) == 1
    assert held[0].n_beams == scan.n_beams // 4
    classes = np.array([1, 2, 3])
    X, y, unknown = semantic_scoring.test_points(held, classes, "points")
    hits = held[0].hit_mask() & (held[0].labels >= 0)
    assert unknown == 0 and int(np.count_nonzero(y > 0)) == int(hits.sum())
    # the labelled test hits are the held-out beams' end points with their labels
    ends = beam_points(held[0].pose, held[0].mount, held[0].ranges[hits], held[0].bearings[hits])
    np.testing.assert_allclose(X[y > 0], ends)
    np.testing.assert_array_equal(y[y > 0], held[0].labels[hits])
    # each free test point lies on a held-out beam, short of its hit
    origin = beam_points(scan.pose, scan.mount, 0.0, np.zeros(2))
    free = X[y == 0]
    assert len(free) > 0.9 * len(ends)
    assert np.all(np.linalg.norm(free - origin, axis=1) < held[0].ranges[hits].max())
    model = GPOccupancyMap(
        optimize=False, max_points=150, quadrature_points=2, n_restarts=0, tile_size=2.0
    ).fit(train)
    semantic = SemanticGPMap(occupancy=model).fit(train)
    block = score_semantic(semantic, train, held, 0.25, "points")
    assert block["n_hits"] == int(hits.sum()) and block["n_free"] == len(free)
    for key in ("gp", "s_bki", "s_csm"):
        r = block[key]
        assert set(r) >= {"miou", "iou", "accuracy", "nll", "ece", "seconds"}
        assert 0.0 <= r["miou"] <= 1.0 and np.isfinite(r["nll"]) and 0.0 <= r["ece"] <= 1.0
    assert block["s_bki"]["ell"] in BKI_SUPPORTS
    # the class GP, fitted on three beams in four, names the fourth's classes
    given_occupied = semantic.predict_class_proba(X[y > 0])
    assert np.mean(1 + np.argmax(given_occupied, axis=1) == y[y > 0]) > 0.9


def write_semantickitti(folder, scans):
    """``scans`` as a SemanticKITTI folder: ``velodyne/NNNNNN.bin`` (float32 x y z intensity in
    the sensor's frame), ``labels/NNNNNN.label`` (uint32, the raw class id in the lower 16 bits,
    an instance id above it) and ``poses.txt`` (KITTI's 12 numbers a line)."""
    from gpom.core.geometry import rotation_matrix

    (folder / "velodyne").mkdir(parents=True)
    (folder / "labels").mkdir()
    lines = []
    for k, s in enumerate(scans):
        hit = s.hit_mask()
        local = beam_points(np.zeros(6), np.zeros(6), s.ranges[hit], s.bearings[hit])
        raw = np.column_stack([local, np.zeros(len(local))]).astype("<f4")
        raw.tofile(folder / "velodyne" / f"{k:06d}.bin")
        ids = np.array([RAW[int(c)] for c in s.labels[hit]], dtype=np.uint32)
        (ids | (np.uint32(7) << np.uint32(16))).astype("<u4").tofile(
            folder / "labels" / f"{k:06d}.label"
        )
        T = np.eye(4)[:3]
        T[:, :3] = rotation_matrix(s.pose[3:])
        T[:, 3] = s.pose[:3]
        lines.append(" ".join(f"{v:.9g}" for v in T.ravel()))
    (folder / "poses.txt").write_text("\n".join(lines) + "\n")
    return folder


CLASS_FILE = """\
labels: {0: unlabeled, 40: road, 50: building, 99: other-object}
color_map: {0: [0, 0, 0], 40: [255, 0, 255], 50: [0, 200, 255], 99: [255, 255, 50]}
learning_map: {0: 0, 40: 1, 50: 2, 99: 3}
learning_map_inv: {0: 0, 1: 40, 2: 50, 3: 99}
"""


def test_gpom_map_scores_one_semantickitti_scan_with_every_4th_point_held_out(tmp_path, capsys):
    from gpom.cli import main

    scan = _rooms_scan(step=4)
    folder = write_semantickitti(tmp_path / "seq", [scan])
    (tmp_path / "semantic-kitti.yaml").write_text(CLASS_FILE)
    (tmp_path / "fast.yaml").write_text(
        "model:\n  optimize: false\n  max_points: 120\n  quadrature_points: 2\n  n_restarts: 0\n"
        "  tile_size: 2.0\nresolution: 0.25\nworkers: 1\noutputs: [npz]\n"
    )
    out = tmp_path / "map"
    argv = ["map", str(folder), "--out", str(out), "--config", str(tmp_path / "fast.yaml")]
    argv += ["--hold-out", "4", "--hold-out-protocol", "points"]
    assert main([*argv, "--classes", str(tmp_path / "semantic-kitti.yaml")]) == 0
    shown = capsys.readouterr().out
    score = json.loads((out / "score.json").read_text())
    hits = int(scan.hit_mask().sum())
    assert score["protocol"] == "points" and score["n_held_out_scans"] == 1
    assert score["n_held_out_beams"] == hits // 4
    assert score["n_held_out_beams"] + score["n_fit_beams"] == hits
    assert f"held out {hits // 4:,} of {hits:,} beams of 1 scans (points)" in shown
    for key in ("gp_points", "gp_raster", "bgk"):
        assert 0.5 < score[key]["auc"] <= 1.0
    sem = score["semantic"]
    assert sem["categories"] == ["free", "road", "building", "other-object"]
    assert sem["n_hits"] == hits // 4 and sem["n_unknown_class"] == 0
    for key in ("gp", "s_bki", "s_csm"):
        assert {"miou", "accuracy", "nll", "ece", "seconds"} <= set(sem[key])
        assert list(sem[key]["iou"]) == sem["categories"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seconds"]["score_semantic"] > 0
    # the fit saw three beams in four (its hits merged per cell)
    assert summary["scans"] == 1 and 0.9 * score["n_fit_beams"] < summary["hits"]
    assert summary["hits"] <= score["n_fit_beams"] == hits - hits // 4


def test_the_points_protocol_on_an_unlabelled_log(tmp_path):
    from gpom.io import write_carmen
    from gpom.pipeline import map_log
    from tiny_logs import config_for, room_log

    log = tmp_path / "room.log"
    write_carmen(room_log(n_poses=2, n_beams=80), log)
    config = config_for(log, tmp_path / "out", hold_out=4, hold_out_protocol="points")
    result = map_log(config)
    score = json.loads((tmp_path / "out" / "score.json").read_text())
    assert "semantic" not in score and score["n_fit_scans"] == score["n_held_out_scans"] == 2
    assert score["n_held_out_beams"] == 40 and score["n_fit_beams"] == 120
    assert 0.5 < score["gp_points"]["auc"] <= 1.0 and "grid" in score
    assert result.counts["scans"] == 2


@pytest.mark.parametrize("protocol", ["points"])
def test_points_protocol_is_a_config_choice(protocol):
    from gpom.config import HOLD_OUT_PROTOCOLS, MapConfig, options_table

    assert protocol in HOLD_OUT_PROTOCOLS
    assert "points: every N-th beam of every scan" in options_table(MapConfig)
