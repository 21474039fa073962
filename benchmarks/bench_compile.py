"""The numba cold compile of a fresh clone: ``python -m recepfl.closedloop.warmup`` (every kernel
``make report`` runs compiled: the plant's step, the three closed-loop kernels, the stepped
sine's period) with an empty cache against the same command with the cache it just wrote.

Each run is a fresh process with its own ``NUMBA_CACHE_DIR`` (a temporary folder: the
repository's cache is left alone); CPU time of the child (user + system), best of the repeats,
interleaved. The compile CPU is cold − warm. The table below it is the compile CPU of each
compiled function, exclusive of the functions it compiles in turn (numba's compile events),
from one more cold run.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from timing import load  # noqa: E402

RIG = str(ROOT / "pipelines" / "gap_rig.toml")

# one cold warm-up with numba's compile events recorded: exclusive CPU per compiled function
PROFILE = r"""
import json, sys, time
from numba.core import event
stack, excl = [], {}
class Listener(event.Listener):
    def on_start(self, e):
        stack.append([e.data["dispatcher"].py_func.__qualname__, time.process_time(), 0.0])
    def on_end(self, e):
        name, t0, inner = stack.pop()
        took = time.process_time() - t0
        excl[name] = excl.get(name, 0.0) + took - inner
        if stack:
            stack[-1][2] += took
event.register("numba:compile", Listener())
from recepfl.closedloop.warmup import warm
from recepfl.rig import load_rig
warm(load_rig(sys.argv[1]))
print(json.dumps(excl))
"""


def _child_cpu(args, cache: str) -> tuple[float, str]:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = subprocess.run(args, env=env, cwd=ROOT, check=True, capture_output=True, text=True).stdout
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), out


def main() -> str:
    warmup = [sys.executable, "-m", "recepfl.closedloop.warmup", RIG]
    cold = warm = float("inf")
    load_start = load()
    for _ in range(3):
        with tempfile.TemporaryDirectory() as cache:
            cold = min(cold, _child_cpu(warmup, cache)[0])
            warm = min(warm, _child_cpu(warmup, cache)[0])
    with tempfile.TemporaryDirectory() as cache:
        excl = json.loads(_child_cpu([sys.executable, "-c", PROFILE, RIG], cache)[1].splitlines()[-1])
    ours = {k: v for k, v in excl.items() if "<locals>" not in k}
    rows = sorted(ours.items(), key=lambda item: -item[1])
    helpers = sum(v for k, v in excl.items() if "<locals>" in k)
    lines = [
        "## numba cold compile (fresh clone)",
        "",
        f"`python -m recepfl.closedloop.warmup pipelines/gap_rig.toml` in a fresh process, CPU time, best of 3 "
        f"(load average {load_start:.1f} → {load():.1f}):",
        "",
        "| run | CPU | ratio |",
        "| --- | --- | --- |",
        f"| empty cache (a fresh clone: everything `make report` runs compiled) | {cold:.1f} s | **{cold / warm:.1f}** |",
        f"| the cache it wrote (baseline: imports, the short runs, loading) | {warm:.1f} s | 1 |",
        "",
        f"Compile CPU (cold − warm): **{cold - warm:.1f} s**. Per compiled function, exclusive of the "
        "functions it compiles in turn (numba's compile events, one more cold run):",
        "",
        "| function | compile CPU |",
        "| --- | --- |",
    ]
    lines += [f"| `{name}` | {took:.2f} s |" for name, took in rows]
    lines.append(f"| numba's own helpers (np.zeros, max, …) | {helpers:.2f} s |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(main())
