"""Tiles of a query: serial, process and Dask backends agree bit for bit; a stopped query resumes
from the tiles it left on disk and gives the same grid."""

from __future__ import annotations

import sys
import time

import numpy as np
import pytest

from gpom import execution
from gpom.errors import InputError
from gpom.execution import (
    DASK_MISSING,
    TileStore,
    model_digest,
    predict_grid,
    predict_tiles,
    stored_tiles,
)
from gpom.mapper import GPOccupancyMap
from scenes import room_scans

FAST = dict(quadrature_points=2, max_points=60, n_restarts=0, free_spacing=0.6, optimize=False)
BOUNDS = (-4.0, -4.0, 4.0, 4.0)


@pytest.fixture(scope="module")
def model():
    scans = room_scans(n_poses=2, n_beams=40, pose_std=(0.05, 0.05, 0.01), range_std=0.02)
    return GPOccupancyMap(**FAST).fit(scans)


def assert_same(a, b):
    for name in ("probability", "variance", "mean", "classes"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_serial_grid_is_the_mappers(model):
    g = predict_grid(model, BOUNDS, 0.5)
    ref = model.grid(BOUNDS, 0.5)
    np.testing.assert_allclose(g.mean, ref.mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(g.probability, ref.probability, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(g.origin, ref.origin)
    assert g.thresholds == (model.free_threshold, model.occupied_threshold)
    n = len(model.tiles(g.cell_centres()))
    assert g.info["tiles"] == g.info["computed"] == n > 4 and g.info["reused"] == 0


@pytest.mark.parametrize("per_lane", [8, 1], ids=["single tiles", "batches of 12"])
def test_processes_give_the_serial_bits(model, tmp_path, monkeypatch, per_lane):
    monkeypatch.setattr(execution, "BATCHES_PER_LANE", per_lane)  # 25 tiles, 2 workers
    serial = predict_grid(model, BOUNDS, 0.5)
    pooled = predict_grid(model, BOUNDS, 0.5, workers=2, tile_dir=tmp_path / "tiles")
    assert pooled.info["backend"] == "process" and pooled.info["workers"] == 2
    assert pooled.info["computed"] == serial.info["tiles"] == stored_tiles(tmp_path / "tiles")
    assert_same(serial, pooled)


def test_a_stopped_query_resumes_bit_for_bit(model, tmp_path):
    whole = predict_grid(model, BOUNDS, 0.5)
    n = whole.info["tiles"]
    calls = []

    def stop_after_five(stage, done, total):
        calls.append(done)
        if done == 5:
            raise KeyboardInterrupt

    tiles = tmp_path / "tiles"
    with pytest.raises(KeyboardInterrupt):
        predict_grid(model, BOUNDS, 0.5, tile_dir=tiles, progress=stop_after_five)
    assert stored_tiles(tiles) == 5
    with (tiles / "tiles.bin").open("ab") as fh:  # a kill in the middle of a tile's record
        fh.write(b"GPT1" + b"\x00" * 20)
    seen = []
    resumed = predict_grid(
        model, BOUNDS, 0.5, tile_dir=tiles, keep_tiles=False, progress=lambda *a: seen.append(a)
    )
    assert seen[0] == ("tiles", 5, n) and seen[-1] == ("tiles", n, n)
    assert resumed.info["reused"] == 5 and resumed.info["computed"] == n - 5
    assert_same(whole, resumed)
    assert not tiles.exists()  # keep_tiles=False cleans up


def test_store_forgets_tiles_of_another_query(model, tmp_path):
    tiles = tmp_path / "tiles"
    n = predict_grid(model, BOUNDS, 0.5, tile_dir=tiles).info["tiles"]
    assert len(TileStore(tiles, "another query")) == 0  # another key empties the store
    g = predict_grid(model, BOUNDS, 0.5, tile_dir=tiles)
    assert g.info["reused"] == 0
    g = predict_grid(model, BOUNDS, 0.5, tile_dir=tiles)
    assert g.info["reused"] == n
    # a damaged tile is computed again, and so are the ones after it in the file
    data = bytearray((tiles / "tiles.bin").read_bytes())
    data[-9] ^= 0xFF  # in the last tile's variance: its checksum fails
    (tiles / "tiles.bin").write_bytes(bytes(data))
    g2 = predict_grid(model, BOUNDS, 0.5, tile_dir=tiles)
    assert g2.info["reused"] == n - 1 and stored_tiles(tiles) == n
    assert_same(g, g2)
    assert model_digest(model) == model_digest(model)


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
    monkeypatch.setattr(execution, "BATCHES_PER_LANE", 1)  # 25 tiles: batches of 12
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
    monkeypatch.setattr(execution, "DASK_CONNECT_TIMEOUT", 1.0)
    start = time.perf_counter()
    with pytest.raises(InputError, match="scheduler: cannot reach the Dask scheduler"):
        predict_tiles(model, np.zeros((3, 2)), scheduler=address)
    assert time.perf_counter() - start < 10


def test_scheduler_flag_reaches_map_and_query_settings():
    from gpom import cli
    from gpom.config import MapConfig, QueryConfig

    for command, cls, flags, positional in (
        ("map", MapConfig, cli._MAP_FLAGS, "log"),
        ("query", QueryConfig, cli._QUERY_FLAGS, "model"),
    ):
        args = cli.build_parser().parse_args([command, "x", "--scheduler", "tcp://h:8786"])
        config = cli._settings(args, cls, flags, positional)
        assert config.scheduler == "tcp://h:8786" and config.executor == "auto"
        args = cli.build_parser().parse_args([command, "x", "--executor", "dask"])
        assert cli._settings(args, cls, flags, positional).executor == "dask"


def test_benchmark_dask_hook(model):
    pytest.importorskip("distributed")
    from gpom.benchmark import dask_vs_processes

    d = dask_vs_processes(model, BOUNDS, 0.5)
    assert d["workers"] == 2 and d["seconds"] > 0 and d["max_abs_diff"] == 0.0
    assert d["over_processes"] == pytest.approx(d["seconds"] / d["process_seconds"])


@pytest.mark.parametrize("workers", [1, 2])
def test_bands_give_the_map_of_one_band_and_resume(model, tmp_path, monkeypatch, workers):
    whole = predict_grid(model, BOUNDS, 0.25)  # 32 x 32 cells: one band
    assert whole.info["bands"] == 1
    monkeypatch.setattr(execution, "BAND_CELLS", 32 * 5)  # 5 rows of cells a band
    banded = predict_grid(model, BOUNDS, 0.25, workers=workers)
    assert banded.info["bands"] == 7 and banded.info["tiles"] > whole.info["tiles"]
    for name in ("mean", "variance", "probability"):  # tiles split across bands: same maths
        np.testing.assert_allclose(getattr(banded, name), getattr(whole, name), atol=1e-12)
    np.testing.assert_array_equal(banded.classes, whole.classes)

    tiles = tmp_path / "tiles"

    def stop(stage, done, total):
        if done == total // 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        predict_grid(model, BOUNDS, 0.25, tile_dir=tiles, progress=stop, workers=workers)
    assert 0 < stored_tiles(tiles) < banded.info["tiles"]
    resumed = predict_grid(model, BOUNDS, 0.25, tile_dir=tiles, workers=workers)
    assert resumed.info["reused"] > 0
    assert_same(banded, resumed)


def test_memory_is_bounded_by_the_band(model, monkeypatch):
    import tracemalloc

    def peak_mb(band_cells, resolution):
        monkeypatch.setattr(execution, "BAND_CELLS", band_cells)
        tracemalloc.start()
        try:
            g = predict_grid(model, BOUNDS, resolution)
            return tracemalloc.get_traced_memory()[1] / 2**20, g
        finally:
            tracemalloc.stop()

    map_mb = 200 * 200 * 8 / 2**20  # one float64 map of 200 x 200 cells
    whole_mb, whole = peak_mb(10**9, 0.04)
    banded_mb, banded = peak_mb(4000, 0.04)
    finer_mb, _ = peak_mb(4000, 0.02)  # 4 times the cells
    np.testing.assert_allclose(banded.probability, whole.probability, atol=1e-12)
    # one band holds the points, tile rows, point copies and results of every cell (> 20 maps)
    assert whole_mb > 20 * map_mb, whole_mb
    # in bands, more cells add only the grid's own arrays (mean, variance, probability, classes)
    assert finer_mb - banded_mb < 6 * 3 * map_mb, (banded_mb, finer_mb)


_BUSY_PARENT = """
import sys
sys.path.insert(0, {tests!r})
from scenes import room_scans
from gpom.execution import predict_grid
from gpom.mapper import GPOccupancyMap

model = GPOccupancyMap(optimize=False, max_points=60).fit(room_scans(n_poses=2))
print("fitted", flush=True)
while True:  # keeps its two worker processes busy until killed
    predict_grid(model, (-4, -4, 4, 4), 0.05, workers=2)
"""


def test_workers_end_with_a_killed_parent(tmp_path):
    import subprocess
    from pathlib import Path

    psutil = pytest.importorskip("psutil")
    script = _BUSY_PARENT.format(tests=str(Path(__file__).parent))
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert parent.stdout.readline().strip() == "fitted"
        deadline = time.monotonic() + 60
        workers = []
        while time.monotonic() < deadline and len(workers) < 2:
            time.sleep(0.2)
            workers = [
                c
                for c in psutil.Process(parent.pid).children()
                if "spawn_main" in " ".join(c.cmdline())
            ]
        assert len(workers) >= 2, "the tile workers never started"
        parent.kill()  # kill -9: no clean-up in the parent
        parent.wait(10)
        # orphans would go on computing their batch and more; these end within a poll or two
        _, alive = psutil.wait_procs(workers, timeout=3 * execution.PARENT_POLL + 5)
        assert not alive, f"workers outlived their parent: {[p.pid for p in alive]}"
    finally:
        if parent.poll() is None:
            parent.kill()
