"""recepfl.forking: no fork beside running threads, no endless wait on a child, no orphan.

The triggers are deterministic: a child that blocks on an Event nobody sets (it uses no CPU
again), one that kills itself, one that exits without sending its result. The stall wait is set
short (RECEPFL_WORKER_STALL) so that a stuck child is found in about a second; a computing child
never trips it (it is judged on CPU used, not on time).
"""

import os
import signal
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

import pytest

from recepfl import forking
from recepfl.forking import ForkedJobs, WorkerError

from conftest import ROOT, thread_running


def _square(x):
    return x * x


def _jobs(fn, items, workers=2):
    return ForkedJobs(fn, items, workers, "test", "rerun with --workers 1")


def test_forked_jobs_return_every_result_once():
    with _jobs(_square, range(7)) as jobs:
        got = dict(jobs.results())
    assert got == {i: i * i for i in range(7)}


def test_an_exception_of_a_job_is_raised_in_the_parent():
    def fn(x):
        if x == 3:
            raise ValueError("item 3 fails")
        return x

    with pytest.raises(ValueError, match="item 3 fails"), _jobs(fn, range(5)) as jobs:
        list(jobs.results())


def test_a_stuck_child_is_one_error_not_an_endless_wait(monkeypatch):
    monkeypatch.setenv("RECEPFL_WORKER_STALL", "0.5")
    never = threading.Event()

    def fn(x):
        if x == 1:
            never.wait()   # blocked for good (a lock held at the fork): no CPU from now on
        return x

    with pytest.raises(WorkerError, match=r"test: a worker process \(pid \d+\) has used no CPU for \d+ s: it is stuck"
                                          r".*rerun with --workers 1 \(RECEPFL_WORKER_STALL"), _jobs(fn, range(4)) as jobs:
        list(jobs.results())
    assert all(p.exitcode is not None for p in jobs.procs)   # stopped and reaped


def test_a_killed_child_is_one_error_naming_the_signal():
    def fn(x):
        if x == 2:
            os.kill(os.getpid(), signal.SIGKILL)   # as the OOM killer would
        return x

    with pytest.raises(WorkerError, match=r"test: a worker process \(pid \d+\) died \(killed by signal 9 \(SIGKILL\)\)"
                                          r"; rerun with --workers 1"), _jobs(fn, range(4)) as jobs:
        list(jobs.results())


def test_children_that_end_with_work_undone_are_an_error():
    def fn(x):
        os._exit(0)   # ends "cleanly" without sending its result

    with pytest.raises(WorkerError, match=r"test: the worker processes ended with 3 result\(s\) not returned"), \
            _jobs(fn, range(3)) as jobs:
        list(jobs.results())


def test_tqdms_monitor_thread_is_no_fork_hazard():
    # any tqdm bar (sdypy-EMA's fits draw them) starts tqdm's monitor thread, alive until the
    # interpreter ends: it made simulate and the report run in-process, one at a time
    import io

    from tqdm import tqdm

    with tqdm(total=1, file=io.StringIO(), mininterval=0) as bar:
        bar.update()
    assert tqdm.monitor is not None and tqdm.monitor.is_alive()
    assert forking.fork_hazard(settle=0) == []


def test_a_running_thread_is_a_fork_hazard_an_idle_pool_worker_is_not():
    assert forking.fork_hazard(settle=0) == []
    with ThreadPoolExecutor(1, thread_name_prefix="idle-pool") as pool:
        pool.submit(int).result()   # the worker thread now waits for work, holding no lock
        assert forking.fork_hazard() == []
        release, started = threading.Event(), threading.Event()
        busy = pool.submit(lambda: (started.set(), release.wait()))
        started.wait()
        try:
            assert forking.fork_hazard(settle=0.05) == ["idle-pool_0"]   # running a task: not idle
        finally:
            release.set()
            busy.result()
    with thread_running("lock-holder"):
        assert forking.fork_hazard(settle=0) == ["lock-holder"]


def test_the_stall_wait_is_checked(monkeypatch):
    for text in ("0", "-1", "x", "inf", "nan"):
        monkeypatch.setenv("RECEPFL_WORKER_STALL", text)
        with pytest.raises(forking.ConfigError, match="RECEPFL_WORKER_STALL"):
            forking.stall_seconds()
    monkeypatch.setenv("RECEPFL_WORKER_STALL", "2.5")
    assert forking.stall_seconds() == 2.5


ORPHAN = """
import os, sys, threading, time
from recepfl.forking import ForkedJobs
jobs = ForkedJobs(lambda x: threading.Event().wait(), range(2), 2, "test", "none")
jobs.__enter__()
print(" ".join(str(p.pid) for p in jobs.procs), flush=True)
sys.stdin.readline()
os.kill(os.getpid(), 9)
"""


@pytest.mark.slow
def test_children_die_with_a_killed_parent():
    proc = subprocess.Popen([sys.executable, "-c", ORPHAN], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                            cwd=ROOT)
    pids = [int(p) for p in proc.stdout.readline().split()]
    assert len(pids) == 2
    proc.stdin.write("\n")
    proc.stdin.flush()
    assert proc.wait(60) == -9
    import time

    for _ in range(600):   # the kernel kills them when the parent dies (PR_SET_PDEATHSIG)
        alive = [pid for pid in pids if os.path.exists(f"/proc/{pid}") and "Z" not in _state(pid)]
        if not alive:
            break
        time.sleep(0.1)
    for pid in alive:
        os.kill(pid, signal.SIGKILL)
    assert not alive, f"orphaned workers {alive}"


def _state(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "Z"
