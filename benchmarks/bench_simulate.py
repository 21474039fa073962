"""recepfl simulate: the compiled closed loop against in-process baselines.

1. One 10 s closed-loop hit at 10 kHz (compiled kernel, numba) against the same loop stepped
   in Python with the plant advanced by scipy ``solve_ivp`` with event detection restarted at
   every sample (``reference_loop`` of tests/reference_ivp.py) — timed over a shorter window and
   scaled per step, their trajectories compared over it (equal accuracy) — and against the
   loop stepped in Python with numpy calling the compiled plant step.
2. The whole test matrix (3 × 13 cases × 5 hits, 10 s each, H1 and fits included) on the
   available cores, excluding the numba compile (``cache=True``, warmed up first): its wall
   time, and the ratio against the numpy-stepped loop's time for the same number of steps.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from reference_ivp import reference_loop  # noqa: E402
from timing import best_of  # noqa: E402


def main() -> str:
    from recepfl import closedloop as cl
    from recepfl import control
    from recepfl.modal import fit_dynamic_stiffness
    from recepfl.rig import load_rig

    rig = load_rig(ROOT / "pipelines" / "gap_rig.toml")
    freq = np.linspace(0.5, 40.0, 400)
    dyn = fit_dynamic_stiffness(freq, rig.receptance(freq))
    one_hit = cl.HammerConfig(peak_forces=(20.0,))
    setup = cl.prepare(cl.SimSetup(rig, dyn, control.LoopConfig(), hammer=one_hit))
    ctl = control.design_controller(*dyn, [0], 16.0, 0.025, rig.nonlinearity)
    cl.simulate_hits(setup, ctl)  # compile / load the cache

    steps = setup.samples
    t_hit = best_of(lambda: cl.simulate_hits(setup, ctl), repeat=3)
    window_ivp, window_np = 300, 3000
    start = time.perf_counter()
    ref = reference_loop(setup, ctl, 20.0, window_ivp)
    t_ivp = (time.perf_counter() - start) / window_ivp * steps
    t_np = best_of(lambda: reference_loop(setup, ctl, 20.0, window_np, plant_advance="numpy"), repeat=2) \
        / window_np * steps
    x = cl.simulate_hits(setup, ctl)["x"][0, :window_ivp]
    err = float(np.abs(x - ref["x"]).max() / np.abs(x).max())

    matrix = cl.load_matrix(ROOT / "pipelines" / "test_matrix.toml")
    full = cl.prepare(cl.SimSetup(rig, dyn, control.LoopConfig()))
    workers = cl.default_workers()
    cpu0 = os.times()
    start = time.perf_counter()
    results = cl.run_matrix(full, matrix, workers=workers)
    t_matrix = time.perf_counter() - start
    cpu1 = os.times()
    cpu = sum(getattr(cpu1, a) - getattr(cpu0, a) for a in ("user", "system", "children_user", "children_system"))
    load = os.getloadavg()[0]
    hits = len(full.hammer.peak_forces)
    total_steps = len(matrix) * hits * full.samples
    t_matrix_np = t_np / steps * total_steps
    per_step = t_hit / steps * 1e9
    diverged = sum(r["diverged"] for r in results)

    lines = [
        "## simulate: compiled closed loop (numba) vs Python-stepped loops",
        "",
        "One 10 s hit at 10 kHz (20 N, gaps closing), sampled loop with ideal actuator, f_n = 16 Hz, ζ = 2.5 %.",
        f"solve_ivp restarted at every sample timed over {window_ivp} samples, numpy-stepped over {window_np}, "
        "both scaled to the 10 s record.",
        "",
        "| run | time (10 s record) | ratio recepfl / baseline |",
        "| --- | --- | --- |",
        f"| recepfl compiled kernel | {t_hit * 1e3:.0f} ms ({per_step:.0f} ns/step) | 1 |",
        f"| loop in Python, plant by solve_ivp per sample (DOP853, rtol 1e-12) | {t_ivp:.1f} s | "
        f"{t_hit / t_ivp:.2e} ({t_ivp / t_hit:.0f}× faster) |",
        f"| loop in Python with numpy, compiled plant step | {t_np:.2f} s | {t_hit / t_np:.3f} ({t_np / t_hit:.0f}× faster) |",
        "",
        f"Equal accuracy: max |x − x_solve_ivp| / max |x| = {err:.1e} over the compared window.",
        "",
        f"Whole test matrix: {len(matrix)} cases × {hits} hits × {full.hammer.record:g} s "
        f"({total_steps:.2e} steps) with H1 and fits, {workers} worker(s) on {os.cpu_count()} cores: "
        f"**{t_matrix:.1f} s** wall, {cpu:.1f} s CPU (aim < 5 s wall; numba compile excluded; load average "
        f"{load:.1f} from other jobs on the machine); the numpy-stepped loop would take "
        f"{t_matrix_np:.0f} s (ratio {t_matrix / t_matrix_np:.4f}). Diverged cases: {diverged}.",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
