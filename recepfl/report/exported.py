"""The exported controller in the report (``recepfl export`` → ``ctl/controller.json`` of the study).

``make report`` exports the controller of one case of the loop as built into ``build/ctl/``
(study table ``[export]``, with ``--verify-sim build/sim_loop.h5``); the report lists it: what
goes to the target (rate, DOFs, gains, filter, delay, force limit), the predicted closed-loop
poles and margins, the provenance, and whether the controller rebuilt from the JSON alone
reproduced its sim.h5 case. The document is read through :func:`recepfl.realtime.from_document`,
so an edited or inconsistent controller.json stops the report with one line.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np
import pandas as pd

from .. import store
from ..errors import InputFileError
from .markup import verdict_paragraph

#: where a study folder keeps its exported controller
CONTROLLER_FILE = Path("ctl") / "controller.json"


def read_exported(folder: Path, sims: dict | None = None) -> dict | None:
    """The checked controller.json of a study folder (None when there is none), with ``sim_poles``: the
    predicted poles of the case it was verified against, when the folder holds that very sim file
    (its SHA-256), else None. ``sims``: the sim files of the study already read (name → StoredFile;
    their ``poles_predicted`` are taken from there, not read again)."""
    from ..realtime import from_document

    path = Path(folder) / CONTROLLER_FILE
    if not path.exists():
        return None
    try:
        doc = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputFileError(f"{path}: not valid JSON ({exc})") from None
    from_document(doc, where=str(path))  # refuses a document that contradicts itself
    return {"path": path, "doc": doc, "sim_poles": _sim_poles(Path(folder), doc, sims or {})}


def _loop_text(doc: dict) -> str:
    f = doc["filter"]
    filt = "no filter" if f["kind"] == "none" else f"Butterworth order {f['order']} at {f['cutoff_hz']:g} Hz on the {f['place']}"
    limit = "no force limit" if doc["force_limit_n"] is None else f"force limit {doc['force_limit_n']:g} N"
    return (f"{doc['sample_rate_hz']:g} Hz, {filt}, delay {doc['delay_samples']} sample(s), {limit}, "
            f"actuator {doc['actuator']['kind']}")


def _margin_text(doc: dict) -> str:
    p = doc["prediction"]
    gm = p["gain_margin"]
    low = "< 0.01" if gm["lower"] is None else f"{gm['lower']:.4g}"
    high = "> 100" if gm["upper"] is None else f"{gm['upper']:.4g}"
    delay = p["delay_margin_samples"]
    return (f"max |z| {p['spectral_radius']:.9f}, slowest decay {p['max_real_part_rad_s']:.3g} rad/s, "
            f"gain margin {low} … {high}, delay margin {'≥ 32' if delay is None else delay} sample(s)")


def _verification_text(doc: dict) -> str:
    v = doc.get("verification")
    if v is None:
        return "not rerun against a sim.h5 (export without --verify-sim)"
    how = "bit for bit" if v["bit_identical"] else "to 1e-12"
    gains = ", with the very gains stored for that case" if v.get("gains_equal") else ""
    return (f"the controller rebuilt from controller.json alone reproduces case {v['case']} of "
            f"{Path(v['sim_path']).name} {how}{gains} (max |Δx| = {v['max_abs_dx_m']:.3g} m, "
            f"max |Δu| = {v['max_abs_du_n']:.3g} N over {v['samples']} samples)")


def exported_verdict(study):
    """(ok, text) of the exported controller: predicted stable, its source is this study's
    modal.h5, and (when checked) the JSON-driven simulation reproduced its sim.h5 case."""
    exp = study.files.get("controller")
    doc = exp["doc"]
    act = doc["actuated"][0]
    assigned = doc["prediction"]["assigned"][0]
    modal = study.folder / "modal.h5"
    same_source = modal.exists() and doc["source"].get("sha256") == store.sha256_of(modal)
    from ..realtime.design import margin_doubts

    p = doc["prediction"]
    doubts = margin_doubts(p["gain_margin"]["lower"], p["gain_margin"]["upper"], p["delay_margin_samples"],
                           int(doc.get("delay_samples", 0) or 0)) if p["stable"] else []
    ok = bool(p["stable"] and same_source and not doubts and
              ("verification" not in doc or doc["verification"]["within_1e-12"]))
    text = (f"{CONTROLLER_FILE.parent}/ (controller.json, .h, .c, .mat), DOF {act['dof']}: f_n {act['fn_hz']:g} Hz, "
            f"ζ {100 * act['zeta']:g} %, {_loop_text(doc)}; predicted "
            f"{'stable' if doc['prediction']['stable'] else 'UNSTABLE'}, assigned pole {assigned['fn_hz']:.4f} Hz, "
            f"ζ {100 * assigned['zeta']:.2f} %; {_margin_text(doc)}; {_verification_text(doc)}; "
            + ("exported from this study's modal.h5" if same_source else "NOT exported from this study's modal.h5")
            + "." + "".join(f" THIN MARGIN: {d}." for d in doubts))
    return ok, text


def table_exported(study) -> pd.DataFrame:
    """What goes to the target, one row per quantity (label, value, unit)."""
    doc = study.files["controller"]["doc"]
    g = doc["gains"]
    rows = [("sample rate", doc["sample_rate_hz"], "Hz"),
            ("measured DOFs (x_measured)", " ".join(str(c["dof"]) for c in doc["measured"]), "m, + along the DOF"),
            ("actuated DOFs (u)", " ".join(str(c["dof"]) for c in doc["actuated"]), "N, + along the DOF")]
    for r, ch in enumerate(doc["actuated"]):
        rows += [(f"assigned f_n, ζ (DOF {ch['dof']})", f"{ch['fn_hz']:g}, {ch['zeta']:g}", "Hz, –"),
                 (f"Kx (DOF {ch['dof']} row)", " ".join(f"{v:.6g}" for v in g["displacement"][r]), "N/m"),
                 (f"Kv (DOF {ch['dof']} row)", " ".join(f"{v:.6g}" for v in g["velocity"][r]), "N s/m")]
    f = doc["filter"]
    rows += [("velocity estimator", doc["velocity_estimator"]["formula"], ""),
             ("filter", "none" if f["kind"] == "none" else f"butter{f['order']} @ {f['cutoff_hz']:g} Hz on the {f['place']}", ""),
             ("filter sections", "; ".join(" ".join(f"{v:.6g}" for v in s) for s in f["sos"]) or "–", "b0 b1 b2 1 a1 a2"),
             ("computation delay", doc["delay_samples"], "samples"),
             ("force limit", "none" if doc["force_limit_n"] is None else doc["force_limit_n"], "N"),
             ("predicted", "stable" if doc["prediction"]["stable"] else "UNSTABLE", "gaps open"),
             ("margins", _margin_text(doc), ""),
             ("JSON-driven simulation", _verification_text(doc), ""),
             ("source", f"{doc['source'].get('path')} sha256 {doc['source'].get('sha256')}", "")]
    return pd.DataFrame(rows, columns=["quantity", "value", "unit"]).astype({"value": str})


def table_exported_poles(study) -> pd.DataFrame:
    """Every predicted closed-loop pole of the exported controller (gaps open), the assigned one
    marked, beside the prediction of the same case in sim_loop.h5 / sim.h5 when the study has it."""
    doc = study.files["controller"]["doc"]
    p = doc["prediction"]
    poles = np.array([complex(q["re"], q["im"]) for q in p["poles"]])
    assigned = np.array([complex(q["re"], q["im"]) for q in p["assigned"]])
    table = pd.DataFrame({"fn_Hz": [q["fn_hz"] for q in p["poles"]], "zeta": [q["zeta"] for q in p["poles"]],
                          "re_rad_s": poles.real, "im_rad_s": poles.imag,
                          "assigned": [bool(np.any(assigned == s)) for s in poles]})
    sim_poles = study.files["controller"].get("sim_poles")
    if sim_poles is not None:
        nearest = np.array([sim_poles[np.argmin(np.abs(sim_poles - s))] if sim_poles.size else np.nan for s in poles])
        table["sim_predicted_fn_Hz"] = np.abs(nearest) / (2 * np.pi)
        table["sim_predicted_zeta"] = -nearest.real / np.abs(nearest)
    return table


def _sim_poles(folder: Path, doc: dict, sims: dict):
    """poles_predicted of the verified sim case (around the rig's M, C, K), when that file is in the
    folder (the one verified: its SHA-256); from ``sims`` when it was read there, else read here."""
    v = doc.get("verification")
    if v is None:
        return None
    path = folder / Path(v["sim_path"]).name
    if not path.exists() or store.sha256_of(path) != v["sha256"]:
        return None
    key = f"sim/cases/{v['case']}/poles_predicted"
    data = sims.get(path.stem)
    if data is None or key not in data:
        data = store.read(path, "sim", load=[key, "sim/summary"])
    poles = data.get(key)
    return None if poles is None else np.asarray(poles, complex)


def exported_tables(study) -> dict[str, pd.DataFrame]:
    """The two tables of the exported controller; none (and no note: the export is optional) without one."""
    if study.files.get("controller") is None:
        return {}
    return {"exported_controller": table_exported(study), "exported_controller_poles": table_exported_poles(study)}


def exported_section(study) -> list[str]:
    """Index section: the exported controller and its predicted poles."""
    esc = html.escape
    ok, text = exported_verdict(study)
    poles = table_exported_poles(study)
    parts = ["<h2 id='exported_controller'>The exported controller (recepfl export)</h2>",
             verdict_paragraph(ok, f"{esc(text)} Files: <code>{esc(str(CONTROLLER_FILE.parent))}/</code>, "
                               "<a href='exported_controller.csv'>table</a>, <a href='exported_controller_poles.csv'>poles</a>; "
                               f"docs/export.md. Exported by <code>{esc(str(study.files['controller']['doc'].get('command')))}</code> "
                               f"({esc(str(study.files['controller']['doc'].get('created')))})."),
             "<table class='exported_poles'><tr><th>f_n (Hz)</th><th>ζ</th><th>Re s (rad/s)</th><th>Im s (rad/s)</th>"
             "<th>assigned</th>" + ("<th>sim.h5 prediction f_n (Hz)</th><th>ζ</th>" if "sim_predicted_fn_Hz" in poles else "")
             + "</tr>"]
    for row in poles.itertuples(index=False):
        cells = [f"{row.fn_Hz:.4f}", f"{row.zeta:.5f}", f"{row.re_rad_s:.5g}", f"{row.im_rad_s:.5g}",
                 "yes" if row.assigned else ""]
        if "sim_predicted_fn_Hz" in poles:
            cells += [f"{row.sim_predicted_fn_Hz:.4f}", f"{row.sim_predicted_zeta:.5f}"]
        parts.append("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in cells) + "</tr>")
    parts.append("</table>")
    return parts


__all__ = ["CONTROLLER_FILE", "exported_section", "exported_tables", "exported_verdict", "read_exported", "table_exported",
           "table_exported_poles"]
