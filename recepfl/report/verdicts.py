"""Verdicts and text of a report: the headline of the index, the stepped-sine line and the loop as
built beside the paper's observations on Figure 13 (quoted)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .figures_closedloop import loop_settings
from .figures_nonlinear import STEPPED_SINE_TOLERANCE, stepped_sine_check
from .study import Study, _attr_list_text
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


def _loop_as_built_verdict(study: Study) -> "Verdict":
    groups = loop_as_built(study)
    n_sat = sum(len(g["saturated"]) for g in groups)
    n_div = sum(len(g["diverged"]) for g in groups)
    short = np.concatenate([np.r_[g["zeta_error_low"], g["zeta_error_high"]] for g in groups])
    text = (f"{loop_settings(study.sim_loop)}: {n_sat} case(s) saturated, {n_div} diverged; identified ζ "
            f"{_range_text(short)} of the assigned (unsaturated cases). Beside the paper's Figure 13 below; "
            "no pass/fail.")
    return Verdict("loop as built", None, text)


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
        zd_table = tables.get("zero_dynamics_per_amplitude")
        if zd_table is not None and "rfp_vs_exact_max_rel_diff" in zd_table:
            diff = zd_table["rfp_vs_exact_max_rel_diff"].to_numpy(float)
            if np.isfinite(diff).any():
                text += (f"; the paper's RFP poles agree with the exact ones within {100 * np.nanmax(diff):.2g} % "
                         f"({int(np.isfinite(diff).sum())} of {diff.size} amplitudes fitted)")
        out.append(Verdict("zero dynamics", stable, text + "."))
    else:
        out.append(Verdict("zero dynamics", None, "zerodyn.h5 missing: no stability verdict."))
    if study.robust is not None:
        from .figures_robust import robust_verdict

        out.append(robust_verdict(study))
    if study.sim is not None and "closed_loop_assigned_vs_achieved" in tables:
        t = tables["closed_loop_assigned_vs_achieved"]
        sat = t["saturated"].to_numpy(bool)
        identified = np.isfinite(t["fn_identified_Hz"].to_numpy(float)) & ~sat
        fn_err = np.abs(t["fn_error_percent"].to_numpy(float))[identified]
        z_err = np.abs(t["zeta_error_percent"].to_numpy(float))[identified]
        text = f"{len(t)} closed-loop cases, {int(sat.sum())} saturated, {int(identified.sum())} identified without saturation"
        ok = None
        if identified.any():
            text += (f": f_n within {np.max(fn_err):.2f} % (median {np.median(fn_err):.2f} %), "
                     f"ζ within {np.max(z_err):.1f} % (median {np.median(z_err):.1f} %) of the assigned values")
            ok = bool(np.median(fn_err) < 2)
        if "diverged" in t and t["diverged"].any():
            text += f"; {int(t['diverged'].sum())} diverged"
            ok = False
        zs = study.sim.group_attrs("sim").get("zerodyn_stable")
        if zs is not None:
            text += f"; zero dynamics checked stable by simulate: {bool(zs)}"
        out.append(Verdict("assigned dynamics", ok, text + "."))
    else:
        out.append(Verdict("assigned dynamics", None, "sim.h5 missing: no closed-loop results."))
    if study.sim_loop is not None:
        out.append(_loop_as_built_verdict(study))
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
