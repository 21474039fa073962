"""Figures of the zero dynamics (paper section 5, eq 26): Figs 8–10 analogues."""

from __future__ import annotations

import numpy as np

from .figures_nonlinear import _family_over_amplitude
from .spec import AMPLITUDE_AXIS, FigureSpec, Panel, Series, gap_line
from .study import Study, _attr_list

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
    vlines = gap_line(gap)
    xscale = "linear" if zoom else "log"
    panels = [
        Panel("real part", AMPLITUDE_AXIS, "Re λ (rad/s)", re_series, xscale=xscale, vlines=vlines,
              hlines=[(0.0, "")]),
        Panel("imaginary part", AMPLITUDE_AXIS, "Im λ / 2π (Hz)", im_series, xscale=xscale, vlines=vlines,
              legend=False),
    ]
    if zoom:  # one row per pole, so that each axis spans only that pole's motion
        n_poles = max((poles.shape[1] for _, poles, _ in sets), default=0)
        panels = []
        for p in range(n_poles):
            for part, unit, series in (("real part", "Re λ (rad/s)", re_series),
                                       ("imaginary part", "Im λ / 2π (Hz)", im_series)):
                mine = [s for s in series if s.key.endswith(f"_{p}")]
                panels.append(Panel(f"pole {p + 1}: {part}", AMPLITUDE_AXIS, unit, mine, xscale="linear",
                                    vlines=vlines, legend=part == "real part"))
        return FigureSpec("fig10_zero_dynamics_poles_zoom", "Figure 10", "Zero-dynamics poles near the gap",
                          "What it shows: Figure 9 zoomed to 0.8 g ≤ X ≤ 4 g (g the gap, vertical line), one row "
                          "per zero-dynamics pole so that each axis spans that pole's own motion. What to look for: "
                          "the poles start to move where the gap closes; the real parts must stay below zero.",
                          panels, ncols=2)
    attrs = zd.group_attrs("zerodyn")
    return FigureSpec("fig09_zero_dynamics_poles", "Figure 9", "Poles of the zero dynamics",
                      f"Real (left) and imaginary (right) parts of the zero-dynamics poles against X; method "
                      f"{attrs.get('method', 'exact')}; stable when every Re λ < 0.", panels, ncols=2)
