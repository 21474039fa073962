"""Plant kernel against solve_ivp: a 10 s run at 10 kHz with gap events under sampled feedback.

The loop: a hammer hit at DOF 1 (half-sine, 30 N, 2 ms) that closes the gaps at DOF 3, and a
stand-in for the controller, u = −k x1 − c ẋ1 evaluated at the sample instants and held over
the step (zero-order hold, as the 10 kHz controller drives the plant). The kernel
(``plant_step`` inside a numba loop) runs the full 10 s (100 000 steps). The baseline is
``solve_ivp`` (DOP853, rtol 1e-12, event detection, the independent reference of
``simulate_solve_ivp``) restarted at every sample; it is timed on the first 0.2 s and scaled to
10 s (said so in the table). The accuracy of the two is compared on that stretch.
"""

from __future__ import annotations

import os
import time

import numba
import numpy as np

from recepfl import simulation as sim
from recepfl.rig import load_rig

try:
    from benchmarks.timing import best_of
except ImportError:  # run as a file by benchmarks/run.py
    from timing import best_of

import sys
from pathlib import Path

RIG = Path(__file__).resolve().parents[1] / "pipelines" / "gap_rig.toml"
sys.path.insert(0, str(RIG.parents[1] / "tests"))
import reference_ivp  # noqa: E402
DT = 1e-4
T_END = 10.0
T_REF = 0.2
GAIN_X, GAIN_V = 2000.0, 2.0         # N/m, N s/m: the stand-in feedback at DOF 1


def hammer_force(steps, n, peak=30.0, duration=2e-3):
    t = np.arange(steps) * DT
    F = np.zeros((steps, n))
    on = t < duration
    F[on, 0] = peak * np.sin(np.pi * t[on] / duration)
    return F


@numba.njit(cache=True)
def zoh_loop(plant, y0, F_ext, gain_x, gain_v):
    """Sampled feedback u = −k x1 − c ẋ1 held over each step; (T+1, N) states, events count."""
    steps = F_ext.shape[0]
    n = plant.n
    Y = np.empty((steps + 1, y0.shape[0]))
    y = y0.copy()
    f = np.zeros(n)
    r = sim.region_of_compiled(plant, y, F_ext[0])
    Y[0] = y
    switches = 0
    for k in range(steps):
        for i in range(n):
            f[i] = F_ext[k, i]
        f[0] += -gain_x * y[0] - gain_v * y[n]
        r_new = sim.plant_step(plant, y, r, f, plant.dt)
        switches += r_new != r
        r = r_new
        Y[k + 1] = y
    return Y, switches


@numba.njit(cache=True)
def zoh_loop_fast(plant, y0, F_ext, gain_x, gain_v, forced, ytok, ftok):
    """:func:`zoh_loop` the way recepfl's compiled loops step the plant (docs/simulation.md): the
    arrays unpacked before the loop, the event-free ``fixed_step`` on them, ``plant_step_called``
    on the steps it flags. The same states bit for bit."""
    steps = F_ext.shape[0]
    N, n = len(ytok), len(ftok)
    Y = np.empty((steps + 1, y0.shape[0]))
    y = y0.copy()
    f = np.zeros(n)
    r = sim.region_of_compiled(plant, y, F_ext[0])
    Y[0] = y
    aff, nonlinear, fast, out = sim.stepper_arrays(plant, plant.dt)
    for k in range(steps):
        for i in range(n):
            f[i] = F_ext[k, i]
        f[0] += -gain_x * y[0] - gain_v * y[n]
        if not (fast and sim.fixed_step(aff, nonlinear, r, y, f, out, N, n, forced)):
            r = sim.plant_step_called(plant, y, r, f, plant.dt)
        for i in range(N):
            Y[k + 1, i] = y[i]
    return Y


@numba.njit(cache=True)
def open_steps(plant, y0, steps):
    """Steps without events (gaps open), for the cost of a bare step."""
    y = y0.copy()
    f = np.zeros(plant.n)
    r = 0
    for k in range(steps):
        r = sim.plant_step(plant, y, r, f, plant.dt)
    return y


def cpu_time(func, repeat=7):
    """Smallest CPU time of ``func`` (process time: less disturbed by other jobs on the machine)."""
    best = float("inf")
    for _ in range(repeat):
        start = time.process_time()
        func()
        best = min(best, time.process_time() - start)
    return best


def reference_loop(rig, F_ext, steps):
    """solve_ivp restarted at every sample with the held feedback force."""
    ref = reference_ivp._Reference(rig, rtol=1e-12, atol=1e-15, method="DOP853")
    n = rig.n
    y = np.zeros(2 * n)
    Y = np.empty((steps + 1, 2 * n))
    Y[0] = y
    mode = ref.initial_mode(y, F_ext[0])
    for k in range(steps):
        f = F_ext[k].copy()
        f[0] += -GAIN_X * y[0] - GAIN_V * y[n]
        t0, t1 = k * DT, (k + 1) * DT
        _, y, mode = ref.run(t0, t1, y, mode, f, np.array([t1]))
        Y[k + 1] = y
    return Y


def main() -> str:
    rig = load_rig(RIG)
    n = rig.n
    plant = sim.build_plant(rig, DT)
    steps = int(round(T_END / DT))
    steps_ref = int(round(T_REF / DT))
    F_ext = hammer_force(steps, n)
    y0 = np.zeros(2 * n)
    zoh_loop(plant, y0, F_ext[:10], GAIN_X, GAIN_V)          # compile (or load the cache)
    args_fast = (plant, y0, F_ext, GAIN_X, GAIN_V, sim.forced_dofs(0), *sim.size_tokens(n))
    zoh_loop_fast(plant, y0, F_ext[:10], *args_fast[3:])
    quiet = np.zeros(2 * n)
    quiet[0] = 1e-7
    open_steps(plant, quiet, 10)

    t_kernel = best_of(lambda: zoh_loop(plant, y0, F_ext, GAIN_X, GAIN_V), repeat=5)
    Y, switches = zoh_loop(plant, y0, F_ext, GAIN_X, GAIN_V)
    t_bare = best_of(lambda: open_steps(plant, quiet, steps), repeat=5)
    cpu_kernel = cpu_time(lambda: zoh_loop(plant, y0, F_ext, GAIN_X, GAIN_V))
    cpu_bare = cpu_time(lambda: open_steps(plant, quiet, steps))
    t_fast = best_of(lambda: zoh_loop_fast(*args_fast), repeat=5)
    cpu_fast = cpu_time(lambda: zoh_loop_fast(*args_fast))
    same = bool(np.array_equal(zoh_loop_fast(*args_fast), Y))
    load_avg = os.getloadavg()[0]

    start = time.perf_counter()
    Y_ref = reference_loop(rig, F_ext, steps_ref)
    t_ref_short = time.perf_counter() - start
    t_ref = t_ref_short * steps / steps_ref
    switches_ref_window = int(np.count_nonzero(np.diff(
        [sim.region_of(plant, y) for y in Y[:steps_ref + 1]])))
    amplitude = np.abs(Y_ref).max(axis=0)
    err = float((np.abs(Y[:steps_ref + 1] - Y_ref).max(axis=0) / amplitude).max())
    x3_max = float(np.abs(Y[:, 2]).max())
    ratio = t_ref / t_kernel
    ratio_fast = t_ref / t_fast

    lines = [
        "## Plant kernel vs solve_ivp (sampled feedback, gap events)",
        "",
        f"10 s at dt = {DT:g} s ({steps} steps), hammer hit at DOF 1 closing the gaps "
        f"(max |x3| = {x3_max / rig.nonlinearity.gap_right:.1f} g, {switches} region switches), "
        f"stand-in feedback u = −{GAIN_X:g} x1 − {GAIN_V:g} ẋ1 held per sample.",
        "",
        "| | wall time | per step | CPU time per step |",
        "| --- | --- | --- | --- |",
        f"| recepfl `plant_step` in a numba loop, 10 s | {t_kernel * 1e3:.1f} ms | {t_kernel / steps * 1e9:.0f} ns "
        f"| {cpu_kernel / steps * 1e9:.0f} ns |",
        f"| recepfl `plant_step`, gaps open (no events) | {t_bare * 1e3:.1f} ms | {t_bare / steps * 1e9:.0f} ns "
        f"| {cpu_bare / steps * 1e9:.0f} ns |",
        f"| recepfl `fixed_step` + `plant_step_called` on flagged steps (the closed-loop kernels' idiom), 10 s "
        f"| {t_fast * 1e3:.1f} ms | {t_fast / steps * 1e9:.0f} ns | **{cpu_fast / steps * 1e9:.0f} ns** |",
        f"| solve_ivp restarted every sample, first {T_REF:g} s timed ({t_ref_short:.2f} s), scaled to 10 s "
        f"| {t_ref:.0f} s | {t_ref / steps * 1e6:.0f} µs | |",
        "",
        f"**Ratio: the kernel is {ratio_fast:,.0f}× faster than solve_ivp** as the compiled loops step it "
        f"({ratio:,.0f}× through `plant_step` per step; aim ≥ 1000×).",
        "",
        f"Accuracy on the timed {T_REF:g} s ({switches_ref_window} region switches): max |kernel − solve_ivp| "
        f"= {err:.1e} of the response amplitude per state (solve_ivp at rtol 1e-12, atol 1e-15; the "
        "kernel is exact up to rounding, so this is the reference's own error).",
        f"The `fixed_step` loop gives the `plant_step` loop's states bit for bit: {same}. "
        f"Load average {load_avg:.1f} on {os.cpu_count()} cores (the machine is shared).",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
