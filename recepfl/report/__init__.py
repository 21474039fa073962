"""Figures, tables and the index of a study: the analogues of the paper's Figures 5–17.

Three layers, kept apart (STYLE.md):

1. **compute** — ``figure_*`` functions read the stage files (:class:`Study`) and return a
   :class:`FigureSpec`: panels of named series (plain arrays) with axis labels and units;
   ``table_*`` functions return :class:`pandas.DataFrame`; :func:`verdicts` the headline.
2. **plot** — :func:`plot` turns a :class:`FigureSpec` into a matplotlib figure (matplotlib
   imported lazily, no backend selected, so Jupyter's inline backend stays in force). Every line
   carries the series ``key`` as its ``gid``, so a test can compare what was drawn with the HDF5
   arrays.
3. **store** — :func:`write_report` saves PNG + PDF per figure, CSV per table and
   ``index.html``; the output folder is replaced atomically.

A study folder holds any of ``frf.h5``, ``modal.h5``, ``sweep.h5``, ``zerodyn.h5``, ``sim.h5``;
a missing file drops the figures that need it, with a note in the index. ``sim_loop.h5`` (a second
``sim`` file: the loop as built, filter and force limit on) adds the loop-as-built Figure 13, its
table and an index section beside the paper's observations.

Modules: :mod:`~recepfl.report.study` (reading a study folder), :mod:`~recepfl.report.spec`
(figure descriptions), one module of figures per section of the paper
(:mod:`~recepfl.report.figures_fit`, :mod:`~recepfl.report.figures_nonlinear`,
:mod:`~recepfl.report.figures_zerodyn`, :mod:`~recepfl.report.figures_closedloop`) and their
table :mod:`~recepfl.report.figures`, :mod:`~recepfl.report.tables`,
:mod:`~recepfl.report.verdicts` (verdicts and text), :mod:`~recepfl.report.plot`,
:mod:`~recepfl.report.index` (index.html) and :mod:`~recepfl.report.write`.
"""

from .figures import FIGURES, compute_figures
from .figures_closedloop import (figure_assigned_vs_achieved, figure_closed_loop_assigned, figure_closed_loop_frf,
                                 figure_closed_loop_phase, figure_internal_dynamics, figure_loop_as_built,
                                 figure_time_responses, loop_settings)
from .figures_fit import QUANTITY_POWER, figure_dynamic_stiffness, figure_frf_fit, figure_stabilisation, window_decay
from ..steppedsine import SteppedSineResult
from .figures_nonlinear import (STEPPED_SINE_MARGIN_HZ, STEPPED_SINE_TOLERANCE, figure_stepped_sine,
                                figure_sweep, stepped_sine_check)
from .figures_zerodyn import figure_zero_dynamics_frf, figure_zero_dynamics_poles
from .index import render_index
from .plot import draw_panel, plot
from .spec import MAX_AMPLITUDE_CURVES, MAX_TIME_POINTS, FigureSpec, Panel, Series
from .study import EXTRA_FILES, KINDS, ClosedLoop, Study, closed_loop_cases, load_study
from .tables import (TABLES, compute_tables, synthesis_error, table_closed_loop, table_loop_as_built, table_modal,
                     table_stepped_sine, table_zero_dynamics)
from .verdicts import (PAPER_ACCURATE_UP_TO, PAPER_FIG13, Verdict, loop_as_built, paper_comparison,
                       stepped_sine_text, verdicts)
from .write import Built, ReportResult, build_report, write_report

__all__ = [
    "FIGURES", "TABLES", "KINDS", "EXTRA_FILES", "MAX_AMPLITUDE_CURVES", "MAX_TIME_POINTS", "QUANTITY_POWER",
    "STEPPED_SINE_TOLERANCE", "STEPPED_SINE_MARGIN_HZ", "PAPER_FIG13", "PAPER_ACCURATE_UP_TO",
    "Study", "load_study", "ClosedLoop", "closed_loop_cases", "Series", "Panel", "FigureSpec", "SteppedSineResult",
    "Verdict", "ReportResult", "window_decay", "stepped_sine_check", "loop_settings",
    "figure_frf_fit", "figure_dynamic_stiffness", "figure_stabilisation", "figure_sweep", "figure_stepped_sine",
    "figure_zero_dynamics_frf", "figure_zero_dynamics_poles", "figure_closed_loop_frf",
    "figure_closed_loop_assigned", "figure_closed_loop_phase", "figure_internal_dynamics",
    "figure_assigned_vs_achieved", "figure_loop_as_built", "figure_time_responses", "compute_figures",
    "table_modal", "table_stepped_sine", "table_zero_dynamics", "table_closed_loop", "table_loop_as_built",
    "synthesis_error", "compute_tables", "verdicts", "loop_as_built", "paper_comparison", "stepped_sine_text",
    "plot", "draw_panel", "render_index", "Built", "build_report", "write_report",
]
