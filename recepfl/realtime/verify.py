"""The exported controller in the simulator: closed-loop runs from ``controller.json`` alone.

:func:`simulate_exported` closes an exported controller (typically :func:`recepfl.realtime.load`
of a controller.json) around the gap rig in the simulator's compiled kernel;
:func:`verify_against_sim` does so for the case of a sim.h5 with the same assigned f_n, ζ and
the same loop, after a round trip of the controller through its JSON text, and compares the
stored time histories — the check that what goes to the target is what was simulated.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from .. import store
from ..errors import ConfigError, DataError
from .design import TargetController
from .document import from_document, to_document

#: the /sim attributes that must agree between sim.h5 and the export for a case to be comparable
LOOP_KEYS = ("rate", "continuous", "actuator", "filter", "filter_order", "filter_cutoff", "filter_place",
             "delay_samples", "force_limit", "actuated_dofs", "hammer_dof", "peak_forces", "pulse_duration",
             "record", "noise_rms", "design")


def _setup(target: TargetController, rig, hammer=None, sensors=None):
    from .. import closedloop

    if [int(d) for d in target.dofs] != [int(d) for d in rig.dofs]:
        raise ConfigError(f"the exported controller measures DOFs {list(target.dofs)}, the rig has "
                          f"DOFs {[int(d) for d in rig.dofs]}")
    nl = rig.nonlinearity
    if nl is not None and (nl.dof - 1) in target.controller.actuated.tolist():
        raise ConfigError(f"the rig's nonlinearity sits on the actuated DOF {nl.dof}: the exported controller "
                          "does not cancel it (the simulator's would)")
    where = str(rig.path) if getattr(rig, "path", None) else "rig"
    hammer = hammer or closedloop.hammer_from_table(rig.section("hammer"), rig.n, where=f"{where} [hammer]")
    sensors = sensors or closedloop.sensors_from_table(rig.section("sensors"), where=f"{where} [sensors]")
    setup = closedloop.SimSetup(rig, None, target.loop, hammer, sensors, target.controller.actuated)
    if "design" in {f.name for f in dataclasses.fields(setup)}:  # the design kind is a /sim attribute
        setup = dataclasses.replace(setup, design=target.design, model=target.design_model)
    return closedloop.prepare(setup)


def simulate_exported(target: TargetController, rig, *, hammer=None, sensors=None) -> dict:
    """The closed-loop hammer hits of the rig with the exported controller (gains, filter,
    delay, force limit and actuator of ``target``), run by the simulator's compiled kernel.

    Parameters
    ----------
    target : typically :func:`recepfl.realtime.load` of a controller.json
    rig : the plant (:class:`~recepfl.rig.Rig`), with its [hammer] and [sensors] tables unless
        ``hammer`` / ``sensors`` (:class:`~recepfl.closedloop.HammerConfig`, ``SensorConfig``) are given

    Returns
    -------
    the dict of :func:`recepfl.closedloop.simulate_hits`: x (hits, T, n) m, u (hits, T) N, …
    """
    from .. import closedloop

    return closedloop.simulate_hits(_setup(target, rig, hammer, sensors), target.controller)


def _same(a, b) -> bool:
    if isinstance(a, (list, tuple, np.ndarray)) or isinstance(b, (list, tuple, np.ndarray)):
        a, b = np.atleast_1d(a), np.atleast_1d(b)
        return a.shape == b.shape and bool(np.all(a == b))
    return a == b


def verify_against_sim(target: TargetController, rig, sim_path) -> dict:
    """Simulate the controller rebuilt from its own JSON text and compare with the sim.h5 case.

    The case is the one of ``sim_path`` with the assigned f_n and ζ of ``target``; the loop and
    hammer attributes of ``/sim`` must equal the export's (:data:`LOOP_KEYS`). The strongest
    hit's x and u (what sim.h5 stores) are compared.

    Returns
    -------
    dict for the document's ``verification``: sim path and sha256, case, max |Δx| (m),
    max |Δu| (N), bit_identical, within_1e-12

    Raises
    ------
    ConfigError : no such case, or the sim file's loop differs from the export's
    DataError : the JSON-driven run differs from the stored case by more than 1e-12 relative
    """
    from .. import closedloop

    # the summary, then the one case compared: not every case's records (a 39-case sim.h5 is 140 MB)
    sim = store.read(sim_path, "sim", load=["sim/summary/"])
    where = str(sim_path)
    rebuilt = from_document(json.loads(json.dumps(to_document(target, command=""))), where="controller.json")
    setup = _setup(rebuilt, rig)
    ours = closedloop.loop_attrs(setup)
    theirs = sim.group_attrs("sim")
    ours.setdefault("design", rebuilt.design)
    theirs.setdefault("design", "paper")  # sim files written before the compensated design
    differ = [k for k in LOOP_KEYS if k not in theirs or not _same(ours[k], theirs[k])]
    if differ:
        raise ConfigError(f"{where}: its loop differs from the export's in {', '.join(differ)} "
                          f"({', '.join(f'{k}: {theirs.get(k)!r} vs {ours[k]!r}' for k in differ)})")
    fn = np.asarray(sim["sim/summary/fn_assigned"], float)
    zeta = np.asarray(sim["sim/summary/zeta_assigned"], float)
    hit = np.flatnonzero((fn == rebuilt.controller.fn[0]) & (zeta == rebuilt.controller.zeta[0]))
    if hit.size == 0:
        raise ConfigError(f"{where}: no case with f_n = {rebuilt.controller.fn[0]:g} Hz, ζ = "
                          f"{rebuilt.controller.zeta[0]:g}")
    case = int(hit[0])
    sim = store.read(sim_path, "sim", load=[f"sim/cases/{case}/"])
    gains_equal = None
    if f"sim/cases/{case}/Kx" in sim:  # sim files that store the case's gains: the very same doubles
        gains_equal = bool(np.array_equal(np.asarray(sim[f"sim/cases/{case}/Kx"]), rebuilt.controller.Kx)
                           and np.array_equal(np.asarray(sim[f"sim/cases/{case}/Kv"]), rebuilt.controller.Kv))
        if not gains_equal:
            raise DataError(f"{where}: case {case} was simulated with other gains than the exported ones "
                            f"({_which_inputs_differ(sim, target, rig) or 'another modal.h5 or design?'})")
    run = closedloop.simulate_hits(setup, rebuilt.controller)
    strongest = int(np.argmax(setup.hammer.peak_forces))
    x_ref, u_ref = np.asarray(sim[f"sim/cases/{case}/x"]), np.asarray(sim[f"sim/cases/{case}/u"])
    T = x_ref.shape[0]
    x, u = run["x"][strongest, :T], run["u"][strongest, :T]
    dx, du = float(np.max(np.abs(x - x_ref))), float(np.max(np.abs(u - u_ref)))
    close = dx <= 1e-12 * np.max(np.abs(x_ref)) and du <= 1e-12 * max(np.max(np.abs(u_ref)), 1e-300)
    if not close:
        why = _which_inputs_differ(sim, target, rig)
        raise DataError(f"{where}: the controller rebuilt from controller.json does not reproduce case {case} "
                        f"(max |Δx| = {dx:.3g} m, max |Δu| = {du:.3g} N)" + (f": {why}" if why else ""))
    return {"sim_path": str(sim_path), "sha256": store.sha256_of(Path(sim_path)), "case": case,
            "fn_hz": float(fn[case]), "zeta": float(zeta[case]), "samples": int(T),
            "max_abs_dx_m": dx, "max_abs_du_n": du, "gains_equal": gains_equal,
            "bit_identical": bool(np.array_equal(x, x_ref) and np.array_equal(u, u_ref)),
            "within_1e-12": bool(close)}


def _which_inputs_differ(sim, target: TargetController, rig) -> str:
    """Why a sim.h5 case may not be the exported controller's, from its recorded inputs (path and
    SHA-256): 'it was simulated with another modal.h5 / on another rig file than …; rerun simulate'
    ('' when the records agree or say nothing)."""
    recorded = {r.get("sha256") for r in sim.inputs if r.get("sha256")}
    if not recorded:
        return ""
    other = []
    modal = target.source.get("path")
    if target.source.get("sha256") and target.source["sha256"] not in recorded:
        other.append(f"with another controller file than {modal}")
    rig_path = getattr(rig, "path", None)
    if rig_path is not None and Path(rig_path).is_file() and store.sha256_of(Path(rig_path)) not in recorded:
        other.append(f"on another rig file than {rig_path}")
    if not other:
        return ""
    return f"it was simulated {' and '.join(other)} (its recorded inputs); rerun simulate with them"


__all__ = ["LOOP_KEYS", "simulate_exported", "verify_against_sim"]
