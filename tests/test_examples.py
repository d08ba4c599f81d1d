"""The scripts in ``examples/`` run, on a tiny log, so that they cannot rot."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from tiny_logs import write_room_carmen

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
if not EXAMPLES.is_dir():
    pytest.skip("no examples/ next to the tests (installed package)", allow_module_level=True)


def _example(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    return write_room_carmen(tmp_path_factory.mktemp("log") / "room.log", n_poses=6, n_beams=60)


def test_map_a_log_writes_map_server_files(log, tmp_path):
    from gpom.io.map_server import read_map_server

    out = _example("map_a_log").main(str(log), str(tmp_path / "map"))
    m = read_map_server(out / "map.yaml")
    assert m.data.size > 0 and (out / "map.npz").is_file()


def test_query_for_a_planner_reports_the_path(log):
    report = _example("query_for_a_planner").main(str(log))
    assert report["length_m"] > 0 and 0.0 <= report["max_p"] <= 1.0
    assert report["max_p_where_driven"] < 0.5  # the robot's own path is free space


def test_fuse_two_platforms_agrees_both_ways(log):
    report = _example("fuse_two_platforms").main(str(log))
    assert report["points"] == 500 and np.isfinite(report["mean_abs_difference"])
    assert report["mean_abs_difference"] < 0.2  # one fit of both and two merged maps


def test_replay_growth_plots(log, tmp_path):
    pytest.importorskip("matplotlib")
    path = _example("replay_growth").main(str(log), str(tmp_path / "replay"))
    assert path.stat().st_size > 0


def test_semantic_floor_plan_maps_and_scores_the_classes(tmp_path):
    pytest.importorskip("matplotlib")
    import json

    out = _example("semantic_floor_plan").main(str(tmp_path / "semantic"), spacing=1.5)
    assert (out / "semantic.png").stat().st_size > 0 and (out / "semantic.npz").is_file()
    score = json.loads((out / "score.json").read_text())["semantic"]
    assert {"gp", "s_bki", "s_csm"} <= set(score) and 0 < score["gp"]["miou"] <= 1
