"""The benchmarks' measuring helpers: peak memory seen without slowing the call down."""

import sys

import numpy as np
import pytest

from gpom.bench.measure import machine, measure


def test_measure_sees_memory_without_slowing_down():
    import time

    def hold():
        a = np.ones(50_000_000 // 8 * 8)  # 400 MB, touched
        time.sleep(0.15)
        return a.sum()

    _, seconds, peak = measure(lambda: None)
    out, seconds, peak_big = measure(hold)
    assert out == 50_000_000 // 8 * 8 and seconds >= 0.15
    assert peak_big > peak + 300  # MB


def test_machine_names_the_cores_and_the_kernel_code():
    text = machine()
    assert "cores" in text and ("kernel: numba" in text or "kernel: numpy" in text)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the high-water mark is Linux's")
def test_measure_sees_a_peak_within_one_call_the_thread_cannot_sample():
    """A large array made and dropped within one call, sampled once a minute: only the
    process's high-water mark sees it."""

    def spike():
        return float(np.ones(50_000_000).sum())  # 400 MB, gone when the call returns

    _, _, base = measure(lambda: None, every=60.0)
    _, _, peak = measure(spike, every=60.0)
    assert peak > base + 300  # MB
