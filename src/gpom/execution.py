"""Running the tiles of a map query: in this process, on worker processes or on a Dask cluster,
each finished tile kept in a folder so that a run that was stopped resumes where it was.

Tiles are independent units of work (:meth:`gpom.mapper.GPOccupancyMap.tiles`,
:meth:`~gpom.mapper.GPOccupancyMap.predict_tile`): a tile's result depends only on the fitted
model and its query points. Every tile is computed with one BLAS thread (parallelism is across
tiles), so its bits do not depend on the backend or the number of workers either; a map
assembled from tiles computed by a killed run and by its restart is the map of an uninterrupted
run, bit for bit.

Backends (:data:`BACKENDS`), chosen by ``executor``:

* ``serial``: tiles one after another in this process;
* ``process``: ``workers`` processes (``concurrent.futures``, spawned, BLAS pinned to one
  thread each; the model reaches them through a private file), tiles in batches
  (:data:`PROCESS_BATCH`), a bounded number in flight;
* ``dask``: a Dask cluster (the optional extra ``gpom[dask]``): the one at ``scheduler``
  (``tcp://host:8786``), or else a local cluster of ``workers`` processes of one thread each,
  started for the query and closed after it (connecting gives up after
  :data:`DASK_CONNECT_TIMEOUT`). The fitted model is scattered to the workers once; tiles go
  in batches (:data:`DASK_BATCH`: a Dask task costs milliseconds, as much as a coarse tile), a
  bounded number in flight, each taken as it completes, so the tile store fills as the query
  goes and a stopped query resumes as with the other backends.

A backend is a context manager ``(model, workers, model_file, scheduler)`` that starts its
workers on entry (a fresh query starts them before counting its tiles, so that they boot
meanwhile) and gives a runner ``(tasks, n_tasks) -> (task index, mean, var)...``; it stops them
on exit. ``executor="auto"`` is ``dask`` when a ``scheduler`` is given, ``process`` when
``workers > 1``, else ``serial``.

A :class:`TileStore` keeps finished tiles in a folder (one checksummed record per tile, appended
as it finishes) with ``tiles.json`` naming the query they belong to; opened for another query,
it is emptied.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import logging
import multiprocessing
import os
import pickle
import struct
import tempfile
import time
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, ThreadPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import AbstractContextManager, ExitStack, closing, contextmanager, nullcontext
from pathlib import Path
from typing import Any

import numpy as np

from gpom.errors import GpomError, InputError
from gpom.grid import OccupancyGrid, grid_shape
from gpom.io._atomic import remove_stale, write_text

__all__ = [
    "BACKENDS",
    "TileStore",
    "model_digest",
    "predict_grid",
    "predict_tiles",
    "remove_tiles",
    "single_blas_thread",
    "stored_tiles",
]

logger = logging.getLogger(__name__)

Progress = Callable[[str, int, int | None], None]
"""``progress(stage, done, total)``; here the stage is ``"tiles"``."""

Task = tuple[np.ndarray, np.ndarray]  # (tile index [2], query points [M, 2])

_BLAS_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")


# -- BLAS threads ----------------------------------------------------------------------------------
def single_blas_thread():
    """A context in which BLAS and OpenMP use one thread (``threadpoolctl``; a no-op without it)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn and most stacks
        return nullcontext()
    return threadpool_limits(limits=1)


@contextmanager
def _child_env() -> Iterator[None]:
    """Set the BLAS thread variables to 1 for the processes spawned inside (this process's BLAS
    is already loaded and keeps its threads)."""
    saved = {k: os.environ.get(k) for k in _BLAS_ENV}
    os.environ.update({k: "1" for k in _BLAS_ENV})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


# -- the tile store --------------------------------------------------------------------------------
_RECORD = struct.Struct("<4sqqqqI")  # magic, band, ix, iy, number of points, crc32 of the payload
_MAGIC = b"GPT2"
TILES_FILE = "tiles.bin"
META_FILE = "tiles.json"

TileKey = tuple[int, int, int]  # (band, ix, iy)


def _read_records(path: Path) -> tuple[dict[TileKey, tuple[int, int]], int]:
    """Where the complete, intact records of a tile file are, ``{(band, ix, iy): (offset of
    the payload, number of points)}``, and the length of that valid prefix. The file is read
    record by record (a resumed huge map is not held in memory)."""
    done: dict[TileKey, tuple[int, int]] = {}
    pos = 0
    try:
        fh = path.open("rb")
    except FileNotFoundError:
        return done, 0
    with fh:
        while True:
            head = fh.read(_RECORD.size)
            if len(head) < _RECORD.size:
                break
            magic, band, ix, iy, n, crc = _RECORD.unpack(head)
            if magic != _MAGIC or n < 0:
                break
            payload = fh.read(16 * n)
            if len(payload) < 16 * n or zlib.crc32(payload) != crc:
                break
            done[(band, ix, iy)] = (pos + _RECORD.size, n)
            pos += _RECORD.size + 16 * n
    return done, pos


class TileStore:
    """Finished tiles of one query in ``folder``, for a run that is stopped and started again.

    Tiles are appended to one file, ``tiles.bin``, as they finish: a record per tile (its band
    and index, its number of points, a CRC-32, then the latent mean and variance as float64;
    a tile is read back only when it is asked for), handed to
    the operating system at once, so a process killed at any moment (``kill -9`` included)
    leaves every finished tile readable; a record cut short by the kill fails its length or
    checksum and is dropped when the store is opened again. (One file rather than one per
    tile: creating, renaming and removing tens of thousands of small files cost a third of a
    long run's time.) ``tiles.json`` names the query the tiles belong to.

    Parameters
    ----------
    folder : created if needed.
    key : names the query (model and points); the tiles of another key are removed.
    """

    def __init__(self, folder: str | Path, key: str) -> None:
        self.folder = Path(folder)
        self.key = key
        self.folder.mkdir(parents=True, exist_ok=True)
        remove_stale(self.folder)
        meta, data = self.folder / META_FILE, self.folder / TILES_FILE
        try:
            old = json.loads(meta.read_text())["key"]
        except (OSError, ValueError, KeyError, TypeError):
            old = None
        if old != key:
            if data.exists():
                logger.info("%s: tiles of another query removed", self.folder)
            data.unlink(missing_ok=True)
            from gpom import __version__

            write_text(meta, json.dumps({"key": key, "gpom": __version__}) + "\n")
        self._done, valid = _read_records(data)
        if data.exists() and data.stat().st_size > valid:
            logger.info("%s: a tile cut short by the interruption is dropped", data)
            os.truncate(data, valid)
        self._fh = data.open("ab")

    def __len__(self) -> int:
        """Number of tiles found on disk when the store was opened."""
        return len(self._done)

    def has(self, tile: np.ndarray, n: int, band: int = 0) -> bool:
        """Whether ``tile`` (of ``band``) is stored with ``n`` points."""
        found = self._done.get((int(band), int(tile[0]), int(tile[1])))
        return found is not None and found[1] == n

    def load(self, tile: np.ndarray, n: int, band: int = 0) -> tuple[np.ndarray, np.ndarray] | None:
        """The stored ``(mean, var)`` of ``tile`` (of ``band``) if it holds ``n`` points."""
        found = self._done.get((int(band), int(tile[0]), int(tile[1])))
        if found is None or found[1] != n:
            return None
        offset, _ = found
        self._fh.flush()
        values = np.fromfile(self.folder / TILES_FILE, dtype="<f8", count=2 * n, offset=offset)
        return values[:n].astype(float), values[n:].astype(float)

    def save(self, tile: np.ndarray, mean: np.ndarray, var: np.ndarray, band: int = 0) -> None:
        """Append a finished tile and hand it to the operating system."""
        payload = np.concatenate([mean, var]).astype("<f8").tobytes()
        crc = zlib.crc32(payload)
        head = _RECORD.pack(_MAGIC, int(band), int(tile[0]), int(tile[1]), len(mean), crc)
        self._fh.write(head + payload)
        self._fh.flush()

    def close(self) -> None:
        """Close the tile file (the tiles stay)."""
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> TileStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def remove(self) -> None:
        """Remove the tiles and ``tiles.json`` (and the folder, if nothing else is in it)."""
        self.close()
        remove_tiles(self.folder)


def stored_tiles(folder: str | Path) -> int:
    """Number of intact tiles in a store's folder (for messages and tests)."""
    return len(_read_records(Path(folder) / TILES_FILE)[0])


def remove_tiles(folder: str | Path) -> None:
    """Remove a tile store's files from ``folder`` (and the folder, if nothing else is in it)."""
    folder = Path(folder)
    if not folder.is_dir():
        return
    (folder / TILES_FILE).unlink(missing_ok=True)
    (folder / META_FILE).unlink(missing_ok=True)
    remove_stale(folder)
    try:
        folder.rmdir()
    except OSError:
        pass


def model_digest(model: Any) -> str:
    """A digest of a fitted model's pickle: tiles of equal digests are equal."""
    return hashlib.sha256(pickle.dumps(model, protocol=pickle.HIGHEST_PROTOCOL)).hexdigest()


def grid_key(digest: str, bounds: Sequence[float], resolution: float, band_rows: int) -> str:
    """The key of a grid query: the model's digest, the bounds, the resolution and the rows of
    cells per band."""
    text = json.dumps([digest, [float(b) for b in bounds], float(resolution), int(band_rows)])
    return hashlib.sha256(text.encode()).hexdigest()


# -- backends --------------------------------------------------------------------------------------
Results = Iterator[tuple[int, np.ndarray, np.ndarray]]
Runner = Callable[[Iterable[Task], int], Results]


@contextmanager
def _serial(model, workers: int, model_file, scheduler=None) -> Iterator[Runner]:
    def run(tasks: Iterable[Task], n_tasks: int) -> Results:
        with single_blas_thread():
            for k, (tile, points) in enumerate(tasks):
                mean, var = model.predict_tile(tile, points)
                yield k, mean, var

    yield run


_WORKER_MODEL: Any = None

#: How often a worker process looks whether the process that started it is still there [s].
PARENT_POLL = 1.0


def exit_with_parent(parent: int) -> None:
    """In a worker process started by the process ``parent`` (its pid, as the parent gave it):
    end the worker when that process dies (``kill -9``, SIGTERM), instead of finishing its batch
    and more as an orphan on the machine's cores. A daemon thread polls the worker's parent pid
    every :data:`PARENT_POLL` seconds; a worker whose parent died while it was starting ends at
    once."""
    import threading

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL)
        os._exit(1)  # re-parented: the parent is gone

    threading.Thread(target=watch, name="gpom-exit-with-parent", daemon=True).start()


def _init_worker(kind: str, data: Any, parent: int) -> None:
    global _WORKER_MODEL
    exit_with_parent(parent)
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=1)
    except ImportError:  # pragma: no cover
        pass
    if kind == "file":
        from gpom.io.model import load_model

        _WORKER_MODEL = load_model(data).model
    else:  # the parent's model, pickled to a private file
        with open(data, "rb") as fh:
            _WORKER_MODEL = pickle.load(fh)


Packed = tuple[np.ndarray, np.ndarray, np.ndarray]


def _work(batch: list[Task]) -> Packed:
    return _pack([_WORKER_MODEL.predict_tile(tile, points) for tile, points in batch])


def _pack(results: list[tuple[np.ndarray, np.ndarray]]) -> Packed:
    """A batch's tile results as one mean array, one variance array and the tiles' lengths:
    three arrays to send back instead of two per tile."""
    lengths = np.array([len(mean) for mean, _ in results], dtype=np.int64)
    return (
        np.concatenate([mean for mean, _ in results]),
        np.concatenate([var for _, var in results]),
        lengths,
    )


def _unpack(packed: Packed) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    mean, var, lengths = packed
    cuts = np.cumsum(lengths)[:-1]
    return zip(np.split(mean, cuts), np.split(var, cuts), strict=True)


PROCESS_BATCH = 16
"""Tiles per task of the ``process`` backend at most: one task per tile cost the parent a
millisecond of pickling and bookkeeping a tile, CPU the workers could use (on the 0.1 m street,
two workers: 13.2 s with single tiles, 12.1 s in batches of 16)..."""
BATCHES_PER_LANE = 8
"""...but at least this many batches per worker (process or Dask thread) when there are tiles
enough, so that the last batches do not leave workers idle."""


def _batch_size(n_tasks: int, lanes: int, cap: int) -> int:
    return max(1, min(cap, n_tasks // (BATCHES_PER_LANE * max(1, lanes))))


def _batches(tasks: Iterable[Task], size: int) -> Iterator[list[Task]]:
    queue = iter(tasks)
    while batch := list(itertools.islice(queue, size)):
        yield batch


def _ready() -> None:
    """A first task for each worker: it starts the process (and loads the model) at once."""


@contextmanager
def _processes(model, workers: int, model_file, scheduler=None) -> Iterator[Runner]:
    """``workers`` spawned processes, started on entry: they import gpom and load the model
    (about a second) while the caller makes its tile groups."""
    with ExitStack() as stack:
        if model_file is not None:
            initargs = ("file", str(model_file), os.getpid())
        else:
            # through a file, not the pipe that starts each worker: a model of a million points
            # is ~100 MB, and the workers would start one after another, a second apart
            folder = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="gpom-")))
            with open(folder / "model.pkl", "wb") as fh:
                pickle.dump(model, fh, protocol=pickle.HIGHEST_PROTOCOL)
            initargs = ("pickle", str(folder / "model.pkl"), os.getpid())
        context = multiprocessing.get_context("spawn")
        with _child_env():
            pool = ProcessPoolExecutor(
                workers, mp_context=context, initializer=_init_worker, initargs=initargs
            )
            stack.callback(pool.shutdown, wait=True, cancel_futures=True)
            for _ in range(workers):  # workers are spawned as tasks arrive
                pool.submit(_ready)
        yield lambda tasks, n_tasks: _run_pool(pool, tasks, n_tasks, workers)


def _run_pool(pool, tasks: Iterable[Task], n_tasks: int, workers: int) -> Results:
    pending: dict[Any, int] = {}  # future -> index of its batch's first task
    queue = _batches(tasks, _batch_size(n_tasks, workers, PROCESS_BATCH))
    taken = 0

    def submit() -> None:
        nonlocal taken
        batch = next(queue, None)
        if batch is not None:
            pending[pool.submit(_work, batch)] = taken
            taken += len(batch)

    try:
        with _child_env():
            for _ in range(2 * workers):
                submit()
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                first = pending.pop(future)
                for k, (mean, var) in enumerate(_unpack(future.result()), start=first):
                    yield k, mean, var
                submit()
        pool.shutdown(wait=False)  # the workers exit while the caller blends the last band
    except BrokenProcessPool:
        raise GpomError(
            "a worker process died (out of memory?); the finished tiles are kept: "
            "run the same command again to resume, perhaps with fewer --workers"
        ) from None


DASK_MISSING = "executor dask needs the optional extra: pip install 'gpom[dask]'"
DASK_CONNECT_TIMEOUT = 10.0
"""Seconds to wait for the Dask scheduler at ``scheduler`` before giving up."""


def _distributed():
    """The ``distributed`` module (imported on first use), or :class:`InputError`."""
    try:
        import distributed
    except ImportError:
        raise InputError(DASK_MISSING) from None
    return distributed


@contextmanager
def _dask_client(distributed, scheduler: str | None, workers: int):
    """A client of the cluster at ``scheduler``, or of a local cluster of ``workers`` processes
    (one thread each) that is closed with it."""
    if scheduler is not None:
        from distributed.comm.addressing import parse_address
        from distributed.comm.registry import get_backend

        failure = None
        try:  # a bad address first: a Client that fails on one hangs when it is collected
            get_backend(parse_address(scheduler)[0])
            client = distributed.Client(
                scheduler, timeout=DASK_CONNECT_TIMEOUT, set_as_default=False
            )
        except (OSError, TimeoutError, ValueError) as exc:
            failure = f"scheduler: cannot reach the Dask scheduler at {scheduler!r}: {exc}"
        if failure is not None:  # raised outside the except: no reference to the dead client
            raise InputError(failure)
        with client:
            yield client
        return
    import dask

    # No dashboard (its health routes on a free port, not on 8787). No statistical profiler in
    # the workers: it samples every thread's stack every 10 ms, under the GIL the tiles need.
    # The C library's default memory policy: Dask sets MALLOC_TRIM_THRESHOLD_ for its workers,
    # which also fixes the mmap threshold at 128 KB, so every tile's megabyte arrays were fresh
    # pages from the kernel (measured: ~20% more time a tile than in a process-backend worker).
    quiet_workers = {
        "distributed.worker.profile.enabled": False,
        "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    }
    with _child_env(), dask.config.set(quiet_workers):
        cluster = distributed.LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            scheduler_kwargs={"dashboard": False},
        )
    with cluster, distributed.Client(cluster, set_as_default=False) as client:
        yield client


@contextmanager
def _dask_quiet() -> Iterator[None]:
    """Dask's loggers at WARNING at least (they log every start and stop at INFO, and their
    records reach this program's handlers)."""
    loggers = [logging.getLogger(name) for name in ("distributed", "dask")]
    saved = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(max(lg.getEffectiveLevel(), logging.WARNING))
    try:
        yield
    finally:
        for lg, level in zip(loggers, saved, strict=True):
            lg.setLevel(level)


_WORKER_THREADS: Any = None
DASK_BATCH = 64
"""Tiles per Dask task at most: a task costs the scheduler and the client a few milliseconds,
more than a coarse tile, so tiles go in batches (at least :data:`BATCHES_PER_LANE` per worker
thread)."""


def _dask_work(model, batch: list[Task]) -> Packed:
    """A batch of tiles on a Dask worker, under one BLAS thread (the worker's pool is left as
    it was; the libraries are looked up once per worker process: a lookup costs a
    millisecond)."""
    global _WORKER_THREADS
    if _WORKER_THREADS is None:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:  # pragma: no cover - threadpoolctl is a dependency
            _WORKER_THREADS = False
        else:
            _WORKER_THREADS = ThreadpoolController()
    with _WORKER_THREADS.limit(limits=1) if _WORKER_THREADS else nullcontext():
        return _pack([model.predict_tile(tile, points) for tile, points in batch])


@contextmanager
def _dask(model, workers: int, model_file, scheduler=None) -> Iterator[Runner]:
    """A Dask cluster, connected (or started) and the model scattered to it once, in a thread
    of its own while the caller counts its tiles; tiles in batches (``model_file`` is not used:
    the workers may not share this file system)."""
    distributed = _distributed()
    with _dask_quiet(), ExitStack() as stack:

        def connect():
            client = stack.enter_context(_dask_client(distributed, scheduler, workers))
            return client, client.scatter(model, broadcast=True, hash=False)

        starter = ThreadPoolExecutor(1)
        ready = starter.submit(connect)
        starter.shutdown(wait=False)

        def run(tasks: Iterable[Task], n_tasks: int) -> Results:
            client, shared = ready.result()
            yield from _run_dask(distributed, client, shared, tasks, n_tasks, workers, scheduler)

        try:
            yield run
        finally:
            error = ready.exception()  # the cluster is up (or failed) before it is closed
        if error is not None:  # not met by a runner: nothing to compute, but say it
            raise error


def _run_dask(distributed, client, shared, tasks, n_tasks: int, workers: int, scheduler):
    from distributed.comm.core import CommClosedError

    lanes = sum(client.nthreads().values()) or workers
    size = _batch_size(n_tasks, lanes, DASK_BATCH)
    pending: dict[Any, int] = {}  # future -> index of its batch's first task
    running = distributed.as_completed(loop=client.loop)
    queue = _batches(tasks, size)
    taken = 0

    def submit() -> None:
        nonlocal taken
        batch = next(queue, None)
        if batch is not None:
            future = client.submit(_dask_work, shared, batch, pure=False)
            pending[future] = taken
            taken += len(batch)
            running.add(future)

    try:
        for _ in range(2 * lanes):
            submit()
        for future in running:
            first = pending.pop(future)
            for k, (mean, var) in enumerate(_unpack(future.result()), start=first):
                yield k, mean, var
            submit()
    except distributed.KilledWorker:
        raise GpomError(
            "a Dask worker died computing tiles (out of memory?); the finished tiles are "
            "kept: run the same command again to resume, perhaps with fewer --workers"
        ) from None
    except (CommClosedError, distributed.CancelledError) as exc:
        where = f"the Dask cluster at {scheduler}" if scheduler else "the local Dask cluster"
        raise GpomError(
            f"{where} lost tiles in progress ({type(exc).__name__}: {exc}): "
            "a worker died (out of memory?) or the scheduler went away; the finished tiles "
            "are kept: run the same command again to resume"
        ) from None
    finally:
        if pending:
            client.cancel(list(pending))


BACKENDS: dict[str, Callable[..., AbstractContextManager[Runner]]] = {
    "serial": _serial,
    "process": _processes,
    "dask": _dask,
}
"""Executor name -> backend."""


def _backend(executor: str, workers: int, scheduler: str | None = None):
    if int(workers) < 1:
        raise InputError(f"workers: must be >= 1, got {workers}")
    if executor == "auto":
        executor = "dask" if scheduler else "process" if workers > 1 else "serial"
    if executor not in BACKENDS:
        raise InputError(
            f"executor: unknown {executor!r}; choose one of auto, {', '.join(BACKENDS)}"
        )
    if scheduler and executor != "dask":
        raise InputError(f"scheduler: only executor dask uses it, not executor {executor}")
    if executor == "dask":
        _distributed()  # the missing extra is said before any work
    return executor, BACKENDS[executor]


# -- queries ---------------------------------------------------------------------------------------
BAND_CELLS = 2_000_000
"""Cells of a grid query computed together (whole rows of cells): the query points, tile groups
and tile results held at once are bounded by a band, not by the map. A tile whose blend band
crosses a band border is computed for each band's points (its factorisation twice); each band's
tile groups are made twice, once to count them (progress, the backend's share) and once to run."""


def _query(
    model: Any,
    bands: Sequence[Callable[[], np.ndarray]],
    finish: Callable[[int, np.ndarray, np.ndarray], None],
    *,
    workers: int,
    executor: str,
    store: TileStore | None,
    model_file: str | Path | None,
    scheduler: str | None,
    progress: Progress | None,
) -> dict:
    """Predict the query points of each band (``bands[b]()`` makes them) tile by tile on one
    backend; ``finish(b, mean, var)`` receives each band's blended latent mean and variance as
    soon as its last tile is in. Returns the run's counts (see :func:`predict_tiles`)."""
    start = time.perf_counter()
    name, backend = _backend(executor, workers, scheduler)
    model_file = None if model_file is None else Path(model_file)
    with ExitStack() as stack:

        def launch(n: int) -> Runner:
            return stack.enter_context(backend(model, n, model_file, scheduler))

        # a fresh query starts its workers first: they boot while the tiles are counted
        run = launch(int(workers)) if store is None or len(store) == 0 else None
        first: list | None = None
        total = todo = 0
        for b, make in enumerate(bands):  # counts first: the progress bar's total, the backend's
            groups = model.tiles(make())
            total += len(groups)
            todo += sum(
                1 for tile, rows in groups if store is None or not store.has(tile, len(rows), b)
            )
            first = groups if len(bands) == 1 else None
        done = total - todo
        if done:
            logger.info("%d of %d tiles found in %s", done, total, store.folder)
        if progress is not None:
            progress("tiles", done, total)
        if run is None and todo:
            run = launch(max(1, min(int(workers), todo)))

        live: dict[int, dict] = {}  # band -> its points, groups, results and tiles still to come
        owner: dict[int, tuple[int, int]] = {}  # task number -> (band, group)

        def close(b: int) -> None:
            band = live.pop(b)
            # blended in the order of the tiles, whatever order they finished in: the same bits
            finish(b, *model.combine(band["points"], band["groups"], band["results"]))

        def tasks() -> Iterator[Task]:
            k = 0
            for b, make in enumerate(bands):
                points = make()
                groups = first if first is not None else model.tiles(points)
                band = live[b] = dict(points=points, groups=groups, results=[None] * len(groups))
                band["left"] = len(groups)
                for g, (tile, rows) in enumerate(groups):
                    found = store.load(tile, len(rows), b) if store is not None else None
                    if found is not None:
                        band["results"][g] = found
                        band["left"] -= 1
                        continue
                    owner[k] = (b, g)
                    k += 1
                    yield tile, points[rows]
                if b in live and band["left"] == 0:  # every tile stored (or back already)
                    close(b)

        queue = tasks()
        with closing(run(queue, todo)) if todo else nullcontext(()) as finished:
            for k, m, v in finished:
                b, g = owner.pop(k)
                band = live[b]
                band["results"][g] = (m, v)
                if store is not None:
                    store.save(band["groups"][g][0], m, v, b)
                band["left"] -= 1
                done += 1
                if progress is not None:
                    progress("tiles", done, total)
                if band["left"] == 0:
                    close(b)
        for _ in queue:  # bands whose tiles were all stored (no backend asked for them)
            raise AssertionError("a tile was left out")
    return dict(
        tiles=total,
        reused=total - todo,
        computed=todo,
        backend=name,
        workers=int(workers) if name != "serial" else 1,
        seconds=time.perf_counter() - start,
    )


def predict_tiles(
    model: Any,
    points: np.ndarray,
    *,
    workers: int = 1,
    executor: str = "auto",
    store: TileStore | None = None,
    model_file: str | Path | None = None,
    scheduler: str | None = None,
    progress: Progress | None = None,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Latent mean and variance ``[M]`` of a fitted model at ``points [M, 2]``, tile by tile.

    Parameters
    ----------
    model : a fitted :class:`~gpom.mapper.GPOccupancyMap`.
    points : query points ``[M, 2]``.
    workers, executor : how many processes, and which backend (``auto``: ``dask`` when a
        ``scheduler`` is given, ``process`` when ``workers > 1``, else ``serial``).
    store : where finished tiles are kept and found again (None: nowhere).
    model_file : a model file of ``model`` (:func:`gpom.io.model.save_model`) that worker
        processes load instead of receiving the model's pickle.
    scheduler : the address of a Dask scheduler (``tcp://host:8786``) for executor ``dask``
        (None: a local cluster of ``workers`` processes).
    progress : called as ``progress("tiles", done, total)``.

    Returns
    -------
    (mean, var, info) : ``info`` counts ``tiles``, ``reused`` (found in the store) and
        ``computed``, and gives ``backend`` and ``seconds``.
    """
    points = np.asarray(points, dtype=float)
    out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    info = _query(
        model,
        [lambda: points],
        lambda b, m, v: out.__setitem__(b, (m, v)),
        workers=workers,
        executor=executor,
        store=store,
        model_file=model_file,
        scheduler=scheduler,
        progress=progress,
    )
    mean, var = out[0]
    return mean, var, info


def predict_grid(
    model: Any,
    bounds: Sequence[float],
    resolution: float,
    *,
    thresholds: tuple[float, float] | None = None,
    workers: int = 1,
    executor: str = "auto",
    tile_dir: str | Path | None = None,
    keep_tiles: bool = True,
    digest: str | None = None,
    model_file: str | Path | None = None,
    scheduler: str | None = None,
    progress: Progress | None = None,
) -> OccupancyGrid:
    """Sample a fitted model on a grid over ``bounds`` at ``resolution``, as
    :meth:`~gpom.mapper.GPOccupancyMap.grid` does, with a choice of backend and with finished
    tiles kept in ``tile_dir`` (a restarted query takes them up again). The grid is computed
    in bands of whole rows (:data:`BAND_CELLS`), so memory beyond the grid's own arrays is
    bounded by a band.

    Parameters
    ----------
    thresholds : ``(free, occupied)`` probabilities of the classes (default: the model's).
    tile_dir : where finished tiles are kept (None: nowhere).
    keep_tiles : keep ``tile_dir``'s tiles once the grid is complete (else remove them).
    digest : the model's :func:`model_digest` (or any string that changes with the model), for
        the tile store's key; computed if None.
    Other parameters as :func:`predict_tiles`.
    """
    shape, origin = grid_shape(tuple(bounds), resolution)
    ny, nx = shape
    rows = max(1, BAND_CELLS // nx)
    starts = list(range(0, ny, rows))
    xs = origin[0] + (np.arange(nx) + 0.5) * resolution
    ys = origin[1] + (np.arange(ny) + 0.5) * resolution

    def band(r0: int) -> Callable[[], np.ndarray]:
        def points() -> np.ndarray:
            gx, gy = np.meshgrid(xs, ys[r0 : r0 + rows])
            return np.column_stack([gx.ravel(), gy.ravel()])

        return points

    mean, var = np.empty(ny * nx), np.empty(ny * nx)

    def finish(b: int, m: np.ndarray, v: np.ndarray) -> None:
        lo = starts[b] * nx
        mean[lo : lo + len(m)], var[lo : lo + len(v)] = m, v

    store = None
    if tile_dir is not None:
        key = grid_key(digest or model_digest(model), bounds, resolution, rows)
        store = TileStore(tile_dir, key)
    try:
        info = _query(
            model,
            [band(r0) for r0 in starts],
            finish,
            workers=workers,
            executor=executor,
            store=store,
            model_file=model_file,
            scheduler=scheduler,
            progress=progress,
        )
    finally:
        if store is not None:
            store.close()
    if store is not None and not keep_tiles:
        store.remove()
    info["bands"] = len(starts)
    return model.grid_from_latent(mean, var, shape, origin, resolution, thresholds, info)
