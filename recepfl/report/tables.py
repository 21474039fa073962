"""Tables of a report (:class:`pandas.DataFrame`, written as CSV): modal parameters, the stepped-sine
check, zero dynamics per amplitude, closed-loop assigned against achieved."""

from __future__ import annotations

import numpy as np

from ..modal import natural_frequency_damping
from .exported import exported_tables
from .figures_fit import _synthesised_on
from .figures_identify import table_identified
from .figures_nonlinear import stepped_sine_check
from .spec import _dof_index
from .study import Study, _summary, compute_available

def table_modal(study: Study):
    """Modal parameters: f_n, ζ, pole, and the synthesis error per mode's band when frf.h5 is given."""
    import pandas as pd

    modal = study.modal
    poles = modal["modal/poles"]
    table = pd.DataFrame({
        "mode": np.arange(1, poles.size + 1),
        "fn_Hz": modal["modal/fn"],
        "zeta_percent": 100 * modal["modal/zeta"],
        "pole_real_rad_s": poles.real,
        "pole_imag_rad_s": poles.imag,
    })
    if "modal/stabilisation/status" in modal:
        table["stable_orders"] = _stable_orders(modal, poles)
    return table


def _stable_orders(modal, poles) -> list[int]:
    """How many orders of the stabilisation diagram hold a fully stable pole within 1 % of each mode."""
    stab = modal["modal/stabilisation/poles"]
    status = modal["modal/stabilisation/status"]
    counts = []
    for lam in poles:
        close = np.isfinite(stab) & (np.abs(stab - lam) <= 0.01 * abs(lam)) & (status >= 3)
        counts.append(int(close.any(axis=1).sum()))
    return counts


def synthesis_error(study: Study):
    """Normalised error ‖H_meas − H_syn‖ / ‖H_meas‖ per measured entry over the fit band: (n_out, n_in)."""
    frf, modal = study.frf, study.modal
    freq = frf["frf/freq"]
    band = modal.group_attrs("modal").get("band")
    sel = freq > 0
    if band is not None:
        sel &= (freq >= band[0]) & (freq <= band[1])
    H = frf["frf/H"][sel]
    syn = _synthesised_on(modal, freq[sel], as_measured=True)
    mdofs = modal["modal/dofs"]
    rows = [_dof_index(mdofs, d) for d in frf["frf/out_dofs"]]
    cols = [_dof_index(mdofs, d) for d in frf["frf/in_dofs"]]
    syn = syn[:, rows][:, :, cols]
    return np.linalg.norm(H - syn, axis=0) / np.linalg.norm(H, axis=0)


def table_zero_dynamics(study: Study):
    """Zero-dynamics verdict per amplitude: max Re λ, stable, and f_n, ζ of each pole."""
    import pandas as pd

    zd = study.zerodyn
    amplitude = zd["zerodyn/amplitude"]
    poles = zd["zerodyn/poles"]
    with np.errstate(invalid="ignore"):
        max_re = np.nanmax(np.where(np.isfinite(poles), poles.real, np.nan), axis=1) if poles.size else np.nan
    table = pd.DataFrame({"amplitude_m": amplitude, "max_real_part_rad_s": max_re,
                          "stable": np.asarray(max_re < 0)})
    fn, zeta = natural_frequency_damping(poles)
    for p in range(poles.shape[1]):
        table[f"pole{p + 1}_fn_Hz"] = fn[:, p]
        table[f"pole{p + 1}_zeta_percent"] = 100 * zeta[:, p]
    if "zerodyn/poles_rfp" in zd:
        rfp = zd["zerodyn/poles_rfp"]
        diff = np.abs(rfp[:, : poles.shape[1]] - poles[:, : rfp.shape[1]]) / np.abs(poles[:, : rfp.shape[1]])
        with np.errstate(invalid="ignore"):
            table["rfp_vs_exact_max_rel_diff"] = np.nanmax(diff, axis=1) if diff.size else np.nan
    return table


def table_closed_loop(study: Study):
    """Assigned, predicted and identified f_n and ζ per case, with saturation (and divergence) flags."""
    return _closed_loop_table(study.sim)


def table_loop_as_built(study: Study):
    """:func:`table_closed_loop` of the loop as built (``sim_loop.h5``)."""
    return _closed_loop_table(study.sim_loop)


def table_compensated(study: Study):
    """:func:`table_closed_loop` of the compensated design (``sim_comp.h5``)."""
    return _closed_loop_table(study.sim_comp)


_BOOL = ("saturated", "diverged", "stable_predicted", "identification_agrees")


def _closed_loop_table(sim):
    import pandas as pd

    columns = {"fn_assigned_Hz": "fn_assigned", "zeta_assigned": "zeta_assigned",
               "stable_predicted": "stable_predicted",
               "fn_predicted_Hz": "fn_predicted", "zeta_predicted": "zeta_predicted",
               "fn_identified_Hz": "fn_identified", "zeta_identified": "zeta_identified",
               "zeta_onemode": "zeta_onemode", "zeta_logdec": "zeta_logdec",
               "identification_agrees": "identification_agrees",
               "fn_below_gap_Hz": "fn_below_gap", "zeta_below_gap": "zeta_below_gap",
               "max_abs_u_N": "max_abs_u", "saturated": "saturated", "diverged": "diverged"}
    data = {}
    for title, name in columns.items():
        value = _summary(sim, name)
        if value is None:
            continue
        data[title] = np.asarray(value).astype(bool) if name in _BOOL else value
    table = pd.DataFrame(data)
    with np.errstate(invalid="ignore", divide="ignore"):
        table["fn_error_percent"] = 100 * (table["fn_identified_Hz"] / table["fn_assigned_Hz"] - 1)
        table["zeta_error_percent"] = 100 * (table["zeta_identified"] / table["zeta_assigned"] - 1)
        if "fn_below_gap_Hz" in table and np.isfinite(table["fn_below_gap_Hz"]).any():
            table["gap_shift_fn_percent"] = 100 * (table["fn_identified_Hz"] / table["fn_below_gap_Hz"] - 1)
            table["gap_shift_zeta_percent"] = 100 * (table["zeta_identified"] / table["zeta_below_gap"] - 1)
        else:
            table = table.drop(columns=[c for c in ("fn_below_gap_Hz", "zeta_below_gap") if c in table])
    return table



def table_stepped_sine(study: Study):
    """Per checked amplitude: frequency, force, |H| stepped sine and describing function, differences."""
    import pandas as pd

    check = stepped_sine_check(study)
    gap = float(study.sweep.group_attrs("sweep").get("gap", np.nan))
    d = check.force_label
    table = pd.DataFrame({"amplitude_m": check.amplitude, "amplitude_over_gap": check.amplitude / gap,
                          "freq_Hz": check.freq, "force_N": check.force})
    for k, dof in enumerate(check.dofs):
        name = f"H{int(dof)}{d}"
        table[f"{name}_stepped_abs_m_N"] = np.abs(check.H[:, k])
        table[f"{name}_df_abs_m_N"] = np.abs(check.H_df[:, k])
        table[f"{name}_magnitude_diff_percent"] = 100 * (np.abs(check.H[:, k]) / np.abs(check.H_df[:, k]) - 1)
        table[f"{name}_phase_diff_deg"] = np.degrees(np.angle(check.H[:, k] / check.H_df[:, k]))
    table["max_magnitude_diff_percent"] = 100 * check.magnitude_error
    table["sticks"] = check.sticks
    return table



TABLES = {
    "modal_parameters": (table_modal, ("modal",)),
    "stepped_sine_check": (table_stepped_sine, ("sweep",)),
    "identified_nonlinearity": (table_identified, ("nl",)),
    "zero_dynamics_per_amplitude": (table_zero_dynamics, ("zerodyn",)),
    "closed_loop_assigned_vs_achieved": (table_closed_loop, ("sim",)),
    "closed_loop_as_built_assigned_vs_achieved": (table_loop_as_built, ("sim_loop",)),
    "closed_loop_compensated_assigned_vs_achieved": (table_compensated, ("sim_comp",)),
}


def compute_tables(study: Study):
    """Every table whose stage files are present ({name: DataFrame}), and a note for each one left out."""
    tables, notes = compute_available(TABLES, study, "{name}.csv", "written")
    tables.update(exported_tables(study))  # with recepfl export's ctl/controller.json only
    return tables, notes
