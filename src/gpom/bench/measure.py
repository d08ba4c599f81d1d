"""Measuring helpers of the benchmarks: wall seconds and peak resident memory of a call, and
a one-line description of the machine."""

from __future__ import annotations

import os
import platform
import threading
import time
from collections.abc import Callable

from gpom.kernels.neural_network import kernel_code
from gpom.utils.processes import rss_mb, tree_rss_mb

__all__ = ["machine", "measure"]


def measure(
    fn: Callable[[], object], workers: bool = False, every: float = 0.02
) -> tuple[object, float, float]:
    """``fn()``, its wall seconds and the process's peak resident memory while it ran [MB]
    (sampled every ``every`` seconds by a thread: unlike ``tracemalloc`` it does not slow ``fn``
    down); ``workers``: of the process and the worker processes it starts, together
    (:func:`~gpom.utils.processes.tree_rss_mb`). On Linux the process's own high-water mark
    (reset as the call starts) counts too: a peak within one long numpy call, which the thread
    cannot sample, is not missed."""
    rss = tree_rss_mb if workers else rss_mb
    own = _reset_high_water()
    peak = [rss()]
    done = threading.Event()

    def sample() -> None:
        while not done.wait(every):
            peak[0] = max(peak[0], rss())

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    t0 = time.perf_counter()
    try:
        out = fn()
        seconds = time.perf_counter() - t0
    finally:
        done.set()
        thread.join()
    high = _high_water_mb() if own else 0.0
    return out, seconds, max(peak[0], rss(), high)


def _reset_high_water() -> bool:
    """Reset this process's resident high-water mark (Linux ``/proc/self/clear_refs``)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _high_water_mb() -> float:
    """This process's resident high-water mark [MB] (``VmHWM``; 0 where it is not known)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024  # kB
    except (OSError, ValueError, IndexError):
        pass
    return 0.0


def machine() -> str:
    """A one-line description of this machine, and of the kernel code that ran."""
    kernel = kernel_code()
    return (
        f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_implementation()} "
        f"{platform.python_version()}, {platform.system()} {platform.release()}, "
        f"kernel: {kernel}"
    )
