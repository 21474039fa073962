"""Figure descriptions, the output of the compute layer and the input of :func:`~recepfl.report.plot.plot`.

A :class:`FigureSpec` is panels of named series (plain arrays) with axis labels and units; every
line drawn carries its series ``key`` as the matplotlib ``gid``, so a test can compare what was
drawn with the HDF5 arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: most curves drawn per panel for families over amplitude (the data keep every amplitude)
MAX_AMPLITUDE_CURVES = 10
#: most points drawn per time history (decimated by a whole step)
MAX_TIME_POINTS = 4000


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


#: the x axis of every figure over amplitude: X in mm
AMPLITUDE_AXIS = "amplitude X (mm)"


def gap_line(gap) -> list[tuple[float, str]]:
    """The gap g as a labelled vertical line on an :data:`AMPLITUDE_AXIS` (none when the file has no gap)."""
    return [] if gap is None else [(1e3 * float(gap), "gap g")]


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
