"""BLAS on one thread (flexsat.common.blas): every BLAS library, numpy's and scipy's own, inside the
block, including one that loads inside it."""

from __future__ import annotations

import os
import subprocess
import sys

from threadpoolctl import threadpool_info

from flexsat.common.blas import ENV, one_blas_thread


def test_every_loaded_blas_runs_on_one_thread_inside_the_block_only():
    import scipy.linalg  # noqa: F401 - scipy's own OpenBLAS, a second library

    before = {i["filepath"]: i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}
    env = {name: os.environ.get(name) for name in ENV}
    with one_blas_thread():
        inside = [i for i in threadpool_info() if i["user_api"] == "blas"]
        assert inside and all(i["num_threads"] == 1 for i in inside)
        assert all(os.environ[name] == "1" for name in ENV)
    assert {i["filepath"]: i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"} == before
    assert {name: os.environ.get(name) for name in ENV} == env


def test_a_blas_that_loads_inside_the_block_starts_on_one_thread():
    """scipy is imported inside the block in a fresh process (as a run imports it on first use): its
    OpenBLAS, unknown when the block began, has one thread too (it ran on two, spinning on the other core,
    before: a campaign worker's run cost 2x its wall time in CPU)."""
    code = ("import numpy\nfrom threadpoolctl import threadpool_info\nfrom flexsat.common.blas import one_blas_thread\n"
            "with one_blas_thread():\n    import scipy.linalg\n"
            "    found = [(i['filepath'], i['num_threads']) for i in threadpool_info() if i['user_api'] == 'blas']\n"
            "print(len(found), all(n == 1 for _, n in found))\n")
    env = {k: v for k, v in os.environ.items() if k not in ENV}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout
    count, ok = out.split()
    assert int(count) >= 1 and ok == "True", out  # pip wheels: numpy's and scipy's, two


def test_blocks_nest_and_overlap_in_threads_and_the_last_to_close_restores():
    import threading

    env = {name: os.environ.get(name) for name in ENV}
    entered, release = threading.Event(), threading.Event()

    def other():
        with one_blas_thread():
            entered.set()
            release.wait(10)

    t = threading.Thread(target=other)
    with one_blas_thread():
        t.start()
        assert entered.wait(10)
        with one_blas_thread():  # nested
            pass
        assert all(os.environ[name] == "1" for name in ENV)
    assert all(os.environ[name] == "1" for name in ENV)  # the other thread's block is still open
    assert all(i["num_threads"] == 1 for i in threadpool_info() if i["user_api"] == "blas")
    release.set()
    t.join(10)
    assert {name: os.environ.get(name) for name in ENV} == env
