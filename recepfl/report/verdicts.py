"""Verdicts and text of a report: the headline of the index, the stepped-sine line and the loop as
built beside the paper's observations on Figure 13 (quoted)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .figures_closedloop import FN_THRESHOLD, ZETA_THRESHOLD, loop_settings
from .figures_nonlinear import STEPPED_SINE_TOLERANCE, stepped_sine_check
from .study import Study, _attr_list_text, actuated_text
from .tables import compute_tables, synthesis_error, table_loop_as_built

# ---- the loop as built (sim_loop.h5) beside the paper's Figure 13

#: the paper's observations on Figure 13 (section 6), quoted; keyed by what they are about
PAPER_FIG13 = {
    "saturation": (
        "“Not all the damping values were achievable because, for higher values of natural frequencies and very "
        "low values of damping ratios, the shaker saturated”. At 16 Hz “the minimum achievable damping ratio is "
        "ζ_n = 3.5 %”, at 19 Hz “the minimum damping ratio assignable is ζ_n = 7.5 %”; none is reported at 13.5 Hz."),
    "damping": (
        "At 13.5 Hz “the damping ratio is assigned accurately until 25 %, beyond which value there is a growing "
        "discrepancy”; at 16 Hz “the damping ratios are slightly less than the desired values”; at 19 Hz they "
        "“follow the increasing trend but are not close to the assigned values”."),
    "frequency": (
        "“Successful assignment of the desired natural frequency … is possible in almost all the cases in which a "
        "pole is identified”; at 19 Hz “the controller continues to assign natural frequencies very well”."),
}

#: assigned ζ at or below which the paper calls the damping assigned accurately (13.5 Hz, section 6)
PAPER_ACCURATE_UP_TO = 0.25


def _percent_list(values) -> str:
    return ", ".join(f"{100 * v:.3g}" for v in values) + " %" if len(values) else "none"


def _range_text(values) -> str:
    values = np.asarray(values, float)
    values = values[np.isfinite(values)]
    if not values.size:
        return "–"
    lo, hi = values.min(), values.max()
    return f"{lo:+.0f} %" if np.isclose(lo, hi, atol=0.5) else f"{lo:+.0f} … {hi:+.0f} %"


def loop_as_built(study: Study) -> list[dict]:
    """Per assigned f_n of ``sim_loop.h5``: the ζ that saturate or diverge, and how far the identified
    ζ and f_n fall from the assigned ones (unsaturated, identified cases; in %, negative = short).

    Keys: ``fn``, ``saturated`` and ``diverged`` (assigned ζ, fractions), ``zeta_error_low`` and
    ``zeta_error_high`` (ζ/ζ_assigned − 1 in % for assigned ζ ≤ / > :data:`PAPER_ACCURATE_UP_TO`),
    ``fn_error`` (f_n/f_n,assigned − 1 in %), each an array over those cases.
    """
    t = table_loop_as_built(study)
    fa, za = t["fn_assigned_Hz"].to_numpy(float), t["zeta_assigned"].to_numpy(float)
    sat = t["saturated"].to_numpy(bool)
    div = t["diverged"].to_numpy(bool) if "diverged" in t else np.zeros_like(sat)
    ok = ~sat & ~div & np.isfinite(t["zeta_identified"].to_numpy(float))
    z_err, f_err = t["zeta_error_percent"].to_numpy(float), t["fn_error_percent"].to_numpy(float)
    groups = []
    for value in np.unique(np.round(fa, 6)):
        sel = np.isclose(fa, value)
        low, high = ok & sel & (za <= PAPER_ACCURATE_UP_TO + 1e-9), ok & sel & (za > PAPER_ACCURATE_UP_TO + 1e-9)
        groups.append({"fn": float(value), "saturated": np.sort(za[sel & sat]), "diverged": np.sort(za[sel & div]),
                       "zeta_error_low": z_err[low], "zeta_error_high": z_err[high], "fn_error": f_err[ok & sel]})
    return groups


def paper_comparison(groups: list[dict]) -> list[tuple[str, str, str]]:
    """(observation, the paper's words, ours) for saturation, damping shortfall and natural frequency."""
    sat = "; ".join(f"{g['fn']:g} Hz: " + (f"saturated at ζ = {_percent_list(g['saturated'])}" if len(g["saturated"])
                                          else "none saturated")
                    + (f" (diverged at {_percent_list(g['diverged'])})" if len(g["diverged"]) else "")
                    for g in groups)
    limit = f"{100 * PAPER_ACCURATE_UP_TO:g} %"
    damping = "; ".join(f"{g['fn']:g} Hz: {_range_text(g['zeta_error_low'])} for ζ ≤ {limit}, "
                        f"{_range_text(g['zeta_error_high'])} above" for g in groups)
    freq = "; ".join(f"{g['fn']:g} Hz: {_range_text(g['fn_error'])}" for g in groups)
    return [("saturation at low ζ and high f_n", PAPER_FIG13["saturation"], sat + "."),
            ("damping short of the assignment at high ζ", PAPER_FIG13["damping"],
             "identified ζ / assigned − 1 (unsaturated cases): " + damping + "."),
            ("natural frequency", PAPER_FIG13["frequency"],
             "identified f_n / assigned − 1 (unsaturated cases): " + freq + ".")]


def _cases(n: int) -> str:
    return f"{n} case" if n == 1 else f"{n} cases"


def _loop_as_built_verdict(study: Study) -> "Verdict":
    from ..hypotheses import score, summary_of, verdict

    groups = loop_as_built(study)
    n_sat = sum(len(g["saturated"]) for g in groups)
    n_div = sum(len(g["diverged"]) for g in groups)
    short = np.concatenate([np.r_[g["zeta_error_low"], g["zeta_error_high"]] for g in groups])
    scores = score(summary_of(study.sim_loop))
    text = (f"{loop_settings(study.sim_loop)}: {_cases(n_sat)} saturated, {n_div} diverged; identified ζ "
            f"{_range_text(short)} of the assigned (unsaturated cases). As a hypothesis for the paper's loop, "
            f"scored against its Figure 13 observations point by point: {verdict(scores)} (table below).")
    return Verdict("loop as built", None, text)


def _errors(sim, fn_key: str, zeta_key: str, mask=None):
    """|f_n / assigned − 1| and |ζ / assigned − 1| (fractions) of the cases with finite values (ζ ≥ 1
    assigned: against its slower real pole, :func:`recepfl.control.assigned_reference`)."""
    from ..control import assigned_reference

    fa, za = assigned_reference(np.asarray(sim["sim/summary/fn_assigned"], float),
                                np.asarray(sim["sim/summary/zeta_assigned"], float))
    f = sim.get(f"sim/summary/{fn_key}")
    z = sim.get(f"sim/summary/{zeta_key}")
    if f is None or z is None:
        return np.zeros(0), np.zeros(0)
    ok = np.isfinite(f) & np.isfinite(z) & (za > 0)
    if mask is not None:
        ok &= mask
    return np.abs(np.asarray(f)[ok] / fa[ok] - 1), np.abs(np.asarray(z)[ok] / za[ok] - 1)


def _within(fe, ze, fn_tol, zeta_tol) -> tuple[bool | None, str]:
    if not fe.size:
        return None, "no case identified"
    ok = bool(np.max(fe) <= fn_tol and np.max(ze) <= zeta_tol)
    return ok, (f"f_n within {100 * np.max(fe):.3g} % (threshold {100 * fn_tol:g} %), ζ within "
                f"{100 * np.max(ze):.3g} % (threshold {100 * zeta_tol:g} %) over {_cases(fe.size)}")


def _model_errors(sim):
    """Errors of the design's own prediction (poles_model, the controller's model) against the assignment."""
    from ..control import assigned_poles, assigned_reference
    from ..modal import natural_frequency_damping

    fa, za = np.asarray(sim["sim/summary/fn_assigned"], float), np.asarray(sim["sim/summary/zeta_assigned"], float)
    fe, ze = [], []
    for k in range(fa.size):
        poles = sim.get(f"sim/cases/{k}/poles_model")
        if poles is None or not np.size(poles):
            continue
        mu = assigned_poles(fa[k], za[k])[0]
        f_ref, z_ref = assigned_reference(fa[k], za[k])
        f, z = natural_frequency_damping(poles[np.argmin(np.abs(poles - mu))])
        fe.append(abs(f / f_ref - 1))
        ze.append(abs(z / z_ref - 1))
    return np.asarray(fe), np.asarray(ze)


def _unstable_named(sim) -> list[str]:
    stable = sim.get("sim/summary/design_stable")
    if stable is None:
        stable = sim.get("sim/summary/stable_predicted")
    if stable is None:
        return []
    fa, za = sim["sim/summary/fn_assigned"], sim["sim/summary/zeta_assigned"]
    return [f"{f:g} Hz / ζ {100 * z:g} %" for f, z, s in zip(fa, za, np.asarray(stable, bool)) if not s]


def _closed_loop_verdict(sim, topic: str) -> "Verdict":
    """Identified against assigned (thresholds :data:`FN_THRESHOLD`, :data:`ZETA_THRESHOLD`) and against the
    sampled-data prediction, over the cases that neither saturated nor diverged."""
    sat = np.asarray(sim["sim/summary/saturated"], bool)
    div = sim.get("sim/summary/diverged")
    bad = sat | (np.zeros_like(sat) if div is None else np.asarray(div, bool))
    closing = _errors(sim, "fn_identified", "zeta_identified", ~bad)
    below_gap = sim.get("sim/summary/fn_below_gap")
    judged_below = below_gap is not None and np.isfinite(below_gap).any()
    if judged_below:
        # the thresholds judge the linear loop (hits below the gap); closing the gaps changes the
        # plant, so what those hits show is reported beside it, not judged against the same bar
        ok, below = _within(*_errors(sim, "fn_below_gap", "zeta_below_gap", ~bad), FN_THRESHOLD, ZETA_THRESHOLD)
        if ok is None:
            ok = _within(*closing, FN_THRESHOLD, ZETA_THRESHOLD)[0]
        text = f"{loop_settings(sim)}. Identified against assigned, hits below the gap: {below}"
        if closing[0].size:
            text += (f"; gap-closing hits (reported, not judged: the closed gaps change the plant): f_n within "
                     f"{100 * np.max(closing[0]):.3g} %, ζ within {100 * np.max(closing[1]):.3g} %")
    else:
        ok, text = _within(*closing, FN_THRESHOLD, ZETA_THRESHOLD)
        text = f"{loop_settings(sim)}. Identified (gap-closing hits) against assigned: {text}"
    fe, ze = _errors(sim, "fn_predicted", "zeta_predicted")
    if fe.size:
        text += (f"; the sampled-data prediction itself is off the assignment by up to {100 * np.max(fe):.3g} % in "
                 f"f_n and {100 * np.max(ze):.3g} % in ζ")
    unstable = _unstable_named(sim)
    if unstable:
        text += f"; predicted unstable (no ζ reported): {', '.join(unstable)}"
    if sat.any():
        text += f"; {_cases(int(sat.sum()))} saturated"
    return Verdict(topic, ok, text + ".")


def _compensated_verdict(study: Study) -> "Verdict":
    sim = study.sim_comp
    fe, ze = _model_errors(sim)
    v = _closed_loop_verdict(sim, "compensated design")
    if fe.size:
        pred_ok = bool(np.max(fe) <= 1e-4 and np.max(ze) <= 1e-3)
        def pct(x):
            return "< 10⁻⁷ %" if x < 1e-9 else f"{100 * x:.2g} %"

        v.text = (f"Predicted pole on the controller's model against the assignment: f_n within {pct(np.max(fe))} "
                  f"(threshold 0.01 %), ζ within {pct(np.max(ze))} (threshold 0.1 %) in every case. " + v.text)
        v.ok = bool(pred_ok and v.ok is not False)
    shift = _gap_shift(sim)
    if shift:
        v.text += " " + shift
    return v


def _gap_shift(sim) -> str:
    """The shift of the identified pole that the gap-closing hits cause (against the hits below the gap)."""
    fb, zb = sim.get("sim/summary/fn_below_gap"), sim.get("sim/summary/zeta_below_gap")
    fi, zi = sim.get("sim/summary/fn_identified"), sim.get("sim/summary/zeta_identified")
    if fb is None or fi is None:
        return ""
    ok = np.isfinite(fb) & np.isfinite(fi)
    if not ok.any():
        return ""
    df = 100 * (np.asarray(fi)[ok] / np.asarray(fb)[ok] - 1)
    dz = 100 * (np.asarray(zi)[ok] / np.asarray(zb)[ok] - 1)
    return (f"Closing the gaps shifts the identified pole by {df.min():+.2g} … {df.max():+.2g} % in f_n and "
            f"{dz.min():+.2g} … {dz.max():+.2g} % in ζ (per case in Figure 13 and the table): the filtered coupling "
            f"cancellation is not exact, so DOF {actuated_text(sim)} feels the gap.")


def next_step(study: Study) -> str:
    """One short paragraph: what to do next, from the verdicts."""
    words = []
    if study.zerodyn is not None:
        attrs = study.zerodyn.group_attrs("zerodyn")
        dofs = ", ".join(str(d) for d in _attr_list_text(attrs.get("actuated_dofs"))) or "1"
        if bool(attrs.get("stable")):
            words.append(f"Zero dynamics stable over every amplitude: safe to switch the controller on at DOF {dofs}.")
        else:
            words.append(f"Zero dynamics UNSTABLE: do not switch the controller on at DOF {dofs}; actuate another DOF "
                         "(recepfl zerodyn --actuated-dofs) or add damping to the internal dynamics first.")
    if study.sim is not None:
        fe, ze = _errors(study.sim, "fn_predicted", "zeta_predicted")
        if ze.size and np.max(ze) > ZETA_THRESHOLD:
            words.append(f"The paper's gains miss ζ by up to {100 * np.max(ze):.3g} % once sampled (and more with a "
                         "filter in the loop): run the loop with recepfl simulate --design compensated.")
    if study.sim_comp is not None:
        unstable = _unstable_named(study.sim_comp)
        if unstable:
            words.append(f"The compensated design cannot stabilise {', '.join(unstable)} in that loop (the filtered "
                         "coupling cancellation destabilises an internal mode): assign more damping there, "
                         "or take the filter off the coupling channels.")
        else:
            words.append("Every case of the compensated design is predicted stable.")
    return " ".join(words)


@dataclass
class Verdict:
    topic: str
    ok: bool | None  # None: no verdict (file missing)
    text: str


def verdicts(study: Study, tables: dict | None = None) -> list[Verdict]:
    """The headline of the index: fitted modes and fit quality, zero-dynamics stability, closed loop."""
    tables = tables if tables is not None else compute_tables(study)[0]
    out = []
    if study.modal is not None:
        modal = study.modal
        modes = ", ".join(f"{fn:.3f} Hz (ζ = {100 * z:.2f} %)" for fn, z in zip(modal["modal/fn"], modal["modal/zeta"]))
        text = f"{modal['modal/poles'].size} modes fitted: {modes}."
        ok = True
        if study.frf is not None:
            err = synthesis_error(study)
            ok = bool(np.max(err) < 0.1)
            text += f" Synthesis error against the measured FRFs: max {100 * np.max(err):.2g} % (normalised, in band)."
        warnings = _attr_list_text(modal.group_attrs("modal").get("warnings"))
        if warnings:
            text += " Fit warnings: " + "; ".join(warnings)
        out.append(Verdict("modal fit", ok, text))
    else:
        out.append(Verdict("modal fit", None, "modal.h5 missing: no modal fit."))
    if study.zerodyn is not None:
        attrs = study.zerodyn.group_attrs("zerodyn")
        stable = bool(attrs.get("stable"))
        max_re = float(attrs.get("max_real_part"))
        worst = float(attrs.get("worst_amplitude"))
        amp = study.zerodyn["zerodyn/amplitude"]
        text = (f"Zero dynamics {'STABLE' if stable else 'UNSTABLE'} over X = {1e3 * amp.min():.3g}–"
                f"{1e3 * amp.max():.3g} mm ({amp.size} amplitudes): max Re λ = {max_re:.4g} rad/s at X = "
                f"{1e3 * worst:.4g} mm, margin {-max_re:.4g} rad/s")
        if attrs.get("min_damping_ratio") is not None:
            text += f", least damping ratio {100 * float(attrs['min_damping_ratio']):.3g} %"
        if float(attrs.get("real_zero_max", -np.inf)) >= 0:
            text += (f"; a real zero-dynamics pole in the right half-plane at {float(attrs['real_zero_max']):.4g} rad/s "
                     "(non-minimum phase: is the actuated DOF measured where it is driven?)")
        zd_table = tables.get("zero_dynamics_per_amplitude")
        if zd_table is not None and "rfp_vs_exact_max_rel_diff" in zd_table:
            diff = zd_table["rfp_vs_exact_max_rel_diff"].to_numpy(float)
            if np.isfinite(diff).any():
                from ..api.zerodyn import AGREEMENT

                fitted = f"({int(np.isfinite(diff).sum())} of {diff.size} amplitudes fitted)"
                text += (f"; the paper's RFP poles agree with the exact ones within {100 * np.nanmax(diff):.2g} % {fitted}"
                         if np.nanmax(diff) <= AGREEMENT else
                         f"; the paper's RFP poles DIFFER from the exact ones by up to {100 * np.nanmax(diff):.2g} % "
                         f"{fitted}: the cross-check fails, the verdict rests on the exact poles alone")
        out.append(Verdict("zero dynamics", stable, text + "."))
    else:
        out.append(Verdict("zero dynamics", None, "zerodyn.h5 missing: no stability verdict."))
    if study.robust is not None:
        from .figures_robust import robust_verdict

        out.append(robust_verdict(study))
    if study.sim is not None and "closed_loop_assigned_vs_achieved" in tables:
        out.append(_closed_loop_verdict(study.sim, "assigned dynamics"))
    else:
        out.append(Verdict("assigned dynamics", None, "sim.h5 missing: no closed-loop results."))
    if study.sim_loop is not None:
        out.append(_loop_as_built_verdict(study))
    if study.sim_comp is not None:
        out.append(_compensated_verdict(study))
    if study.files.get("controller") is not None:
        from .exported import exported_verdict

        out.append(Verdict("exported controller", *exported_verdict(study)))
    return out



def stepped_sine_text(study: Study) -> tuple[bool, str]:
    """(within the bar, one line): the relative magnitude differences of the check at each amplitude."""
    check = stepped_sine_check(study)
    gap = float(study.sweep.group_attrs("sweep").get("gap", np.nan))
    j, d = check.column, check.force_label
    driven = np.abs(np.abs(check.H[:, j]) / np.abs(check.H_df[:, j]) - 1)
    ok = bool(np.all(check.magnitude_error < STEPPED_SINE_TOLERANCE))
    points = "; ".join(f"X = {x / gap:.3g} g at {f:.3f} Hz: {100 * e:.2f} % (H{d}{d} {100 * h:.2f} %)"
                       for x, f, e, h in zip(check.amplitude, check.freq, check.magnitude_error, driven))
    text = (f"Amplitude-controlled stepped sine of the open-loop rig ({check.rig or 'rig file'}, force at DOF {d}) "
            f"at the describing-function resonance of the nonlinear mode against H_nl(X) of the sweep: largest "
            f"relative magnitude difference over the column {points}; "
            f"{'within' if ok else 'NOT within'} the {100 * STEPPED_SINE_TOLERANCE:g} % bar.")
    if check.sticks.any():
        text += f" Friction would stick {int(check.sticks.sum())} time(s) (not modelled by the describing function)."
    return ok, text
