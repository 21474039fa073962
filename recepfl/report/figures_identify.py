"""The identified nonlinearity (nl.h5 of ``recepfl identify``): the describing-function points against
the fitted law and the rig file's values, the predicted H_nl(X) against the measured steps, a table
and the index paragraph."""

from __future__ import annotations

import html
import math

import numpy as np

from ..nlident import LAWS, PREDICTION_TOLERANCE
from .markup import section, verdict_paragraph
from .spec import FigureSpec, Panel, Series
from .study import Study, _attr_values

#: the bar of issue 14 for the identified values against the rig file's: gap, k2 2 %, eps 5 %
IDENTIFY_TOLERANCE = {"gap": 0.02, "k2": 0.02, "eps": 0.05}


def _nl(study: Study):
    nl = study.nl
    if nl is None:
        raise ValueError("no nl.h5 (run recepfl identify)")
    return nl, nl.group_attrs("nl")


def _reference_curve(attrs, X):
    """The rig file's describing function (eqs 5–10) on X, or None without a reference."""
    if not all(f"reference_{k}" in attrs for k in ("gap", "k2")):
        return None
    p = [attrs["reference_gap"], attrs["reference_k2"], attrs.get("reference_eps", 0.0)]
    return LAWS["gap"](X, np.array(p))


def figure_identified(study: Study) -> FigureSpec:
    """Re N and Im N of every step against X, the fitted law, the rig file's law; the check of H_nl."""
    nl, attrs = _nl(study)
    X = np.asarray(nl["nl/amplitude"], float)
    N = np.asarray(nl["nl/N_step"], complex) - np.asarray(nl.get("nl/correction", np.zeros(X.size)), complex)
    curve_X = np.asarray(nl["nl/curve/amplitude"], float)
    curve_N = np.asarray(nl["nl/curve/N"], complex)
    gap = float(attrs.get("gap", math.nan))
    scale = gap if np.isfinite(gap) and gap > 0 else float(np.max(X))
    unit = "g" if np.isfinite(gap) else "X_max"
    ref = _reference_curve(attrs, curve_X)
    panels = []
    for part, label in ((np.real, "Re N (N/m): stiffness"), (np.imag, "Im N (N/m): friction")):
        series = [Series(f"points_{label[:2]}", X / scale, part(N), "measured steps (eq 13 solved for N)",
                         {"marker": ".", "ls": "none", "ms": 4, "color": "C0"})]
        if attrs.get("identified"):
            series.append(Series(f"fit_{label[:2]}", curve_X / scale, part(curve_N),
                                 f"identified {attrs.get('law')} law", {"color": "C3", "lw": 1.5}))
        if ref is not None:
            series.append(Series(f"reference_{label[:2]}", curve_X / scale, part(ref), "rig file",
                                 {"color": "k", "ls": "--", "lw": 1.0}))
        panels.append(Panel(label.split(":")[0], f"amplitude X / {unit}", label, series, xscale="log"))
    err = 100 * np.asarray(nl["nl/check/error"], float)
    dofs = np.asarray(nl["nl/dofs"]).astype(int)
    d = int(attrs.get("force_dof"))
    checks = [Series(f"check_H{int(k)}{d}", X / scale, err[:, c], f"H{int(k)}{d}",
                     {"marker": "os^dv"[c % 5], "ls": "none", "ms": 4, "mfc": "none", "color": f"C{c}"})
              for c, k in enumerate(dofs)]
    panels.append(Panel("identified model against the steps", f"amplitude X / {unit}",
                        "|H_model − H_measured| / |H_measured| (%)", checks, xscale="log", yscale="log"))
    caption = (f"Describing function at DOF {attrs.get('nl_dof')} from {X.size} stepped-sine steps (force at DOF {d}): "
               f"one N per step from the receptance identity (eq 13 solved for N) with the hammer test's modal model, "
               f"less the share of the higher harmonics of the motion; the {attrs.get('law')} law fitted by "
               f"least squares (red) and the rig file's values (dashed). Right: the identified model's H_nl(X) "
               f"(eq 13) against every measured step and FRF; max {100 * float(attrs.get('prediction_error_max', math.nan)):.2f} %, "
               f"rms {100 * float(attrs.get('prediction_error_rms', math.nan)):.2f} %.")
    return FigureSpec("identified_nonlinearity", "issue 14", "The nonlinearity identified from stepped-sine tests",
                      caption, panels, ncols=3)


def table_identified(study: Study):
    """One row per parameter: estimate, intervals, the rig file's value and the error."""
    import pandas as pd

    nl, attrs = _nl(study)
    names = [str(n) for n in nl["nl/param_names"]]
    units = [str(u) for u in nl.get("nl/param_units", np.array([""] * len(names)))]
    p = np.asarray(nl["nl/params"], float)
    cj = np.asarray(nl["nl/ci_jacobian"], float)
    cb = np.asarray(nl["nl/ci_bootstrap"], float)
    ref = np.array([float(attrs.get(f"reference_{n}", math.nan)) for n in names])
    return pd.DataFrame({"parameter": names, "unit": units, "identified": p,
                         "ci_jacobian_low": cj[:, 0], "ci_jacobian_high": cj[:, 1],
                         "ci_bootstrap_low": cb[:, 0], "ci_bootstrap_high": cb[:, 1],
                         "rig_file": ref, "error_percent": 100 * (p / ref - 1),
                         "rig_file_inside_bootstrap_ci": (cb[:, 0] <= ref) & (ref <= cb[:, 1])})


def identify_section(study: Study) -> list[str]:
    """Index section: the identified values against the rig file's, the check number and the warnings."""
    esc = html.escape
    parts, loaded = section("identify", "The nonlinearity identified from stepped-sine tests", _nl, study)
    if loaded is None:
        return parts
    nl, attrs = loaded
    table = table_identified(study)
    if not attrs.get("identified"):
        return parts + [verdict_paragraph(False, f"not identified: {esc('; '.join(map(str, _attr_values(attrs.get('warnings')))))}")]
    items = []
    ok = True
    for row in table.itertuples():
        text = f"{row.parameter} = {row.identified:.5g} {row.unit} (95 % bootstrap [{row.ci_bootstrap_low:.5g}, {row.ci_bootstrap_high:.5g}])"
        if np.isfinite(row.rig_file):
            within = abs(row.error_percent) <= 100 * IDENTIFY_TOLERANCE.get(row.parameter, 0.02)
            ok &= bool(within)
            text += f", rig file {row.rig_file:.5g} ({row.error_percent:+.2f} %)"
        items.append(text)
    ok &= float(attrs.get("prediction_error_rms", 0.0)) <= PREDICTION_TOLERANCE   # the law reproduces the steps
    parts.append(verdict_paragraph(ok, f"{esc('; '.join(items))}. The identified model predicts the "
                                   f"measured steps' H_nl(X) within {100 * float(attrs.get('prediction_error_rms')):.2f} % rms "
                                   f"({100 * float(attrs.get('prediction_error_max')):.2f} % at most) "
                                   "(<a href='#identified_nonlinearity'>figure</a>, <a href='identified_nonlinearity.csv'>table</a>)."))
    for w in _attr_values(attrs.get("warnings")):
        parts.append(f"<p class='bad'>warning: {esc(w)}</p>")
    return parts
