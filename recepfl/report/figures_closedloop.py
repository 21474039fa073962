"""Figures of the closed loop (paper section 6, sim.h5 and sim_loop.h5): Figs 11–17 analogues."""

from __future__ import annotations

import numpy as np

from .spec import MAX_TIME_POINTS, FigureSpec, Panel, Series, _family_colour
from .study import ClosedLoop, Study, _case, _summary, _time_group, closed_loop_cases

def _zeta_position(cases: ClosedLoop, members) -> np.ndarray:
    """Colour positions in [0, 1] of the members' ζ over the whole matrix (one scale for all panels)."""
    finite = cases.zeta[np.isfinite(cases.zeta)]
    lo, span = (finite.min(), max(np.ptp(finite), 1e-12)) if finite.size else (0.0, 1.0)
    return (cases.zeta[members] - lo) / span


def _zeta_colorbar(cases: ClosedLoop) -> dict:
    finite = cases.zeta[np.isfinite(cases.zeta)]
    return {"label": "assigned ζ (%)", "vmin": 100 * finite.min(), "vmax": 100 * finite.max(), "log": False}


def _group_panels(sim, cases: ClosedLoop, quantity, ylabel, yscale, open_loop_key=None, phase=False):
    panels = []
    for fn, members in cases.groups:
        series = []
        position = _zeta_position(cases, members)
        for pos, idx in zip(position, members):
            name = cases.names[idx]
            freq, H = _case(sim, name, "freq"), _case(sim, name, quantity)
            if freq is None or H is None:
                continue
            y = np.degrees(np.unwrap(np.angle(H))) if phase else np.abs(H)
            series.append(Series(f"case_{name}", freq, y, f"ζ = {100 * cases.zeta[idx]:.3g} %",
                                 _family_colour(pos)))
        if open_loop_key and "sim/open_loop/freq" in sim and f"sim/open_loop/{open_loop_key}" in sim:
            H = sim[f"sim/open_loop/{open_loop_key}"]
            y = np.degrees(np.unwrap(np.angle(H))) if phase else np.abs(H)
            series.insert(0, Series(f"open_loop_{fn:g}", sim["sim/open_loop/freq"], y, "open loop",
                                    {"color": "0.5", "ls": "--", "lw": 1.0}))
        panels.append(Panel(f"assigned f_n = {fn:g} Hz", "frequency (Hz)", ylabel, series, yscale=yscale,
                            vlines=[(fn, "")], hlines=[(-90.0, "")] if phase else [],
                            legend=len(series) <= 8))
    return panels


def figure_closed_loop_frf(study: Study) -> FigureSpec:
    """Fig 11 analogue: the H1 estimates of H11 from the virtual closed-loop hammer tests."""
    sim = study.sim
    cases = closed_loop_cases(sim)
    panels = _group_panels(sim, cases, "H11", "|H11| (m/N)", "log", open_loop_key="H11")
    return FigureSpec("fig11_closed_loop_frf", "Figure 11", "Closed-loop FRFs of the linearised DOF",
                      "H1 estimates of the closed-loop receptance H11 (five hammer hits at DOF 1 of the simulated "
                      "gap rig with the sampled controller), one panel per assigned f_n.",
                      panels, ncols=len(panels), colorbar=_zeta_colorbar(cases))


def _mass_m11(study: Study) -> float:
    if study.modal is not None and "modal/dynamic_stiffness/m" in study.modal:
        return float(study.modal["modal/dynamic_stiffness/m"][0, 0])
    return float("nan")


def figure_closed_loop_assigned(study: Study) -> FigureSpec:
    """Fig 12 analogue: the receptance the controller assigns, 1/(m (s² + f̄ s + ḡ)) (eqs 23–25)."""
    sim = study.sim
    cases = closed_loop_cases(sim)
    m = _mass_m11(study)
    panels = []
    for fn, members in cases.groups:
        series = []
        position = _zeta_position(cases, members)
        for pos, idx in zip(position, members):
            freq = _case(sim, cases.names[idx], "freq")
            if freq is None:
                continue
            s = 2j * np.pi * freq
            omega = 2 * np.pi * fn
            target = 1.0 / (m * (s**2 + 2 * cases.zeta[idx] * omega * s + omega**2))
            series.append(Series(f"assigned_{cases.names[idx]}", freq, np.abs(target),
                                 f"ζ = {100 * cases.zeta[idx]:.3g} %", _family_colour(pos)))
        panels.append(Panel(f"assigned f_n = {fn:g} Hz", "frequency (Hz)", "|H11| (m/N)", series, yscale="log",
                            vlines=[(fn, "")], legend=len(series) <= 8))
    return FigureSpec("fig12_closed_loop_frf_assigned", "Figure 12", "Assigned closed-loop FRFs",
                      f"The single-mode receptance 1/(m(s² + 2ζω_n s + ω_n²)) that eqs (23)–(25) assign, "
                      f"m = m11 = {m:.4g} kg of the dynamic-stiffness fit (modal.h5).", panels, ncols=len(panels), colorbar=_zeta_colorbar(cases))


def figure_closed_loop_phase(study: Study) -> FigureSpec:
    """Fig 14 analogue: phase of the closed-loop H11; the assigned f_n sits near −90°."""
    sim = study.sim
    cases = closed_loop_cases(sim)
    panels = _group_panels(sim, cases, "H11", "phase of H11 (deg)", "linear",
                           open_loop_key="H11", phase=True)
    return FigureSpec("fig14_closed_loop_phase", "Figure 14", "Closed-loop FRF phases",
                      "Unwrapped phase of the closed-loop H11; the assigned natural frequency (vertical line) "
                      "should sit at −90°, and the slope there falls as ζ rises.", panels, ncols=len(panels), colorbar=_zeta_colorbar(cases))


def figure_internal_dynamics(study: Study) -> FigureSpec:
    """Figs 16–17 analogue: closed-loop H13, the internal (un-actuated) dynamics."""
    sim = study.sim
    cases = closed_loop_cases(sim)
    panels = _group_panels(sim, cases, "H13", "|H13| (m/N)", "log", open_loop_key="H13")
    return FigureSpec("fig16_internal_dynamics_H13", "Figures 16–17", "Closed-loop internal dynamics H13",
                      "Receptance from the hammer at DOF 1 to DOF 3 with the controller on: two fixed peaks "
                      "near open-loop modes 1 and 3 and one at the assigned dynamics.", panels, ncols=len(panels), colorbar=_zeta_colorbar(cases))


def _assigned_vs_achieved(sim, name: str, title: str, caption: str) -> FigureSpec:
    """Assigned, predicted and identified f_n and ζ of one sim file, per f_n group; saturation and
    divergence marked (a diverged case has no identified values: its mark sits on the assigned ones)."""
    fa, za = _summary(sim, "fn_assigned"), _summary(sim, "zeta_assigned")
    fi, zi = _summary(sim, "fn_identified"), _summary(sim, "zeta_identified")
    fp, zp = _summary(sim, "fn_predicted"), _summary(sim, "zeta_predicted")
    saturated = np.asarray(_summary(sim, "saturated")).astype(bool)
    diverged = _summary(sim, "diverged")
    diverged = np.zeros_like(saturated) if diverged is None else np.asarray(diverged).astype(bool)
    fn_series, zeta_series = [], []
    for g, value in enumerate(np.unique(np.round(fa, 6))):
        sel = np.isclose(fa, value)
        x = 100 * za[sel]
        colour = f"C{g}"
        tag = f"{value:g}"
        fn_series += [
            Series(f"fn_assigned_{tag}", x, fa[sel], f"{tag} Hz assigned", {"color": colour, "ls": ":", "lw": 1}),
            Series(f"fn_identified_{tag}", x, fi[sel], f"{tag} Hz identified",
                   {"color": colour, "marker": "o", "ls": "none"}),
        ]
        zeta_series += [
            Series(f"zeta_assigned_{tag}", x, 100 * za[sel], f"{tag} Hz assigned", {"color": colour, "ls": ":", "lw": 1}),
            Series(f"zeta_identified_{tag}", x, 100 * zi[sel], f"{tag} Hz identified",
                   {"color": colour, "marker": "o", "ls": "none"}),
        ]
        if fp is not None:
            fn_series.append(Series(f"fn_predicted_{tag}", x, fp[sel], f"{tag} Hz predicted",
                                    {"color": colour, "marker": "x", "ls": "none"}))
        if zp is not None:
            zeta_series.append(Series(f"zeta_predicted_{tag}", x, 100 * zp[sel], f"{tag} Hz predicted",
                                      {"color": colour, "marker": "x", "ls": "none"}))
    if saturated.any():
        ring = {"color": "r", "marker": "o", "ms": 11, "mfc": "none", "ls": "none", "mew": 1.2}
        fn_sat = np.where(np.isfinite(fi), fi, fa)[saturated]
        zeta_sat = 100 * np.where(np.isfinite(zi), zi, za)[saturated]
        fn_series.append(Series("fn_saturated", 100 * za[saturated], fn_sat, "actuator saturated", ring))
        zeta_series.append(Series("zeta_saturated", 100 * za[saturated], zeta_sat, "actuator saturated", ring))
    if diverged.any():
        cross = {"color": "k", "marker": "X", "ms": 9, "ls": "none"}
        fn_series.append(Series("fn_diverged", 100 * za[diverged], fa[diverged], "diverged (not identified)", cross))
        zeta_series.append(Series("zeta_diverged", 100 * za[diverged], 100 * za[diverged],
                                  "diverged (not identified)", cross))
    panels = [Panel("natural frequency", "assigned ζ (%)", "f_n (Hz)", fn_series, legend=False),
              Panel("damping ratio", "assigned ζ (%)", "ζ (%)", zeta_series, legend=True)]
    return FigureSpec(name, "Figure 13", title, caption, panels, ncols=2)


_FIG13_MARKS = ("Dotted: assigned; ×: predicted (sampled loop, filter and actuator included); ●: identified "
                "from the closed-loop H11; red rings: the actuator saturated; black X (on the assigned value): "
                "the case diverged. NaN (not identified) is not drawn.")


def figure_assigned_vs_achieved(study: Study) -> FigureSpec:
    """Fig 13 analogue: assigned, predicted and identified f_n and ζ, per f_n group; saturation marked."""
    return _assigned_vs_achieved(study.sim, "fig13_assigned_vs_achieved", "Assigned against achieved f_n and ζ",
                                 f"Loop of sim.h5 ({loop_settings(study.sim)}). " + _FIG13_MARKS)


def figure_loop_as_built(study: Study) -> FigureSpec:
    """Fig 13 analogue for the loop as built (``sim_loop.h5``: filter and force limit on)."""
    return _assigned_vs_achieved(study.sim_loop, "fig13_loop_as_built", "Assigned against achieved f_n and ζ, "
                                 "the loop as built", f"Loop of sim_loop.h5 ({loop_settings(study.sim_loop)}), "
                                 "to set beside the paper's Figure 13 (saturation at low ζ and high f_n, damping "
                                 "short of the assignment at high ζ). " + _FIG13_MARKS)


_FILTER_PLACE = {"velocity": "differentiated velocities", "sensors": "sensor signals", "command": "command"}


def loop_settings(sim) -> str:
    """The loop of a sim file in words, from its ``sim`` group attributes."""
    attrs = sim.group_attrs("sim")
    words = []
    if attrs.get("rate") is not None:
        words.append("continuous controller" if attrs.get("continuous") else f"{float(attrs['rate']):g} Hz sampled")
    if attrs.get("actuator") is not None:
        words.append(f"{attrs['actuator']} actuator")
    filt = str(attrs.get("filter", "none"))
    words.append("no filter" if filt == "none" else
                 f"filter {filt}" + (f" on the {_FILTER_PLACE.get(str(attrs['filter_place']), attrs['filter_place'])}"
                                         if attrs.get("filter_place") else ""))
    limit = float(attrs.get("force_limit", 0.0) or 0.0)
    words.append(f"force limit {limit:g} N" if limit > 0 else "no force limit")
    return ", ".join(words)


def figure_time_responses(study: Study, near_hz: float = 16.0) -> FigureSpec:
    """Fig 15 analogue: z1, z2, z3 after the strongest hit, the f_n group nearest 16 Hz.

    One row per drawn case (lowest, middle and highest ζ), one column per DOF; the time
    histories are decimated by a whole step to at most :data:`MAX_TIME_POINTS` points.
    """
    sim = study.sim
    cases = closed_loop_cases(sim)
    fn, members = _time_group(cases, near_hz)
    panels = []
    n = 0
    for row, idx in enumerate(members):
        name = cases.names[idx]
        t, x = _case(sim, name, "t"), _case(sim, name, "x")
        if t is None or x is None:
            continue
        step = max(1, int(np.ceil(t.size / MAX_TIME_POINTS)))
        n = x.shape[1]
        for d in range(n):
            series = [Series(f"z{d + 1}_{name}", t[::step], 1e6 * x[::step, d], None,
                             {"color": f"C{d}", "lw": 0.8})]
            panels.append(Panel(f"ζ = {100 * cases.zeta[idx]:.3g} %: z{d + 1}", "time (s)", f"z{d + 1} (µm)",
                                series, legend=False))
    return FigureSpec("fig15_time_responses", "Figure 15", f"Time responses for f_n = {fn:g} Hz",
                      "Displacements of DOFs 1–3 (z = x, T = I) after the strongest hammer hit at DOF 1, for the "
                      "lowest, a middle and the highest assigned ζ: the controlled z1 rings at the assigned mode, "
                      "z2 and z3 carry the internal dynamics.", panels, ncols=max(1, n))
