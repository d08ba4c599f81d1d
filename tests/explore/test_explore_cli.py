"""``gpom explore`` on a tiny map_server floor plan: files, JSON, no collisions."""

import csv
import importlib.util
import json

import numpy as np

from gpom.cli import main
from gpom.io.map_server import write_map_server


def _box_yaml(tmp_path):
    """A 6 m x 4 m box at 0.05 m, split by a wall with a gap at the top, as map_server files."""
    res = 0.05
    classes = np.zeros((80, 120), dtype=np.int8)
    classes[:4, :] = classes[-4:, :] = classes[:, :4] = classes[:, -4:] = 1
    classes[:52, 60:64] = 1
    path, _ = write_map_server(tmp_path / "box.yaml", classes, (0.0, 0.0), res)
    return path


def test_explore_cli_writes_its_outputs(tmp_path, capsys):
    world = _box_yaml(tmp_path)
    out = tmp_path / "run"
    argv = [
        "explore",
        str(world),
        "--start",
        "1.5,2.0,0",
        "--out",
        str(out),
        "--budget",
        "15",
        "--policy",
        "grid-frontier",
        "--score-every",
        "2",
    ]
    assert main(argv) == 0
    captured = capsys.readouterr()
    printed = captured.out
    assert "gpom explore: box, grid-frontier" in printed and "collisions 0" in printed
    # loops are closed by default where GTSAM is installed (the test extras install it)
    gtsam = importlib.util.find_spec("gtsam") is not None
    assert ("loops closed" in printed) is gtsam
    # progress: the metres of the budget, then each map's checkpoints, each bar to its end
    last: dict[str, str] = {}  # each bar's last line: label -> done/total
    for line in (ln for ln in captured.err.splitlines() if "[" in ln):
        last[line.split("[")[0].strip()] = line.split("]")[-1].split()[0]
    assert list(last) == ["exploring (m)", "scoring gp", "scoring grid"]
    assert last["exploring (m)"] == "15/15"
    for bar in last.values():
        done, total = bar.split("/")
        assert done == total
    doc = json.loads((out / "explore.json").read_text())
    assert doc["summary"]["collisions"] == 0
    assert doc["summary"]["metres"] <= 15.0 + 1e-9
    assert set(doc["scores"]) == {"gp", "grid"}
    gp = doc["scores"]["gp"]
    assert len(gp["metres"]) == len(gp["correct"]) >= 2
    assert gp["correct"][-1] > gp["correct"][0]
    with open(out / "trajectory.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == doc["summary"]["scans"]
    assert float(rows[0]["true_x"]) == 1.5
    # the estimate (odom_*) and the odometry alone (dead_*) start together
    assert float(rows[0]["dead_x"]) == float(rows[0]["odom_x"]) == 1.5
    assert isinstance(doc["loops"], list) and doc["summary"]["loop_closure"] is gtsam
    if importlib.util.find_spec("matplotlib") is not None:
        assert "loops.png" in doc["files"]
    files = doc["files"]
    if "animation.gif" in files:
        assert (out / "animation.gif").stat().st_size > 0
    for f in files:
        assert (out / f).exists()


def test_explore_cli_bad_input(tmp_path, capsys):
    assert main(["explore", "mars", "--out", str(tmp_path / "x")]) == 2
    assert "error" in capsys.readouterr().err
