"""Worker processes: how they start, and what they inherit."""

import os
from concurrent.futures import ProcessPoolExecutor

from gpom.utils.processes import BLAS_ENV, blas_env_one, worker_context


def test_workers_start_with_one_blas_thread_whatever_this_process_has(monkeypatch):
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "4")
    with ProcessPoolExecutor(1, mp_context=worker_context()) as pool:
        seen = pool.submit(os.getenv, "OPENBLAS_NUM_THREADS").result()
        parent = pool.submit(os.getppid).result()
    assert seen == "1"
    if worker_context().get_start_method() == "forkserver":  # forked by the server, not us
        assert parent != os.getpid()
    assert worker_context() is worker_context()  # one server for every pool


def test_blas_env_one_restores_what_was_there(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    with blas_env_one():
        assert all(os.environ[k] == "1" for k in BLAS_ENV)
    assert os.environ["OMP_NUM_THREADS"] == "3"
    assert "MKL_NUM_THREADS" not in os.environ
