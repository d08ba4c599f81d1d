"""Process helpers: one BLAS thread for tile-sized algebra, how worker processes start and that
they end with their parent, and the resident memory of this process."""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager

from threadpoolctl import ThreadpoolController

__all__ = [
    "BLAS_ENV",
    "PARENT_POLL",
    "WORKER_PRELOAD",
    "blas_env_one",
    "exit_with_parent",
    "rss_mb",
    "single_blas_thread",
    "tree_rss_mb",
    "worker_context",
]

_CONTROLLER: ThreadpoolController | None = None

#: How often a worker process looks whether the process that started it is still there [s].
PARENT_POLL = 1.0


def single_blas_thread() -> AbstractContextManager:
    """A context in which BLAS (and OpenMP) use one thread.

    Tile-sized linear algebra runs fastest on one thread: several threads on matrices of a few
    hundred rows spend their time competing (a 150-point Cholesky took 0.14 s instead of a
    millisecond while another process was busy), and parallelism is across tiles. One thread
    also makes a tile's bits independent of where it runs.
    """
    global _CONTROLLER
    if _CONTROLLER is None:  # inspecting the loaded libraries is the slow part: do it once
        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER.limit(limits=1)


#: The BLAS and OpenMP thread variables, set to 1 for gpom's worker processes.
BLAS_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")

#: What the fork server imports once, before it forks each worker: the tiles' and the training
#: points' code (a spawned worker imports it anew, about a second of CPU).
WORKER_PRELOAD = ("gpom.core.mapper",)

_CONTEXT = None


@contextmanager
def blas_env_one() -> Iterator[None]:
    """Set the BLAS thread variables (:data:`BLAS_ENV`) to 1 for the processes started inside
    (this process's BLAS is already loaded and keeps its threads)."""
    saved = {k: os.environ.get(k) for k in BLAS_ENV}
    os.environ.update({k: "1" for k in BLAS_ENV})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def worker_context():
    """The :mod:`multiprocessing` context of gpom's worker pools (the tiles', the training
    points', the benchmarks').

    ``forkserver`` where the platform has it: a server process started once, with BLAS pinned
    to one thread, imports :data:`WORKER_PRELOAD` and forks each worker from itself, so a pool
    of two workers is ready in about 0.2 s instead of the 1.2 s in which two spawned workers
    import gpom (measured on a 2-core machine). Elsewhere (Windows) ``spawn``. Never ``fork``:
    a fork of a process with threads (a query's tile threads, GTSAM's, a user's) can deadlock.
    """
    global _CONTEXT
    if _CONTEXT is None:
        if "forkserver" in multiprocessing.get_all_start_methods():
            context = multiprocessing.get_context("forkserver")
            context.set_forkserver_preload(list(WORKER_PRELOAD))
            from multiprocessing import forkserver

            with blas_env_one():  # the server's environment is every worker's
                forkserver.ensure_running()
        else:  # pragma: no cover - platforms without a fork server
            context = multiprocessing.get_context("spawn")
        _CONTEXT = context
    return _CONTEXT


def exit_with_parent(parent: int) -> None:
    """In a worker process started for the process ``parent`` (its pid, as the parent gave
    it): end the worker when that process dies (``kill -9``, SIGTERM), instead of finishing its
    batch and more as an orphan on the machine's cores. A daemon thread looks every
    :data:`PARENT_POLL` seconds whether the worker's own parent (``parent`` itself, or the fork
    server it started, which ends with it) is still its parent and ``parent`` still there; a
    worker whose parent died while it was starting ends at once."""
    own = os.getppid()

    def alive() -> bool:
        if os.getppid() != own:
            return False  # re-parented: the parent (or its fork server) is gone
        try:
            os.kill(parent, 0)
        except ProcessLookupError:
            return False
        except PermissionError:  # pragma: no cover - another user's process took the pid
            return False
        return True

    def watch() -> None:
        while alive():
            time.sleep(PARENT_POLL)
        os._exit(1)

    threading.Thread(target=watch, name="gpom-exit-with-parent", daemon=True).start()


def rss_mb() -> float:
    """This process's resident memory now [MB] (Linux ``/proc``), else its peak so far."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError, AttributeError):
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**10  # KiB on Linux


def _proc_rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def tree_rss_mb() -> float:
    """The resident memory now [MB] of this process and every process it started, and they
    started (its workers: Linux ``/proc``); elsewhere :func:`rss_mb`."""
    try:
        parents: dict[int, list[int]] = {}
        for entry in os.listdir("/proc"):
            if not entry.isdigit():
                continue
            try:
                with open(f"/proc/{entry}/stat") as f:
                    stat = f.read()
            except OSError:  # ended meanwhile
                continue
            ppid = int(stat[stat.rindex(")") + 2 :].split()[1])
            parents.setdefault(ppid, []).append(int(entry))
        total, todo = 0.0, [os.getpid()]
        while todo:
            pid = todo.pop()
            try:
                total += _proc_rss_mb(pid)
            except (OSError, ValueError, IndexError):
                continue
            todo += parents.get(pid, [])
        return total
    except (OSError, ValueError, IndexError, AttributeError):
        return rss_mb()
