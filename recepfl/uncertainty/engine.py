"""Running the samples on Dask: a local process cluster by default, or an existing scheduler.

The samples are cut into batches (one Dask task each, :func:`batch_size`); each task is
:func:`~recepfl.uncertainty.evaluate.evaluate_batch`, a pure function of the problem and its sample
indices, so the result does not depend on where, in which order or how often a task ran. The
problem is scattered once to every worker. A task lost with its worker is rerun by the
scheduler (``distributed.scheduler.allowed-failures``); a task that raised is retried
``retries`` times. The results are put back in sample order.

No network beyond this machine by default: the local cluster listens on 127.0.0.1 only and
has no dashboard.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from dataclasses import dataclass

from .evaluate import Problem, concatenate, evaluate_batch

#: a task should hold at least this much work (s) so that Dask's per-task cost stays < 10 %
TASK_SECONDS = 1.0
#: tasks per worker at least (load balance: the idle tail is ≤ 1/8 of a worker's share; a lost worker costs little)
TASKS_PER_WORKER = 8
#: wall time (s) a local cluster takes before its first task on idle cores: the scheduler, then the
#: worker processes spawned, each importing dask, distributed, numpy, scipy and recepfl. Measured
#: with 2 workers: 4.0 s of CPU (1.9 s per worker, 0.2 s here), 9–15 s wall at load 6 (≈ 9 s at
#: load 1); on idle cores the workers start side by side, ≈ 2–3 s.
CLUSTER_START_SECONDS = 3.0


def batch_size(samples: int, workers: int, seconds_per_sample: float) -> int:
    """Samples per task: ≥ :data:`TASK_SECONDS` of work, yet ≥ :data:`TASKS_PER_WORKER` tasks per worker."""
    by_work = math.ceil(TASK_SECONDS / max(seconds_per_sample, 1e-6))
    by_balance = math.ceil(samples / (TASKS_PER_WORKER * max(workers, 1)))
    return max(1, min(by_work, by_balance))


@dataclass
class RunInfo:
    """How a run went (stored as provenance, not as results)."""

    scheduler: str
    workers: int
    batch: int
    tasks: int
    wall_seconds: float
    task_seconds: float      #: Σ of the compute time measured inside the tasks (wall)
    task_cpu_seconds: float = 0.0   #: Σ of the CPU time of the compute thread inside the tasks

    def as_dict(self) -> dict:
        return dict(self.__dict__)


#: Dask's self-monitoring, slowed for batches of pure compute: the statistical profiler (a stack
#: sample every 10 ms), the event-loop tick (20 ms), the memory monitors (100 ms) and the system
#: monitor (500 ms) of the scheduler, the nannies and the workers cost, measured on the sample
#: data with 2 workers, 8.5 % of a core while idle and 17–21 % of the task CPU during a run
#: (more as the run is stretched by a loaded machine: they tick by the clock); with these
#: settings 2 % and 4–8 %. Only the dashboard's plots and the warnings of a blocked event loop
#: need the fast ticks; memory limits are still enforced, once a second.
QUIET = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "1s",
         "distributed.admin.system-monitor.interval": "2s", "distributed.worker.memory.monitor-interval": "1s"}


def local_cluster(workers: int):
    """A LocalCluster of ``workers`` single-threaded processes on 127.0.0.1, no dashboard, with
    Dask's periodic self-monitoring slowed (:data:`QUIET`).

    The scheduler's remaining HTTP routes (health, metrics) listen on a free loopback port, not
    on 8787 (which another cluster on the machine may hold).
    """
    import logging

    import dask
    from distributed import LocalCluster

    with dask.config.set(QUIET):    # read when the scheduler and the nannies are made (and kept on restarts)
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                            scheduler_port=0, dashboard_address=None, silence_logs=logging.ERROR,
                            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})


def in_process_is_faster(samples: int, workers: int, seconds_per_sample: float) -> bool:
    """True when the samples' work (``samples × seconds_per_sample``, on one core) ends before a
    local cluster of ``workers`` would: its start-up (:data:`CLUSTER_START_SECONDS`) plus the work
    shared out. Always true for one worker."""
    work = samples * max(seconds_per_sample, 0.0)
    return work <= CLUSTER_START_SECONDS + work / max(workers, 1)


def run(problem: Problem, samples: int, *, workers: int = 1, scheduler: str | None = None, batch: int | None = None,
        seconds_per_sample: float = 0.2, retries: int = 2, progress: bool = True, client=None) -> tuple[dict, RunInfo]:
    """All samples 0 … samples − 1 on Dask; returns (the per-sample table in index order, RunInfo).

    Parameters
    ----------
    scheduler : address of an existing scheduler (``tcp://HOST:8786``); None = a local cluster
        of ``workers`` processes (or ``client``, an existing :class:`distributed.Client`)
    batch : samples per task (default :func:`batch_size`)
    progress : Dask's progress bar on stderr
    """
    from distributed import Client

    start = time.perf_counter()
    with contextlib.ExitStack() as stack:
        if client is None:
            if scheduler:
                client = stack.enter_context(Client(scheduler, timeout="20s"))
            else:
                cluster = stack.enter_context(local_cluster(workers))
                client = stack.enter_context(Client(cluster))
        n_workers = max(len(client.scheduler_info().get("workers", {})), 1)
        size = batch or batch_size(samples, n_workers, seconds_per_sample)
        chunks = [range(a, min(a + size, samples)) for a in range(0, samples, size)]
        shared = client.scatter(problem, broadcast=True, hash=False)
        futures = [client.submit(evaluate_batch, shared, list(chunk), key=f"robust-{problem.seed}-{chunk.start}-{id(shared)}",
                                 retries=retries, pure=False) for chunk in chunks]
        if progress:
            _show_progress(futures)
        batches = client.gather(futures)
        label = scheduler or f"LocalCluster({n_workers} processes, 127.0.0.1)"
    table = concatenate(batches)
    info = RunInfo(label, n_workers, size, len(chunks), time.perf_counter() - start, float(table["seconds"].sum()),
                   float(table["cpu_seconds"].sum()))
    return table, info


def _show_progress(futures) -> None:
    """Dask's progress bar on stderr when it is a terminal; else a line at every tenth of the tasks
    (a log file would get a bar redrawn ten times a second)."""
    if sys.stderr.isatty():
        from distributed import progress as dask_progress

        with contextlib.redirect_stdout(sys.stderr):   # Dask's text bar writes to stdout
            dask_progress(futures)
        sys.stderr.write("\n")
        return
    from distributed import as_completed

    step = max(len(futures) // 10, 1)
    for done, _ in enumerate(as_completed(futures), 1):
        if done % step == 0 or done == len(futures):
            print(f"robust: {done}/{len(futures)} tasks done", file=sys.stderr)


def run_serial(problem: Problem, samples: int) -> dict:
    """The same table computed in this process, without Dask (tests, tiny runs, the benchmark baseline)."""
    return concatenate([evaluate_batch(problem, range(samples))])


def run_in_process(problem: Problem, samples: int) -> tuple[dict, RunInfo]:
    """:func:`run_serial` with its :class:`RunInfo` (one task of every sample, in this process)."""
    start = time.perf_counter()
    table = run_serial(problem, samples)
    return table, RunInfo("in-process", 1, samples, 1, time.perf_counter() - start, float(table["seconds"].sum()),
                          float(table["cpu_seconds"].sum()))
