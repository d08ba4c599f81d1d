"""Where the tiles of a query run: in this process, on worker processes or on a Dask cluster.

Every tile is computed with one BLAS thread (parallelism is across tiles:
:func:`~gpom.utils.processes.single_blas_thread` here, the BLAS thread variables pinned to 1 in the
workers), so a tile's bits do not depend on the backend or the number of workers.

Backends (:data:`BACKENDS`), chosen by ``executor``:

* ``serial``: tiles one after another in this process;
* ``process``: ``workers`` processes (``concurrent.futures``, forked from gpom's fork server,
  :func:`~gpom.utils.processes.worker_context`; BLAS pinned to one thread each; the model
  reaches them through a private file), tiles in batches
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
``workers > 1``, else ``serial`` (:func:`choose_backend`).
"""

from __future__ import annotations

import itertools
import logging
import os
import pickle
import tempfile
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, ThreadPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import AbstractContextManager, ExitStack, contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from gpom.errors import GpomError, InputError
from gpom.utils.processes import (
    blas_env_one,
    exit_with_parent,
    single_blas_thread,
    worker_context,
)

__all__ = [
    "BACKENDS",
    "choose_backend",
]

Task = tuple[np.ndarray, np.ndarray]  # (tile index [2], query points [M, 2])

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
    """``workers`` processes (:func:`~gpom.utils.processes.worker_context`), started on entry:
    they load the model while the caller makes its tile groups."""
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
        with blas_env_one():
            pool = ProcessPoolExecutor(
                workers, mp_context=worker_context(), initializer=_init_worker, initargs=initargs
            )
            stack.callback(pool.shutdown, wait=True, cancel_futures=True)
            for _ in range(workers):  # workers start as tasks arrive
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
        with blas_env_one():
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
    with blas_env_one(), dask.config.set(quiet_workers):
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


DASK_BATCH = 64
"""Tiles per Dask task at most: a task costs the scheduler and the client a few milliseconds,
more than a coarse tile, so tiles go in batches (at least :data:`BATCHES_PER_LANE` per worker
thread)."""


def _dask_work(model, batch: list[Task]) -> Packed:
    """A batch of tiles on a Dask worker, under one BLAS thread (the worker's pool is left as
    it was; the libraries are looked up once per worker process: a lookup costs a
    millisecond)."""
    with single_blas_thread():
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


def choose_backend(executor: str, workers: int, scheduler: str | None = None):
    """``(name, backend)`` of an ``executor`` (``auto`` resolved), or :class:`InputError` for
    settings that do not go together."""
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
