"""The datasets and attributes of sim.h5 (DESIGN.md contract) from the results of a matrix."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .config import SimSetup


#: summary columns of sim.h5 (contract first, then the agreed extras, then this module's own)
SUMMARY_COLUMNS = ("fn_assigned", "zeta_assigned", "fn_identified", "zeta_identified", "saturated", "max_abs_u",
                   "fn_predicted", "zeta_predicted", "zeta_logdec", "diverged",
                   "fn_onemode", "zeta_onemode", "stable_predicted", "max_demand",
                   "design_stable", "design_margin", "gap_closed", "identification_agrees",
                   "fn_below_gap", "zeta_below_gap", "below_gap_closed")
BOOL_COLUMNS = ("saturated", "diverged", "stable_predicted", "design_stable", "gap_closed",
                "identification_agrees", "below_gap_closed")
CASE_DATASETS = ("t", "x", "u", "f_ext", "freq", "H11", "H13", "coherence11", "Kx", "Kv")


def summary_table(results: Sequence[dict]) -> dict[str, np.ndarray]:
    """The summary columns (C,) of a list of :func:`run_case` results."""
    table = {}
    for name in SUMMARY_COLUMNS:
        values = [r[name] for r in results]
        dtype = bool if name in BOOL_COLUMNS else float
        table[name] = np.asarray(values, dtype=dtype)
    return table


def loop_attrs(setup: SimSetup) -> dict:
    """Group attributes of /sim: how the loop was built."""
    loop = setup.loop
    return {"rate": loop.rate, "continuous": loop.continuous, "actuator": loop.actuator,
            "filter": loop.filter if loop.filter == "none" else f"{loop.filter}{loop.filter_order}@{loop.filter_cutoff:g}Hz",
            "filter_order": loop.filter_order, "filter_cutoff": loop.filter_cutoff,
            "filter_place": loop.filter_place, "delay_samples": loop.delay_samples,
            "force_limit": loop.force_limit if loop.force_limit is not None else 0.0,
            "actuated_dofs": (setup.actuated + 1).tolist(), "hammer_dof": setup.hammer.dof + 1,
            "peak_forces": list(setup.hammer.peak_forces), "pulse_duration": setup.hammer.duration,
            "record": setup.hammer.record, "noise_rms": setup.sensors.noise_rms,
            "design": setup.design, "below_gap_scale": setup.below_gap,
            "plant_model": "modal model" if setup.model is not None else "dynamic stiffness"}


#: per-case datasets that are the same in every case of a matrix (stored once, hard-linked)
SHARED_AXES = ("t", "f_ext", "freq")


def sim_datasets(results: Sequence[dict], open_loop: dict | None = None) -> tuple[dict, dict]:
    """(datasets, group_attrs) of sim.h5 for ``store.write(path, "sim", …)`` (DESIGN.md contract).

    ``t``, ``f_ext`` and ``freq`` are the same in every case that ran its whole record (and in
    the open loop): they are given as one array object, which :func:`recepfl.store.write`
    stores once and hard-links under every case's name (a diverged case keeps its own,
    shorter, copies). Every case still reads ``/sim/cases/<k>/t`` etc. as before.
    """
    data = {f"sim/summary/{k}": v for k, v in summary_table(results).items()}
    attrs: dict[str, dict] = {}
    runs = [*results, *([open_loop] if open_loop is not None else [])]
    shared = {name: max((np.asarray(r[name]) for r in runs), key=np.size) for name in SHARED_AXES} if runs else {}

    def once(name, value):
        value = np.asarray(value)
        first = shared.get(name)
        if first is not None and first.shape == value.shape and np.array_equal(first, value):
            return first
        return value

    for k, r in enumerate(results):
        for name in CASE_DATASETS:
            data[f"sim/cases/{k}/{name}"] = once(name, r[name])
        for name in ("poles_predicted", "poles_model"):
            if name in r:
                data[f"sim/cases/{k}/{name}"] = np.asarray(r[name], complex)
        attrs[f"sim/cases/{k}"] = {"fn_assigned": float(r["fn_assigned"]), "zeta_assigned": float(r["zeta_assigned"])}
    if not results:
        attrs["sim/cases"] = {}
    if open_loop is not None:
        for name in ("t", "x", "f_ext", "freq", "H11", "H13", "coherence11"):
            data[f"sim/open_loop/{name}"] = once(name, open_loop[name])
    return data, attrs
