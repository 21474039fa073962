"""recepfl.report.layout: the fixed layout of a printed report figure is as clean as matplotlib's own.

Every figure of the fixture study is placed by ``fixed_layout`` and drawn; matplotlib then measures
what it drew (the tight boxes of every Axes, the tick labels, the axis labels): nothing leaves the
figure, no panel's decorations overlap another's or the colour bar's or the suptitle, and every axis
label sits ``labelpad`` from its tick labels, where matplotlib's automatic placement puts it.
"""

import numpy as np
import pytest

import contract_fixtures as cf
from recepfl import report


@pytest.fixture(scope="module")
def printed(tmp_path_factory, rig, exact_modal):
    """Every figure of the fixture study with its fixed layout, drawn at the report's dpi."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from recepfl.report.layout import fixed_layout
    from recepfl.report.plot import freeze_minor_ticks
    from recepfl.report.write import PNG_DPI

    folder = tmp_path_factory.mktemp("study")
    cf.write_study(folder, rig, exact_modal)
    out = []
    for spec in report.build_report(report.load_study(folder)).specs:
        fig = report.plot(spec, fixed=True)
        fig.set_dpi(PNG_DPI)
        freeze_minor_ticks(fig)
        canvas = FigureCanvasAgg(fig)
        fixed_layout(fig, canvas.get_renderer())
        canvas.draw()
        out.append((spec.name, fig, canvas.get_renderer()))
    return out


def _drawn_tick_labels(axis, renderer):
    """The boxes of the tick labels drawn on ``axis`` (those within the Axes along the axis)."""
    box = axis.axes.get_window_extent(renderer)
    along = (box.x0, box.x1) if axis.axis_name == "x" else (box.y0, box.y1)
    out = []
    for label in axis.get_ticklabels(minor=False) + axis.get_ticklabels(minor=True):
        if not (label.get_visible() and label.get_text()):
            continue
        b = label.get_window_extent(renderer)
        centre = (b.x0 + b.x1) / 2 if axis.axis_name == "x" else (b.y0 + b.y1) / 2
        if along[0] - 1 <= centre <= along[1] + 1:
            out.append(b)
    return out


def test_the_figures_have_both_kinds_of_decorations(printed):
    """The fixture study exercises a twin y axis and a colour bar (else the checks below prove less)."""
    assert any(len([a for a in fig.axes if a.get_subplotspec() is None]) == 1 for _, fig, _ in printed)
    assert any(a.yaxis.get_label_position() == "right" and a.get_subplotspec() is not None
               for _, fig, _ in printed for a in fig.axes)


def test_nothing_leaves_the_figure_and_no_panel_overlaps_another(printed):
    for name, fig, renderer in printed:
        width, height = fig.bbox.width, fig.bbox.height
        boxes = []
        for ax in fig.axes:
            if not ax.get_visible():
                continue
            spec = ax.get_subplotspec()
            box = ax.get_tightbbox(renderer)
            assert box.x0 >= -0.5 and box.y0 >= -0.5 and box.x1 <= width + 0.5 and box.y1 <= height + 0.5, \
                (name, box.bounds, (width, height))
            boxes.append(("bar" if spec is None else spec.num1, box))
        top = fig._suptitle.get_window_extent(renderer)
        for i, (cell, box) in enumerate(boxes):
            assert not box.overlaps(top), (name, cell)
            for other, box2 in boxes[i + 1:]:
                assert cell == other or not box.overlaps(box2), (name, cell, other)


def test_axis_labels_sit_labelpad_from_their_tick_labels(printed):
    """The label coordinates the layout fixed are where matplotlib's placement would put them: the
    sizes of the tick labels were computed right (within a pixel of matplotlib's own boxes)."""
    checked = 0
    for name, fig, renderer in printed:
        for ax in fig.axes:
            for axis in (ax.xaxis, ax.yaxis):
                if not (ax.get_visible() and axis.get_visible() and axis.label.get_text()):
                    continue
                ticks = _drawn_tick_labels(axis, renderer)
                if not ticks:
                    continue
                label = axis.label.get_window_extent(renderer)
                pad = axis.labelpad * fig.dpi / 72
                side = axis.get_label_position()
                gap = {"bottom": min(b.y0 for b in ticks) - label.y1, "top": label.y0 - max(b.y1 for b in ticks),
                       "left": min(b.x0 for b in ticks) - label.x1, "right": label.x0 - max(b.x1 for b in ticks)}[side]
                assert gap == pytest.approx(pad, abs=1.5), (name, axis.label.get_text(), side, gap, pad)
                checked += 1
    assert checked > 50


def test_each_panel_has_the_size_of_the_others_and_most_of_its_cell(printed):
    """Like constrained layout: the panels of a grid are equal, and the margins are not wasteful."""
    for name, fig, renderer in printed:
        panels = [a for a in fig.axes if a.get_visible() and a.get_subplotspec() is not None]
        sizes = np.array([a.get_position().size for a in panels])
        assert np.allclose(sizes, sizes[0], rtol=1e-9), name
        nrows, ncols = panels[0].get_subplotspec().get_gridspec().get_geometry()
        assert sizes[0][0] * ncols > 0.6 and sizes[0][1] * nrows > 0.55, (name, sizes[0])


def test_only_the_ticks_in_the_view_are_made(printed):
    """The layout pins the major ticks it measured, those in the view: the draw makes no Tick artist for
    the locations its locator returns outside (a quarter of them, three lines and two texts each)."""
    for name, fig, _ in printed:
        for ax in fig.axes:
            if ax.get_subplotspec() is None or not ax.get_visible():
                continue   # the colour bar keeps its own locator
            for axis in (ax.xaxis, ax.yaxis):
                if axis.get_visible():
                    low, high = sorted(axis.get_view_interval())
                    span = high - low
                    locs = axis.get_majorticklocs()
                    assert len(locs) and all(low - 1e-9 * span <= v <= high + 1e-9 * span for v in locs), name
