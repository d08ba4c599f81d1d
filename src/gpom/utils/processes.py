"""Process helpers: one BLAS thread for tile-sized algebra, worker processes that end with
their parent, and the resident memory of this process."""

from __future__ import annotations

import os
import threading
import time
from contextlib import AbstractContextManager

from threadpoolctl import ThreadpoolController

__all__ = ["PARENT_POLL", "exit_with_parent", "rss_mb", "single_blas_thread", "tree_rss_mb"]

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


def exit_with_parent(parent: int) -> None:
    """In a worker process started by the process ``parent`` (its pid, as the parent gave it):
    end the worker when that process dies (``kill -9``, SIGTERM), instead of finishing its batch
    and more as an orphan on the machine's cores. A daemon thread polls the worker's parent pid
    every :data:`PARENT_POLL` seconds; a worker whose parent died while it was starting ends at
    once."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL)
        os._exit(1)  # re-parented: the parent is gone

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
