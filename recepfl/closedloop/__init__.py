"""Closed-loop virtual hammer tests of the gap rig (paper section 6, DESIGN.md points 8–9).

The non-smooth rig is advanced exactly between events by :mod:`recepfl.simulation`
(``plant_step``); this module closes the loop around it at the controller rate, compiled with
numba (a numpy call per step costs ~10 µs, a compiled step well under a µs):

    sample x_k ─▶ pre (differentiation, filter) ─▶ law [Kx Kv] (+ f_nl cancellation)
               ─▶ post (command filter, delay) ─▶ saturator ─▶ actuator (ideal | PD + shaker)
               ─▶ mean force over the sample, held constant ─▶ plant_step over dt

The linear blocks are those of :func:`recepfl.control.loop_blocks`, so that the prediction of
:func:`recepfl.control.predict` and the simulation describe the same loop. ``continuous`` folds
u = Gx q + Gv q̇ into the plant instead (no sampling), t, x, u still stored at the controller
rate.

A virtual test (:func:`run_case`) is five hits at DOF 1 of different strengths (half-sine
pulses from the rig file's [hammer] table, strong enough to close the gaps), 10 s records, an
H1 estimate of the closed-loop receptances H11 and H13 (:func:`h1_estimate`), a fit of H11 that
allows for the internal modes that leak into it (:func:`identify_assigned_mode`) and a
logarithmic decrement of z1 (:func:`log_decrement_damping`). Divergence (a state beyond
:data:`DIVERGENCE_BOUND` or a response that grows) is detected in the kernel: the run stops,
the case is flagged, no NaN trace is stored.

The package, one module per responsibility (every name below is importable from
``recepfl.closedloop`` as before the split):

==========  ===================================================================================
config      [hammer], [sensors], the half-sine hits, :class:`SimSetup`, the test matrix and rig
compiled    the numba kernels of the loop (sampled generic and flat, continuous)
identify    H1, the common-pole rational fit, the assigned mode, the logarithmic decrement
hits        one case: the hits through the kernels and their analysis (:func:`run_case`)
matrix      every case of a matrix, in turn or on forked workers (:func:`run_matrix`)
simfile     the datasets and attributes of sim.h5
==========  ===================================================================================
"""

from .compiled import kernels
from .config import (
    DIVERGENCE_BOUND,
    HammerConfig,
    SensorConfig,
    SimSetup,
    half_sine_force,
    hammer_from_table,
    load_matrix,
    rig_modes_hz,
    sensors_from_table,
    setup_from_rig,
)
from .identify import (
    AGREEMENT,
    fit_common_poles,
    fit_order,
    h1_estimate,
    identification_agrees,
    identify_assigned_mode,
    log_decrement_damping,
)
from .hits import prepare, run_case, run_open_loop, simulate_hits
from ..limits import available_cores as default_workers
from .matrix import check_cases, design_cases, run_matrix, unstable_cases
from .simfile import BOOL_COLUMNS, CASE_DATASETS, SUMMARY_COLUMNS, loop_attrs, sim_datasets, summary_table

__all__ = [
    "AGREEMENT", "BOOL_COLUMNS", "check_cases", "design_cases", "fit_order", "identification_agrees",
    "unstable_cases", "CASE_DATASETS", "DIVERGENCE_BOUND", "SUMMARY_COLUMNS", "HammerConfig", "SensorConfig", "SimSetup",
    "default_workers", "fit_common_poles", "h1_estimate", "half_sine_force", "hammer_from_table",
    "identify_assigned_mode", "kernels", "load_matrix", "log_decrement_damping", "loop_attrs", "prepare",
    "rig_modes_hz", "run_case", "run_matrix", "run_open_loop", "sensors_from_table", "setup_from_rig",
    "sim_datasets", "simulate_hits", "summary_table",
]
