"""The gpom command line through its console script, on tiny logs of every format: outputs,
summary, query, resume after kill -9, one-line errors that leave no output behind."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from gpom.cli import main
from gpom.cli.common import Bar
from gpom.io.map_server import read_map_server
from gpom.io.outputs import load_npz
from gpom.parallel.tile_store import stored_tiles
from tiny_logs import FAST_YAML, write_room_bag, write_room_carmen, write_room_g2o

pytest.importorskip("yaml")

_SCRIPT = Path(sys.executable).parent / "gpom"
GPOM = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "gpom.cli"]


def start(*args, cwd):
    return subprocess.Popen(
        [*GPOM, *map(str, args)],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )


def finish(proc, timeout=120):
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def run(*args, cwd):
    return finish(start(*args, cwd=cwd))


@pytest.fixture
def work(tmp_path):
    (tmp_path / "fast.yaml").write_text(FAST_YAML)
    return tmp_path


def check_map_files(out: Path):
    grid = load_npz(out / "map.npz")
    m = read_map_server(out / "map.yaml")
    free, occ = grid.thresholds
    p = grid.probability
    np.testing.assert_array_equal(m.data, np.where(p >= occ, 100, np.where(p <= free, 0, -1)))
    np.testing.assert_allclose(m.origin, [*grid.origin, 0.0])
    assert m.resolution == grid.resolution == 0.5
    assert (grid.classes == 1).any() and (grid.classes == 0).any()  # walls and free space
    return grid


FORMATS = {"g2o": "g2o", "carmen": "carmen", "ros1": "rosbag", "ros2": "rosbag"}


def test_map_every_format(work):
    logs = {
        "g2o": write_room_g2o(work / "room.g2o"),
        "carmen": write_room_carmen(work / "room.log"),
    }
    try:
        import rosbags  # noqa: F401

        logs["ros1"] = write_room_bag(work / "room.bag", ros1=True)
        logs["ros2"] = write_room_bag(work / "room_bag", ros1=False)
    except ImportError:
        pass
    procs = {
        name: start("map", log, "--config", "fast.yaml", "--out", f"out-{name}", "-q",
                    "--outputs", "map_server,npz", cwd=work)
        for name, log in logs.items()
    }  # fmt: skip
    grids = {}
    for name, proc in procs.items():
        rc, out, err = finish(proc)
        assert rc == 0, err
        assert out == "" and "Traceback" not in err  # quiet
        grids[name] = check_map_files(work / f"out-{name}")
        config = (work / f"out-{name}" / "config.yaml").read_text()
        assert f"log: {logs[name]}" in config and "max_points: 60" in config
        summary = json.loads((work / f"out-{name}" / "summary.json").read_text())
        assert summary["scans"] == 3 and summary["format"] == FORMATS[name]
    # the same room from every format: the same map
    for grid in grids.values():
        np.testing.assert_allclose(grid.probability, grids["g2o"].probability, atol=1e-4)


def test_outputs_summary_and_query(work):
    write_room_g2o(work / "room.g2o")
    rc, out, err = run(
        "map", "room.g2o", "--config", "fast.yaml", "--out", "room", "--save-model",
        "--poses", "odometry", "--sensor", "range_std=0.03,bearing_std=0.002", cwd=work,
    )  # fmt: skip
    assert rc == 0, err
    lines = out.splitlines()
    assert lines[0].startswith("gpom map: 3 scans, ") and "cells at 0.5 m" in lines[0]
    assert " tiles in " in lines[0] and " s" in lines[0]
    assert any(line.split()[:1] == ["map_server"] and "room/map.yaml" in line for line in lines)
    assert "gpom: fitting..." in err and "gpom: tiles" in err  # progress, not a terminal
    names = {p.name for p in (work / "room").iterdir()}
    assert {"map.yaml", "map.pgm", "map.npz", "config.yaml", "summary.json", "model.gpom"} <= names
    assert "tiles" not in names and not [n for n in names if n.startswith(".")]
    config = (work / "room" / "config.yaml").read_text()
    assert "poses: odometry" in config and "range_std: 0.03" in config
    if "figures" in json.loads((work / "room" / "summary.json").read_text())["files"]:
        for name in ("probability", "variance", "classes"):
            assert (work / "room" / f"{name}.png").stat().st_size > 5000
    grid = check_map_files(work / "room")

    x0, y0 = grid.origin + 2 * grid.resolution
    region = f"{x0},{y0},{x0 + 3},{y0 + 2}"
    rc, out, err = run(
        "query", "room/model.gpom", "--region", region, "--resolution", "0.25", "--out", "detail",
        "--outputs", "npz", cwd=work,
    )  # fmt: skip
    assert rc == 0, err
    assert out.startswith("gpom query: 12 x 8 cells at 0.25 m (96 cells)")
    fine = load_npz(work / "detail" / "map.npz")
    np.testing.assert_allclose(fine.origin, [x0, y0])
    coarse = grid.probability[2:6, 2:8]
    assert np.abs(fine.probability.reshape(4, 2, 6, 2).mean(axis=(1, 3)) - coarse).mean() < 0.1


def test_query_at_points(work):
    from gpom.core.classifier import classify
    from gpom.io.model import load_model

    write_room_g2o(work / "room.g2o")
    rc, _, err = run(
        "map", "room.g2o", "--config", "fast.yaml", "--out", "room", "--save-model",
        "--poses", "odometry", "-q", cwd=work,
    )  # fmt: skip
    assert rc == 0, err
    model = load_model(work / "room" / "model.gpom").model
    lo, hi = model.training_.mean.min(axis=0) - 1, model.training_.mean.max(axis=0) + 1
    points = np.random.default_rng(3).uniform(lo, hi, size=(40, 2))
    rows = [f"p{k},{y!r},{x!r}" for k, (x, y) in enumerate(points.tolist())]
    (work / "pts.csv").write_text("# goals\nname,y,x\n" + "\n".join(rows) + "\n")
    (work / "bare.csv").write_text("".join(f"{x!r},{y!r}\n" for x, y in points[:5].tolist()))
    rc, out, err = run(
        "query", "room/model.gpom", "--points", "pts.csv", "--out", "pred.csv", "--workers", "2",
        cwd=work,
    )  # fmt: skip
    assert rc == 0, err
    assert out.startswith("gpom query: 40 points, ") and "pred.csv" in out
    assert (work / "pred.csv").read_text().startswith("x,y,p,variance,class\n")
    table = np.loadtxt(work / "pred.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(table[:, :2], points)  # the points as given, bit for bit
    p = model.predict_proba(points)
    np.testing.assert_allclose(table[:, 2], p, rtol=0, atol=1e-12)
    np.testing.assert_allclose(table[:, 3], model.predict(points)[1], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(table[:, 4], model.classify(points))
    assert {0, 1} <= set(table[:, 4].astype(int))  # free and occupied points among them
    rc, out, err = run(
        "query", "room/model.gpom", "--points", "bare.csv", "--out", "sub/bare-p.csv",
        "--thresholds", "0.4,0.6", "--workers", "1", "-q", cwd=work,
    )  # fmt: skip
    assert rc == 0 and out == "", err
    table = np.loadtxt(work / "sub" / "bare-p.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(table[:, 2], p[:5], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(table[:, 4], classify(p[:5], 0.4, 0.6))

    (work / "bad.csv").write_text("x,y\n1,2\n\n# c\n3,abc\n")
    (work / "inf.csv").write_text("1,2\ninf,3\n")
    (work / "nox.csv").write_text("u,y\n1,2\n")
    query = ["query", "room/model.gpom", "--points"]
    cases = {
        "bad": (["bad.csv"], "bad.csv:5: field 'y': expected a number, got 'abc'"),
        "inf": (["inf.csv"], "inf.csv:2: field 'x': expected a finite number, got 'inf'"),
        "nox": (["nox.csv"], "nox.csv:1: no column 'x' in the header"),
        "region": (["pts.csv", "--region", "0,0,1,1"], "--region: not allowed with --points"),
        "resolution": (["pts.csv", "--resolution", "1"], "--resolution: not allowed with"),
        "folder": (["pts.csv", "--out", "room"], "room: is a folder"),
    }
    procs = {
        name: start(*query, *argv, *([] if "--out" in argv else ["--out", f"{name}-p.csv"]),
                    cwd=work)
        for name, (argv, _) in cases.items()
    }  # fmt: skip
    for name, proc in procs.items():
        rc, out, err = finish(proc)
        assert rc == 2, (name, err)
        last = err.splitlines()[-1]  # after the progress lines
        assert last.startswith("gpom: error: ") and cases[name][1] in last, (name, err)
        assert out == "" and "Traceback" not in err, (name, err)
        assert not (work / f"{name}-p.csv").exists(), name
    assert not [n for n in os.listdir(work) if n.startswith(".")]  # no temporary file left


KILL_AFTER_FIVE_TILES = """
import os, signal, sys
import gpom.cli

show = gpom.cli.common.Display.__call__

def killer(self, stage, done, total):
    show(self, stage, done, total)
    if stage == "tiles" and done == 5:
        os.kill(os.getpid(), signal.SIGKILL)

gpom.cli.common.Display.__call__ = killer
sys.exit(gpom.cli.main(sys.argv[1:]))
"""


def test_resume_after_kill_9_gives_the_same_map(work):
    write_room_g2o(work / "room.g2o")
    args = ["map", "room.g2o", "--config", "fast.yaml", "--outputs", "map_server,npz", "-q"]
    whole = start(*args, "--out", "whole", cwd=work)
    killed = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(KILL_AFTER_FIVE_TILES), *args, "--out", "again"],
        cwd=work,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    killed.communicate(timeout=120)
    assert killed.returncode == -9
    tiles = work / "again" / "tiles"
    assert stored_tiles(tiles) == 5 and not (work / "again" / "map.npz").exists()
    rc, _, err = run(*args, "--out", "again", cwd=work)
    assert rc == 0, err
    assert finish(whole)[0] == 0
    summary = json.loads((work / "again" / "summary.json").read_text())
    assert summary["model_reused"] and summary["tiles"]["reused"] == 5
    a, b = load_npz(work / "whole" / "map.npz"), load_npz(work / "again" / "map.npz")
    for name in ("probability", "variance", "mean", "classes"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert (work / "whole" / "map.pgm").read_bytes() == (work / "again" / "map.pgm").read_bytes()
    assert not tiles.exists()


def test_malformed_inputs_give_one_line_and_no_output(work):
    write_room_g2o(work / "room.g2o")
    text = (work / "room.g2o").read_text()
    (work / "truncated.g2o").write_text(text[: text.index("ROBOTLASER1") + 400])
    write_room_carmen(work / "room.log")
    (work / "bad.yaml").write_text("resolution: 0.5\nmodel:\n  tile_sise: 2\n")
    (work / "blocker").write_text("a file, not a folder")
    cases = {
        "truncated": (["truncated.g2o"], r"truncated.g2o:2: ROBOTLASER1 line is truncated"),
        "format": (["room.log", "--format", "g2o"], r"room.log:\d+: ROBOTLASER1 comes before"),
        "config": (["room.g2o", "--config", "bad.yaml"], r"bad.yaml:3: unknown key 'model.tile_s"),
        "folder": (["room.g2o", "--out", "blocker/out"], r"blocker is not a folder"),
        "flag": (
            ["room.g2o", "--region", "1,2,3"],
            r"--region: key 'region': need 4 numbers x0,y0,x1,y1",
        ),
    }
    if os.geteuid() != 0:  # root writes anywhere: a read-only folder stops only others
        (work / "locked").mkdir(mode=0o555)
        cases["locked"] = (["room.g2o", "--out", "locked/out"], r"cannot write there")
    procs = {
        name: start("map", *argv, *([] if "--out" in argv else ["--out", f"out-{name}"]), "-q",
                    cwd=work)
        for name, (argv, _) in cases.items()
    }  # fmt: skip
    import re

    for name, proc in procs.items():
        rc, out, err = finish(proc)
        assert rc == 2, (name, err)
        assert out == "" and err.count("\n") == 1 and err.startswith("gpom: error: "), (name, err)
        assert re.search(cases[name][1], err), (name, err)
        assert not (work / f"out-{name}").exists() and not (work / "blocker" / "out").exists()


def test_help_version_and_plain_errors(capsys, tmp_path):
    for argv in (["--help"], ["map", "--help"], ["query", "--help"], ["--version"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "examples:" in text and "gpom map killian.g2o.zip" in text
    assert "--resolution M" in text and "(default: 0.1)" in text
    assert "--poses SOURCE" in text and "given, odometry, corrected" in text
    assert "gpom query killian/model.gpom" in text and "gpom 0." in text
    assert main([]) == 0 and "COMMAND" in capsys.readouterr().out
    assert main(["query", str(tmp_path / "none.pkl"), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("gpom: error: ") and "cannot read the model file" in err


def test_every_command_help_shows_an_example(capsys):
    from gpom.cli import COMMANDS

    names = [c.__name__.rsplit(".", 1)[-1] for c in COMMANDS]
    for name in names:
        with pytest.raises(SystemExit) as exc:
            main([name, "--help"])
        assert exc.value.code == 0
        text = capsys.readouterr().out
        assert "examples:\n" in text and f"\n  gpom {name} " in text, name


def test_every_documented_flag_is_a_flag():
    """Each setting whose metadata names a flag is accepted by its command, and reaches its key."""
    import dataclasses

    from gpom.cli import build_parser
    from gpom.cli import map as map_command
    from gpom.cli import query as query_command
    from gpom.config import MapConfig, QueryConfig

    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices
    for cls, command, table in (
        (MapConfig, "map", map_command.FLAGS),
        (QueryConfig, "query", query_command.FLAGS),
    ):
        options = {o for a in commands[command]._actions for o in a.option_strings}
        for f in dataclasses.fields(cls):
            flag = f.metadata.get("flag")
            if not flag or not flag.startswith("--") or " " in flag:
                continue  # positional, or given as --set / --sensor KEY=V
            assert flag in options, f"{command}: {flag} ({f.name}) is not a flag"
            assert table.get(flag[2:].replace("-", "_")) == f.name, f"{command}: {flag}"


def test_progress_bar_gives_no_estimate_before_the_first_unit(capsys):
    bar = Bar("tiles")
    bar(0, 10)
    assert "0/10 eta     ?" in capsys.readouterr().err
    bar(10, 10)
    err = capsys.readouterr().err
    assert "10/10 eta" in err and "?" not in err
