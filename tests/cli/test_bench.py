"""``gpom bench``'s options and dispatch: one JSON file for several kinds of scene; the real
data's folders asked for by name."""

import json

import pytest

from gpom.bench import scenes as benchmark
from gpom.cli import bench as bench_cli
from gpom.errors import InputError
from scenes import room_scans


@pytest.fixture
def tiny_scene(monkeypatch):
    scene = benchmark.Scene("room", 0.5, lambda: (room_scans(n_poses=2), (-4, -4, 4, 4)))
    monkeypatch.setitem(benchmark.SCENES, "room", scene)
    return scene


def test_one_json_file_keeps_every_kind_of_scene(tiny_scene, tmp_path, monkeypatch, capsys):
    """``gpom bench --scene logs --scene room --json F``: both results in F, each under its
    kind; one kind alone keeps its own shape."""
    import argparse

    logs = {"machine": "m", "hold_out": 10, "logs": [{"log": "a"}]}
    monkeypatch.setattr(bench_cli, "run_logs", lambda *a, json_path=None, **k: logs)
    monkeypatch.setattr(bench_cli, "format_logs", lambda result: "logs table")
    parser = argparse.ArgumentParser()
    bench_cli.add_arguments(parser)
    out = tmp_path / "bench.json"
    args = parser.parse_args(
        ["--scene", "logs", "--logs", str(tmp_path), "--scene", "room", "--json", str(out)]
    )
    assert bench_cli.main(args) == 0
    saved = json.loads(out.read_text())
    assert saved["logs"] == logs
    assert [s["scene"] for s in saved["scenes"]["scenes"]] == ["room"]
    alone = tmp_path / "alone.json"
    assert bench_cli.main(parser.parse_args(["--scene", "room", "--json", str(alone)])) == 0
    assert [s["scene"] for s in json.loads(alone.read_text())["scenes"]] == ["room"]


def test_the_real_data_scenes_name_their_missing_folder(monkeypatch):
    import argparse

    monkeypatch.delenv("GPOM_LOGS", raising=False)
    monkeypatch.delenv("GPOM_DATA_3D", raising=False)
    parser = argparse.ArgumentParser()
    bench_cli.add_arguments(parser)
    with pytest.raises(InputError, match="pass --logs DIR or set GPOM_LOGS"):
        bench_cli.main(parser.parse_args(["--scene", "logs"]))
    with pytest.raises(InputError, match="pass --data-3d DIR or set GPOM_DATA_3D"):
        bench_cli.main(parser.parse_args(["--scene", "3d"]))
