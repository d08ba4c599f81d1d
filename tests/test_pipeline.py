"""gpom map / query as library calls: poses, sensor settings, outputs, resume, multi-resolution."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gpom.config import MapConfig, QueryConfig, load_yaml, resolve
from gpom.errors import InputError
from gpom.io import read_log
from gpom.io.map_server import read_map_server
from gpom.io.outputs import load_npz
from gpom.parallel.tile_store import stored_tiles
from gpom.pipeline import apply_sensor, default_bounds, map_log, query_model
from gpom.poses import select_poses
from tiny_logs import config_for, room_log, write_room_carmen, write_room_g2o

yaml = pytest.importorskip("yaml")


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    return {"g2o": write_room_g2o(d / "room.g2o"), "carmen": write_room_carmen(d / "room.log")}


def test_poses(logs):
    g2o = read_log(logs["g2o"])
    assert select_poses(g2o, "given") is g2o
    odo = select_poses(g2o, "odometry")
    np.testing.assert_allclose(odo.poses, g2o.poses, atol=1e-9)  # the edges are exact
    assert np.all(np.diff(odo.pose_covs[:, 0, 0]) > 0)  # dead reckoning: covariance grows
    np.testing.assert_array_equal(odo.pose_covs[0], 0.0)
    carmen = read_log(logs["carmen"])
    odo = select_poses(carmen, "odometry")
    np.testing.assert_allclose(odo.poses, carmen.poses, atol=1e-9)
    assert np.all(np.diff(odo.pose_covs[:, 1, 1]) > 0)
    # relative (the default) against marginal: a pose's covariance given the first pose near it
    marginal = select_poses(carmen, "odometry", covariance="marginal")
    assert np.all(np.diff(marginal.pose_covs[:, 1, 1]) > 0)
    assert np.all(
        np.trace(odo.pose_covs, axis1=1, axis2=2)
        <= 1e-12 + np.trace(marginal.pose_covs, axis1=1, axis2=2)
    )
    near = select_poses(carmen, "odometry", anchor_radius=1e6)  # everything anchored to scan 0
    np.testing.assert_allclose(near.pose_covs, marginal.pose_covs, atol=1e-12)
    with pytest.raises(InputError, match="pose_covariance: expected relative or marginal"):
        select_poses(carmen, "odometry", covariance="absolute")
    with pytest.raises(InputError, match=r"needs a pose graph .* this carmen log has none"):
        select_poses(carmen, "corrected")
    pytest.importorskip("gtsam")
    fixed = select_poses(g2o, "corrected")
    np.testing.assert_allclose(fixed.poses, g2o.poses, atol=1e-6)
    # the loop closure makes the last pose more certain than dead reckoning does
    assert fixed.pose_covs[-1, 0, 0] < select_poses(g2o, "odometry").pose_covs[-1, 0, 0]


def test_sensor_settings_and_bounds():
    from gpom.config import SensorSettings

    log = room_log()
    out = apply_sensor(log, SensorSettings(range_std=0.05, bearing_std=0.01))
    assert {(s.sensor.range_std, s.sensor.bearing_std) for s in out.scans} == {(0.05, 0.01)}
    assert out.scans[0].sensor.max_range == log.scans[0].sensor.max_range
    assert apply_sensor(log, SensorSettings()) is log
    with pytest.raises(InputError, match=r"sensor: SensorModel\.max_range: must exceed"):
        apply_sensor(log, SensorSettings(min_range=50.0))

    class Fitted:
        margin = 1.0

        class training_:
            mean = np.array([[-1.23, 0.01], [2.01, 3.0], [40.0, -30.0]])
            y = np.array([1.0, 1.0, -1.0])

    # the hits' extent plus the margin, out to whole cells; the tip of a free ray left out
    assert default_bounds(Fitted, 0.5) == (-2.5, -1.0, 3.5, 4.0)
    Fitted.training_.y = -np.ones(3)  # no hits at all: the free points' extent
    assert default_bounds(Fitted, 0.5) == (-2.5, -31.0, 41.0, 4.0)


def test_a_killed_run_resumes_to_the_same_map(logs, tmp_path):
    seen = []
    whole = map_log(
        config_for(logs["g2o"], tmp_path / "whole", outputs="map_server,npz"),
        progress=lambda *a: seen.append(a),
    )
    # the fit is shown as training points (a count of scans), then the rest of the fit
    training = [a for a in seen if a[0] == "training"]
    assert training[0][1] == 0 and training[-1][1] == training[-1][2] == whole.counts["scans"]
    after = seen[seen.index(training[-1]) + 1 :]
    assert after[:2] == [("fit", 0, 1), ("fit", 1, 1)] and after[2][0] == "tiles"
    n = whole.grid.info["tiles"]
    assert not (tmp_path / "whole" / "tiles").exists()  # cleaned up once finished

    def interrupt(stage, done, total):
        if stage == "tiles" and done == 7:
            raise KeyboardInterrupt

    config = config_for(logs["g2o"], tmp_path / "again", outputs="map_server,npz")
    with pytest.raises(KeyboardInterrupt):
        map_log(config, progress=interrupt)
    tiles = tmp_path / "again" / "tiles"
    assert stored_tiles(tiles) == 7 and (tiles / "model.gpom").is_file()
    assert not (tmp_path / "again" / "map.npz").exists()
    again = map_log(config)
    assert again.resumed and again.grid.info["reused"] == 7 and again.grid.info["computed"] == n - 7
    a, b = load_npz(tmp_path / "whole" / "map.npz"), load_npz(tmp_path / "again" / "map.npz")
    for name in ("probability", "variance", "mean", "classes", "origin"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    pgm = [(tmp_path / d / "map.pgm").read_bytes() for d in ("whole", "again")]
    assert pgm[0] == pgm[1]
    summary = json.loads((tmp_path / "again" / "summary.json").read_text())
    assert summary["model_reused"] and summary["tiles"]["reused"] == 7


def test_outputs_config_and_multi_resolution(logs, tmp_path):
    out = tmp_path / "coarse"
    r = map_log(config_for(logs["g2o"], out, outputs="map_server,npz", save_model="true"))
    assert set(r.files) == {"map_server", "npz", "model", "config", "summary"}
    g = r.grid
    m = read_map_server(out / "map.yaml")
    expected = np.where(
        g.probability >= g.thresholds[1], 100, np.where(g.probability <= g.thresholds[0], 0, -1)
    )
    np.testing.assert_array_equal(m.data, expected)
    np.testing.assert_allclose(m.origin[:2], g.origin)
    # the resolved configuration repeats the run
    again = resolve(MapConfig, load_yaml(out / "config.yaml", MapConfig))
    assert again.region == tuple(g.extent) and again.log == str(logs["g2o"])
    again.out = str(tmp_path / "repeat")
    np.testing.assert_array_equal(map_log(again).grid.probability, g.probability)

    # a detail at a third of the cell size, from the same model, without refitting
    x0, y0 = g.origin + 2 * g.resolution
    region = (x0, y0, x0 + 6 * g.resolution, y0 + 6 * g.resolution)
    q = QueryConfig(
        model_file=str(out / "model.gpom"),
        out=str(tmp_path / "fine"),
        region=region,
        resolution=g.resolution / 3,
        outputs=["npz"],
    )
    fine = query_model(q).grid
    assert fine.shape == (18, 18) and fine.thresholds == g.thresholds
    # every third fine cell shares its centre with a coarse cell: the same value
    coarse = g.probability[2:8, 2:8]
    np.testing.assert_allclose(fine.probability[1::3, 1::3], coarse, atol=1e-9)
    # elsewhere the fine map lies between its coarse neighbours (within interpolation)
    block = fine.probability.reshape(6, 3, 6, 3).mean(axis=(1, 3))
    assert np.abs(block - coarse).mean() < 0.1
    written = yaml.safe_load((tmp_path / "fine" / "config.yaml").read_text())
    assert written["resolution"] == pytest.approx(g.resolution / 3)


def test_errors_before_any_output(logs, tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="is not a folder"):
        map_log(config_for(logs["g2o"], tmp_path / "file" / "out"))
    with pytest.raises(InputError, match="no such file"):
        map_log(config_for(tmp_path / "missing.g2o", tmp_path / "o"))
    with pytest.raises(InputError, match=r"reader\.topic: the g2o reader has no option"):
        map_log(resolve(MapConfig, {"log": (str(logs["g2o"]), "x"), "reader.topic": ("a", "x")}))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_hold_out_scores_the_map_and_the_grid(tmp_path):
    from gpom.baselines.log_odds import OccupancyGridMap
    from gpom.evaluation import hold_out, score_held_out, score_points, split_held_out
    from gpom.io.model import load_model
    from tiny_logs import write_room_g2o as write

    log = write(tmp_path / "room12.g2o", n_poses=12)
    config = config_for(log, tmp_path / "out", hold_out=3, resolution=0.25, save_model="true")
    map_log(config)
    score = json.loads((tmp_path / "out" / "score.json").read_text())
    # the literature's protocol: a block of consecutive scans (4 of 12: 12 // 3) held out
    assert score["protocol"] == "blocks"
    assert score["n_held_out_scans"] == 4 and score["n_fit_scans"] == 8
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["scans"] == 8 and summary["score"] == score
    # the same numbers from the library's own pieces: a model of the 8 scans, its raster, a grid
    train, held, points = hold_out(read_log(log).scans, 3)
    assert [s.timestamp for s in held] == [s.timestamp for s in read_log(log).scans[4:8]]
    model = load_model(tmp_path / "out" / "model.gpom").model
    assert sorted(np.unique(model.training_.scan).tolist()) == list(range(8))
    raster = load_npz(tmp_path / "out" / "map.npz")
    refs = {
        "gp_points": score_points(points, model.predict_proba(points.points)),
        "gp_raster": score_points(points, raster.probability_at(points.points)),
        "grid": score_held_out(
            OccupancyGridMap(resolution=0.25).fit(train, bounds=raster.extent).predict_proba,
            points,
        ),
    }
    for name, ref in refs.items():
        for key in ("auc", "fpr_at_tpr95", "n_occupied", "n_free"):
            assert score[name][key] == pytest.approx(ref[key], abs=1e-9), (name, key)
    assert score["gp_points"]["auc"] > 0.8  # a room's walls, seen from the other scans
    try:
        import octomap  # noqa: F401

        assert score["octomap"]["auc"] > 0.5
    except ImportError:
        assert "octomap" not in score
    if "figures" in summary["files"]:
        assert (tmp_path / "out" / "roc.png").stat().st_size > 5000
        assert (tmp_path / "out" / "reliability.png").stat().st_size > 5000
    # a rerun that reuses the fitted model reads the held-out scans again: the same score
    again = config_for(log, tmp_path / "again", hold_out=3, resolution=0.25, keep_tiles="true")
    first = map_log(again).counts["score"]
    rerun = map_log(again)
    assert rerun.resumed and rerun.counts["score"] == first == score
    # every N-th scan, free points at a fixed spacing: the other protocol
    every = config_for(log, tmp_path / "every", hold_out=3, hold_out_protocol="every")
    got = map_log(every).counts["score"]
    train, held = split_held_out(read_log(log).scans, 3)
    assert got["protocol"] == "every" and got["n_held_out_scans"] == len(held) == 4
    assert got["n_fit_scans"] == len(train)
    with pytest.raises(InputError, match="hold_out': must be 0"):
        config_for(log, tmp_path / "bad", hold_out=1)
    with pytest.raises(InputError, match="hold_out_protocol"):
        config_for(log, tmp_path / "bad", hold_out=3, hold_out_protocol="random")


def test_a_rerun_leaves_only_its_own_outputs(logs, tmp_path):
    out = tmp_path / "out"
    map_log(config_for(logs["g2o"], out, outputs="map_server,npz", save_model="true"))
    assert {"map.yaml", "map.pgm", "map.npz", "model.gpom"} <= {p.name for p in out.iterdir()}
    (out / "notes.txt").write_text("mine")  # not gpom's: kept
    map_log(config_for(logs["g2o"], out, outputs="npz"))
    names = {p.name for p in out.iterdir()}
    assert names == {"map.npz", "config.yaml", "summary.json", "notes.txt"}


def test_rerun_output_only_when_asked_and_holds_the_map_and_its_evidence(logs, tmp_path):
    chunk = pytest.importorskip("rerun.chunk")
    from gpom.io.outputs import available_outputs

    assert "rerun" not in available_outputs(2) and "rerun" not in available_outputs(3)
    out = tmp_path / "rec"
    r = map_log(config_for(logs["g2o"], out, outputs="npz,rerun", poses="odometry"))
    assert r.files["rerun"] == [out / "map.rrd"]
    entities = {}
    for ch in chunk.RrdReader(out / "map.rrd").stream():
        entities[str(ch.entity_path)] = entities.get(str(ch.entity_path), 0) + ch.num_rows
    assert {"/world/map/occupied", "/world/trajectory", "/map/probability"} <= set(entities)
    assert "/world/pose_uncertainty" in entities  # dead reckoning: the covariances grow
    assert entities["/world/scans"] >= 2  # one row per scan with hits, on the scan timeline


def test_a_very_large_planar_grid_is_warned_of_before_it_is_computed(
    logs, tmp_path, caplog, monkeypatch
):
    import logging

    import gpom.pipeline as pipeline

    with caplog.at_level(logging.WARNING, logger="gpom.pipeline"):
        small = map_log(config_for(logs["g2o"], tmp_path / "a", outputs="npz"))
        assert "cells at" not in caplog.text
        monkeypatch.setattr(pipeline, "LARGE_GRID_CELLS", small.grid.cells - 1)
        map_log(config_for(logs["g2o"], tmp_path / "b", outputs="npz"))
    assert "holds 256 cells at 0.5 m: about 0 GB" in caplog.text
