"""The test matrix: every (f_n, ζ) case of :func:`recepfl.closedloop.hits.run_case`, in turn
or on forked worker processes.
"""

from __future__ import annotations

import mmap
import multiprocessing as mp
import os
import queue
import warnings
from typing import Callable, Sequence

import numpy as np

from .. import control, forking
from ..errors import RecepflWarning
from .config import SimSetup, rig_modes_hz
from .hits import _histories, _one_blas_thread, prepare, run_case, warm_up


class _ForkedWorkers:
    """``workers − 1`` processes forked for one :func:`run_matrix` call, the calling process being
    the last worker.

    What the workers need (the prepared setup with its plant and compiled kernels, the jobs with
    their controllers) is inherited by fork and never pickled; each process claims the next job
    from a shared counter (the jobs ordered the likely most expensive first, :func:`_by_cost`,
    so that the last ones to finish are short) and the forked ones send their results back on a
    queue, without the records: x and u go through shared memory (:class:`_Slots`), t and f_ext
    are left out (the parent knows them, :func:`recepfl.closedloop.hits._histories`), so that
    only the small rest of a result (its spectra, summary and gains) is pickled.
    The calling process runs cases too and takes in the others' results between its own: one
    fork and one result stream fewer than a pool of ``workers`` children beside an idle parent.
    An exception in a case is raised in the parent; a worker that dies, hangs or ends with its
    cases undone is one :class:`~recepfl.forking.WorkerError` line (:class:`~recepfl.forking.Watch`),
    and a worker dies with the parent (:func:`~recepfl.forking.die_with_parent`).
    """

    def __init__(self, setup: SimSetup, jobs: list, workers: int):
        ctx = mp.get_context("fork")
        self.setup, self.jobs = setup, jobs
        self.claims = forking.Claims(ctx, len(jobs))
        self.results = ctx.Queue()
        self.slots = _Slots(ctx, 2 * (workers - 1), setup.samples, setup.rig.n)
        self.parent = os.getpid()
        self.procs = [ctx.Process(target=self._serve, daemon=True) for _ in range(workers - 1)]
        self.watch = forking.Watch(self.procs, "simulate", "rerun with --workers 1 (workers=1 in Python)")

    def _claim(self):
        """The next job nobody has taken, or None."""
        j = self.claims.next()
        return None if j is None else self.jobs[j]

    def _serve(self):
        forking.die_with_parent(self.parent)
        with _one_blas_thread():
            while (job := self._claim()) is not None:
                try:
                    result = run_case(self.setup, job[1], job[2], job[3])
                    del result["t"], result["f_ext"]
                    slot = self.slots.put(result, self.parent)
                    if slot is None:
                        return  # the parent is gone
                    self.results.put((job[0], result, None, slot))
                except BaseException as exc:  # sent back, raised in the parent
                    self.results.put((job[0], None, exc, None))
                    return

    def __enter__(self):
        self.received = self.own = 0   # results taken from the workers; cases run here
        for p in self.procs:
            p.start()
        return self

    def __exit__(self, *exc):
        forking.stop(self.procs)   # SIGTERM, SIGKILL for one stuck in C, reaped
        self.results.close()
        self.slots.close()

    def _received(self, wait: bool):
        """A forked worker's (index, result) with t and f_ext put back; None when ``wait`` is
        False and none is ready."""
        if wait:
            self.watch.waiting()
        while True:
            try:
                i, result, exc, slot = self.results.get(timeout=1.0) if wait else self.results.get_nowait()
                break
            except queue.Empty:
                if not wait:
                    return None
                self.watch.check("running the cases")
                if self.watch.all_ended() and self.results.empty():
                    raise self.watch.lost(len(self.jobs) - self.own - self.received, "case(s)") from None
        self.received += 1
        if exc is not None:
            raise exc
        self.slots.take(result, slot)
        t, f_ext = _histories(self.setup)
        last = result["x"].shape[0]  # shorter when the loop diverged
        result["t"], result["f_ext"] = t[:last], f_ext[:last]
        return i, result

    def run(self):
        """Yield (index, result) as the cases finish (in any order), this process's own among them."""
        done = 0
        while (job := self._claim()) is not None:
            yield job[0], run_case(self.setup, job[1], job[2], job[3])
            done += 1
            self.own += 1
            while (got := self._received(wait=False)) is not None:
                done += 1
                yield got
        while done < len(self.jobs):
            done += 1
            yield self._received(wait=True)


class _Slots:
    """A ring of ``count`` buffers for the records x (T, n) and u (T,) of a case, in memory that
    the forked workers share with the parent (an anonymous shared mmap made before the fork).

    A worker copies a finished case's records into a free slot (:meth:`put`, waiting while all
    are taken) and sends the slot's number; the parent copies them out and frees the slot
    (:meth:`take`). Pickled through the result queue instead, the 3.2 MB of a 10 s case cost
    the worker ~2.5 ms and the parent ~4 ms (pickle, pipe and the unpickled bytes' fresh pages);
    ``count`` bounds the memory of a streamed matrix of any size (2 slots a forked worker:
    6.4 MB each at 10 s, 10 kHz, 3 DOFs).
    """

    def __init__(self, ctx, count: int, T: int, n: int):
        self._buf = mmap.mmap(-1, max(count, 1) * T * (n + 1) * 8)   # MAP_SHARED | MAP_ANONYMOUS
        data = np.frombuffer(self._buf, dtype=float)
        self.x = data[: count * T * n].reshape(count, T, n)
        self.u = data[count * T * n:].reshape(count, T)
        self.free = ctx.Queue()
        for k in range(count):
            self.free.put(k)

    def put(self, result: dict, parent: int):
        """Move ``result``'s x and u into a free slot (the worker's side); returns the slot,
        or None when the parent process ``parent`` has gone (this worker then stops)."""
        while True:
            try:
                slot = self.free.get(timeout=1.0)
                break
            except queue.Empty:
                if os.getppid() != parent:
                    return None
        x, u = result.pop("x"), result.pop("u")
        last = x.shape[0]                      # shorter when the loop diverged
        self.x[slot, :last] = x
        self.u[slot, :last] = u
        result["_records"] = last
        return slot

    def take(self, result: dict, slot: int) -> None:
        """Put the records of ``slot`` back into ``result`` (copies) and free the slot."""
        last = result.pop("_records")
        result["x"] = self.x[slot, :last].copy()
        result["u"] = self.u[slot, :last].copy()
        self.free.put(slot)

    def close(self) -> None:
        self.free.close()
        del self.x, self.u
        self._buf.close()


def _by_cost(jobs: list) -> list:
    """The jobs, the likely most expensive first: the least damped assignments ring longest,
    with the most gap events, each a slow step of the kernel (a heuristic: the order of the
    work changes no result)."""
    return sorted(jobs, key=lambda job: job[2])


def run_matrix(setup: SimSetup, cases: Sequence[tuple[float, float]], workers: int = 1,
               on_done: Callable[[int, int], None] | None = None,
               controllers: Sequence[control.Controller] | None = None,
               on_case: Callable[[int, dict], object] | None = None) -> list:
    """Every (f_n, ζ) case, in parallel on ``workers`` processes (this one and ``workers`` − 1
    forked ones: the compiled kernels and the plant are inherited), results in the order of ``cases``.

    ``on_done(done, total)`` reports progress; ``controllers`` (from :func:`design_cases`) saves
    designing them again. ``on_case(index, result)``, called in this process as each case
    finishes (in the order they finish, ``index`` its position in ``cases``), may take the
    result away (e.g. write it to a file): what it returns is kept in its place in the
    returned list (the result itself, a summary, or None to keep nothing).
    """
    prepare(setup)
    check_cases(setup, cases)
    if controllers is None:
        controllers = design_cases(setup, cases)  # an unreachable assignment fails here, before any hit
    results: list = [None] * len(cases)
    jobs = [(i, fn, zeta, ctl) for i, ((fn, zeta), ctl) in enumerate(zip(cases, controllers))]
    workers = max(1, min(int(workers), len(cases)))
    if workers == 1 or "fork" not in mp.get_all_start_methods():
        with _one_blas_thread():
            for done, job in enumerate(jobs, 1):
                res = run_case(setup, job[1], job[2], job[3])
                results[job[0]] = on_case(job[0], res) if on_case else res
                if on_done:
                    on_done(done, len(jobs))
        return results
    if threads := forking.fork_hazard():
        warnings.warn(forking.hazard_warning("simulate", threads, "the cases run in this process, one at a time"),
                      RecepflWarning, stacklevel=2)
        return run_matrix(setup, cases, 1, on_done, controllers, on_case)
    with _one_blas_thread():
        warm_up(setup, *cases[0])  # compiled once, here, before the fork
        with _ForkedWorkers(setup, _by_cost(jobs), workers) as pool:
            for done, (i, res) in enumerate(pool.run(), 1):
                results[i] = on_case(i, res) if on_case else res
                if on_done:
                    on_done(done, len(jobs))
    return results


def check_cases(setup: SimSetup, cases: Sequence[tuple[float, float]]) -> None:
    """Bad input fails before any work starts: f_n, ζ of every case, the rate against Nyquist."""
    for fn, zeta in cases:
        control.pole_assignment_gains(fn, zeta)
    if cases:
        control.check_rate(setup.loop, rig_modes_hz(setup.rig), max(fn for fn, _ in cases))


def design_cases(setup: SimSetup, cases: Sequence[tuple[float, float]]) -> list[control.Controller]:
    """The controller of every case (``setup.design``), before any simulation: an assignment the
    design cannot reach raises :class:`recepfl.compensated.UnreachableError` naming it; the cases it
    cannot stabilise are the ones whose ``stable_predicted`` is False (:func:`unstable_cases`).

    BLAS is held to one thread: the designs are small matrices (a 7 × 7 ``expm`` each), which
    a multi-threaded BLAS on a loaded machine made 5–10× slower (0.45 s → 0.05 s for 39 cases,
    before any worker starts)."""
    with _one_blas_thread():
        return [setup.controller(fn, zeta) for fn, zeta in cases]


def unstable_cases(controllers: Sequence[control.Controller]) -> list[tuple[float, float]]:
    """(f_n, ζ) of the designs predicted unstable on the controller's own model (gaps open)."""
    return [(float(c.fn[0]), float(c.zeta[0])) for c in controllers if c.stable_predicted is False]


