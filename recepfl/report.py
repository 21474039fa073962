"""Figures, tables and the index of a study: the analogues of the paper's Figures 5–17.

Three layers, kept apart (STYLE.md):

1. **compute** — ``figure_*`` functions read the stage files (:class:`Study`) and return a
   :class:`FigureSpec`: panels of named series (plain arrays) with axis labels and units;
   ``table_*`` functions return :class:`pandas.DataFrame`; :func:`verdicts` the headline.
2. **plot** — :func:`plot` turns a :class:`FigureSpec` into a matplotlib figure (Agg backend,
   imported lazily). Every line carries the series ``key`` as its ``gid``, so a test can
   compare what was drawn with the HDF5 arrays.
3. **store** — :func:`write_report` saves PNG + PDF per figure, CSV per table and
   ``index.html``; the output folder is replaced atomically.

A study folder holds any of ``frf.h5``, ``modal.h5``, ``sweep.h5``, ``zerodyn.h5``, ``sim.h5``;
a missing file drops the figures that need it, with a note in the index. ``sim_loop.h5`` (a second
``sim`` file: the loop as built, filter and force limit on) adds the loop-as-built Figure 13, its
table and an index section beside the paper's observations.
"""

from __future__ import annotations

import html
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import store
from .errors import InputFileError
from .modal import from_stored, natural_frequency_damping

#: the stage files of a study folder, in pipeline order
KINDS = ("frf", "modal", "sweep", "zerodyn", "sim")
#: further stage files a study folder may hold: name → contract kind
EXTRA_FILES = {"sim_loop": "sim"}

#: most curves drawn per panel for families over amplitude (the data keep every amplitude)
MAX_AMPLITUDE_CURVES = 10
#: most points drawn per time history (decimated by a whole step)
MAX_TIME_POINTS = 4000


# ---------------------------------------------------------------------------------------------
# data of a study


@dataclass
class Study:
    """The stage files found in a study folder (``None`` for the missing ones)."""

    folder: Path
    files: dict = field(default_factory=dict)

    def __getattr__(self, kind):
        if kind in KINDS or kind in EXTRA_FILES:
            return self.files.get(kind)
        raise AttributeError(kind)

    def has(self, *kinds) -> bool:
        return all(self.files.get(k) is not None for k in kinds)

    def missing(self) -> list[str]:
        return [k for k in KINDS if self.files.get(k) is None]


def load_study(folder: str | os.PathLike) -> Study:
    """Read the stage files of ``folder`` (``frf.h5`` … ``sim.h5``); missing ones stay ``None``.

    A file that exists but breaks the contract raises :class:`~recepfl.errors.ContractError`.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputFileError(f"{folder}: no such study folder")
    study = Study(folder)
    for kind in KINDS:
        path = folder / f"{kind}.h5"
        if not path.exists():
            study.files[kind] = None
        elif kind == "sim":
            study.files[kind] = _read_sim(path)
        else:
            study.files[kind] = store.read(path, kind)
    for name, kind in EXTRA_FILES.items():
        path = folder / f"{name}.h5"
        # the loop-as-built run: only its summary is drawn and tabulated
        study.files[name] = store.read(path, kind, load=["sim/summary"]) if path.exists() else None
    if all(v is None for v in study.files.values()):
        raise InputFileError(f"{folder}: holds none of {', '.join(k + '.h5' for k in KINDS)}")
    return study


def _read_sim(path: Path):
    """sim.h5, loading the time histories (``t``, ``x``…) only of the cases Figure 15 draws.

    A full test matrix at 10 kHz holds a few hundred MB of time data; the frequency-domain
    datasets and the summary are small and always loaded.
    """
    import h5py

    try:
        with h5py.File(path, "r") as h5:
            group = h5.get("sim/cases")
            names = list(group.keys()) if isinstance(group, h5py.Group) else []
            attrs = {name: (float(group[name].attrs.get("fn_assigned", np.nan)),
                            float(group[name].attrs.get("zeta_assigned", np.nan))) for name in names}
    except OSError as exc:
        raise InputFileError(f"{path}: not an HDF5 file or unreadable ({exc})") from None
    load = ["sim/summary", "sim/open_loop/freq", "sim/open_loop/H1"]
    for name in names:
        load += [f"sim/cases/{name}/freq", f"sim/cases/{name}/H1", f"sim/cases/{name}/coherence"]
    if names:
        cases = _group_cases(names, np.array([attrs[n][0] for n in names]), np.array([attrs[n][1] for n in names]))
        load += [f"sim/cases/{cases.names[i]}/" for i in _time_group(cases)[1]]
    return store.read(path, "sim", load=load)


# ---------------------------------------------------------------------------------------------
# figure descriptions (compute output, plot input)


@dataclass
class Series:
    """One curve or marker set. ``key`` is unique in its figure and becomes the Line2D ``gid``."""

    key: str
    x: np.ndarray
    y: np.ndarray
    label: str | None = None
    style: dict = field(default_factory=dict)
    right: bool = False  # drawn against the twin (right) y axis


@dataclass
class Panel:
    title: str
    xlabel: str
    ylabel: str
    series: list[Series] = field(default_factory=list)
    xscale: str = "linear"
    yscale: str = "linear"
    ylabel_right: str | None = None
    yscale_right: str = "linear"
    xlim: tuple | None = None
    ylim: tuple | None = None
    vlines: list[tuple[float, str]] = field(default_factory=list)
    hlines: list[tuple[float, str]] = field(default_factory=list)
    legend: bool = True


@dataclass
class FigureSpec:
    """A figure: its file stem, the paper figure it answers, caption, panels on a grid."""

    name: str
    paper: str
    title: str
    caption: str
    panels: list[Panel]
    ncols: int = 1
    colorbar: dict | None = None  # {"label", "vmin", "vmax", "log"} for families over amplitude

    def series(self, key: str) -> Series:
        for panel in self.panels:
            for s in panel.series:
                if s.key == key:
                    return s
        raise KeyError(key)


def _family_colour(value: float) -> dict:
    """Style of one member of a family (amplitude, damping): a viridis position in [0, 1]."""
    return {"cmap": float(np.clip(value, 0.0, 1.0)), "lw": 1.0}


def _subset(n_total: int, n_max: int) -> np.ndarray:
    """Evenly spread indices (first and last kept) to draw at most ``n_max`` of ``n_total`` curves."""
    if n_total <= n_max:
        return np.arange(n_total)
    return np.unique(np.round(np.linspace(0, n_total - 1, n_max)).astype(int))


def _log_position(values: np.ndarray) -> np.ndarray:
    values = np.asarray(values, float)
    lo, hi = np.log10(values.min()), np.log10(values.max())
    return np.zeros_like(values) if hi == lo else (np.log10(values) - lo) / (hi - lo)


def _dof_index(dofs, dof) -> int:
    return int(np.flatnonzero(np.asarray(dofs).astype(int) == int(dof))[0])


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


# ---------------------------------------------------------------------------------------------
# compute: one function per figure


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
                title=f"H{int(out)}{int(inp)}", xlabel="frequency (Hz)", ylabel="|H| (m/N)", yscale="log",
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
            Z_meas = np.linalg.inv(Hm)
        else:
            note = (" frf.h5 holds part of the matrix (outputs "
                    f"{list(out)} × inputs {list(inp)}), so only the synthesised matrix can be inverted.")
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
                panels.append(Panel(f"{label}{mdofs[i]}{mdofs[j]}", "frequency (Hz)", f"{label} (N/m)",
                                    series, legend=(label == "Re Z" and i == rows[0] and j == 0)))
    return FigureSpec("fig06_dynamic_stiffness", "Figure 6", "Inverse receptances (dynamic stiffness)",
                      "Real and imaginary parts of Z = H⁻¹ on the actuated row(s), with the least-squares "
                      "fit m s² + c s + k used by the control law (eq 22)"
                      + (f". The measured FRFs carry the test's exponential window (σ_w = {sigma:.4g} 1/s), which "
                         "adds damping: compare them with the synthesis with the window applied; the fit and the "
                         "synthesis with the window removed are the structure's" if sigma else "") + "." + note,
                      panels, ncols=len(mdofs))


def _family_over_amplitude(name, paper, title, caption, freq, amplitude, H, dofs, symbol):
    """|H| (A, F, p, p) as p×p panels, one curve per drawn amplitude, coloured by log X."""
    chosen = _subset(amplitude.size, MAX_AMPLITUDE_CURVES)
    position = _log_position(amplitude)
    panels = []
    for i, di in enumerate(dofs):
        for j, dj in enumerate(dofs):
            series = [Series(f"{symbol}_{int(di)}{int(dj)}_X{a}", freq, np.abs(H[a, :, i, j]),
                             f"X = {1e3 * amplitude[a]:.3g} mm", _family_colour(position[a])) for a in chosen]
            panels.append(Panel(f"{symbol}{int(di)}{int(dj)}", "frequency (Hz)", f"|{symbol}| (m/N)", series,
                                yscale="log", legend=False))
    return FigureSpec(name, paper, title, caption, panels, ncols=len(dofs),
                      colorbar={"label": "amplitude X (mm)", "vmin": 1e3 * amplitude.min(),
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


def _zerodyn_dofs(zd) -> np.ndarray:
    p = zd["zerodyn/H"].shape[-1]
    dofs = zd.get("zerodyn/dofs")
    return np.arange(1, p + 1) if dofs is None else np.asarray(dofs).astype(int)


def figure_zero_dynamics_frf(study: Study) -> FigureSpec:
    """Fig 8 analogue: the zero-dynamics receptance (eq 26) over amplitude."""
    zd = study.zerodyn
    return _family_over_amplitude(
        "fig08_zero_dynamics_frf", "Figure 8", "Zero-dynamics FRFs, changing amplitude X",
        "H̃22 − H̃21 H̃11⁻¹ H̃12 (eq 26): the receptance of the un-actuated DOFs with the actuated "
        f"DOFs {_attr_list(zd.group_attrs('zerodyn').get('actuated_dofs'))} clamped.",
        zd["zerodyn/freq"], zd["zerodyn/amplitude"], zd["zerodyn/H"], _zerodyn_dofs(zd), "Hzd")


def _attr_values(value) -> list:
    """An attribute that holds a list: stored as an array, a JSON string, a scalar or absent."""
    if value is None:
        return []
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except ValueError:
            return [value]
    return list(np.atleast_1d(value))


def _attr_list(value) -> list[int]:
    return [int(v) for v in _attr_values(value)]


def _study_gap(study: Study) -> float | None:
    """The gap g: sweep.h5 attribute, else estimated from where the zero-dynamics poles start to move.

    Below the gap the describing function is 0 (eq 6), so the poles of the smallest amplitudes
    are equal; the first amplitude whose poles differ by more than 1e-6 relative is just above g.
    """
    for f, group in ((study.sweep, "sweep"), (study.zerodyn, "zerodyn")):
        if f is not None and f.group_attrs(group).get("gap") is not None:
            return float(f.group_attrs(group)["gap"])
    if study.zerodyn is None:
        return None
    amplitude, poles = study.zerodyn["zerodyn/amplitude"], study.zerodyn["zerodyn/poles"]
    with np.errstate(invalid="ignore"):
        change = np.nanmax(np.abs(poles - poles[:1]) / np.abs(poles[:1]), axis=1)
    moved = np.flatnonzero(change > 1e-6)
    if moved.size == 0 or moved[0] == 0:
        return None
    return float(np.sqrt(amplitude[moved[0] - 1] * amplitude[moved[0]]))


def figure_zero_dynamics_poles(study: Study, zoom: bool = False) -> FigureSpec:
    """Figs 9–10 analogue: zero-dynamics poles, real and imaginary parts against X.

    ``zoom`` keeps the amplitudes between 0.8 g and 4 g (Fig. 10, "close to the gap").
    """
    zd = study.zerodyn
    amplitude = zd["zerodyn/amplitude"]
    sets = [("exact", zd["zerodyn/poles"], {"marker": ".", "ms": 3, "lw": 1.2})]
    if "zerodyn/poles_rfp" in zd:
        sets.append(("rfp", zd["zerodyn/poles_rfp"], {"marker": "o", "ls": "none", "mfc": "none", "ms": 6}))
    gap = _study_gap(study)
    keep = np.ones(amplitude.size, bool)
    if zoom:
        if gap is None:
            raise ValueError("the zoom near the gap needs the gap (sweep.h5) or poles that move with X")
        keep = (amplitude >= 0.8 * gap) & (amplitude <= 4 * gap)
        if keep.sum() < 2:
            keep = np.argsort(np.abs(np.log(amplitude / gap)))[:5]
            keep = np.isin(np.arange(amplitude.size), keep)
    X = 1e3 * amplitude[keep]
    re_series, im_series = [], []
    for tag, poles, style in sets:
        poles = poles[keep]
        for p in range(poles.shape[1]):
            colour = {"color": f"C{p}"}
            re_series.append(Series(f"re_{tag}_{p}", X, poles[:, p].real, f"pole {p + 1} ({tag})", {**style, **colour}))
            im_series.append(Series(f"im_{tag}_{p}", X, poles[:, p].imag / (2 * np.pi), f"pole {p + 1} ({tag})",
                                    {**style, **colour}))
    vlines = [(1e3 * gap, "gap g")] if gap is not None else []
    xscale = "linear" if zoom else "log"
    panels = [
        Panel("real part", "amplitude X (mm)", "Re λ (rad/s)", re_series, xscale=xscale, vlines=vlines,
              hlines=[(0.0, "")]),
        Panel("imaginary part", "amplitude X (mm)", "Im λ / 2π (Hz)", im_series, xscale=xscale, vlines=vlines,
              legend=False),
    ]
    if zoom:
        return FigureSpec("fig10_zero_dynamics_poles_zoom", "Figure 10", "Zero-dynamics poles near the gap",
                          "Figure 9 for 0.8 g ≤ X ≤ 4 g, where the gap starts to close.", panels, ncols=2)
    attrs = zd.group_attrs("zerodyn")
    return FigureSpec("fig09_zero_dynamics_poles", "Figure 9", "Poles of the zero dynamics",
                      f"Real (left) and imaginary (right) parts of the zero-dynamics poles against X; method "
                      f"{attrs.get('method', 'exact')}; stable when every Re λ < 0.", panels, ncols=2)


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
                      "Poles of the rational-fraction-polynomial fit at increasing order, marked by what stayed "
                      "stable from the previous order; vertical lines are the selected modes.", [panel])


# ---- the time-domain check of the describing function (sweep.h5, /sweep/stepped_sine)

#: the bar of issue 4 (item 6): the stepped sine within 5 % of |H_nl(X)| at the nonlinear resonance
STEPPED_SINE_TOLERANCE = 0.05
#: the describing-function curves are drawn this far (Hz) below and above the checked frequencies
STEPPED_SINE_MARGIN_HZ = 1.5


@dataclass
class SteppedSine:
    """The stepped-sine check stored by ``recepfl sweep --stepped-sine`` (one row per checked amplitude).

    ``H`` and ``H_df`` are (S, n) complex m/N: the measured receptance column of the driven DOF and
    the sweep's H_nl(X, iω) column at the same (X, f); ``column`` is the index of the driven DOF.
    """

    amplitude: np.ndarray
    freq: np.ndarray
    force: np.ndarray
    H: np.ndarray
    H_df: np.ndarray
    magnitude_error: np.ndarray
    sticks: np.ndarray
    dofs: np.ndarray
    force_dof: int
    column: int
    rig: str | None


def stepped_sine_check(study: Study) -> SteppedSine:
    """The ``/sweep/stepped_sine`` group of sweep.h5; ValueError when the sweep was run without it."""
    sw = study.sweep
    if sw is None or "sweep/stepped_sine/H" not in sw:
        raise ValueError("sweep.h5 has no /sweep/stepped_sine group (run sweep --stepped-sine RIG.toml)")
    attrs = sw.group_attrs("sweep/stepped_sine")
    dofs = np.asarray(sw["modal/dofs"]).astype(int)
    force_dof = int(attrs.get("force_dof", sw.group_attrs("sweep").get("nl_dof")))
    key = "sweep/stepped_sine/"
    return SteppedSine(np.asarray(sw[key + "amplitude"], float), np.asarray(sw[key + "freq"], float),
                       np.asarray(sw[key + "force"], float), np.asarray(sw[key + "H"], complex),
                       np.asarray(sw[key + "H_df"], complex), np.asarray(sw[key + "magnitude_error"], float),
                       np.asarray(sw[key + "sticks"]).astype(int), dofs, force_dof, _dof_index(dofs, force_dof),
                       attrs.get("rig"))


def _stepped_sine_df_curves(study: Study, check: SteppedSine):
    """|H_nl(X, iω)| (S, F') of the driven entry at each checked X on the sweep's lines near the resonance.

    The sweep's own model (its copy of the modal model, eq 2) with its describing function (eqs 5–12)
    and eq (13), at exactly the checked amplitudes (the sweep's grid need not hold them).
    """
    from .nonlinear import nonlinear_receptance, nonlinearity_from_settings

    sw = study.sweep
    freq = np.asarray(sw["sweep/freq"], float)
    lo, hi = check.freq.min() - STEPPED_SINE_MARGIN_HZ, check.freq.max() + STEPPED_SINE_MARGIN_HZ
    freq = freq[(freq >= lo) & (freq <= hi)]
    attrs = sw.group_attrs("sweep")
    nl = nonlinearity_from_settings(dof=attrs.get("nl_dof"), gap=attrs.get("gap"), k2=attrs.get("k2"),
                                    eps=attrs.get("eps", 0.0), n=check.dofs.size, where="sweep.h5")
    H = nonlinear_receptance(from_stored(sw), freq, nl, check.amplitude)
    return freq, np.abs(H[:, :, check.column, check.column]), nl.gap


def figure_stepped_sine(study: Study) -> FigureSpec:
    """The describing-function receptance against the amplitude-controlled stepped sine (issue 4, item 6)."""
    check = stepped_sine_check(study)
    freq, curves, gap = _stepped_sine_df_curves(study, check)
    j, d = check.column, check.force_dof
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
        "stepped_sine_check", "issue 4, item 6", "Describing function against a stepped sine in time",
        f"Left: |{entry}| of the describing-function model (eqs 5–13, the sweep's modal model) at each checked "
        f"amplitude X, and the amplitude-controlled stepped sine of the open-loop nonlinear rig "
        f"({check.rig or 'rig file'}, force at DOF {d}) at the DF resonance of the nonlinear mode (●; + the "
        f"sweep's value there). Right: relative magnitude difference of every entry of the column; dash-dot "
        f"lines at ±{limit:g} %.", panels, ncols=2)


def table_stepped_sine(study: Study):
    """Per checked amplitude: frequency, force, |H| stepped sine and describing function, differences."""
    import pandas as pd

    check = stepped_sine_check(study)
    gap = float(study.sweep.group_attrs("sweep").get("gap", np.nan))
    d = check.force_dof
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


def stepped_sine_text(study: Study) -> tuple[bool, str]:
    """(within the bar, one line): the relative magnitude differences of the check at each amplitude."""
    check = stepped_sine_check(study)
    gap = float(study.sweep.group_attrs("sweep").get("gap", np.nan))
    j, d = check.column, check.force_dof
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


# ---- closed loop (sim.h5)


@dataclass
class ClosedLoop:
    """The cases of sim.h5, grouped by assigned natural frequency."""

    names: list[str]
    fn: np.ndarray
    zeta: np.ndarray
    groups: list[tuple[float, list[int]]]  # (f_n, case indices sorted by ζ)


def closed_loop_cases(sim) -> ClosedLoop:
    """The cases of a read sim.h5 (names from its datasets, f_n and ζ from the case attributes)."""
    names = sorted({k.split("/")[2] for k in sim.keys() if k.startswith("sim/cases/") and k.count("/") >= 3})
    fn, zeta = [], []
    for name in names:
        attrs = sim.group_attrs(f"sim/cases/{name}")
        fn.append(float(attrs.get("fn_assigned", np.nan)))
        zeta.append(float(attrs.get("zeta_assigned", np.nan)))
    return _group_cases(names, np.asarray(fn), np.asarray(zeta))


def _group_cases(names, fn, zeta) -> ClosedLoop:
    order = sorted(range(len(names)), key=lambda i: (len(names[i]), names[i]))
    names, fn, zeta = [names[i] for i in order], fn[order], zeta[order]
    groups = []
    for value in np.unique(np.round(fn[np.isfinite(fn)], 6)):
        members = np.flatnonzero(np.isclose(fn, value))
        groups.append((float(value), [int(i) for i in members[np.argsort(zeta[members])]]))
    return ClosedLoop(names, fn, zeta, groups)


def _zeta_position(cases: ClosedLoop, members) -> np.ndarray:
    """Colour positions in [0, 1] of the members' ζ over the whole matrix (one scale for all panels)."""
    finite = cases.zeta[np.isfinite(cases.zeta)]
    lo, span = (finite.min(), max(np.ptp(finite), 1e-12)) if finite.size else (0.0, 1.0)
    return (cases.zeta[members] - lo) / span


def _zeta_colorbar(cases: ClosedLoop) -> dict:
    finite = cases.zeta[np.isfinite(cases.zeta)]
    return {"label": "assigned ζ (%)", "vmin": 100 * finite.min(), "vmax": 100 * finite.max(), "log": False}


def _case(sim, name, what):
    return sim.get(f"sim/cases/{name}/{what}")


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


def _summary(sim, name):
    return sim.get(f"sim/summary/{name}")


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


def _time_group(cases: ClosedLoop, near_hz: float = 16.0, n_cases: int = 3):
    """The f_n group nearest ``near_hz`` and up to ``n_cases`` of its cases (lowest to highest ζ)."""
    fn, members = min(cases.groups, key=lambda g: abs(g[0] - near_hz))
    return fn, [members[i] for i in _subset(len(members), n_cases)]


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


#: figure name → (compute function, stage files it needs)
FIGURES = {
    "fig05_frf_measured_vs_synthesised": (figure_frf_fit, ("frf", "modal")),
    "fig06_dynamic_stiffness": (figure_dynamic_stiffness, ("modal",)),
    "stabilisation_diagram": (figure_stabilisation, ("modal",)),
    "fig07_frf_matrix_over_amplitude": (figure_sweep, ("sweep",)),
    "stepped_sine_check": (figure_stepped_sine, ("sweep",)),
    "fig08_zero_dynamics_frf": (figure_zero_dynamics_frf, ("zerodyn",)),
    "fig09_zero_dynamics_poles": (figure_zero_dynamics_poles, ("zerodyn",)),
    "fig10_zero_dynamics_poles_zoom": (lambda s: figure_zero_dynamics_poles(s, zoom=True), ("zerodyn",)),
    "fig11_closed_loop_frf": (figure_closed_loop_frf, ("sim",)),
    "fig12_closed_loop_frf_assigned": (figure_closed_loop_assigned, ("sim", "modal")),
    "fig13_assigned_vs_achieved": (figure_assigned_vs_achieved, ("sim",)),
    "fig13_loop_as_built": (figure_loop_as_built, ("sim_loop",)),
    "fig14_closed_loop_phase": (figure_closed_loop_phase, ("sim",)),
    "fig15_time_responses": (figure_time_responses, ("sim",)),
    "fig16_internal_dynamics_H13": (figure_internal_dynamics, ("sim",)),
}


def compute_figures(study: Study) -> tuple[list[FigureSpec], list[str]]:
    """Every figure whose stage files are present, and a note for each one dropped."""
    specs, notes = [], []
    for name, (compute, needs) in FIGURES.items():
        missing = [k + ".h5" for k in needs if not study.has(k)]
        if missing:
            notes.append(f"{name}: not drawn, {', '.join(missing)} missing")
            continue
        try:
            specs.append(compute(study))
        except (KeyError, ValueError) as exc:
            notes.append(f"{name}: not drawn ({exc})")
    return specs, notes


# ---------------------------------------------------------------------------------------------
# compute: tables and verdicts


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


def _closed_loop_table(sim):
    import pandas as pd

    columns = {"fn_assigned_Hz": "fn_assigned", "zeta_assigned": "zeta_assigned",
               "fn_predicted_Hz": "fn_predicted", "zeta_predicted": "zeta_predicted",
               "fn_identified_Hz": "fn_identified", "zeta_identified": "zeta_identified",
               "zeta_logdec": "zeta_logdec", "max_abs_u_N": "max_abs_u",
               "saturated": "saturated", "diverged": "diverged"}
    data = {}
    for title, name in columns.items():
        value = _summary(sim, name)
        if value is None:
            continue
        data[title] = np.asarray(value).astype(bool) if name in ("saturated", "diverged") else value
    table = pd.DataFrame(data)
    with np.errstate(invalid="ignore", divide="ignore"):
        table["fn_error_percent"] = 100 * (table["fn_identified_Hz"] / table["fn_assigned_Hz"] - 1)
        table["zeta_error_percent"] = 100 * (table["zeta_identified"] / table["zeta_assigned"] - 1)
    return table


TABLES = {
    "modal_parameters": (table_modal, ("modal",)),
    "stepped_sine_check": (table_stepped_sine, ("sweep",)),
    "zero_dynamics_per_amplitude": (table_zero_dynamics, ("zerodyn",)),
    "closed_loop_assigned_vs_achieved": (table_closed_loop, ("sim",)),
    "closed_loop_as_built_assigned_vs_achieved": (table_loop_as_built, ("sim_loop",)),
}


def compute_tables(study: Study):
    tables, notes = {}, []
    for name, (compute, needs) in TABLES.items():
        missing = [k + ".h5" for k in needs if not study.has(k)]
        if missing:
            notes.append(f"{name}.csv: not written, {', '.join(missing)} missing")
            continue
        try:
            tables[name] = compute(study)
        except ValueError as exc:  # an optional group the stage file does not hold
            notes.append(f"{name}.csv: not written ({exc})")
    return tables, notes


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
    return out


def _attr_list_text(value) -> list[str]:
    return [str(v) for v in _attr_values(value)]


# ---------------------------------------------------------------------------------------------
# plot


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def plot(spec: FigureSpec):
    """Draw a :class:`FigureSpec`; returns the matplotlib Figure (lines carry ``gid = series.key``)."""
    plt = _pyplot()
    from matplotlib import colors

    cmap = plt.get_cmap("viridis")
    n = max(1, len(spec.panels))
    ncols = max(1, min(spec.ncols, n))
    nrows = int(np.ceil(n / ncols))
    width = 3.6 * ncols + 0.6 if ncols > 1 else 6.4
    fig, axes = plt.subplots(nrows, ncols, figsize=(width, 2.9 * nrows + 0.8 if ncols > 1 else 4.4), squeeze=False,
                             layout="constrained")
    for ax, panel in zip(axes.flat, spec.panels):
        right = ax.twinx() if any(s.right for s in panel.series) else None
        for s in panel.series:
            style = dict(s.style)
            if "cmap" in style:
                style["color"] = cmap(style.pop("cmap"))
            target = right if s.right else ax
            (line,) = target.plot(s.x, s.y, label=s.label, **style)
            line.set_gid(s.key)
        for value, label in panel.vlines:
            ax.axvline(value, color="0.7", lw=0.8, ls="-.", zorder=0)
        for value, label in panel.hlines:
            ax.axhline(value, color="0.7", lw=0.8, ls="-.", zorder=0)
        ax.set_xscale(panel.xscale)
        ax.set_yscale(panel.yscale)
        ax.set_title(panel.title, fontsize=9)
        ax.set_xlabel(panel.xlabel)
        ax.set_ylabel(panel.ylabel)
        if panel.xlim:
            ax.set_xlim(panel.xlim)
        if panel.ylim:
            ax.set_ylim(panel.ylim)
        if right is not None:
            right.set_yscale(panel.yscale_right)
            right.set_ylabel(panel.ylabel_right or "")
        ax.grid(True, which="major", lw=0.3, alpha=0.6)
        if panel.legend and any(s.label and not s.right for s in panel.series):
            ax.legend(fontsize=6, loc="best")
    for ax in list(axes.flat)[len(spec.panels):]:
        ax.set_visible(False)
    if spec.colorbar:
        cb = spec.colorbar
        norm = (colors.LogNorm if cb.get("log") else colors.Normalize)(vmin=cb["vmin"], vmax=cb["vmax"])
        fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), ax=axes, label=cb["label"], shrink=0.8)
    fig.suptitle(f"{spec.title} ({spec.paper})" if spec.paper.startswith("Fig") else spec.title, fontsize=11)
    return fig


# ---------------------------------------------------------------------------------------------
# store


@dataclass
class ReportResult:
    folder: Path
    figures: list[str]
    tables: list[str]
    notes: list[str]
    verdicts: list[Verdict]


def write_report(study_folder: str | os.PathLike, output: str | os.PathLike, progress=None) -> ReportResult:
    """Compute, plot and store the report of a study folder into ``output`` (replaced atomically)."""
    study = load_study(study_folder)
    output = Path(output)
    from .outputs import atomic_folder

    notes = [f"{k}.h5 missing in {study.folder}" for k in study.missing()]
    with atomic_folder(output, "report", [study.folder]) as tmp:   # refuses a folder it did not write
        tables, table_notes = compute_tables(study)
        specs, figure_notes = compute_figures(study)
        notes += table_notes + figure_notes
        for name, table in tables.items():
            table.to_csv(tmp / f"{name}.csv", index=False)
        plt = _pyplot()
        for spec in specs:
            if progress:
                progress(f"report: {spec.name}")
            fig = plot(spec)
            fig.savefig(tmp / f"{spec.name}.png", dpi=110)
            fig.savefig(tmp / f"{spec.name}.pdf")
            plt.close(fig)
        found = verdicts(study, tables)
        (tmp / "index.html").write_text(render_index(study, specs, tables, found, notes))
    return ReportResult(output, [s.name for s in specs], list(tables), notes, found)


def render_index(study: Study, specs, tables, found: list[Verdict], notes: list[str]) -> str:
    """index.html: verdicts first, then tables and figures (PNG embedded by relative link, PDF linked)."""
    esc = html.escape
    mark = {True: ("ok", "✔"), False: ("bad", "✘"), None: ("none", "–")}
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        "<title>recepfl report</title><style>",
        "body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.4}",
        ".ok{color:#070}.bad{color:#b00}.none{color:#777}table{border-collapse:collapse;font-size:85%}",
        "td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}img{max-width:100%}",
        "figure{margin:1.5em 0}figcaption{font-size:90%;color:#333}</style></head><body>",
        "<h1>recepfl report: receptance-based feedback linearisation</h1>",
        f"<p>Study folder <code>{esc(str(study.folder))}</code>.</p>",
        "<h2>Verdicts</h2><ul>",
    ]
    for v in found:
        cls, sym = mark[v.ok]
        parts.append(f"<li class='{cls}'><b>{sym} {esc(v.topic)}</b>: {esc(v.text)}</li>")
    parts.append("</ul>")
    if study.sweep is not None:
        parts += _stepped_sine_section(study)
    if study.sim_loop is not None:
        parts += _loop_as_built_section(study)
    if notes:
        parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{esc(n)}</li>" for n in notes) + "</ul>")
    parts.append("<h2>Provenance</h2><ul>")
    for kind in (*KINDS, *EXTRA_FILES):
        f = study.files.get(kind)
        if f is not None:
            parts.append(f"<li><code>{kind}.h5</code>: {esc(str(f.attrs.get('command')))} "
                         f"({esc(str(f.attrs.get('created')))})</li>")
    parts.append("</ul><h2>Tables</h2>")
    for name, table in tables.items():
        parts.append(f"<h3>{esc(name)} (<a href='{name}.csv'>CSV</a>)</h3>")
        parts.append(table.to_html(index=False, float_format=lambda v: f"{v:.5g}", na_rep="–", border=0))
    parts.append("<h2>Figures</h2>")
    for spec in specs:
        parts.append(
            f"<figure id='{spec.name}'><a href='{spec.name}.pdf'><img src='{spec.name}.png' alt='{esc(spec.title)}'>"
            f"</a><figcaption><b>{esc(spec.paper)} — {esc(spec.title)}.</b> {esc(spec.caption)} "
            f"(<a href='{spec.name}.pdf'>PDF</a>)</figcaption></figure>")
    parts.append("</body></html>\n")
    return "\n".join(parts)


def _loop_as_built_section(study: Study) -> list[str]:
    """Index section: which cases of the loop as built saturate or diverge, the ζ shortfall, beside the paper."""
    esc = html.escape
    groups = loop_as_built(study)
    parts = ["<h2 id='loop_as_built'>The loop as built, beside the paper's Figure 13</h2>",
             f"<p>sim_loop.h5: {esc(loop_settings(study.sim_loop))} (<a href='#fig13_loop_as_built'>figure</a>, "
             "<a href='closed_loop_as_built_assigned_vs_achieved.csv'>table</a>). Shortfall = identified / assigned "
             "− 1 over the cases that neither saturated nor diverged; no pass/fail on the paper's thresholds.</p>",
             "<table class='loop_as_built'><tr><th>assigned f_n</th><th>saturated at ζ</th><th>diverged at ζ</th>"
             f"<th>ζ shortfall, ζ ≤ {100 * PAPER_ACCURATE_UP_TO:g} %</th>"
             f"<th>ζ shortfall, ζ &gt; {100 * PAPER_ACCURATE_UP_TO:g} %</th><th>f_n error</th></tr>"]
    for g in groups:
        cells = [f"{g['fn']:g} Hz", _percent_list(g["saturated"]), _percent_list(g["diverged"]),
                 _range_text(g["zeta_error_low"]), _range_text(g["zeta_error_high"]), _range_text(g["fn_error"])]
        parts.append("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in cells) + "</tr>")
    parts.append("</table><table class='paper_vs_ours'><tr><th>observation</th><th>paper (section 6, Fig. 13)</th>"
                 "<th>ours (loop as built)</th></tr>")
    for topic, paper, ours in paper_comparison(groups):
        parts.append(f"<tr><td>{esc(topic)}</td><td style='text-align:left'>{esc(paper)}</td>"
                     f"<td style='text-align:left'>{esc(ours)}</td></tr>")
    parts.append("</table>")
    return parts


def _stepped_sine_section(study: Study) -> list[str]:
    """Index section: the time-domain check of the describing function, or why there is none."""
    esc = html.escape
    parts = ["<h2 id='stepped_sine'>Describing function against the time domain</h2>"]
    try:
        ok, text = stepped_sine_text(study)
    except ValueError as exc:
        return parts + [f"<p class='none'>– No stepped-sine check: {esc(str(exc))}.</p>"]
    cls, sym = ("ok", "✔") if ok else ("bad", "✘")
    return parts + [f"<p class='{cls}'><b>{sym}</b> {esc(text)} (<a href='#stepped_sine_check'>figure</a>, "
                    "<a href='stepped_sine_check.csv'>table</a>)</p>"]
