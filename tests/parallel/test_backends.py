"""Backends of a tile query: serial, process and Dask agree bit for bit; bad settings and a
missing extra are said before any work; workers end with a killed parent."""

from __future__ import annotations

import sys
import time

import numpy as np
import pytest

from gpom.errors import InputError
from gpom.parallel import backends
from gpom.parallel.backends import DASK_MISSING
from gpom.parallel.tile_query import predict_grid, predict_tiles
from gpom.parallel.tile_store import stored_tiles
from gpom.utils.processes import PARENT_POLL
from tile_fixtures import BOUNDS, assert_same, fit_room_model


@pytest.fixture(scope="module")
def model():
    return fit_room_model()


@pytest.mark.parametrize("per_lane", [8, 1], ids=["single tiles", "batches of 12"])
def test_processes_give_the_serial_bits(model, tmp_path, monkeypatch, per_lane):
    monkeypatch.setattr(backends, "BATCHES_PER_LANE", per_lane)  # 25 tiles, 2 workers
    serial = predict_grid(model, BOUNDS, 0.5)
    pooled = predict_grid(model, BOUNDS, 0.5, workers=2, tile_dir=tmp_path / "tiles")
    assert pooled.info["backend"] == "process" and pooled.info["workers"] == 2
    assert pooled.info["computed"] == serial.info["tiles"] == stored_tiles(tmp_path / "tiles")
    assert_same(serial, pooled)


def test_bad_backend_settings(model):
    pts = np.zeros((1, 2))
    with pytest.raises(InputError, match="executor: unknown 'spark'"):
        predict_tiles(model, pts, executor="spark")
    with pytest.raises(InputError, match="scheduler: only executor dask uses it"):
        predict_tiles(model, pts, executor="process", scheduler="tcp://127.0.0.1:8786")
    with pytest.raises(InputError, match="workers: must be >= 1"):
        predict_tiles(model, pts, workers=0)


def test_dask_needs_its_extra(model, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if not installed
    with pytest.raises(InputError, match=r"pip install 'gpom\[dask\]'") as err:
        predict_tiles(model, np.zeros((1, 2)), executor="dask")
    assert str(err.value) == DASK_MISSING


# -- Dask (CI installs gpom[dask]; the skip only guards a bare install) ---------------------------
@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as c:
        yield c


def test_dask_local_cluster_gives_the_serial_bits(model):
    pytest.importorskip("distributed")
    serial = predict_grid(model, BOUNDS, 0.5)
    dask = predict_grid(model, BOUNDS, 0.5, workers=2, executor="dask")  # its own LocalCluster
    assert dask.info["backend"] == "dask" and dask.info["computed"] == serial.info["tiles"]
    assert np.abs(dask.mean - serial.mean).max() < 1e-9
    assert np.abs(dask.variance - serial.variance).max() < 1e-9
    assert_same(serial, dask)  # in fact bit for bit


def test_dask_query_resumes_from_the_store(model, cluster, tmp_path, monkeypatch):
    monkeypatch.setattr(backends, "BATCHES_PER_LANE", 1)  # 25 tiles: batches of 12
    whole = predict_grid(model, BOUNDS, 0.5)
    n = whole.info["tiles"]

    def stop_after_five(stage, done, total):
        if done == 5:
            raise KeyboardInterrupt

    tiles, address = tmp_path / "tiles", cluster.scheduler_address
    with pytest.raises(KeyboardInterrupt):  # executor auto: a scheduler means dask
        predict_grid(
            model, BOUNDS, 0.5, tile_dir=tiles, scheduler=address, progress=stop_after_five
        )
    assert stored_tiles(tiles) == 5  # stored tile by tile, though computed in a batch
    resumed = predict_grid(model, BOUNDS, 0.5, tile_dir=tiles, scheduler=address)
    assert resumed.info["backend"] == "dask"
    assert resumed.info["reused"] == 5 and resumed.info["computed"] == n - 5
    assert_same(whole, resumed)


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:9", "nonsense://nowhere"])
def test_dask_unreachable_scheduler_is_said_fast(model, address, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr(backends, "DASK_CONNECT_TIMEOUT", 1.0)
    start = time.perf_counter()
    with pytest.raises(InputError, match="scheduler: cannot reach the Dask scheduler"):
        predict_tiles(model, np.zeros((3, 2)), scheduler=address)
    assert time.perf_counter() - start < 10


def test_scheduler_flag_reaches_map_and_query_settings():
    from gpom import cli
    from gpom.cli import common
    from gpom.cli import map as map_command
    from gpom.cli import query as query_command
    from gpom.config import MapConfig, QueryConfig

    for command, cls, flags, positional in (
        ("map", MapConfig, map_command.FLAGS, "log"),
        ("query", QueryConfig, query_command.FLAGS, "model"),
    ):
        args = cli.build_parser().parse_args([command, "x", "--scheduler", "tcp://h:8786"])
        config = common.settings_from(args, cls, flags, positional)
        assert config.scheduler == "tcp://h:8786" and config.executor == "auto"
        args = cli.build_parser().parse_args([command, "x", "--executor", "dask"])
        assert common.settings_from(args, cls, flags, positional).executor == "dask"


def test_benchmark_dask_hook(model):
    pytest.importorskip("distributed")
    from gpom.bench.scenes import dask_vs_processes

    d = dask_vs_processes(model, BOUNDS, 0.5)
    assert d["workers"] == 2 and d["seconds"] > 0 and d["max_abs_diff"] == 0.0
    assert d["over_processes"] == pytest.approx(d["seconds"] / d["process_seconds"])


_BUSY_PARENT = """
import sys
sys.path.insert(0, {tests!r})
from scenes import room_scans
from gpom.parallel.tile_query import predict_grid
from gpom.core.mapper import GPOccupancyMap

model = GPOccupancyMap(optimize=False, max_points=60).fit(room_scans(n_poses=2))
print("fitted", flush=True)
while True:  # keeps its two worker processes busy until killed
    predict_grid(model, (-4, -4, 4, 4), 0.05, workers=2)
"""


def _tile_workers(parent) -> list:
    """The worker processes under ``parent`` (spawned ones are its children; forked ones, the
    fork server's): those busy computing, not the fork server or the resource tracker."""
    found = []
    for c in parent.children(recursive=True):
        line = " ".join(c.cmdline())
        if "spawn_main" in line or (
            "forkserver" in line and c.ppid() != parent.pid  # forked by the server
        ):
            found.append(c)
    return found


def test_workers_end_with_a_killed_parent(tmp_path):
    import subprocess
    from pathlib import Path

    psutil = pytest.importorskip("psutil")
    script = _BUSY_PARENT.format(tests=str(Path(__file__).parents[1]))
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert parent.stdout.readline().strip() == "fitted"
        deadline = time.monotonic() + 60
        workers = []
        while time.monotonic() < deadline and len(workers) < 2:
            time.sleep(0.2)
            workers = _tile_workers(psutil.Process(parent.pid))
        assert len(workers) >= 2, "the tile workers never started"
        everyone = psutil.Process(parent.pid).children(recursive=True)
        parent.kill()  # kill -9: no clean-up in the parent
        parent.wait(10)
        # orphans would go on computing their batch and more; these end within a poll or two,
        # and so does every other process the parent started (the fork server among them)
        _, alive = psutil.wait_procs(everyone, timeout=3 * PARENT_POLL + 5)
        assert not alive, f"processes outlived their parent: {[p.pid for p in alive]}"
    finally:
        if parent.poll() is None:
            parent.kill()
