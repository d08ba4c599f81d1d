"""The real-data benchmarks' plumbing on a tiny log (no timing assertions: speed is not a
test), and where their data folders come from."""

import json

import pytest

from gpom.bench import logs as bench_logs
from gpom.errors import InputError


def test_real_logs_benchmark_maps_and_scores_each_log(tmp_path, caplog):
    import gzip
    import logging

    caplog.set_level(logging.WARNING)  # whatever level an earlier command left the root at

    from tiny_logs import write_room_carmen

    write_room_carmen(tmp_path / "room.log", n_poses=12)
    with gzip.open(tmp_path / "room-corrected.log.gz", "wb") as fh:
        fh.write((tmp_path / "room.log").read_bytes())
    out = tmp_path / "logs.json"
    result = bench_logs.run_logs(tmp_path, ("room", "absent"), hold_out=3, workers=1, json_path=out)
    assert "absent" in caplog.text  # a missing log is skipped with a warning
    assert json.loads(out.read_text()) == json.loads(json.dumps(result))
    (row,) = result["logs"]
    assert row["log"] == "room" and row["scans"] == 12 and row["workers"] == 1
    assert row["score"]["n_held_out_scans"] == 4 and row["score"]["protocol"] == "blocks"
    assert 0 < row["fit_seconds"] < row["seconds"] and row["peak_mb"] > 0
    for name in ("gp_points", "gp_raster", "grid"):
        assert 0.5 < row["score"][name]["auc"] <= 1.0
    table = bench_logs.format_logs(result)
    assert "room" in table and "GP raster" in table and "occupancy grid" in table


def test_data_folders_come_from_the_option_or_the_environment(tmp_path, monkeypatch):
    monkeypatch.delenv("GPOM_LOGS", raising=False)
    with pytest.raises(
        InputError, match=r"--scene logs: no data folder: pass --logs DIR or set GPOM_LOGS"
    ):
        bench_logs.data_folder(None, "GPOM_LOGS", "--logs", "--scene logs")
    monkeypatch.setenv("GPOM_LOGS", str(tmp_path))
    assert bench_logs.data_folder(None, "GPOM_LOGS", "--logs", "--scene logs") == tmp_path
    given = tmp_path / "given"
    given.mkdir()
    assert bench_logs.data_folder(given, "GPOM_LOGS", "--logs", "--scene logs") == given
    with pytest.raises(InputError, match=r"--scene logs: \$GPOM_LOGS .*nowhere: no such folder"):
        monkeypatch.setenv("GPOM_LOGS", str(tmp_path / "nowhere"))
        bench_logs.data_folder(None, "GPOM_LOGS", "--logs", "--scene logs")
    with pytest.raises(InputError, match=r"--scene 3d: --data-3d .*absent: no such folder"):
        bench_logs.data_folder(tmp_path / "absent", "GPOM_DATA_3D", "--data-3d", "--scene 3d")


def test_lidar_benchmark_maps_and_scores_a_3d_sequence(tmp_path):
    """``gpom bench --scene lidar``: every 4th scan held out, at most 2000 random rays of each
    scored; the GP against OctoMap and BGK; seconds and the peak memory with workers."""
    pypcd4 = pytest.importorskip("pypcd4")
    import numpy as np

    from gpom.core.geometry import beam_points
    from gpom.io.pcd import rpy_quaternion
    from scenes import cube_room_scans

    folder = tmp_path / "room"
    folder.mkdir()
    scans = cube_room_scans(n_poses=8, n_azimuth=72, n_elevation=32, range_std=0.0, seed=2)
    for k, s in enumerate(scans, start=1):
        cloud = pypcd4.PointCloud.from_xyz_points(
            beam_points(s.pose, s.mount, s.ranges, s.bearings).astype(np.float32)
        )
        cloud.metadata.viewpoint = (*s.pose[:3], *rpy_quaternion(s.pose[3:]))
        cloud.save(folder / f"room_{k}.pcd")
    out = tmp_path / "lidar.json"
    result = bench_logs.run_lidar([folder], workers=1, json_path=out)
    assert json.loads(out.read_text()) == json.loads(json.dumps(result))
    (row,) = result["logs"]
    score = row["score"]
    assert row["log"] == "room" and row["scans"] == 8 and score["protocol"] == "rays"
    assert score["n_held_out_scans"] == 2  # the 4th and the 8th
    assert score["gp_points"]["n_occupied"] == 2 * 2000  # 2304 rays a scan, 2000 drawn
    assert 0.5 < score["gp_points"]["auc"] <= 1.0 and "bgk" in score
    assert 0 < row["gp_seconds"] and row["peak_mb"] > 0
    table = bench_logs.format_lidar(result)
    assert "room: 8 scans" in table and "gp_points" in table and "seconds: gpom" in table
