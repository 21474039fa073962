"""recepfl simulate: the compiled closed loop against in-process baselines.

1. One 10 s closed-loop hit at 10 kHz (compiled kernel, numba) against the same loop stepped
   in Python with the plant advanced by scipy ``solve_ivp`` with event detection restarted at
   every sample (``reference_loop`` of tests/reference_ivp.py) — timed over a shorter window and
   scaled per step, their trajectories compared over it (equal accuracy) — and against the
   loop stepped in Python with numpy calling the compiled plant step.
   The yardstick of the kernel: ``benchmarks/stepper.py``, an independent numba stepper of the
   same closed loop written from docs/simulation.md (binary subdivision of the step), on the
   same case, CPU time per step, best of interleaved repeats.
2. The whole test matrix (3 × 13 cases × 5 hits, 10 s each, H1 and fits included) on the
   available cores, excluding the numba compile (``cache=True``, warmed up first): its wall
   time, and the ratio against the numpy-stepped loop's time for the same number of steps.
3. Peak memory (RSS) of a matrix of 20 and of 200 cases on one worker, written to sim.h5,
   each in a fresh process: streamed case by case (what ``recepfl simulate`` does) and, for
   200, all in memory first (``recepfl.simulate``).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "benchmarks"))

from reference_ivp import reference_loop  # noqa: E402
import stepper  # noqa: E402
from timing import best_of, load, peak_rss  # noqa: E402


def _breakdown(setup, matrix):
    """CPU seconds of the matrix's parts, run in turn in this process (process time, so that the
    other jobs on the machine count less): design, kernel (the hits), H1, identification, rest."""
    from recepfl import closedloop as cl
    from recepfl.closedloop import hits

    parts = dict.fromkeys(("design", "hits (kernel)", "H1 (FFT)", "identification (fits)"), 0.0)

    def timed(name, func):
        def wrapper(*args, **kwargs):
            start = time.process_time()
            try:
                return func(*args, **kwargs)
            finally:
                parts[name] += time.process_time() - start
        return wrapper

    originals = {name: getattr(hits, name) for name in ("simulate_hits", "h1_estimate", "identify_assigned_mode")}
    start = time.process_time()
    controllers = cl.design_cases(setup, matrix)
    parts["design"] = time.process_time() - start
    hits.simulate_hits = timed("hits (kernel)", originals["simulate_hits"])
    hits.h1_estimate = timed("H1 (FFT)", originals["h1_estimate"])
    hits.identify_assigned_mode = timed("identification (fits)", originals["identify_assigned_mode"])
    try:
        start = time.process_time()
        cl.run_matrix(setup, matrix, workers=1, controllers=controllers)
        total = time.process_time() - start + parts["design"]
    finally:
        for name, func in originals.items():
            setattr(hits, name, func)
    parts["rest (predictions, bookkeeping)"] = total - sum(parts.values())
    return parts, total


def _cpu_per_step(func, steps, repeat=5):
    best = float("inf")
    for _ in range(repeat):
        start = time.process_time()
        func()
        best = min(best, time.process_time() - start)
    return best / steps * 1e9


RSS_CODE = """
import numpy as np, tempfile, os
from recepfl import closedloop as cl, control, store
from recepfl.modal import fit_dynamic_stiffness
from recepfl.rig import load_rig
rig = load_rig({rig!r})
freq = np.linspace(0.5, 40.0, 400)
dyn = fit_dynamic_stiffness(freq, rig.receptance(freq))
cases = [(fn, z) for fn in np.linspace(13.0, 19.0, {nf}) for z in np.linspace(0.025, 0.5, 20)]
setup = cl.prepare(cl.SimSetup(rig, dyn, control.LoopConfig()))
with tempfile.TemporaryDirectory() as tmp:
    if {streamed}:   # recepfl simulate: each case stored as it finishes (closedloop.simfile.SimFileWriter)
        from recepfl.closedloop.simfile import SimFileWriter
        with store.writing(os.path.join(tmp, "sim.h5"), "sim", command="bench") as out:
            sim = SimFileWriter(out)
            cl.run_matrix(setup, cases, workers=1, on_case=sim.add_case)
            sim.finish(len(cases), {{}})
    else:            # recepfl.simulate (the API): every case in memory, then written
        results = cl.run_matrix(setup, cases, workers=1)
        data, attrs = cl.sim_datasets(results)
        store.write(os.path.join(tmp, "sim.h5"), "sim", data, group_attrs=attrs, command="bench")
"""


def main() -> str:
    from recepfl import closedloop as cl
    from recepfl import control
    from recepfl.modal import fit_dynamic_stiffness
    from recepfl.rig import load_rig

    rig = load_rig(ROOT / "pipelines" / "gap_rig.toml")
    nl = rig.nonlinearity
    freq = np.linspace(0.5, 40.0, 400)
    dyn = fit_dynamic_stiffness(freq, rig.receptance(freq))
    one_hit = cl.HammerConfig(peak_forces=(20.0,))
    setup = cl.prepare(cl.SimSetup(rig, dyn, control.LoopConfig(), hammer=one_hit))
    ctl = control.design_controller(*dyn, [0], 16.0, 0.025, rig.nonlinearity)
    cl.simulate_hits(setup, ctl)  # compile / load the cache
    steps = setup.samples
    dt = setup.loop.dt

    P, Q, Mi = stepper.tables(rig.M, rig.C, rig.K, nl.dof - 1, nl.k2, nl.eps, nl.gap_left, nl.gap_right, dt)
    f_ext = setup.forces()[0]
    x_own = np.zeros((steps, rig.n))

    def own():
        stepper.run(P, Q, Mi, rig.K, rig.C, nl.dof - 1, nl.gap_left, nl.gap_right, nl.k2, nl.eps, dt,
                    ctl.Kx[0], ctl.Kv[0], ctl.cancel_row >= 0, f_ext, setup.hammer.dof, x_own)

    own()  # compile / load the cache
    # the kernel alone, with the arguments simulate_hits gives it (its outputs written again in
    # place, as the stepper's are), beside the whole simulate_hits call
    from recepfl.closedloop import hits as hits_module
    captured = []
    real = hits_module._static_kernel
    hits_module._static_kernel = lambda *args: captured.append(args) or real(*args)
    try:
        cl.simulate_hits(setup, ctl)
    finally:
        hits_module._static_kernel = real
    ns_kernel = ns_own = ns_call = float("inf")
    load_kernel = load()
    for _ in range(3):  # interleaved
        ns_kernel = min(ns_kernel, _cpu_per_step(lambda: real(*captured[0]), steps, 3))
        ns_own = min(ns_own, _cpu_per_step(own, steps, 3))
        ns_call = min(ns_call, _cpu_per_step(lambda: cl.simulate_hits(setup, ctl), steps, 3))
    x_kernel = cl.simulate_hits(setup, ctl)["x"][0]
    agree = float(np.abs(x_kernel - x_own).max() / np.abs(x_kernel).max())

    t_hit = ns_kernel * 1e-9 * steps
    window_ivp, window_np = 300, 3000
    start = time.perf_counter()
    ref = reference_loop(setup, ctl, 20.0, window_ivp)
    t_ivp = (time.perf_counter() - start) / window_ivp * steps
    t_np = best_of(lambda: reference_loop(setup, ctl, 20.0, window_np, plant_advance="numpy"), repeat=2) \
        / window_np * steps
    err = float(np.abs(x_kernel[:window_ivp] - ref["x"]).max() / np.abs(x_kernel[:window_ivp]).max())

    matrix = cl.load_matrix(ROOT / "pipelines" / "test_matrix.toml")
    workers = cl.default_workers()

    def timed_matrix():
        """(wall s, CPU s here, CPU s in the forked workers, results, load) of the matrix on a
        freshly prepared setup (nothing of an earlier run's shared data kept)."""
        setup = cl.prepare(cl.SimSetup(rig, dyn, control.LoopConfig()))
        cpu0, load0, start = os.times(), load(), time.perf_counter()
        out = cl.run_matrix(setup, matrix, workers=workers)
        wall, cpu1 = time.perf_counter() - start, os.times()
        mine = sum(getattr(cpu1, a) - getattr(cpu0, a) for a in ("user", "system"))
        forked = sum(getattr(cpu1, a) - getattr(cpu0, a) for a in ("children_user", "children_system"))
        return wall, mine, forked, out, load0

    # the first run in this process loads the full setup's kernels from numba's cache and grows
    # the heap; the runs after it are what a second simulate call in a notebook costs
    t_first, cpu_first_self, cpu_first_children, results, load_first = timed_matrix()
    t_matrix, cpu_self, cpu_children, _, load_matrix = min((timed_matrix() for _ in range(2)), key=lambda r: r[0])
    cpu, cpu_first = cpu_self + cpu_children, cpu_first_self + cpu_first_children
    full = cl.prepare(cl.SimSetup(rig, dyn, control.LoopConfig()))
    hits = len(full.hammer.peak_forces)
    total_steps = len(matrix) * hits * full.samples
    t_matrix_np = t_np / steps * total_steps
    diverged = sum(r["diverged"] for r in results)
    load_parts = load()
    parts, serial = _breakdown(full, matrix)
    part_rows = [f"| {name} | {sec:.2f} s | {100 * sec / serial:.0f} % |" for name, sec in parts.items()]

    rss = []
    for nf, streamed in ((1, True), (10, True), (10, False)):
        load_rss = load()
        wall, mb = peak_rss(RSS_CODE.format(rig=str(ROOT / "pipelines" / "gap_rig.toml"), nf=nf, streamed=streamed),
                            cwd=ROOT)
        how = "streamed to sim.h5 (`recepfl simulate`)" if streamed else "in memory, then sim.h5 (`recepfl.simulate`)"
        rss.append(f"| {20 * nf} cases, 1 worker, {how} | {wall:.1f} s | **{mb:.0f} MB** | {load_rss:.1f} |")

    lines = [
        "## simulate: compiled closed loop (numba) vs an independent stepper and Python-stepped loops",
        "",
        "One 10 s hit at 10 kHz (20 N, gaps closing), sampled loop with ideal actuator, f_n = 16 Hz, ζ = 2.5 %.",
        "CPU time per step, best of interleaved repeats (the machine is shared: the load average is beside "
        "each figure).",
        "",
        "| run | per step | ratio recepfl / baseline | load |",
        "| --- | --- | --- | --- |",
        f"| recepfl compiled kernel (`closedloop.compiled._static_kernel`, one hit) | **{ns_kernel:.0f} ns** | 1 | "
        f"{load_kernel:.1f} |",
        f"| the same through `closedloop.simulate_hits` (+ its set-up and checks in Python) | {ns_call:.0f} ns | "
        f"{ns_kernel / ns_call:.2f} | {load_kernel:.1f} |",
        f"| independent numba stepper (`benchmarks/stepper.py`) | {ns_own:.0f} ns | **{ns_kernel / ns_own:.2f}** "
        f"(aim ≤ 1.5; kernel aim ≤ 50 ns) | {load_kernel:.1f} |",
        f"| loop in Python, plant by solve_ivp per sample (DOP853, rtol 1e-12) | {t_ivp / steps * 1e9:.3g} ns | "
        f"{t_hit / t_ivp:.2e} | {load_kernel:.1f} |",
        f"| loop in Python with numpy, compiled plant step | {t_np / steps * 1e9:.3g} ns | {t_hit / t_np:.3f} | "
        f"{load_kernel:.1f} |",
        "",
        f"Kernel against the independent stepper: max |Δx| / max |x| = {agree:.1e} over the 10 s; against "
        f"solve_ivp {err:.1e} over the first {window_ivp} samples.",
        "",
        f"Whole test matrix: {len(matrix)} cases × {hits} hits × {full.hammer.record:g} s "
        f"({total_steps:.2e} steps) with H1 and fits, {workers} worker(s) on {os.cpu_count()} cores: "
        f"**{t_matrix:.2f} s** wall, {cpu:.2f} s CPU, the better of two runs after a first one in this process "
        f"(aim ≤ 1 s wall at low load; numba compile excluded, "
        f"kernels compiled before the fork; the calling process is one of the workers: {cpu_self:.2f} s CPU there, "
        f"{cpu_children:.2f} s in the forked one(s); load average {load_matrix:.1f}). The first run in this process, "
        f"which also loads the full setup's kernels from numba's cache: **{t_first:.2f} s** wall, {cpu_first:.2f} s "
        f"CPU ({cpu_first_self:.2f} + {cpu_first_children:.2f} s; load {load_first:.1f}); "
        "the numpy-stepped loop would take "
        f"{t_matrix_np:.0f} s (ratio {t_matrix / t_matrix_np:.4f}). Diverged cases: {diverged}.",
        "",
        f"What the matrix is made of: its parts run in turn in one process, CPU time (load {load_parts:.1f}; "
        f"{serial:.2f} s in all; the 2-worker run adds the fork and the forked worker's results handed back: "
        "its records through shared memory, the rest pickled):",
        "",
        "| part | CPU | share |",
        "| --- | --- | --- |",
        *part_rows,
        "",
        "Peak memory of `run_matrix` + sim.h5 in a fresh process (aim: 200 cases on 1 worker ≤ 1.2 GB):",
        "",
        "| run | wall | peak RSS | load |",
        "| --- | --- | --- | --- |",
        *rss,
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
