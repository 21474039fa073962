"""Figures of the modal fit (paper section 3): Figs 5–6 analogues and the stabilisation diagram."""

from __future__ import annotations

import numpy as np

from ..dofs import entry_name
from ..modal import from_stored, natural_frequency_damping
from .spec import FigureSpec, Panel, Series, _dof_index
from .study import Study, _attr_list

#: power p of s in the measured quantity s^p H(s) (receptance, mobility, accelerance)
QUANTITY_POWER = {"receptance": 0, "mobility": 1, "accelerance": 2}


def _synthesised_on(modal, freq, as_measured: bool = False) -> np.ndarray:
    """Eq (2) synthesis of the fitted model on ``freq``: (F, n, n).

    ``as_measured`` puts the exponential window e^{−σ_w t} of the hammer test back, so that
    the synthesis compares like with like with the windowed FRFs of frf.h5. The window acted on
    the measured quantity Q(s) = s^p H(s) (``/modal`` attributes ``window_decay``,
    ``window_quantity``), so the windowed receptance is ((s + σ_w)/s)^p · H(s + σ_w): every
    pole moved by −σ_w, residues unchanged, times the window factor.
    """
    model = from_stored(modal)
    sigma = window_decay(modal) if as_measured else 0.0
    if sigma == 0.0:
        return model.receptance(freq)
    model.poles = model.poles - sigma
    s = 2j * np.pi * np.asarray(freq, dtype=float)
    power = QUANTITY_POWER.get(str(modal.group_attrs("modal").get("window_quantity", "receptance")), 0)
    factor = ((s + sigma) / s) ** power
    return model.receptance(freq) * factor[:, None, None]


def window_decay(modal) -> float:
    """σ_w (1/s) of the exponential window the fit corrected for (0 when none)."""
    value = modal.group_attrs("modal").get("window_decay", 0.0)
    try:
        return float(value)
    except (TypeError, ValueError):
        return 0.0


def _hz(poles) -> np.ndarray:
    return natural_frequency_damping(poles)[0]



def figure_frf_fit(study: Study) -> FigureSpec:
    """Fig 5 analogue: measured receptances against the eq (2) synthesis from the fitted modes."""
    frf, modal = study.frf, study.modal
    freq = frf["frf/freq"]
    H = frf["frf/H"]
    band = modal.group_attrs("modal").get("band")
    shown = freq > 0  # the window factor has a pole at 0 Hz
    if band is not None:  # the fitted band and a margin on either side (−A/ω² is noise near 0 Hz)
        shown &= (freq >= float(band[0]) / 1.4) & (freq <= 1.4 * float(band[1]))
    freq, H = freq[shown], H[shown]
    sigma = window_decay(modal)
    syn = _synthesised_on(modal, freq, as_measured=True)
    mdofs = modal["modal/dofs"]
    panels = []
    for a, out in enumerate(frf["frf/out_dofs"]):
        for b, inp in enumerate(frf["frf/in_dofs"]):
            i, j = _dof_index(mdofs, out), _dof_index(mdofs, inp)
            panels.append(Panel(
                title=entry_name("H", out, inp), xlabel="frequency (Hz)", ylabel="|H| (m/N)", yscale="log",
                legend=(a == 0 and b == 0), series=[
                    Series(f"measured_{out}_{inp}", freq, np.abs(H[:, a, b]), "measured", {"color": "k", "lw": 1.2}),
                    Series(f"synthesised_{out}_{inp}", freq, np.abs(syn[:, i, j]), "synthesised, eq (2)",
                           {"color": "C3", "ls": "--", "lw": 1.2}),
                ]))
    return FigureSpec("fig05_frf_measured_vs_synthesised", "Figure 5", "Measured and synthesised FRFs",
                      "Receptances of the hammer test (frf.h5) and the modal synthesis of eq (2) from the "
                      "fitted poles and residues (modal.h5)"
                      + (f", with the exponential window of the test put back (σ_w = {sigma:.4g} 1/s) to compare "
                         "like with like" if sigma else "") + ".", panels, ncols=min(3, len(panels)))


def figure_dynamic_stiffness(study: Study) -> FigureSpec:
    """Fig 6 analogue: inverse receptance (dynamic stiffness) of the actuated rows.

    Drawn: the inverse of the measured matrix when frf.h5 holds a full square one and the
    inverse of the synthesis with the test's window put back (these two must agree), the
    inverse of the synthesis without the window (the structure) and the fitted m s² + c s + k
    of ``/modal/dynamic_stiffness`` (these two must agree). Rows: the actuated DOFs of
    zerodyn.h5, else the fitted rows.
    """
    frf, modal = study.frf, study.modal
    freq = modal["modal/freq"] if frf is None else frf["frf/freq"]
    band = modal.group_attrs("modal").get("band")
    in_band = freq > 0
    if band is not None:
        in_band &= (freq >= float(band[0])) & (freq <= float(band[1]))
    freq = freq[in_band]
    mdofs = modal["modal/dofs"].astype(int)
    sigma = window_decay(modal)
    Z_syn = np.linalg.inv(_synthesised_on(modal, freq, as_measured=True))
    Z_structure = np.linalg.inv(_synthesised_on(modal, freq)) if sigma else None
    Z_meas = None
    note = ""
    if frf is not None:
        out, inp = frf["frf/out_dofs"].astype(int), frf["frf/in_dofs"].astype(int)
        if sorted(out) == sorted(inp) == sorted(mdofs):
            order_o = [_dof_index(out, d) for d in mdofs]
            order_i = [_dof_index(inp, d) for d in mdofs]
            Hm = frf["frf/H"][in_band][:, order_o][:, :, order_i]
            from ..fit import inverse_receptances
            from ..lsfd import measured_layout

            # Figure 6's inverse of the measured matrix: the fit's own function (the matrix is complete here)
            Z_meas = inverse_receptances(Hm, from_stored(modal), freq, measured_layout(mdofs, mdofs))[0]
        else:
            note = (" frf.h5 holds part of the matrix (outputs "
                    f"{[int(d) for d in out]} × inputs {[int(d) for d in inp]}), so only the synthesised matrix can be inverted.")
    mck = [modal.get(f"modal/dynamic_stiffness/{x}") for x in "mck"]
    rows = [0]
    if mck[0] is not None:
        fitted = np.flatnonzero(np.all(np.isfinite(mck[0]), axis=1))
        rows = list(fitted) if fitted.size else [0]
    if study.zerodyn is not None:
        actuated = [_dof_index(mdofs, d) for d in _attr_list(study.zerodyn.group_attrs("zerodyn").get("actuated_dofs"))
                    if d in mdofs]
        rows = [i for i in rows if i in actuated] or rows
    omega = 2 * np.pi * freq
    panels = []
    for part, label in ((np.real, "Re Z"), (np.imag, "Im Z")):
        for i in rows:
            for j in range(len(mdofs)):
                key = f"{mdofs[i]}_{mdofs[j]}"
                series = [Series(f"{label[:2].lower()}_synthesised_{key}", freq, part(Z_syn[:, i, j]),
                                 "inverse of synthesised H" + (", window applied" if sigma else ""),
                                 {"color": "C3", "ls": "--", "lw": 1.2})]
                if Z_structure is not None:
                    series.append(Series(f"{label[:2].lower()}_structure_{key}", freq, part(Z_structure[:, i, j]),
                                         "inverse of synthesised H, window removed", {"color": "C2", "lw": 1.2}))
                if Z_meas is not None:
                    series.insert(0, Series(f"{label[:2].lower()}_measured_{key}", freq, part(Z_meas[:, i, j]),
                                            "inverse of measured H", {"color": "k", "lw": 1.0}))
                if mck[0] is not None:
                    m, c, k = (a[i, j] for a in mck)
                    fit = (k - omega**2 * m) + 1j * omega * c
                    series.append(Series(f"{label[:2].lower()}_fit_{key}", freq, part(fit), "m s² + c s + k fit",
                                         {"color": "C0", "ls": ":", "lw": 1.5}))
                panels.append(Panel(entry_name(label, mdofs[i], mdofs[j]), "frequency (Hz)", f"{label} (N/m)",
                                    series, legend=(label == "Re Z" and i == rows[0] and j == 0)))
    return FigureSpec("fig06_dynamic_stiffness", "Figure 6", "Inverse receptances (dynamic stiffness)",
                      "Real and imaginary parts of Z = H⁻¹ on the actuated row(s), with the least-squares "
                      "fit m s² + c s + k used by the control law (eq 22)"
                      + (f". The measured FRFs carry the test's exponential window (σ_w = {sigma:.4g} 1/s), which "
                         "adds damping: compare them with the synthesis with the window applied; the fit and the "
                         "synthesis with the window removed are the structure's" if sigma else "") + "." + note,
                      panels, ncols=len(mdofs))


def figure_stabilisation(study: Study) -> FigureSpec:
    """Stabilisation diagram of the modal fit: pole frequency against model order, by status."""
    modal = study.modal
    orders = modal["modal/stabilisation/orders"]
    poles = modal["modal/stabilisation/poles"]
    status = modal["modal/stabilisation/status"]
    labels = {0: ("new", {"marker": "o", "mfc": "none", "color": "0.6"}),
              1: ("stable in f", {"marker": "x", "color": "C1"}),
              2: ("stable in f, ζ", {"marker": "d", "color": "C0"}),
              3: ("stable in f, ζ, residue", {"marker": "s", "color": "C2"})}
    series = []
    finite = np.isfinite(poles)
    band = modal.group_attrs("modal").get("band")
    for code, (label, style) in labels.items():
        sel = finite & (status == code)
        if band is not None:
            sel &= (_hz(np.where(finite, poles, 0)) >= band[0]) & (_hz(np.where(finite, poles, 0)) <= band[1])
        rows = np.broadcast_to(orders[:, None], poles.shape)[sel]
        series.append(Series(f"status_{code}", _hz(poles[sel]), rows.astype(float), label,
                             {**style, "ls": "none", "ms": 5}))
    if "modal/stabilisation/cluster" in modal:      # issue 9: the clusters of the chosen modes
        cluster = np.asarray(modal["modal/stabilisation/cluster"])
        member = finite & (cluster >= 0)
        rows = np.broadcast_to(orders[:, None], poles.shape)[member]
        series.append(Series("cluster", _hz(poles[member]), rows.astype(float), "cluster of a chosen mode",
                             {"marker": ".", "color": "k", "ls": "none", "ms": 3}))
    if "modal/stabilisation/chosen" in modal and np.size(modal["modal/stabilisation/chosen"]):
        chosen = np.asarray(modal["modal/stabilisation/chosen"], dtype=int)
        series.append(Series("chosen", _hz(poles[chosen[:, 0], chosen[:, 1]]), orders[chosen[:, 0]].astype(float),
                             "chosen pole", {"marker": "*", "color": "C3", "ls": "none", "ms": 10}))
    vlines = [(float(fn), "") for fn in modal["modal/fn"]]
    ylabel_right = None
    if study.frf is not None:
        freq, H = study.frf["frf/freq"], study.frf["frf/H"]
        indicator = np.abs(H).reshape(freq.size, -1).sum(axis=1)
        if band is not None:
            sel = (freq >= band[0]) & (freq <= band[1])
            freq, indicator = freq[sel], indicator[sel]
        series.append(Series("mode_indicator", freq, indicator, "Σ|H|", {"color": "k", "lw": 0.8}, right=True))
        ylabel_right = "Σ |H_ij| (m/N)"
    panel = Panel("", "frequency (Hz)", "model order", series, ylabel_right=ylabel_right, yscale_right="log",
                  vlines=vlines)
    return FigureSpec("stabilisation_diagram", "stabilisation", "Stabilisation diagram of the modal fit",
                      "Poles of the fit at increasing order, marked by what stayed stable from the previous order; "
                      "black dots: the poles clustered (frequency, damping, MAC) into each chosen mode; red stars: "
                      "the pole taken from each cluster (before refinement); vertical lines: the selected modes.",
                      [panel])
