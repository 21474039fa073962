"""Timing helper shared by the benchmarks: best of several repeats, interleaved."""

from __future__ import annotations

import time


def best_of(func, repeat: int = 5, number: int = 1) -> float:
    """Smallest wall time of ``number`` calls of ``func`` over ``repeat`` repeats, in seconds per call."""
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        for _ in range(number):
            func()
        best = min(best, (time.perf_counter() - start) / number)
    return best


def ratio(candidate, baseline, repeat: int = 5, number: int = 1) -> tuple[float, float, float]:
    """(t_candidate, t_baseline, t_candidate / t_baseline), the two interleaved repeat by repeat."""
    tc = tb = float("inf")
    for _ in range(repeat):
        tc = min(tc, best_of(candidate, 1, number))
        tb = min(tb, best_of(baseline, 1, number))
    return tc, tb, tc / tb


def cpu_ratio(candidate, baseline, repeat: int = 5) -> tuple[float, float, float]:
    """As :func:`ratio` in CPU time of this process (``time.process_time``, every thread): what a
    loaded machine inflates least (the wall time waits for the other users' processes)."""
    tc = tb = float("inf")
    for _ in range(repeat):
        for func, best in ((candidate, "c"), (baseline, "b")):
            start = time.process_time()
            func()
            took = time.process_time() - start
            if best == "c":
                tc = min(tc, took)
            else:
                tb = min(tb, took)
    return tc, tb, tc / tb


def load() -> float:
    """The 1-minute load average (the machine is shared: every figure is reported beside it)."""
    import os

    return os.getloadavg()[0]


def peak_rss(code: str, cwd=None) -> tuple[float, float]:
    """(wall s, peak RSS MB) of ``code`` run by a fresh Python (this venv) in a subprocess.

    The child reports its own peak (``VmHWM``, Linux) after running ``code``, so each figure is
    the peak of that run alone (imports included).
    """
    import subprocess
    import sys

    # VmHWM of /proc/self/status: the peak of this process image (ru_maxrss survives exec on Linux
    # and would report the parent's peak)
    wrapper = ("import time\nt0 = time.perf_counter()\n" + code +
               "\nhwm = [ln for ln in open('/proc/self/status') if ln.startswith('VmHWM')][0].split()[1]"
               "\nprint('RSS', time.perf_counter() - t0, hwm)\n")
    out = subprocess.run([sys.executable, "-c", wrapper], capture_output=True, text=True, cwd=cwd, check=True)
    line = [ln for ln in out.stdout.splitlines() if ln.startswith("RSS ")][-1].split()
    return float(line[1]), float(line[2]) / 1024.0
