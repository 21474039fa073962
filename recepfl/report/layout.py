"""A fixed layout for a report figure printed once: every Axes placed from the sizes of its
decorations, computed from the strings of its tick labels, titles and axis labels (the text metrics
of the renderer the figure is printed with), without laying out and measuring the Tick artists.

matplotlib's constrained layout measures every tick label of every Axes in two passes, and the draw
measures them again to place the axis labels and the titles: about a third of the drawing time of
the report (docs/report.md, "Drawing time"). The figures of :func:`~recepfl.report.plot.plot` are a
regular grid of panels (an optional twin y axis on the right of a panel, an optional colour bar at
the right of the grid, a suptitle), so their geometry follows from a few text sizes: the widest y
tick label of each column, the tallest x tick label of each row, the titles and labels. Like
constrained layout, every panel of the grid has the same size and the margins of each row and
column are as wide as its own decorations. The axis labels and the titles are then fixed where the
draw would put them, so that the draw measures nothing more to place them (a panel whose y axis has an
offset text, ``1e−5`` above it, keeps matplotlib's own placement of its title).

For a figure about to be printed at its size: resizing it afterwards keeps the margins in points.
"""

from __future__ import annotations

import numpy as np

#: space around each panel with its decorations, and below the suptitle (points)
PAD = 4.0
#: offset texts sit this far from the tick labels (matplotlib's ``Axis.OFFSETTEXTPAD``, points)
OFFSET_PAD = 3.0
#: the colour bar: its length over the span of the grid, length / width, and its gap to the grid
#: over the width of the grid (``Figure.colorbar``'s shrink, aspect and pad as the report drew it)
COLORBAR_SHRINK, COLORBAR_ASPECT, COLORBAR_PAD = 0.8, 20.0, 0.04


class _Text:
    """Sizes of one-line strings (points) as matplotlib lays them out on the renderer the figure is
    printed with: each string (with its font) measured once, by a :class:`matplotlib.text.Text`."""

    def __init__(self, fig, renderer):
        self.fig, self.renderer, self.scale = fig, renderer, 72.0 / fig.dpi
        self.known: dict = {}

    def size(self, text: str, prop) -> tuple[float, float]:
        """(width, height) in points."""
        from matplotlib.text import Text

        if not text:
            return 0.0, 0.0
        key = (text, hash(prop))
        if key not in self.known:
            probe = Text(0.0, 0.0, text, fontproperties=prop.copy())
            probe.set_figure(self.fig)
            box = probe.get_window_extent(self.renderer)
            self.known[key] = (box.width * self.scale, box.height * self.scale)
        return self.known[key]


def _tick_labels(axis) -> tuple[list[tuple[float, str]], str, np.ndarray]:
    """The (position in axes fraction, string) of every tick label the draw shows, the offset text and
    the major tick locations within the view.

    The same locators and formatters the draw calls, on the same view interval (major and minor ticks,
    those within the view); a formatter keeps the state of its last call, as after the draw.
    """
    from matplotlib.ticker import NullLocator

    low, high = sorted(axis.get_view_interval())
    transform = axis.get_transform()
    t_low, t_high = transform.transform([low, high])
    span = t_high - t_low
    out, offset, major = [], "", np.zeros(0)
    for locator, formatter, locs in ((axis.get_major_locator(), axis.get_major_formatter(), axis.get_majorticklocs),
                                     (axis.get_minor_locator(), axis.get_minor_formatter(), axis.get_minorticklocs)):
        if isinstance(locator, NullLocator):
            continue
        where = np.asarray(locs(), float)
        labels = formatter.format_ticks(where)
        fraction = (transform.transform(where) - t_low) / span if span else np.zeros_like(where)
        inside = (fraction >= -1e-10) & (fraction <= 1 + 1e-10)
        if formatter is axis.get_major_formatter():
            offset, major = formatter.get_offset(), where[inside]
        out += [(float(f), s) for f, s, keep in zip(fraction, labels, inside) if s and keep]
    return out, offset, major


def _tick_reach(name: str) -> tuple[float, float]:
    """(outward length of a major tick, pad to its label) in points, from rcParams ('x' or 'y')."""
    from matplotlib import rcParams

    size, direction = rcParams[f"{name}tick.major.size"], rcParams[f"{name}tick.direction"]
    return {"out": 1.0, "inout": 0.5}.get(direction, 0.0) * size, rcParams[f"{name}tick.major.pad"]


class _Decorations:
    """The decorations of one panel (an Axes, its twins) outside its box, in points, and where the
    axis labels go."""

    def __init__(self, ax, twins, text: _Text, width: float, height: float):
        from matplotlib import rcParams

        self.ax, self.twins = ax, twins
        self.left = self.right = self.bottom = self.top = 0.0
        self.labels = []   # (axis, side, distance from the axes edge in points)
        self.pinned = []   # (axis, its major tick locations in the view)
        self.keep_title, self.offset = False, ""   # the offset text of the panel's own y axis
        for a in (ax, *twins):
            for axis, side in ((a.xaxis, a.xaxis.get_label_position()), (a.yaxis, a.yaxis.get_label_position())):
                if axis.get_visible():
                    self._axis(axis, side, text, width if axis is a.xaxis else height)
        title = ax.title.get_text()
        if title:
            w, h = text.size(title, ax.title.get_fontproperties())
            title_top = rcParams["axes.titlepad"] + h
            if self.offset:   # '1e−5' above the y axis: matplotlib lifts a title it overlaps
                ow, oh = text.size(self.offset, ax.yaxis.offsetText.get_fontproperties())
                self.keep_title = True
                overlap = ow > (width - w) / 2
                title_top = max(title_top, OFFSET_PAD + oh + (h + rcParams["axes.titlepad"] if overlap else 0.0))
            self.top = max(self.top, title_top)

    def _axis(self, axis, side, text: _Text, length: float):
        from matplotlib.ticker import FixedLocator

        tick_out, pad = _tick_reach("x" if side in ("bottom", "top") else "y")
        labels, offset, major = _tick_labels(axis)
        if not isinstance(axis.get_major_locator(), FixedLocator) and not hasattr(axis.axes, "_colorbar"):
            self.pinned.append((axis, major))
        if axis is self.ax.yaxis:
            self.offset = offset
        reach = tick_out
        if labels:
            prop = _tick_font(axis)
            sizes = [(f, *text.size(s, prop)) for f, s in labels]
            vertical = side in ("left", "right")
            across = max(w if vertical else h for _, w, h in sizes)
            reach = tick_out + pad + across
            # a label at either end of the axis reaches past it by half its extent along the axis
            before = max([(w if not vertical else h) / 2 - f * length for f, w, h in sizes] + [0.0])
            after = max([(w if not vertical else h) / 2 - (1 - f) * length for f, w, h in sizes] + [0.0])
            if vertical:
                self.bottom, self.top = max(self.bottom, before), max(self.top, after)
            else:
                self.left, self.right = max(self.left, before), max(self.right, after)
        self.labels.append((axis, side, reach + axis.labelpad))
        total = reach
        label = axis.label.get_text()
        if label:
            total += axis.labelpad + text.size(label, axis.label.get_fontproperties())[1]
        if offset:
            oh = text.size(offset, axis.offsetText.get_fontproperties())[1]
            if side in ("bottom", "top"):
                total = max(total, reach + OFFSET_PAD + oh)
            else:
                self.top = max(self.top, OFFSET_PAD + oh)
        setattr(self, side, max(getattr(self, side), total))


def _tick_font(axis):
    from matplotlib import rcParams
    from matplotlib.font_manager import FontProperties

    name = "x" if axis.axis_name == "x" else "y"
    return FontProperties(size=rcParams[f"{name}tick.labelsize"])


def fixed_layout(fig, renderer) -> None:
    """Place the panels of a :func:`~recepfl.report.plot.plot` figure (no layout engine) for printing.

    ``renderer``: the one the figure is printed with (``FigureCanvasAgg(fig).get_renderer()``), at the
    figure's dpi. The panels are the Axes with a subplot spec (one per grid cell; a twin shares its
    cell), a colour bar any other Axes (drawn right of the grid). Two passes: the tick locators of
    the second see the panel sizes of the first (``AutoLocator`` chooses its ticks by the length of
    the axis).
    """
    from matplotlib.ticker import FixedLocator
    from matplotlib.transforms import ScaledTranslation

    panels, twins, bars = {}, {}, []
    for ax in fig.axes:
        spec = ax.get_subplotspec()
        if spec is None:
            bars.append(ax)
        elif not ax.get_visible():
            continue
        elif (key := (spec.rowspan.start, spec.colspan.start)) in panels:
            twins[key].append(ax)
        else:
            panels[key], twins[key] = ax, []
    if not panels:
        return
    grid = next(iter(panels.values())).get_subplotspec().get_gridspec()
    nrows, ncols = grid.get_geometry()
    text = _Text(fig, renderer)
    width_pt, height_pt = fig.get_figwidth() * 72.0, fig.get_figheight() * 72.0
    suptitle = fig._suptitle if getattr(fig, "_suptitle", None) is not None else None
    top_band = PAD
    if suptitle is not None and suptitle.get_text():   # at the top, like constrained layout puts it
        suptitle.set_y(1 - PAD / height_pt)
        top_band = 2 * PAD + text.size(suptitle.get_text(), suptitle.get_fontproperties())[1]
    inner_w, inner_h = width_pt / ncols / 2, height_pt / nrows / 2   # a first guess, for the end labels
    for _ in range(2):   # the locators of the second pass see the panels where the first put them
        deco = {key: _Decorations(ax, twins[key], text, inner_w, inner_h) for key, ax in panels.items()}
        left = [max([d.left for (r, c), d in deco.items() if c == col] + [0.0]) for col in range(ncols)]
        right = [max([d.right for (r, c), d in deco.items() if c == col] + [0.0]) for col in range(ncols)]
        top = [max([d.top for (r, c), d in deco.items() if r == row] + [0.0]) for row in range(nrows)]
        bottom = [max([d.bottom for (r, c), d in deco.items() if r == row] + [0.0]) for row in range(nrows)]
        inner_h = (height_pt - top_band - sum(top) - sum(bottom) - 2 * PAD * nrows) / nrows
        span = nrows * inner_h + sum(top[1:]) + sum(bottom[:-1]) + 2 * PAD * (nrows - 1)
        bar_w = COLORBAR_SHRINK * span / COLORBAR_ASPECT
        bar_deco = [_Decorations(bar, [], text, bar_w, COLORBAR_SHRINK * span) for bar in bars]
        bar_gap = COLORBAR_PAD * (width_pt - sum(2 * PAD + d.right + d.left + bar_w for d in bar_deco))
        bar_band = sum(bar_gap + PAD + bar_w + d.right + d.left for d in bar_deco)
        inner_w = (width_pt - sum(left) - sum(right) - 2 * PAD * ncols - bar_band) / ncols
        if inner_w <= 0 or inner_h <= 0:
            return   # decorations larger than the figure: leave matplotlib's default positions
        x_of = np.cumsum([0.0] + [left[c] + right[c] + 2 * PAD + inner_w for c in range(ncols)])
        y_of = np.cumsum([0.0] + [top[r] + bottom[r] + 2 * PAD + inner_h for r in range(nrows)])
        for (row, col), ax in panels.items():
            x0 = x_of[col] + PAD + left[col]
            y_top = top_band + y_of[row] + PAD + top[row]
            ax.set_position([x0 / width_pt, 1 - (y_top + inner_h) / height_pt, inner_w / width_pt,
                             inner_h / height_pt])
        x, y_top = x_of[-1], top_band + PAD + top[0] + (1 - COLORBAR_SHRINK) / 2 * span
        for bar, d in zip(bars, bar_deco):
            x += bar_gap + d.left
            bar.set_position([x / width_pt, 1 - (y_top + COLORBAR_SHRINK * span) / height_pt, bar_w / width_pt,
                              COLORBAR_SHRINK * span / height_pt])
            x += bar_w + d.right + PAD
    placed = [*deco.values(), *bar_deco]
    for d in placed:
        # the major ticks the layout measured, those in the view only: the draw makes a Tick artist
        # (three lines, two texts) for every location its locator returns, a quarter of them outside
        for axis, locations in d.pinned:
            axis.set_major_locator(FixedLocator(locations))
        # the axis labels where the draw would put them (it measures nothing to do so)
        for axis, side, distance in d.labels:
            if not axis.label.get_text():
                continue
            dx, dy = {"left": (-distance, 0.0), "right": (distance, 0.0), "bottom": (0.0, -distance),
                      "top": (0.0, distance)}[side]
            x, y = {"left": (0.0, 0.5), "right": (1.0, 0.5), "bottom": (0.5, 0.0), "top": (0.5, 1.0)}[side]
            axis.set_label_coords(x, y, transform=axis.axes.transAxes
                                  + ScaledTranslation(dx / 72.0, dy / 72.0, fig.dpi_scale_trans))
        title = d.ax.title
        if title.get_text() and not d.keep_title:
            d.ax.set_title(title.get_text(), y=1.0, fontproperties=title.get_fontproperties().copy(),
                           color=title.get_color())
