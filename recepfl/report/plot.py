"""Draw a :class:`~recepfl.report.spec.FigureSpec` with matplotlib.

The figure is a plain :class:`matplotlib.figure.Figure`, not one managed by pyplot: drawing
selects no backend (Jupyter's inline backend stays in force) and a batch of figures needs no
``plt.close``. Every line carries the series ``key`` as its ``gid``.
"""

from __future__ import annotations

import numpy as np

from .spec import FigureSpec, Panel

def plot(spec: FigureSpec, fixed: bool = False):
    """Draw a :class:`FigureSpec`; returns the matplotlib Figure (lines carry ``gid = series.key``).

    The Figure is not registered with pyplot (no backend is selected, nothing to close); in
    Jupyter it shows inline as the value of a cell, and ``fig.savefig`` writes it anywhere.
    ``fixed``: no layout engine (constrained layout otherwise), the colour bar an Axes of its own,
    for :func:`~recepfl.report.layout.fixed_layout` to place everything before the figure is printed.
    """
    import matplotlib
    from matplotlib import colors
    from matplotlib.cm import ScalarMappable
    from matplotlib.figure import Figure

    cmap = matplotlib.colormaps["viridis"]
    n = max(1, len(spec.panels))
    ncols = max(1, min(spec.ncols, n))
    nrows = int(np.ceil(n / ncols))
    width = 3.6 * ncols + 0.6 if ncols > 1 else 6.4
    fig = Figure(figsize=(width, 2.9 * nrows + 0.8 if ncols > 1 else 4.4), layout=None if fixed else "constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False)
    for ax, panel in zip(axes.flat, spec.panels):
        draw_panel(ax, panel, cmap)
    for ax in list(axes.flat)[len(spec.panels):]:
        ax.set_visible(False)
    if spec.colorbar:
        cb = spec.colorbar
        norm = (colors.LogNorm if cb.get("log") else colors.Normalize)(vmin=cb["vmin"], vmax=cb["vmax"])
        mappable = ScalarMappable(norm=norm, cmap=cmap)
        if fixed:
            fig.colorbar(mappable, cax=fig.add_axes((0.9, 0.1, 0.02, 0.8)), label=cb["label"])
        else:
            fig.colorbar(mappable, ax=axes, label=cb["label"], shrink=0.8)
    fig.suptitle(f"{spec.title} ({spec.paper})" if spec.paper.startswith("Fig") else spec.title, fontsize=11)
    return fig


def draw_panel(ax, panel: Panel, cmap=None) -> list:
    """Draw one :class:`Panel` on the matplotlib Axes ``ax``; returns the Line2D objects drawn.

    ``cmap`` colours the members of a family (series styled with a ``cmap`` position); viridis
    when not given.
    """
    if cmap is None:
        import matplotlib

        cmap = matplotlib.colormaps["viridis"]
    drawn = []
    right = ax.twinx() if any(s.right for s in panel.series) else None
    for s in panel.series:
        style = dict(s.style)
        if "cmap" in style:
            style["color"] = cmap(style.pop("cmap"))
        target = right if s.right else ax
        (line,) = target.plot(s.x, s.y, label=s.label, **style)
        line.set_gid(s.key)
        drawn.append(line)
    for value, label in panel.vlines:
        ax.axvline(value, color="0.7", lw=0.8, ls="-.", zorder=0)
        if label:  # the line says what it is (the gap, the assigned f_n …)
            ax.text(value, 0.98, f" {label}", transform=ax.get_xaxis_transform(), rotation=90, va="top",
                    ha="right", fontsize=6, color="0.35")
    for value, label in panel.hlines:
        ax.axhline(value, color="0.7", lw=0.8, ls="-.", zorder=0)
        if label:
            ax.text(0.01, value, f" {label}", transform=ax.get_yaxis_transform(), va="bottom", ha="left",
                    fontsize=6, color="0.35")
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
    return drawn


def freeze_minor_ticks(fig) -> None:
    """Replace the minor Tick artists of every log axis spanning more than a decade by one Line2D
    of tick marks at the same places, for a figure about to be printed once (a PNG of the report).

    Each minor Tick is two lines, a grid line and two labels, updated and measured by every layout
    pass and the draw; on such an axis matplotlib labels no minor tick (``LogFormatter``'s
    ``minor_thresholds``), so only the marks are drawn: the same marker, size, width and colour,
    outside the layout. The marks stay where they are when the view changes afterwards: not for a
    figure shown interactively (:func:`plot` returns the figure with its usual ticks).
    """
    from matplotlib.lines import Line2D
    from matplotlib.ticker import NullLocator

    for ax in fig.axes:
        for axis, limits, name in ((ax.xaxis, ax.get_xlim, "x"), (ax.yaxis, ax.get_ylim, "y")):
            if axis.get_scale() != "log" or not axis.get_visible():
                continue
            low, high = sorted(limits())
            if not (low > 0 and np.log10(high / low) > 1.0):   # minor labels may show below a decade
                continue
            locs = np.asarray(axis.get_minorticklocs())
            locs = locs[(locs >= low) & (locs <= high)]
            tick = axis.get_minor_ticks(1)[0]
            mark = tick.tick1line if tick.tick1line.get_visible() else tick.tick2line
            at = np.full_like(locs, 0.0 if mark is tick.tick1line else 1.0)
            xy = (locs, at) if name == "x" else (at, locs)
            marks = Line2D(*xy, transform=ax.get_xaxis_transform() if name == "x" else ax.get_yaxis_transform(),
                           linestyle="none", marker=mark.get_marker(), markersize=mark.get_markersize(),
                           markeredgewidth=mark.get_markeredgewidth(), color=mark.get_color(), clip_on=False,
                           zorder=axis.get_zorder())
            marks.set_in_layout(False)
            ax.add_artist(marks)
            axis.set_minor_locator(NullLocator())
