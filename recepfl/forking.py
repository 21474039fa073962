"""Worker processes forked for one call (simulate's cases, the report's figures): forked only
when it is safe, never waited for blindly, never left behind.

Fork copies the whole memory but only the thread that forks: a lock another thread held at that
instant (an import, a write to stderr, a BLAS call of a Dask worker thread, the SHA-256 of the
inputs) stays held in the child for ever, and the child hangs when it needs it. So:

* :func:`fork_hazard` names the other threads alive in this process (a Dask client or an
  in-process cluster, a user's thread); the callers then run in this process with one warning
  line instead of forking. tqdm's monitor thread (it sleeps) does not count, nor does an idle
  worker of a ``concurrent.futures`` thread pool (Dask's offload thread, which outlives every
  client; ``store.writing``'s SHA-256 thread once its hashes are done): neither holds a lock;
  a busy pool worker is given :data:`SETTLE_SECONDS` to become idle.
* :class:`Watch` is every wait on the children: a child that died (a signal, the OOM killer),
  that ended with work outstanding, or that used no CPU for :func:`stall_seconds` while the
  parent waited for it (blocked for good) is stopped and becomes one :class:`WorkerError` line
  naming the command and what to do — never an endless wait.
* :func:`die_with_parent`, called first in a child: it is killed when the parent dies (SIGKILL,
  the OOM killer), rather than waiting for ever on a queue nobody reads.

``RECEPFL_WORKER_STALL``: the seconds without CPU a busy child may spend (default 60; a computing
child, even on a loaded machine, gets CPU many times a second).
"""

from __future__ import annotations

import linecache
import os
import signal
import sys
import threading
import time

from .errors import ConfigError, RecepflError

#: seconds given to busy thread-pool workers to become idle before forking (the SHA-256 of small inputs)
SETTLE_SECONDS = 2.0
DEFAULT_STALL = 60.0


class WorkerError(RecepflError):
    """A worker process died, hung or ended with its work undone."""


def stall_seconds() -> float:
    """``RECEPFL_WORKER_STALL`` (s, default 60): how long a busy child may go without CPU."""
    text = os.environ.get("RECEPFL_WORKER_STALL")
    if not text:
        return DEFAULT_STALL
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0 or value == float("inf"):
        raise ConfigError(f"RECEPFL_WORKER_STALL = {text!r} is not a positive number of seconds")
    return value


def _idle_pool_worker(frame) -> bool:
    """True when a thread's innermost Python frame is ``concurrent.futures``' worker loop blocked
    in its queue's ``get`` (no task running, no lock held)."""
    code = frame.f_code
    if code.co_name != "_worker" or not code.co_filename.endswith(os.path.join("concurrent", "futures", "thread.py")):
        return False
    return "work_queue.get(block=True)" in linecache.getline(code.co_filename, frame.f_lineno)


def _progress_monitor(thread: threading.Thread) -> bool:
    """True for tqdm's monitor thread (``tqdm._monitor.TMonitor``, started by any tqdm bar, e.g.
    sdypy-EMA's, and alive until the interpreter ends): it sleeps, and takes only tqdm's own lock,
    which no forked worker of ours uses."""
    return type(thread).__name__ == "TMonitor" and type(thread).__module__.startswith("tqdm")


def other_threads() -> list[str]:
    """The names of the Python threads of this process other than the calling one, idle
    thread-pool workers and tqdm's monitor left out."""
    me = threading.get_ident()
    frames = sys._current_frames()
    busy = []
    for thread in threading.enumerate():
        if thread.ident == me or thread.ident is None or _progress_monitor(thread):
            continue
        frame = frames.get(thread.ident)
        if frame is not None and _idle_pool_worker(frame):
            continue
        busy.append(thread.name)
    return busy


def fork_hazard(settle: float = SETTLE_SECONDS) -> list[str]:
    """The threads that make a fork unsafe now (empty: fork away); busy pool workers are given
    ``settle`` seconds to become idle."""
    deadline = time.monotonic() + settle
    while True:
        names = other_threads()
        if not names or time.monotonic() >= deadline:
            return names
        time.sleep(0.01)


def hazard_warning(command: str, names: list[str], instead: str) -> str:
    """The one warning line of a call that does not fork because of ``names``."""
    shown = ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
    return (f"{command}: {len(names)} other thread(s) running in this process ({shown}; a Dask client?): forked "
            f"workers could hang on a lock held by one, so {instead}; close the client (or run the command "
            "in its own process) for parallel workers")


def die_with_parent(parent: int) -> None:
    """In a forked child of ``parent`` (its pid, taken before the fork): be killed when the parent
    dies (Linux ``PR_SET_PDEATHSIG``); ends at once if it already has. Elsewhere nothing (the
    :class:`Watch` still ends the children of a live parent)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)   # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:
        os._exit(1)


def cpu_ticks(pid: int) -> int | None:
    """User + system CPU of process ``pid`` in clock ticks (Linux /proc), None when unknown."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
        return int(fields[11]) + int(fields[12])   # utime, stime (fields 14, 15 of proc(5))
    except (OSError, IndexError, ValueError):
        return None


class Watch:
    """Liveness and progress of forked children, checked by the parent while it waits for them.

    Parameters
    ----------
    procs : the ``multiprocessing.Process`` children.
    command : the command named in the messages (``simulate``, ``report``).
    advice : what the user should do (``rerun with --workers 1``).

    :meth:`check` is called between short waits (≈ 1 s): it raises :class:`WorkerError` when a
    child died with a non-zero exit code or by a signal, or when a child that has not ended has
    used no CPU for :func:`stall_seconds` of waiting; the start of every wait (:meth:`waiting`,
    called again after each result) restarts the clocks: time the parent spends on its own work,
    with a child blocked on a full pipe, is not a stall.
    """

    def __init__(self, procs, command: str, advice: str):
        self.procs, self.command, self.advice = list(procs), command, advice
        self.stall = stall_seconds()
        self._cpu: dict[int, tuple[int | None, float]] = {}

    def waiting(self) -> None:
        """The parent starts waiting (or got a result): every child's clock starts now."""
        now = time.monotonic()
        self._cpu = {p.pid: (cpu_ticks(p.pid), now) for p in self.procs if p.pid is not None}

    def check(self, what: str = "") -> None:
        """Raise :class:`WorkerError` for a dead or stalled child (``what``: the work outstanding)."""
        now = time.monotonic()
        for p in self.procs:
            code = p.exitcode
            if code not in (None, 0):
                how = f"killed by signal {-code} ({_signal_name(-code)})" if code < 0 else f"exit code {code}"
                raise WorkerError(f"{self.command}: a worker process (pid {p.pid}) died ({how}){_what(what)}; "
                                  f"{self.advice}")
            if code is not None:
                continue
            ticks = cpu_ticks(p.pid)
            last, since = self._cpu.get(p.pid, (None, now))
            if ticks is None or ticks != last:
                self._cpu[p.pid] = (ticks, now)
            elif now - since >= self.stall:
                raise WorkerError(f"{self.command}: a worker process (pid {p.pid}) has used no CPU for "
                                  f"{now - since:.0f} s{_what(what)}: it is stuck (a lock held at the fork?) and was "
                                  f"stopped; {self.advice} (RECEPFL_WORKER_STALL sets the wait, now {self.stall:g} s)")

    def all_ended(self) -> bool:
        return all(p.exitcode is not None for p in self.procs)

    def lost(self, missing: int, what: str) -> WorkerError:
        """The error of children that all ended with ``missing`` results never sent."""
        return WorkerError(f"{self.command}: the worker processes ended with {missing} {what} not returned; "
                           f"{self.advice}")


def _what(what: str) -> str:
    return f" while {what}" if what else ""


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return "unknown"


class Claims:
    """The indices 0 … ``count`` − 1, each handed out once across the processes forked after it
    is made (a counter in shared memory): :meth:`next` is the next index nobody has taken, or
    None when all are."""

    def __init__(self, ctx, count: int):
        self._next, self.count = ctx.Value("l", 0), count

    def next(self) -> int | None:
        with self._next.get_lock():
            j = self._next.value
            self._next.value += 1
        return j if j < self.count else None


def stop(procs) -> None:
    """Terminate the children still running (SIGTERM, then SIGKILL after 5 s) and reap them all."""
    for p in procs:
        if p.exitcode is None:
            p.terminate()
    for p in procs:
        p.join(5.0)
        if p.exitcode is None:
            p.kill()
            p.join()


class ForkedJobs:
    """``fn(item)`` for every item on ``workers`` forked children (the items and ``fn`` inherited by
    fork, never pickled; each child claims the next item from a shared counter, so the children
    finish together when the items come costliest first); the results come back on a queue.

    Use as a context (the children are stopped and reaped on leaving, whatever happened) and
    iterate :meth:`results` for (index, result) in the order they finish; an exception of ``fn``
    is raised there, and a dead, stuck or lost child is a :class:`WorkerError` (:class:`Watch`).
    """

    def __init__(self, fn, items, workers: int, command: str, advice: str):
        import multiprocessing as mp

        ctx = mp.get_context("fork")
        self.fn, self.items = fn, list(items)
        self.claims = Claims(ctx, len(self.items))
        self.queue = ctx.SimpleQueue()   # no feeder thread: a child's put is done when it returns
        self.parent = os.getpid()
        self.procs = [ctx.Process(target=self._serve, daemon=True) for _ in range(max(1, workers))]
        self.watch = Watch(self.procs, command, advice)

    def _serve(self) -> None:
        die_with_parent(self.parent)
        while (j := self.claims.next()) is not None:
            try:
                self.queue.put((j, self.fn(self.items[j]), None))
            except BaseException as exc:  # sent back, raised in the parent
                self.queue.put((j, None, exc))
                return

    def __enter__(self):
        for p in self.procs:
            p.start()
        return self

    def __exit__(self, *exc):
        stop(self.procs)
        self.queue.close()

    def results(self):
        """Yield (index, result) as the items finish."""
        reader = self.queue._reader
        for done in range(len(self.items)):
            self.watch.waiting()
            while not reader.poll(1.0):
                self.watch.check()
                if self.watch.all_ended() and not reader.poll(0):
                    raise self.watch.lost(len(self.items) - done, "result(s)")
            j, result, exc = self.queue.get()
            if exc is not None:
                raise exc
            yield j, result
