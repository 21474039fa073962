"""Figures of the nonlinear receptance (paper section 4): Fig 7 analogue and the stepped-sine check
of the describing function (``/sweep/stepped_sine`` of sweep.h5)."""

from __future__ import annotations


import numpy as np

from ..dofs import entry_name
from ..modal import from_stored
from ..steppedsine import SteppedSineResult, stored_check
from .spec import AMPLITUDE_AXIS, MAX_AMPLITUDE_CURVES, FigureSpec, Panel, Series, _family_colour, _log_position, _subset
from .study import Study

def _family_over_amplitude(name, paper, title, caption, freq, amplitude, H, dofs, symbol):
    """|H| (A, F, p, p) as p×p panels, one curve per drawn amplitude, coloured by log X."""
    chosen = _subset(amplitude.size, MAX_AMPLITUDE_CURVES)
    position = _log_position(amplitude)
    panels = []
    for i, di in enumerate(dofs):
        for j, dj in enumerate(dofs):
            series = [Series(f"{symbol}_{int(di)}{int(dj)}_X{a}", freq, np.abs(H[a, :, i, j]),
                             f"X = {1e3 * amplitude[a]:.3g} mm", _family_colour(position[a])) for a in chosen]
            panels.append(Panel(entry_name(symbol, di, dj), "frequency (Hz)", f"|{symbol}| (m/N)", series,
                                yscale="log", legend=False))
    return FigureSpec(name, paper, title, caption, panels, ncols=len(dofs),
                      colorbar={"label": AMPLITUDE_AXIS, "vmin": 1e3 * amplitude.min(),
                                "vmax": 1e3 * amplitude.max(), "log": True})


def figure_sweep(study: Study) -> FigureSpec:
    """Fig 7 analogue: the amplitude-dependent receptance matrix of eq (13)."""
    sw = study.sweep
    attrs = sw.group_attrs("sweep")
    return _family_over_amplitude(
        "fig07_frf_matrix_over_amplitude", "Figure 7", "FRF matrix of the nonlinear system, changing amplitude",
        f"|H_nl(X, iω)| from the describing function (eqs 5–12) and Sherman–Morrison (eq 13); "
        f"nonlinearity at DOF {attrs.get('nl_dof')}, gap {1e3 * float(attrs.get('gap')):.3g} mm, "
        f"k2 = {float(attrs.get('k2')):.5g} N/m, ε = {float(attrs.get('eps')):.4g}.",
        sw["sweep/freq"], sw["sweep/amplitude"], sw["sweep/H"], sw["modal/dofs"], "H")



# ---- the time-domain check of the describing function (sweep.h5, /sweep/stepped_sine)

#: the bar of issue 4 (item 6): the stepped sine within 5 % of |H_nl(X)| at the nonlinear resonance
STEPPED_SINE_TOLERANCE = 0.05
#: the describing-function curves are drawn this far (Hz) below and above the checked frequencies
STEPPED_SINE_MARGIN_HZ = 1.5


def stepped_sine_check(study: Study) -> SteppedSineResult:
    """The ``/sweep/stepped_sine`` group of sweep.h5; ValueError when the sweep was run without it."""
    if study.sweep is None:
        raise ValueError("no sweep.h5")
    return stored_check(study.sweep)


def _stepped_sine_df_curves(study: Study, check: SteppedSineResult):
    """|H_nl(X, iω)| (S, F') of the driven entry at each checked X on the sweep's lines near the resonance.

    The sweep's own model (its copy of the modal model, eq 2) with its describing function (eqs 5–12)
    and eq (13), at exactly the checked amplitudes (the sweep's grid need not hold them).
    """
    from ..nonlinear import nonlinear_receptance, nonlinearity_from_settings

    sw = study.sweep
    freq = np.asarray(sw["sweep/freq"], float)
    lo, hi = check.freq.min() - STEPPED_SINE_MARGIN_HZ, check.freq.max() + STEPPED_SINE_MARGIN_HZ
    freq = freq[(freq >= lo) & (freq <= hi)]
    attrs = sw.group_attrs("sweep")
    nl = nonlinearity_from_settings(dof=attrs.get("nl_dof"), gap=attrs.get("gap"), k2=attrs.get("k2"),
                                    eps=attrs.get("eps", 0.0), dofs=check.dofs, where="sweep.h5")
    H = nonlinear_receptance(from_stored(sw), freq, nl, check.amplitude)
    return freq, np.abs(H[:, :, check.column, check.column]), nl.gap


def figure_stepped_sine(study: Study) -> FigureSpec:
    """The describing-function receptance against the amplitude-controlled stepped sine (eqs 5–13 checked in time)."""
    check = stepped_sine_check(study)
    freq, curves, gap = _stepped_sine_df_curves(study, check)
    j, d = check.column, check.force_label
    entry = f"H{d}{d}"
    series = []
    for s, X in enumerate(check.amplitude):
        colour = {"color": f"C{s}"}
        series += [
            Series(f"df_X{s}", freq, curves[s], f"X = {X / gap:.3g} g ({1e3 * X:.3g} mm)", {**colour, "lw": 1.2}),
            Series(f"stepped_X{s}", check.freq[s:s + 1], np.abs(check.H[s:s + 1, j]),
                   "stepped sine" if s == 0 else None, {**colour, "marker": "o", "ms": 7, "ls": "none"}),
            Series(f"df_point_X{s}", check.freq[s:s + 1], np.abs(check.H_df[s:s + 1, j]),
                   "sweep's H_nl there" if s == 0 else None, {"color": "k", "marker": "+", "ms": 9, "ls": "none"}),
        ]
    top, bottom = float(np.max(curves)), float(np.min(curves))
    diffs = []
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = 100 * (np.abs(check.H) / np.abs(check.H_df) - 1)
    # the driven entry first (large, filled), the rest of the column hollow on top of it
    for k in [j] + [k for k in range(check.dofs.size) if k != j]:
        dof = int(check.dofs[k])
        diffs.append(Series(f"rel_diff_{dof}{d}", check.amplitude / gap, rel[:, k], f"H{dof}{d}",
                            {"color": f"C{k}", "marker": "os^dv"[k % 5], "ls": "none",
                             "ms": 9 if k == j else 5, "mfc": f"C{k}" if k == j else "none"}))
    limit = 100 * STEPPED_SINE_TOLERANCE
    span = 1.6 * max(limit, float(np.nanmax(np.abs(rel))))
    panels = [
        Panel(f"driven entry {entry} near the nonlinear resonance", "frequency (Hz)", f"|{entry}| (m/N)", series,
              yscale="log", ylim=(0.8 * bottom, 4 * top)),
        Panel("stepped sine against describing function", f"amplitude X / g (g = {1e6 * gap:.3g} µm)",
              "|H| / |H_nl| − 1 (%)", diffs, xlim=(0, 1.1 * float(np.max(check.amplitude / gap))),
              hlines=[(limit, ""), (-limit, ""), (0.0, "")], ylim=(-span, span)),
    ]
    return FigureSpec(
        "stepped_sine_check", "Check of eqs (5)–(13)", "Describing function against a stepped sine in time",
        f"Left: |{entry}| of the describing-function model (eqs 5–13, the sweep's modal model) at each checked "
        f"amplitude X, and the amplitude-controlled stepped sine of the open-loop nonlinear rig "
        f"({check.rig or 'rig file'}, force at DOF {d}) at the DF resonance of the nonlinear mode (●; + the "
        f"sweep's value there). Right: relative magnitude difference of every entry of the column; dash-dot "
        f"lines at ±{limit:g} %.", panels, ncols=2)
