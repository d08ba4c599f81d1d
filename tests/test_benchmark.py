"""The benchmark's plumbing on a tiny scene (no timing assertions: speed is not a test)."""

import json

import numpy as np
import pytest

from gpom.bench import scenes as benchmark
from gpom.core.gp import LocalGP
from gpom.core.mapper import GPOccupancyMap
from gpom.kernels import SquaredExponentialKernel
from scenes import room_scans


@pytest.fixture
def tiny_scene(monkeypatch):
    scene = benchmark.Scene("room", 0.5, lambda: (room_scans(n_poses=2), (-4, -4, 4, 4)))
    monkeypatch.setitem(benchmark.SCENES, "room", scene)
    return scene


def test_benchmark_json_shape(tiny_scene, tmp_path):
    out = tmp_path / "bench.json"
    result = benchmark.run_benchmark(["room"], out, naive_sample=10)
    saved = json.loads(out.read_text())
    assert saved == json.loads(json.dumps(result))
    s = saved["scenes"][0]
    assert s["scene"] == "room" and s["cells"] == 256
    for method in ("gpom", "grid", "naive"):
        assert s[method]["seconds"] > 0 and s[method]["peak_mb"] >= 0
    assert s["naive"]["extrapolated"] is True
    assert s["gpom_over_grid"] == pytest.approx(s["gpom"]["seconds"] / s["grid"]["seconds"])
    assert "naive/gpom" in benchmark.format_table(result)
    with pytest.raises(Exception, match="unknown"):
        benchmark.run_benchmark(["nowhere"])


def test_naive_per_cell_is_one_gp_per_point():
    # with a margin covering everything and a stationary kernel, every per-cell GP is the global GP
    kernel = SquaredExponentialKernel(1.0, 0.7)
    m = GPOccupancyMap(
        kernel, noise=0.3, optimize=False, margin=50.0, max_points=100_000, free_spacing=0.8
    ).fit(room_scans())
    X = np.random.default_rng(0).uniform(-3, 3, size=(5, 2))
    mean, var = benchmark.naive_per_cell(m, X)
    t = m.training_
    ref_mean, ref_var = LocalGP(kernel, 0.3).fit(t.mean, t.cov, t.y).predict(X)
    np.testing.assert_allclose(mean, ref_mean, atol=1e-9)
    np.testing.assert_allclose(var, ref_var, atol=1e-9)


def test_measure_sees_memory_without_slowing_down():
    import time

    def hold():
        a = np.ones(50_000_000 // 8 * 8)  # 400 MB, touched
        time.sleep(0.15)
        return a.sum()

    _, seconds, peak = benchmark.measure(lambda: None)
    out, seconds, peak_big = benchmark.measure(hold)
    assert out == 50_000_000 // 8 * 8 and seconds >= 0.15
    assert peak_big > peak + 300  # MB


def test_scenes_and_their_extras(tiny_scene, monkeypatch):
    assert benchmark.available(benchmark.SCENES["street"])
    missing = benchmark.Scene("far", 1.0, lambda: None, needs="no_such_module_here")
    assert not benchmark.available(missing)
    monkeypatch.setattr(benchmark, "SCENES", {"room": tiny_scene, "far": missing})
    result = benchmark.run_benchmark(naive_sample=5, workers=2)  # default: the available ones
    assert [s["scene"] for s in result["scenes"]] == ["room"]
    assert result["scenes"][0]["gpom"]["workers"] == 2


def test_real_logs_benchmark_maps_and_scores_each_log(tmp_path, caplog):
    import gzip
    import logging

    caplog.set_level(logging.WARNING)  # whatever level an earlier command left the root at

    from tiny_logs import write_room_carmen

    write_room_carmen(tmp_path / "room.log", n_poses=12)
    with gzip.open(tmp_path / "room-corrected.log.gz", "wb") as fh:
        fh.write((tmp_path / "room.log").read_bytes())
    out = tmp_path / "logs.json"
    result = benchmark.run_logs(tmp_path, ("room", "absent"), hold_out=3, workers=1, json_path=out)
    assert "absent" in caplog.text  # a missing log is skipped with a warning
    assert json.loads(out.read_text()) == json.loads(json.dumps(result))
    (row,) = result["logs"]
    assert row["log"] == "room" and row["scans"] == 12 and row["workers"] == 1
    assert row["score"]["n_held_out_scans"] == 4 and row["score"]["protocol"] == "blocks"
    assert 0 < row["fit_seconds"] < row["seconds"] and row["peak_mb"] > 0
    for name in ("gp_points", "gp_raster", "grid"):
        assert 0.5 < row["score"][name]["auc"] <= 1.0
    table = benchmark.format_logs(result)
    assert "room" in table and "GP raster" in table and "occupancy grid" in table


def test_online_benchmark_replays_a_log_and_times_it(tmp_path):
    from gpom.bench.online import format_online, run_online, thin_beams
    from gpom.io import read_log
    from tiny_logs import write_room_carmen

    path = write_room_carmen(tmp_path / "room.log", n_poses=8, n_beams=40)
    assert {s.n_beams for s in thin_beams(read_log(path), 20).scans} == {20}
    fast = dict(optimize=False, max_points=60, n_restarts=0, free_spacing=0.6)
    out = tmp_path / "online.json"
    r = run_online(
        path,
        beams=20,
        every=2.0,
        window=4.0,
        resolution=0.5,
        fit_scans=3,
        exact_scans=3,
        workers=1,
        model=fast,
        json_path=out,
    )
    assert json.loads(out.read_text()) == json.loads(json.dumps(r))
    assert r["beams"] == 20 and r["scans"] == 8 and r["fit_scans"] == 3
    assert r["update"]["n"] == r["window"]["n"] == 5 and r["window_exact"]["scans"] == 3
    assert r["realtime_factor"] > 0 and r["growth"][-1][0] == 8
    assert r["octomap"] is None or r["octomap"]["seconds"] > 0
    assert "real-time factor" in format_online(r)


def test_one_json_file_keeps_every_kind_of_scene(tiny_scene, tmp_path, monkeypatch, capsys):
    """``gpom bench --scene logs --scene room --json F``: both results in F, each under its
    kind; one kind alone keeps its own shape."""
    import argparse

    logs = {"machine": "m", "hold_out": 10, "logs": [{"log": "a"}]}
    monkeypatch.setattr(benchmark, "run_logs", lambda *a, json_path=None, **k: logs)
    monkeypatch.setattr(benchmark, "format_logs", lambda result: "logs table")
    parser = argparse.ArgumentParser()
    benchmark.add_arguments(parser)
    out = tmp_path / "bench.json"
    args = parser.parse_args(["--scene", "logs", "--scene", "room", "--json", str(out)])
    assert benchmark.main(args) == 0
    saved = json.loads(out.read_text())
    assert saved["logs"] == logs
    assert [s["scene"] for s in saved["scenes"]["scenes"]] == ["room"]
    alone = tmp_path / "alone.json"
    assert benchmark.main(parser.parse_args(["--scene", "room", "--json", str(alone)])) == 0
    assert [s["scene"] for s in json.loads(alone.read_text())["scenes"]] == ["room"]
