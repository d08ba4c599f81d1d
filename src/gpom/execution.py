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
  thread each), a bounded number of tiles in flight;
* ``dask``: a Dask cluster (the optional extra ``gpom[dask]``): the one at ``scheduler``
  (``tcp://host:8786``), or else a local cluster of ``workers`` processes of one thread each,
  started for the query and closed after it (connecting gives up after
  :data:`DASK_CONNECT_TIMEOUT`). The fitted model is scattered to the workers once; tiles go
  in batches (:data:`DASK_BATCH`: a Dask task costs milliseconds, as much as a coarse tile), a
  bounded number in flight, each taken as it completes, so the tile store fills as the query
  goes and a stopped query resumes as with the other backends.

A backend is a generator ``(model, tasks, workers, model_file, scheduler) -> (task index, mean,
var)``; ``executor="auto"`` is ``dask`` when a ``scheduler`` is given, ``process`` when
``workers > 1``, else ``serial``.

A :class:`TileStore` keeps finished tiles in a folder (one checksummed record per tile, appended
as it finishes) with ``tiles.json`` naming the query they belong to; opened for another query,
it is emptied.
"""

from __future__ import annotations

import hashlib
import json
import logging
import multiprocessing
import os
import pickle
import struct
import time
import zlib
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import closing, contextmanager, nullcontext
from pathlib import Path
from typing import Any

import numpy as np

from gpom.errors import GpomError, InputError
from gpom.grid import OccupancyGrid, grid_points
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
_RECORD = struct.Struct("<4sqqqI")  # magic, ix, iy, number of points, crc32 of the payload
_MAGIC = b"GPT1"
TILES_FILE = "tiles.bin"
META_FILE = "tiles.json"


def _read_records(path: Path) -> tuple[dict[tuple[int, int], tuple[np.ndarray, np.ndarray]], int]:
    """The complete, intact records of a tile file and the length of that valid prefix."""
    done: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return done, 0
    pos = 0
    while pos + _RECORD.size <= len(raw):
        magic, ix, iy, n, crc = _RECORD.unpack_from(raw, pos)
        end = pos + _RECORD.size + 16 * n
        if magic != _MAGIC or n < 0 or end > len(raw):
            break
        payload = raw[pos + _RECORD.size : end]
        if zlib.crc32(payload) != crc:
            break
        values = np.frombuffer(payload, dtype="<f8")
        done[(ix, iy)] = (values[:n].copy(), values[n:].copy())
        pos = end
    return done, pos


class TileStore:
    """Finished tiles of one query in ``folder``, for a run that is stopped and started again.

    Tiles are appended to one file, ``tiles.bin``, as they finish: a record per tile (its index,
    its number of points, a CRC-32, then the latent mean and variance as float64), handed to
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

    def load(self, tile: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The stored ``(mean, var)`` of ``tile`` if it holds ``n`` points, else None."""
        found = self._done.get((int(tile[0]), int(tile[1])))
        if found is None or found[0].shape != (n,):
            return None
        return found

    def save(self, tile: np.ndarray, mean: np.ndarray, var: np.ndarray) -> None:
        """Append a finished tile and hand it to the operating system."""
        payload = np.concatenate([mean, var]).astype("<f8").tobytes()
        head = _RECORD.pack(_MAGIC, int(tile[0]), int(tile[1]), len(mean), zlib.crc32(payload))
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


def grid_key(digest: str, bounds: Sequence[float], resolution: float) -> str:
    """The key of a grid query: the model's digest, the bounds and the resolution."""
    text = json.dumps([digest, [float(b) for b in bounds], float(resolution)])
    return hashlib.sha256(text.encode()).hexdigest()


# -- backends --------------------------------------------------------------------------------------
def _serial(model, tasks: list[Task], workers: int, model_file: Path | None, scheduler=None):
    with single_blas_thread():
        for k, (tile, points) in enumerate(tasks):
            mean, var = model.predict_tile(tile, points)
            yield k, mean, var


_WORKER_MODEL: Any = None


def _init_worker(kind: str, data: Any) -> None:
    global _WORKER_MODEL
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=1)
    except ImportError:  # pragma: no cover
        pass
    if kind == "file":
        from gpom.io.model import load_model

        _WORKER_MODEL = load_model(data).model
    else:
        _WORKER_MODEL = pickle.loads(data)


def _work(tile: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return _WORKER_MODEL.predict_tile(tile, points)


def _processes(model, tasks: list[Task], workers: int, model_file: Path | None, scheduler=None):
    if not tasks:
        return
    workers = max(1, min(workers, len(tasks)))
    if model_file is not None:
        initargs = ("file", str(model_file))
    else:
        initargs = ("bytes", pickle.dumps(model, protocol=pickle.HIGHEST_PROTOCOL))
    context = multiprocessing.get_context("spawn")
    with _child_env():
        pool = ProcessPoolExecutor(
            workers, mp_context=context, initializer=_init_worker, initargs=initargs
        )
    pending: dict[Any, int] = {}
    queue = iter(enumerate(tasks))

    def submit() -> None:
        item = next(queue, None)
        if item is not None:
            k, (tile, points) = item
            pending[pool.submit(_work, tile, points)] = k

    try:
        with _child_env():
            for _ in range(2 * workers):
                submit()
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                k = pending.pop(future)
                mean, var = future.result()
                yield k, mean, var
                submit()
    except BrokenProcessPool:
        raise GpomError(
            "a worker process died (out of memory?); the finished tiles are kept: "
            "run the same command again to resume, perhaps with fewer --workers"
        ) from None
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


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
    with _child_env():  # no dashboard; its health routes on a free port, not on 8787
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
more than a coarse tile, so tiles go in batches..."""
DASK_BATCHES_PER_THREAD = 8
"""...but at least this many batches per worker thread (when there are tiles enough)."""


def _dask_work(model, batch: list[Task]) -> list[tuple[np.ndarray, np.ndarray]]:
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
        return [model.predict_tile(tile, points) for tile, points in batch]


def _dask(model, tasks: list[Task], workers: int, model_file: Path | None, scheduler=None):
    """The tiles on a Dask cluster, in batches (``model_file`` is not used: the workers may
    not share this file system, the model is scattered to them)."""
    if not tasks:
        return
    distributed = _distributed()
    from distributed.comm.core import CommClosedError

    with (
        _dask_quiet(),
        _dask_client(distributed, scheduler, max(1, min(workers, len(tasks)))) as client,
    ):
        lanes = sum(client.nthreads().values()) or workers
        size = max(1, min(DASK_BATCH, len(tasks) // (DASK_BATCHES_PER_THREAD * lanes)))
        shared = client.scatter(model, broadcast=True, hash=False)  # once, not with every tile
        pending: dict[Any, int] = {}  # future -> index of its batch's first task
        running = distributed.as_completed(loop=client.loop)
        starts = iter(range(0, len(tasks), size))

        def submit() -> None:
            first = next(starts, None)
            if first is not None:
                batch = tasks[first : first + size]
                future = client.submit(_dask_work, shared, batch, pure=False)
                pending[future] = first
                running.add(future)

        try:
            for _ in range(2 * lanes):
                submit()
            for future in running:
                first = pending.pop(future)
                for k, (mean, var) in enumerate(future.result(), start=first):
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


BACKENDS: dict[str, Callable[..., Iterator[tuple[int, np.ndarray, np.ndarray]]]] = {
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
    start = time.perf_counter()
    name, backend = _backend(executor, workers, scheduler)
    points = np.asarray(points, dtype=float)
    groups = model.tiles(points)
    results: list[tuple[np.ndarray, np.ndarray] | None] = [None] * len(groups)
    todo: list[int] = []
    for g, (tile, rows) in enumerate(groups):
        found = store.load(tile, len(rows)) if store is not None else None
        if found is None:
            todo.append(g)
        else:
            results[g] = found
    total, done = len(groups), len(groups) - len(todo)
    if done:
        logger.info("%d of %d tiles found in %s", done, total, store.folder)
    if progress is not None:
        progress("tiles", done, total)
    tasks = [(groups[g][0], points[groups[g][1]]) for g in todo]
    model_file = None if model_file is None else Path(model_file)
    with closing(backend(model, tasks, int(workers), model_file, scheduler)) as finished:
        for k, m, v in finished:
            tile, _ = groups[todo[k]]
            results[todo[k]] = (m, v)
            if store is not None:
                store.save(tile, m, v)
            done += 1
            if progress is not None:
                progress("tiles", done, total)
    info = dict(
        tiles=total,
        reused=total - len(todo),
        computed=len(todo),
        backend=name,
        workers=int(workers) if name != "serial" else 1,
        seconds=time.perf_counter() - start,
    )
    # blend in the order of the tiles, whatever order they finished in: the same bits always
    mean, var = model.combine(points, groups, results)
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
    tiles kept in ``tile_dir`` (a restarted query takes them up again).

    Parameters
    ----------
    thresholds : ``(free, occupied)`` probabilities of the classes (default: the model's).
    tile_dir : where finished tiles are kept (None: nowhere).
    keep_tiles : keep ``tile_dir``'s tiles once the grid is complete (else remove them).
    digest : the model's :func:`model_digest` (or any string that changes with the model), for
        the tile store's key; computed if None.
    Other parameters as :func:`predict_tiles`.
    """
    points, shape, origin = grid_points(tuple(bounds), resolution)
    store = None
    if tile_dir is not None:
        key = grid_key(digest or model_digest(model), bounds, resolution)
        store = TileStore(tile_dir, key)
    try:
        mean, var, info = predict_tiles(
            model,
            points,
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
    return model.grid_from_latent(mean, var, shape, origin, resolution, thresholds, info)
