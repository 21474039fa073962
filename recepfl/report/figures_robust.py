"""How sure is the verdict (robust.h5, docs/robust.md): spread of f_n and ζ, the zero-dynamics
margin band beside Figure 9, the predicted closed-loop ζ spread beside Figure 13, and the
verdict line with P(zero dynamics unstable) and its interval."""

from __future__ import annotations

import numpy as np

from .spec import AMPLITUDE_AXIS, FigureSpec, Panel, Series, gap_line
from .study import Study

#: the band drawn: the 5 % and 95 % quantiles (levels of /robust/summary/levels)
LOW, HIGH = 0.05, 0.95


def _level(robust, value: float) -> int:
    levels = np.asarray(robust["robust/summary/levels"], float)
    hit = np.flatnonzero(np.isclose(levels, value))
    if hit.size == 0:
        raise ValueError(f"robust.h5 has no {100 * value:g} % quantile")
    return int(hit[0])


def _method_text(robust) -> str:
    a = robust.group_attrs("robust")
    how = (f"coherence noise model of H1, n = {a.get('averages')}" if a.get("method") == "coherence"
           else "bootstrap over the hits")
    return f"{a.get('valid')} of {a.get('samples')} plausible tests ({how}, seed {a.get('seed')})"


def figure_robust_modal(study: Study) -> FigureSpec:
    """f_n and ζ of every mode over the population: 5 %, median and 95 % quantiles against the nominal fit."""
    r = study.robust
    lo, mid, hi = (_level(r, v) for v in (LOW, 0.5, HIGH))
    modes = np.arange(1, r["robust/modal/nominal_fn"].size + 1, dtype=float)
    panels = []
    for name, unit, scale, title in (("fn", "f_n − nominal (mHz)", 1e3, "natural frequency"),
                                      ("zeta", "ζ − nominal (% points)", 100.0, "damping ratio")):
        q = (r[f"robust/summary/{name}"] - r[f"robust/modal/nominal_{name}"][None, :]) * scale
        panels.append(Panel(title, "mode", unit, [
            Series(f"{name}_q05", modes, q[lo], "5 %", {"marker": "v", "ls": "none", "color": "C0"}),
            Series(f"{name}_median", modes, q[mid], "median", {"marker": "o", "ls": "none", "color": "C1"}),
            Series(f"{name}_q95", modes, q[hi], "95 %", {"marker": "^", "ls": "none", "color": "C0"}),
        ], hlines=[(0.0, "nominal")], xlim=(0.5, modes.size + 0.5)))
    nominal = ", ".join(f"{f:.4f} Hz / {100 * z:.3f} %" for f, z in
                        zip(r["robust/modal/nominal_fn"], r["robust/modal/nominal_zeta"]))
    return FigureSpec("robust_modal_spread", "robust.h5", "Spread of the fitted modes",
                      f"f_n and ζ of each mode over {_method_text(r)}, as deviations from the fit of the measured "
                      f"FRFs ({nominal}): the 5 %, 50 % and 95 % quantiles.", panels, ncols=2)


def figure_robust_margin(study: Study) -> FigureSpec:
    """Beside Figure 9: the zero-dynamics margin −max Re λ over X, median and 5–95 % band."""
    r = study.robust
    lo, mid, hi = (_level(r, v) for v in (LOW, 0.5, HIGH))
    X = 1e3 * r["robust/zerodyn/amplitude"]
    q = r["robust/summary/margin"]
    series = [Series("margin_q05", X, q[lo], "5 %", {"ls": "--", "color": "C0"}),
              Series("margin_median", X, q[mid], "median", {"color": "C0", "lw": 1.6}),
              Series("margin_q95", X, q[hi], "95 %", {"ls": "--", "color": "C0"}),
              Series("margin_nominal", X, r["robust/zerodyn/nominal_margin"], "measured FRF",
                     {"ls": ":", "color": "k"})]
    a = r.group_attrs("robust")
    vlines = gap_line(a.get("gap"))
    return FigureSpec(
        "fig09_robust_zero_dynamics_margin", "Figure 9", "Zero-dynamics stability margin over amplitude, with its spread",
        f"−max Re λ of the zero-dynamics poles (rad/s; > 0 is stable) against X over {_method_text(r)}: median and "
        f"5–95 % band, and the measured FRF's own fit. P(unstable at some X) = {float(a.get('p_unstable')):.3g} "
        f"(95 % interval {float(a.get('p_unstable_low')):.3g}–{float(a.get('p_unstable_high')):.3g}).",
        [Panel("margin of the zero dynamics", AMPLITUDE_AXIS, "−max Re λ (rad/s)", series, xscale="log",
               vlines=vlines, hlines=[(0.0, "")]),
         Panel("its spread about the measured FRF's", AMPLITUDE_AXIS, "quantile − measured (rad/s)",
               [Series(f"{s.key}_spread", X, s.y - r["robust/zerodyn/nominal_margin"], s.label, s.style)
                for s in series[:3]], xscale="log", vlines=vlines, hlines=[(0.0, "")])], ncols=2)


def figure_robust_closed_loop(study: Study) -> FigureSpec:
    """Beside Figure 13: the predicted closed-loop ζ over the population, per assigned f_n."""
    r = study.robust
    if "robust/summary/cl_zeta" not in r:
        raise ValueError("robust.h5 has no closed-loop prediction (run recepfl robust --closed-loop)")
    lo, mid, hi = (_level(r, v) for v in (LOW, 0.5, HIGH))
    fa, za = r["robust/control/fn_assigned"], r["robust/control/zeta_assigned"]
    q = r["robust/summary/cl_zeta"]
    series, relative = [], []
    for k, value in enumerate(np.unique(np.round(fa, 6))):
        sel = np.flatnonzero(np.isclose(fa, value))
        sel = sel[np.argsort(za[sel])]
        colour = f"C{k}"
        series.append(Series(f"zeta_median_{value:g}", 100 * za[sel], 100 * q[mid, sel], f"{value:g} Hz median",
                             {"marker": "o", "ms": 3, "color": colour}))
        for tag, row in (("q05", lo), ("q95", hi)):
            series.append(Series(f"zeta_{tag}_{value:g}", 100 * za[sel], 100 * q[row, sel], None,
                                 {"ls": "--", "color": colour}))
            relative.append(Series(f"zeta_{tag}_{value:g}_relative", 100 * za[sel], 100 * (q[row, sel] / q[mid, sel] - 1),
                                   f"{value:g} Hz" if tag == "q05" else None, {"ls": "--", "color": colour}))
    line = 100 * np.array([za.min(), za.max()])
    series.append(Series("assigned", line, line, "assigned", {"color": "0.6", "lw": 0.8}))
    spread = (q[hi] - q[lo]) / np.where(q[mid] > 0, q[mid], np.nan)
    return FigureSpec(
        "fig13_robust_closed_loop_zeta", "Figure 13", "Predicted closed-loop damping, with its spread",
        f"ζ of the assigned mode from the sampled-data prediction (gaps open) with each sample's gains, over "
        f"{_method_text(r)}: median and 5–95 % (dashed) per assigned f_n; the 5–95 % width is at most "
        f"{100 * np.nanmax(spread):.2g} % of the median.",
        [Panel("assigned against predicted ζ", "assigned ζ (%)", "predicted ζ (%)", series),
         Panel("5 % and 95 % quantiles about the median", "assigned ζ (%)", "quantile / median − 1 (%)",
               relative, hlines=[(0.0, "")])], ncols=2)


def robust_verdict(study: Study):
    """The verdict line: P(zero dynamics unstable at some amplitude) with its interval, and the spreads."""
    from .verdicts import Verdict

    r = study.robust
    a = r.group_attrs("robust")
    k, n = int(a.get("n_unstable", 0)), int(a.get("valid", 0))
    lo, hi = _level(r, LOW), _level(r, HIGH)
    fn = (r["robust/summary/fn"][hi] - r["robust/summary/fn"][lo]) / r["robust/modal/nominal_fn"]
    zeta = (r["robust/summary/zeta"][hi] - r["robust/summary/zeta"][lo]) / r["robust/modal/nominal_zeta"]
    text = (f"Over {_method_text(r)}: P(zero dynamics unstable at some amplitude) = {k / n if n else float('nan'):.3g} "
            f"({k} of {n}; {100 * float(a.get('confidence', 0.95)):.0f} % interval (Clopper–Pearson) "
            f"{100 * float(a.get('p_unstable_low')):.3g}–{100 * float(a.get('p_unstable_high')):.3g} %); 5–95 % width "
            f"of f_n {100 * np.nanmax(fn):.2g} % and of ζ {100 * np.nanmax(zeta):.2g} % of the nominal (widest mode); "
            f"smallest 5 % margin {np.nanmin(r['robust/summary/margin'][lo]):.3g} rad/s")
    if "robust/closed_loop/p_unstable" in r:
        p = np.asarray(r["robust/closed_loop/p_unstable"], float)
        text += f"; predicted closed loop unstable in {int(np.count_nonzero(p > 0))} of {p.size} cases for some sample"
    if int(a.get("failed", 0)):
        text += f"; {int(a['failed'])} sample(s) could not be fitted"
    return Verdict("robustness of the zero dynamics", k == 0 and n > 0, text + ".")
