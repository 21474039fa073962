"""``controller.json``: the exported controller as a document (schema ``docs/controller.schema.json``).

:func:`to_document` turns a :class:`~recepfl.realtime.design.TargetController` into plain JSON
values (floats written by ``json`` round-trip exactly); :func:`from_document` rebuilds the
controller and the loop from such a document alone and checks it against itself: the discrete
realisation stored for the target must be exactly what :func:`recepfl.control.loop_blocks`
builds from the stored gains and loop, the filter's second-order sections what
:func:`recepfl.control.butterworth.lowpass_sections` gives for its order, cut-off and rate (those
of ``scipy.signal.butter``, to rounding), and the stored poles what
:func:`recepfl.control.predict` gives around the stored plant model. An edited or truncated
file is refused with one line naming the field.
"""

from __future__ import annotations

import datetime as _dt
import json
import sys
from pathlib import Path

import numpy as np

from .. import __version__, control
from ..errors import DataError, InputFileError, RecepflError
from ..modal import natural_frequency_damping
from .design import GAIN_SPAN, Margins, TargetController, design_gains

SCHEMA = "recepfl/controller/1"

CONVENTIONS = {
    "equation_of_motion": "M x'' + C x' + K x + f_nl = f_ext + B u (B: unit force at each actuated DOF)",
    "displacement": "m, positive along the DOF, measured from the rest position (zero at equilibrium)",
    "velocity": "m/s, positive along the DOF",
    "force": "N, positive along the DOF (the direction of positive displacement)",
    "time": "s; frequencies in Hz, poles in rad/s",
}


def _matrix(a) -> list:
    return np.asarray(a, dtype=float).tolist()


def _block(A, B, C, D) -> dict:
    return {"states": int(np.asarray(A).shape[0]), "A": _matrix(A), "B": _matrix(B), "C": _matrix(C), "D": _matrix(D)}


def _pole(p) -> dict:
    fn, zeta = natural_frequency_damping(np.asarray([p]))
    return {"re": float(np.real(p)), "im": float(np.imag(p)), "fn_hz": float(fn[0]), "zeta": float(zeta[0])}


def filter_sections(loop: control.LoopConfig) -> np.ndarray:
    """The Butterworth of the loop as second-order sections (rows b0 b1 b2 1 a1 a2); (0, 6) for none."""
    if loop.filter == "none":
        return np.zeros((0, 6))
    return control.lowpass_sections(loop.filter_order, loop.filter_cutoff, loop.rate)


def _finite(value):
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def to_document(target: TargetController, command: str | None = None) -> dict:
    """The JSON document of ``controller.json`` (docs/export.md lists every field)."""
    ctl, loop, pred, mar = target.controller, target.loop, target.prediction, target.margins
    blk = target.blocks
    labels = list(target.dofs)
    sos = filter_sections(loop)
    actuator = {"kind": loop.actuator}
    if loop.actuator == "shaker":
        s = loop.shaker
        actuator.update(fn_hz=s.fn, zeta=s.zeta, gain_n_per_v=s.gain, kp_v_per_n=s.kp, kd_v_s_per_n=s.kd,
                        feedforward=s.feedforward,
                        note="assumed by the prediction only: the exported command is the force demand of "
                             "the inner force loop, which runs on the amplifier side")
    else:
        actuator["note"] = "the command is the force applied at the actuated DOF"
    m, c, k = target.plant
    return {
        "schema": SCHEMA,
        "recepfl_version": __version__,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "command": command if command is not None else " ".join(["recepfl", *sys.argv[1:]]),
        "design": target.design,
        "control_law": "u = Kx x_hat + Kv v_hat: eq (22) in the mass-normalised form, gains of eqs (24)-(25)",
        "sample_rate_hz": loop.rate,
        "sample_time_s": loop.dt,
        "conventions": CONVENTIONS,
        "measured": [{"dof": int(d), "index": i, "quantity": "displacement", "unit": "m",
                      "sign": "positive along the DOF"} for i, d in enumerate(labels)],
        "actuated": [{"dof": int(labels[a]), "index": r, "quantity": "force", "unit": "N",
                      "sign": "positive along the DOF", "fn_hz": float(ctl.fn[r]), "zeta": float(ctl.zeta[r]),
                      "assigned_pole": {"re": float(ctl.poles[r].real), "im": float(ctl.poles[r].imag)},
                      "mass_kg": float(ctl.mass[r, r])} for r, a in enumerate(ctl.actuated)],
        "gains": {"displacement": _matrix(ctl.Kx), "displacement_unit": "N/m",
                  "velocity": _matrix(ctl.Kv), "velocity_unit": "N s/m", "mass": _matrix(ctl.mass),
                  "mass_unit": "kg", "columns": [f"x{d}" for d in labels]},
        "velocity_estimator": {"kind": "backward_difference", "formula": "v_k = (x_k - x_(k-1)) / dt",
                               "initial_previous_m": 0.0},
        "filter": {"kind": loop.filter, "order": loop.filter_order if loop.filter != "none" else 0,
                   "cutoff_hz": loop.filter_cutoff if loop.filter != "none" else None,
                   "place": loop.filter_place if loop.filter != "none" else None,
                   "discretisation": "bilinear, cut-off prewarped, fs = sample rate (the sections of scipy.signal.butter)" if loop.filter != "none" else None,
                   "sos": _matrix(sos)},
        "delay_samples": int(loop.delay_samples),
        "force_limit_n": loop.force_limit,
        "actuator": actuator,
        "realisation": {
            "description": "per sample k: [x_hat; v_hat] = pre(x_k); w = law [x_hat; v_hat]; u_cmd = post(w); "
                           "u = clip(u_cmd, -force_limit, force_limit); each block y = C s + D in, s <- A s + B in",
            "signals": [f"x{d}" for d in labels] + [f"v{d}" for d in labels],
            "pre": _block(blk.Ap, blk.Bp, blk.Cp, blk.Dp),
            "law": _matrix(blk.law),
            "post": _block(blk.Aq, blk.Bq, blk.Cq, blk.Dq),
        },
        "prediction": {
            "plant": "measured dynamic stiffness m s^2 + c s + k of the modal file, gaps open, discretised exactly "
                     "(zero-order hold) at the sample rate",
            "plant_model": {"m": _matrix(m), "c": _matrix(c), "k": _matrix(k)},
            "stable": bool(pred.stable),
            "poles": [_pole(p) for p in pred.poles],
            "assigned": [_pole(p) for p in pred.assigned],
            "spectral_radius": mar.spectral_radius,
            "max_real_part_rad_s": mar.max_real_part,
            "min_damping_ratio": _finite(mar.min_damping_ratio),
            "gain_margin": {"lower": mar.gain_lower, "upper": mar.gain_upper,
                            "searched": [1 / GAIN_SPAN, GAIN_SPAN]},
            "delay_margin_samples": mar.delay_margin,
        },
        "source": dict(target.source),
        **({"design_model": _modal_document(target.design_model)} if target.design_model is not None else {}),
    }


def _complex_matrix(a):
    return None if a is None else {"re": _matrix(np.real(a)), "im": _matrix(np.imag(a))}


def _modal_document(model) -> dict:
    """The compensated design's plant model: the modal model of eq (2) as stored in modal.h5."""
    return {"kind": "modal model", "dofs": [int(d) for d in model.dofs],
            "poles": [{"re": float(p.real), "im": float(p.imag)} for p in np.asarray(model.poles, complex)],
            "residues": {"re": np.real(model.residues).tolist(), "im": np.imag(model.residues).tolist()},
            "lower": _complex_matrix(model.lower), "upper": _complex_matrix(model.upper)}


def _modal_from_document(doc: dict, n: int, where: str):
    from ..modal import ModalModel

    poles = np.array([complex(p["re"], p["im"]) for p in doc["poles"]])
    P = poles.size
    res = np.asarray(doc["residues"]["re"], float) + 1j * np.asarray(doc["residues"]["im"], float)
    if res.shape != (P, n, n):
        raise DataError(f"{where}: design_model.residues is not {P}×{n}×{n}")

    def matrix(value):
        if value is None:
            return None
        return _array(value["re"], (n, n), where, "design_model") + 1j * _array(value["im"], (n, n), where, "design_model")

    return ModalModel(poles, res, np.asarray(doc["dofs"], int), matrix(doc.get("lower")), matrix(doc.get("upper")))


# ---------------------------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------------------------
def _get(doc, key, where, kind=None):
    try:
        value = doc[key]
    except (KeyError, TypeError):
        raise DataError(f"{where}: no field {key!r}") from None
    if kind is not None and not isinstance(value, kind):
        raise DataError(f"{where}: field {key!r} has the wrong type ({type(value).__name__})")
    return value


def _array(value, shape, where, name) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
        arr = arr.reshape(shape)
    except (TypeError, ValueError):
        raise DataError(f"{where}: {name} is not a {shape[0]}×{shape[1]} matrix of numbers") from None
    if not np.all(np.isfinite(arr)):
        raise DataError(f"{where}: {name} holds values that are not finite")
    return arr


def _read_block(doc, nin, nout, where, name):
    states = int(_get(doc, "states", f"{where} {name}"))
    return tuple(_array(doc[key], shape, where, f"realisation.{name}.{key}")
                 for key, shape in (("A", (states, states)), ("B", (states, nin)), ("C", (nout, states)),
                                    ("D", (nout, nin))))


def from_document(doc: dict, where: str = "controller.json") -> TargetController:
    """The :class:`TargetController` of a ``controller.json`` document, checked against itself
    (module docstring); for the paper's design also the gains against eqs (22)–(25) of the stored
    plant model and assigned f_n, ζ. Raises :class:`~recepfl.errors.DataError` naming the field
    at fault, or saying the document is malformed."""
    try:
        return _from_document(doc, where)
    except RecepflError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
        raise DataError(f"{where}: malformed controller document ({type(exc).__name__}: {exc}); "
                        "export it again") from None


def _from_document(doc: dict, where: str) -> TargetController:
    if _get(doc, "schema", where) != SCHEMA:
        raise DataError(f"{where}: schema {doc.get('schema')!r} is not {SCHEMA!r}")
    measured = _get(doc, "measured", where, list)
    actuated = _get(doc, "actuated", where, list)
    labels = tuple(int(ch["dof"]) for ch in measured)
    n, na = len(labels), len(actuated)
    index = [labels.index(int(ch["dof"])) if int(ch["dof"]) in labels else -1 for ch in actuated]
    if n == 0 or na == 0 or -1 in index:
        raise DataError(f"{where}: every actuated DOF must be one of the measured DOFs {list(labels)}")
    gains = _get(doc, "gains", where, dict)
    Kx = _array(gains.get("displacement"), (na, n), where, "gains.displacement")
    Kv = _array(gains.get("velocity"), (na, n), where, "gains.velocity")
    mass = _array(gains.get("mass"), (na, na), where, "gains.mass")
    fn = np.array([float(ch["fn_hz"]) for ch in actuated])
    zeta = np.array([float(ch["zeta"]) for ch in actuated])
    controller = control.Controller(np.array(index, dtype=int), Kx, Kv, mass, fn, zeta)
    filt = _get(doc, "filter", where, dict)
    act = _get(doc, "actuator", where, dict)
    shaker = control.ShakerModel()
    if act.get("kind") == "shaker":
        shaker = control.ShakerModel(float(act["fn_hz"]), float(act["zeta"]), float(act["gain_n_per_v"]),
                                     float(act["kp_v_per_n"]), float(act["kd_v_s_per_n"]), bool(act["feedforward"]))
    limit = doc.get("force_limit_n")
    kind = filt.get("kind", "none")
    try:
        loop = control.LoopConfig(
            rate=float(_get(doc, "sample_rate_hz", where)), filter=kind,
            filter_order=int(filt["order"]) if kind != "none" else 1,
            filter_cutoff=float(filt["cutoff_hz"]) if kind != "none" else control.LoopConfig.filter_cutoff,
            filter_place=filt["place"] if kind != "none" else "velocity",
            delay_samples=int(_get(doc, "delay_samples", where)),
            force_limit=float(limit) if limit is not None else None,
            actuator=str(act.get("kind", "ideal")), shaker=shaker).validated(where)
    except (KeyError, TypeError, ValueError):
        raise DataError(f"{where}: the filter, delay, force limit or actuator fields are incomplete") from None
    sos = _array(filt.get("sos", []), (-1, 6), where, "filter.sos")
    # to rounding: files of earlier versions hold scipy.signal.butter's sections (≤ 2e-15 apart)
    own = filter_sections(loop)
    if sos.shape != own.shape or not np.allclose(sos, own, rtol=1e-12, atol=1e-15 * np.abs(own).max(initial=0.0)):
        raise DataError(f"{where}: filter.sos is not the {kind} filter of order {filt.get('order')} at "
                        f"{filt.get('cutoff_hz')} Hz and {loop.rate:g} Hz; the file was edited")
    real = _get(doc, "realisation", where, dict)
    stored = (*_read_block(real["pre"], n, 2 * n, where, "pre"), _array(real["law"], (na, 2 * n), where, "law"),
              *_read_block(real["post"], na, na, where, "post"))
    built = control.loop_blocks(controller, loop)
    for name, a, b in zip(built._fields, stored, built):
        if a.shape != b.shape or not np.array_equal(a, b):
            raise DataError(f"{where}: the realisation ({name}) is not the one its gains and loop give; "
                            "the file was edited — export it again")
    pred_doc = _get(doc, "prediction", where, dict)
    model = _get(pred_doc, "plant_model", where, dict)
    plant = tuple(_array(model.get(x), (n, n), where, f"prediction.plant_model.{x}") for x in "mck")
    design = str(doc.get("design", "paper"))
    model = _modal_from_document(doc["design_model"], n, where) if design == "compensated" else None
    again = design_gains(design, plant, model, controller.actuated, fn, zeta, loop)
    if not (np.array_equal(again.Kx, Kx) and np.array_equal(again.Kv, Kv) and np.array_equal(again.mass, mass)):
        law = "eqs (22)-(25)" if design == "paper" else "the compensated design"
        raise DataError(f"{where}: the gains are not those of {law} for the stored plant model and "
                        "assigned f_n, ζ; the file was edited — export it again")
    controller = again
    prediction = control.predict(*plant, controller, loop)
    poles = np.array([complex(p["re"], p["im"]) for p in pred_doc.get("poles", [])])
    if poles.shape != prediction.poles.shape or not np.allclose(poles, prediction.poles, rtol=1e-9, atol=0):
        raise DataError(f"{where}: prediction.poles are not the poles of its plant model and controller")
    margins = Margins(prediction.spectral_radius, pred_doc.get("max_real_part_rad_s"),
                      pred_doc.get("min_damping_ratio"), pred_doc.get("gain_margin", {}).get("lower"),
                      pred_doc.get("gain_margin", {}).get("upper"), pred_doc.get("delay_margin_samples"))
    return TargetController(controller, loop, labels, design, plant, prediction,
                            margins, dict(doc.get("source", {})), model)


def load(path) -> TargetController:
    """Read and check ``controller.json`` (:func:`from_document`)."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: no such controller file")
    try:
        doc = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputFileError(f"{path}: not valid JSON ({exc})") from None
    return from_document(doc, where=str(path))


def describe(path) -> list[str]:
    """What a controller.json holds, in a few lines (``recepfl inspect controller.json``); checked
    on the way (:func:`load`)."""
    target = load(path)
    doc = json.loads(Path(path).read_text())
    ctl, loop, pred, mar = target.controller, target.loop, target.prediction, target.margins
    filt = "none" if loop.filter == "none" else f"butter{loop.filter_order}@{loop.filter_cutoff:g}Hz on the {loop.filter_place}"
    lines = [f"{path}: controller ({SCHEMA}), {target.design} design, exported {doc.get('created')} by recepfl "
             f"{doc.get('recepfl_version')}",
             f"  measured DOFs {list(target.dofs)} (m), actuated DOFs {target.actuated_dofs} (N), {loop.rate:g} Hz, "
             f"filter {filt}, delay {loop.delay_samples}, force limit "
             f"{'none' if loop.force_limit is None else f'{loop.force_limit:g} N'}, actuator {loop.actuator}"]
    for r, dof in enumerate(target.actuated_dofs):
        lines.append(f"  DOF {dof}: f_n {ctl.fn[r]:g} Hz, ζ {ctl.zeta[r]:g}; Kx {np.array2string(ctl.Kx[r], precision=6)} N/m, "
                     f"Kv {np.array2string(ctl.Kv[r], precision=6)} N s/m")
    lines.append(f"  predicted {'stable' if pred.stable else 'UNSTABLE'}: assigned {pred.fn[0]:.5g} Hz, ζ {pred.zeta[0]:.5g}; "
                 f"max |z| {mar.spectral_radius:.9f}; gain margin "
                 f"{'< 0.01' if mar.gain_lower is None else f'{mar.gain_lower:.4g}'} … "
                 f"{'> 100' if mar.gain_upper is None else f'{mar.gain_upper:.4g}'}; delay margin "
                 f"{'≥ 32' if mar.delay_margin is None else mar.delay_margin} sample(s)")
    check = doc.get("verification")
    if check:
        lines.append(f"  verified: case {check['case']} of {check['sim_path']} "
                     f"{'bit for bit' if check['bit_identical'] else 'to 1e-12'} from the JSON alone")
    lines.append(f"  source: {target.source.get('path')} (sha256 {target.source.get('sha256')})")
    return lines


__all__ = ["CONVENTIONS", "SCHEMA", "describe", "filter_sections", "from_document", "load", "to_document"]
