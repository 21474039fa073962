"""Figures of the closed loop (paper section 6, sim.h5 and sim_loop.h5): Figs 11–17 analogues."""

from __future__ import annotations

import numpy as np

from .spec import MAX_TIME_POINTS, FigureSpec, Panel, Series, _family_colour
from .study import (ClosedLoop, Study, _attr_list, _case, _summary, _time_group, actuated_text,
                    closed_loop_cases)

def _zeta_position(cases: ClosedLoop, members) -> np.ndarray:
    """Colour positions in [0, 1] of the members' ζ over the whole matrix (one scale for all panels)."""
    finite = cases.zeta[np.isfinite(cases.zeta)]
    lo, span = (finite.min(), max(np.ptp(finite), 1e-12)) if finite.size else (0.0, 1.0)
    return (cases.zeta[members] - lo) / span


def _zeta_colorbar(cases: ClosedLoop) -> dict:
    finite = cases.zeta[np.isfinite(cases.zeta)]
    return {"label": "assigned ζ (%)", "vmin": 100 * finite.min(), "vmax": 100 * finite.max(), "log": False}


#: the sim files of a study drawn side by side: (file, short label)
VARIANTS = (("sim", "ideal loop, paper's design"), ("sim_loop", "loop as built, paper's design"),
            ("sim_comp", "loop as built, compensated design"))
#: the same, short enough for a panel title
_SHORT = {"sim": "ideal", "sim_loop": "as built, paper", "sim_comp": "as built, compensated"}


def variants(study: Study) -> list[tuple[str, str, object]]:
    """(file name, short label, read sim file) of the closed-loop runs present, ideal loop first."""
    return [(key, label, study.files[key]) for key, label in VARIANTS if study.files.get(key) is not None]


def _variant_note(study: Study) -> str:
    rows = [f"{label} ({key}.h5: {loop_settings(sim)})" for key, label, sim in variants(study)]
    return "Rows: " + "; ".join(rows) + "." if len(rows) > 1 else f"Loop: {loop_settings(study.sim)}."


def _variant_panels(study: Study, quantity, ylabel, yscale, open_loop_key=None, phase=False):
    """The panels of every variant, one row each (one column per assigned f_n)."""
    panels = []
    many = len(variants(study)) > 1
    for key, _, sim in variants(study):
        cases = closed_loop_cases(sim)
        for fn, panel in zip((g[0] for g in cases.groups),
                             _group_panels(sim, cases, quantity, ylabel, yscale, open_loop_key, phase, open_sim=study.sim)):
            if many:
                panel.title = f"{_SHORT[key]}: f_n = {fn:g} Hz"
            panels.append(panel)
    return panels


def _group_panels(sim, cases: ClosedLoop, quantity, ylabel, yscale, open_loop_key=None, phase=False, open_sim=None):
    open_sim = sim if open_sim is None else open_sim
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
        if open_loop_key and "sim/open_loop/freq" in open_sim and f"sim/open_loop/{open_loop_key}" in open_sim:
            H = open_sim[f"sim/open_loop/{open_loop_key}"]
            y = np.degrees(np.unwrap(np.angle(H))) if phase else np.abs(H)
            series.insert(0, Series(f"open_loop_{fn:g}", open_sim["sim/open_loop/freq"], y, "open loop",
                                    {"color": "0.5", "ls": "--", "lw": 1.0}))
        panels.append(Panel(f"assigned f_n = {fn:g} Hz", "frequency (Hz)", ylabel, series, yscale=yscale,
                            vlines=[(fn, "assigned f_n")], hlines=[(-90.0, "−90°")] if phase else [],
                            legend=len(series) <= 8))
    return panels


def _loop_dofs(study: Study) -> tuple[int, int]:
    """(hit DOF, internal DOF) of sim.h5, as the rig file numbers them."""
    attrs = study.sim.group_attrs("sim")
    return int(attrs.get("hammer_dof", 1)), int(attrs.get("internal_dof", 3))


def zero_dynamics_hz(study: Study) -> str:
    """Where the zero dynamics lie, in words: from zerodyn.h5 when it is of the loop's actuated DOFs
    (each pole's range of frequency over the swept amplitudes), else the reference rig's values,
    named as such."""
    zd = study.zerodyn
    if zd is not None and "zerodyn/poles" in zd and study.sim is not None:
        actuated = _attr_list(zd.group_attrs("zerodyn").get("actuated_dofs")) or [1]
        loop = _attr_list(study.sim.group_attrs("sim").get("actuated_dofs")) or [1]   # as actuated_text
        poles = np.asarray(zd["zerodyn/poles"])
        if actuated == loop and poles.size:
            f = np.abs(poles.imag) / (2 * np.pi)
            ranges = sorted((float(np.nanmin(col)), float(np.nanmax(col))) for col in f.T if np.isfinite(col).any())
            parts = [f"{lo:.3g} Hz" if f"{lo:.3g}" == f"{hi:.3g}" else f"{lo:.3g}–{hi:.3g} Hz" for lo, hi in ranges]
            text = parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]
            return f"{text} in zerodyn.h5, over the swept amplitudes"
    return "on the reference rig 10.4–12.1 Hz, moving with the gap state, and 15.3 Hz"


def figure_closed_loop_frf(study: Study) -> FigureSpec:
    """Fig 11 analogue: the H1 estimates of H11 from the virtual closed-loop hammer tests."""
    cases = closed_loop_cases(study.sim)
    hit, _ = _loop_dofs(study)
    H = f"H{hit}{hit}"
    panels = _variant_panels(study, "H11", f"|{H}| (m/N)", "log", open_loop_key="H11")
    return FigureSpec("fig11_closed_loop_frf", "Figure 11", "Closed-loop FRFs of the linearised DOF",
                      f"What it shows: H1 estimates of the closed-loop receptance {H} from five hammer hits at "
                      f"DOF {hit} of the simulated rig (the hits close the gaps), one column per assigned f_n, the open "
                      "loop dashed. " + _variant_note(study) + " What to look for: one peak at the assigned f_n "
                      "(vertical line) that widens as ζ rises. A second, sharp peak at a zero-dynamics frequency "
                      f"({zero_dynamics_hz(study)}) is the internal mode leaking into {H} because the sampled and "
                      "filtered coupling cancellation lags; with a filter in the loop the paper's gains also move the "
                      "peak itself (f_n up, ζ short), which the compensated design puts back. With the compensated "
                      f"design at high ζ |{H}| rises below the assigned f_n: the assigned pair is exact, but the "
                      "filter's real closed-loop pole is left where it falls and shows there.",
                      panels, ncols=len(cases.groups), colorbar=_zeta_colorbar(cases))


def _mass_at(study: Study, dof: int) -> float:
    """m_dd of the dynamic-stiffness fit at DOF ``dof`` (a label of the model); NaN without one."""
    modal = study.modal
    if modal is None or "modal/dynamic_stiffness/m" not in modal:
        return float("nan")
    # a file without /modal/dofs: its first DOF, as the report took it before
    dofs = np.asarray(modal["modal/dofs"]).astype(int).tolist() if "modal/dofs" in modal else [dof]
    if dof not in dofs:
        return float("nan")
    i = dofs.index(dof)
    return float(modal["modal/dynamic_stiffness/m"][i, i])


def figure_closed_loop_assigned(study: Study) -> FigureSpec:
    """Fig 12 analogue: the receptance the controller assigns, 1/(m (s² + f̄ s + ḡ)) (eqs 23–25)."""
    sim = study.sim
    cases = closed_loop_cases(sim)
    hit, _ = _loop_dofs(study)
    m = _mass_at(study, hit)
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
        panels.append(Panel(f"assigned f_n = {fn:g} Hz", "frequency (Hz)", f"|H{hit}{hit}| (m/N)", series,
                            yscale="log", vlines=[(fn, "")], legend=len(series) <= 8))
    return FigureSpec("fig12_closed_loop_frf_assigned", "Figure 12", "The assigned target (analytic, not a simulation)",
                      f"What it shows: the single-mode receptance 1/(m(s² + 2ζω_n s + ω_n²)) that eqs (23)–(25) "
                      f"assign, m = m{hit}{hit} = {m:.4g} kg of the dynamic-stiffness fit (modal.h5) — the target, computed, "
                      "not the paper's numerical simulation (its Fig. 12; the simulations here are Figure 11). "
                      "What to look for: set Figure 11 beside it; where they differ, the loop missed the target.",
                      panels, ncols=len(panels), colorbar=_zeta_colorbar(cases))


def figure_closed_loop_phase(study: Study) -> FigureSpec:
    """Fig 14 analogue: phase of the closed-loop H11; the assigned f_n sits near −90°."""
    cases = closed_loop_cases(study.sim)
    hit, _ = _loop_dofs(study)
    panels = _variant_panels(study, "H11", f"phase of H{hit}{hit} (deg)", "linear", open_loop_key="H11", phase=True)
    return FigureSpec("fig14_closed_loop_phase", "Figure 14", "Closed-loop FRF phases",
                      f"What it shows: the unwrapped phase of the closed-loop H{hit}{hit}. " + _variant_note(study) +
                      " What to look for: the phase crosses −90° (horizontal line) at the assigned natural "
                      "frequency (vertical line) and its slope there falls as ζ rises; a crossing elsewhere is a "
                      f"missed f_n, a local wiggle at a zero-dynamics frequency ({zero_dynamics_hz(study)}) the "
                      "leaked internal mode.",
                      panels, ncols=len(cases.groups), colorbar=_zeta_colorbar(cases))


def figure_internal_dynamics(study: Study) -> FigureSpec:
    """Figs 16–17 analogue: closed-loop H13, the internal (un-actuated) dynamics."""
    cases = closed_loop_cases(study.sim)
    hit, internal = _loop_dofs(study)
    panels = _variant_panels(study, "H13", f"|H{hit}{internal}| (m/N)", "log", open_loop_key="H13")
    return FigureSpec("fig16_internal_dynamics_H13", "Figures 16–17", f"Closed-loop internal dynamics H{hit}{internal}",
                      f"What it shows: the receptance from the hammer at DOF {hit} to DOF {internal} with the controller "
                      "on. " + _variant_note(study) + " What to look for: peaks that stay put whatever the "
                      f"assignment — the zero-dynamics frequencies (the structure with DOF {hit} held; "
                      f"{zero_dynamics_hz(study)}), not open-loop modes — and one that follows the "
                      "assigned f_n. Fixed peaks that grow or sharpen from row to row mean a less damped internal "
                      "mode.", panels, ncols=len(cases.groups), colorbar=_zeta_colorbar(cases))


def _assigned_vs_achieved(sim, name: str, title: str, caption: str) -> FigureSpec:
    """Assigned, predicted and identified f_n and ζ of one sim file, per f_n group; saturation and
    divergence marked (a diverged case has no identified values: its mark sits on the assigned ones)."""
    fa, za = _summary(sim, "fn_assigned"), _summary(sim, "zeta_assigned")
    fi, zi = _summary(sim, "fn_identified"), _summary(sim, "zeta_identified")
    fp, zp = _summary(sim, "fn_predicted"), _summary(sim, "zeta_predicted")
    saturated = np.asarray(_summary(sim, "saturated")).astype(bool)
    diverged = _summary(sim, "diverged")
    diverged = np.zeros_like(saturated) if diverged is None else np.asarray(diverged).astype(bool)
    fb, zb = _summary(sim, "fn_below_gap"), _summary(sim, "zeta_below_gap")
    fn_series, zeta_series, fn_err, zeta_err = [], [], [], []
    with np.errstate(invalid="ignore", divide="ignore"):
        for g, value in enumerate(np.unique(np.round(fa, 6))):
            sel = np.isclose(fa, value)
            x = 100 * za[sel]
            colour = f"C{g}"
            tag = f"{value:g}"
            for key, f, z, label, mark in (("identified", fi, zi, "identified", "o"), ("predicted", fp, zp, "predicted", "x"),
                                            ("below_gap", fb, zb, "identified, hits below the gap", "D")):
                if f is None or z is None or not np.isfinite(f[sel]).any():
                    continue
                style = {"color": colour, "marker": mark, "ls": "none", "ms": 4 if mark == "D" else 6}
                if mark == "D":
                    style["mfc"] = "none"
                fn_err.append(Series(f"fn_error_{key}_{tag}", x, 100 * (f[sel] / value - 1), f"{tag} Hz {label}", style))
                zeta_err.append(Series(f"zeta_error_{key}_{tag}", x, 100 * (z[sel] / za[sel] - 1),
                                       f"{tag} Hz {label}", style))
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
              Panel("damping ratio", "assigned ζ (%)", "ζ (%)", zeta_series, legend=True),
              Panel("f_n error", "assigned ζ (%)", "f_n / assigned − 1 (%)", fn_err, legend=False,
                    hlines=[(0.0, ""), (100 * FN_THRESHOLD, f"±{100 * FN_THRESHOLD:g} %"), (-100 * FN_THRESHOLD, "")]),
              Panel("ζ error", "assigned ζ (%)", "ζ / assigned − 1 (%)", zeta_err, legend=False,
                    hlines=[(0.0, ""), (100 * ZETA_THRESHOLD, f"±{100 * ZETA_THRESHOLD:g} %"), (-100 * ZETA_THRESHOLD, "")])]
    return FigureSpec(name, "Figure 13", title, caption, panels, ncols=2)


#: the thresholds of the verdicts (issue 15): identified against assigned, below the gap
FN_THRESHOLD = 0.003
ZETA_THRESHOLD = 0.03


_FIG13_MARKS = ("Dotted: assigned; ×: predicted (the sampled loop as built, gaps open); ●: identified from the "
                "closed-loop driving-point FRF of the gap-closing hits; ◇: identified from hits small enough "
                "to keep the gaps "
                "open (when run); red rings: the actuator saturated; black X (on the assigned value): the case "
                "diverged. A case predicted unstable has no identified value. Lower panels: the relative errors, "
                "with the verdict thresholds (f_n ±0.3 %, ζ ±3 %). What to look for: × on the dotted line "
                "means the design hits its target in the loop as built; ● on × means the simulation agrees "
                "with the prediction; the gap between ◇ and ● is what the nonlinearity adds.")


def figure_assigned_vs_achieved(study: Study) -> FigureSpec:
    """Fig 13 analogue: assigned, predicted and identified f_n and ζ, per f_n group; saturation marked."""
    return _assigned_vs_achieved(study.sim, "fig13_assigned_vs_achieved", "Assigned against achieved f_n and ζ",
                                 f"Loop of sim.h5 ({loop_settings(study.sim)}). " + _FIG13_MARKS)


def figure_compensated(study: Study) -> FigureSpec:
    """Fig 13 analogue for the compensated design in the loop as built (``sim_comp.h5``)."""
    return _assigned_vs_achieved(study.sim_comp, "fig13_compensated", "Assigned against achieved f_n and ζ, "
                                 "the compensated design", f"Loop of sim_comp.h5 ({loop_settings(study.sim_comp)}), "
                                 f"gains on DOF {actuated_text(study.sim_comp)} solved from the sampled "
                                 "characteristic equation of that loop. "
                                 + _FIG13_MARKS)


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
    if filt == "none":
        words.append("no filter")
    else:
        import re

        parsed = re.match(r"[a-z]+(\d+)\D+([\d.]+)", filt)   # "butter1@21Hz" of older files
        order = int(attrs.get("filter_order", parsed.group(1) if parsed else 1))
        ordinal = {1: "first", 2: "second", 3: "third", 4: "fourth"}.get(order, f"order-{order}")
        cutoff = float(attrs.get("filter_cutoff", parsed.group(2) if parsed else np.nan))
        place = _FILTER_PLACE.get(str(attrs.get("filter_place", "")), str(attrs.get("filter_place", "")))
        words.append(f"{ordinal}-order {cutoff:g} Hz Butterworth" + (f" on the {place}" if place else ""))
    if str(attrs.get("design", "paper")) != "paper":   # the paper's design goes without saying
        words.append(f"{attrs['design']} design")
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
    hit, _ = _loop_dofs(study)
    panels = []
    n = 0
    peak = None   # max |z| of each DOF over the drawn cases: what the caption says of them is read off these
    for row, idx in enumerate(members):
        name = cases.names[idx]
        t, x = _case(sim, name, "t"), _case(sim, name, "x")
        if t is None or x is None:
            continue
        step = max(1, int(np.ceil(t.size / MAX_TIME_POINTS)))
        n = x.shape[1]
        case_peak = np.max(np.abs(x), axis=0)
        peak = case_peak if peak is None else np.maximum(peak, case_peak)
        for d in range(n):
            series = [Series(f"z{d + 1}_{name}", t[::step], 1e6 * x[::step, d], None,
                             {"color": f"C{d}", "lw": 0.8})]
            panels.append(Panel(f"ζ = {100 * cases.zeta[idx]:.3g} %: z{d + 1}", "time (s)", f"z{d + 1} (µm)",
                                series, legend=False))
    larger = ([d + 1 for d in range(n) if d + 1 != hit and peak[d] > peak[hit - 1]]
              if peak is not None and 0 < hit <= n else [])
    if larger:
        names = ", ".join(f"z{d}" for d in larger)
        others = (f"{names} {'is' if len(larger) == 1 else 'are'} larger than z{hit} here, the opposite of the "
                  f"paper's Fig. 15: the controller acts at DOF {actuated_text(sim)} only, so z{hit} drives the "
                  "other DOFs through the rig's own springs into the lightly damped zero dynamics "
                  f"({zero_dynamics_hz(study)}); they ring longer and larger than the controlled DOF.")
    else:
        others = f"The other DOFs stay below z{hit} here, as in the paper's Fig. 15."
    return FigureSpec("fig15_time_responses", "Figure 15", f"Time responses for f_n = {fn:g} Hz",
                      f"What it shows: displacements of DOFs 1–{n} (z = x, T = I) after the strongest hammer hit at "
                      f"DOF {hit} (ideal loop), for the lowest, a middle and the highest assigned ζ. What to look for: "
                      f"z{hit} rings at the assigned mode and decays at the assigned ζ. " + others +
                      " Decaying responses of the other DOFs show stable zero dynamics.",
                      panels, ncols=max(1, n))
