"""The datasets and attributes of sim.h5 (DESIGN.md contract) from the results of a matrix: all
at once (:func:`sim_datasets`) or streamed case by case as they finish (:class:`SimFileWriter`)."""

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
            "internal_dof": setup.internal_index + 1,
            "peak_forces": list(setup.hammer.peak_forces), "pulse_duration": setup.hammer.duration,
            "record": setup.hammer.record, "noise_rms": setup.sensors.noise_rms,
            "design": setup.design, "below_gap_scale": setup.below_gap,
            "plant_model": "modal model" if setup.model is not None else "dynamic stiffness"}


#: per-case datasets that are the same in every case of a matrix (stored once, hard-linked)
SHARED_AXES = ("t", "f_ext", "freq")
#: datasets of /sim/open_loop
OPEN_LOOP_DATASETS = ("t", "x", "f_ext", "freq", "H11", "H13", "coherence11")


def _case_items(k: int, result: dict):
    """(name, dataset path, value) of case ``k`` of sim.h5 (``/sim/cases/<k>/…``)."""
    for name in CASE_DATASETS:
        yield name, f"sim/cases/{k}/{name}", result[name]
    for name in ("poles_predicted", "poles_model"):
        if name in result:
            yield name, f"sim/cases/{k}/{name}", np.asarray(result[name], complex)


def _case_attrs(result: dict) -> dict:
    return {"fn_assigned": float(result["fn_assigned"]), "zeta_assigned": float(result["zeta_assigned"])}


def _open_loop_items(result: dict):
    for name in OPEN_LOOP_DATASETS:
        yield name, f"sim/open_loop/{name}", result[name]


def sim_datasets(results: Sequence[dict], open_loop: dict | None = None) -> tuple[dict, dict]:
    """(datasets, group_attrs) of sim.h5 for ``store.write(path, "sim", …)`` (DESIGN.md contract),
    all cases in memory (``recepfl.simulate``; ``recepfl simulate`` streams them instead,
    :class:`SimFileWriter`).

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
        for name, path, value in _case_items(k, r):
            data[path] = once(name, value)
        attrs[f"sim/cases/{k}"] = _case_attrs(r)
    if not results:
        attrs["sim/cases"] = {}
    if open_loop is not None:
        for name, path, value in _open_loop_items(open_loop):
            data[path] = once(name, value)
    return data, attrs


class SimFileWriter:
    """sim.h5 written case by case as the cases finish (``recepfl simulate``): each case's
    datasets go to the file at once and the case is dropped, so that the memory of a matrix of
    any size is one case and the summary rows; the summary is written last (:meth:`finish`).

    ``t``, ``f_ext`` and ``freq`` equal to those of a case stored before are hard links to it
    (stored once, as :func:`sim_datasets` does in memory): the longest of each seen so far is
    kept to compare with (a diverged case's shorter axes are its own).

    Parameters
    ----------
    out : recepfl.store.Writer
        The open file (:func:`recepfl.store.writing` of kind ``"sim"``).
    """

    def __init__(self, out):
        self._out = out
        self._rows: dict[int, dict] = {}
        self._shared: dict[str, tuple[str, np.ndarray]] = {}

    def _put(self, name: str, path: str, value) -> None:
        value = np.asarray(value)
        first = self._shared.get(name) if name in SHARED_AXES else None
        if first is not None and first[1].shape == value.shape and np.array_equal(first[1], value):
            self._out.link(path, first[0])
            return
        self._out.add(path, value)
        if name in SHARED_AXES and (first is None or value.size > first[1].size):
            self._shared[name] = (path, value)

    def add_case(self, k: int, result: dict) -> None:
        """Store case ``k`` (a :func:`recepfl.closedloop.run_case` result); keep its summary row.
        Returns None: as ``on_case`` of :func:`recepfl.closedloop.run_matrix`, nothing is kept."""
        if k in self._rows:
            raise ValueError(f"case {k} was stored already")
        for name, path, value in _case_items(k, result):
            self._put(name, path, value)
        self._out.group_attrs(f"sim/cases/{k}", _case_attrs(result))
        self._rows[k] = {name: result[name] for name in SUMMARY_COLUMNS}

    def add_open_loop(self, result: dict) -> None:
        """Store the controller-off run (``/sim/open_loop``, :func:`recepfl.closedloop.run_open_loop`)."""
        for name, path, value in _open_loop_items(result):
            self._put(name, path, value)

    def finish(self, cases: int, attrs: dict) -> dict[str, np.ndarray]:
        """Write the summary of cases 0 … ``cases`` − 1 (every one must have been stored) and the
        group attributes ``attrs`` (group → attributes); returns the summary table."""
        missing = [k for k in range(cases) if k not in self._rows]
        if missing or len(self._rows) != cases:
            raise RuntimeError(f"sim.h5: {len(missing)} of {cases} cases were not stored (first: case {missing[:1]})")
        table = summary_table([self._rows[k] for k in range(cases)])
        for name, column in table.items():
            self._out.add(f"sim/summary/{name}", column)
        if not cases:
            self._out.group_attrs("sim/cases", {})
        for group, values in attrs.items():
            self._out.group_attrs(group, values)
        return table
