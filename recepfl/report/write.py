"""Store a report: PNG + PDF per figure, CSV per table and ``index.html``; the output folder is
replaced atomically, and only when it is new, empty or an earlier report (:mod:`recepfl.outputs`)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from ..limits import available_cores
from ..outputs import atomic_folder
from .figures import compute_figures
from .index import render_index
from .layout import fixed_layout
from .plot import freeze_minor_ticks, plot
from .spec import FigureSpec
from .study import Study, load_study
from .tables import compute_tables
from .verdicts import Verdict, verdicts

@dataclass
class ReportResult:
    folder: Path
    figures: list[str]
    tables: list[str]
    notes: list[str]
    verdicts: list[Verdict]


@dataclass
class Built:
    """A report computed but not drawn: figure descriptions, tables, verdicts, notes and index.html."""

    study: Study
    specs: list[FigureSpec]
    tables: dict
    notes: list[str]
    verdicts: list[Verdict]
    index: str

    @property
    def figures(self) -> list[str]:
        return [s.name for s in self.specs]


def build_report(study: Study, pdf: bool = True) -> Built:
    """Compute every figure, table and verdict of ``study`` and render index.html (nothing drawn or
    written); ``pdf``: the index links a PDF of every figure (else the PNG)."""
    notes = [f"{k}.h5 missing in {study.folder}" for k in study.missing()]
    tables, table_notes = compute_tables(study)
    specs, figure_notes = compute_figures(study)
    notes += table_notes + figure_notes
    found = verdicts(study, tables)
    return Built(study, specs, tables, notes, found, render_index(study, specs, tables, found, notes, pdf=pdf))


#: the resolution of the PNG figures
PNG_DPI = 110
#: zlib level of the PNGs: 1 encodes the 20 figures in 0.50 s of CPU where PIL's default 6 took 0.80 s,
#: for files 6 % larger (3.3 MB against 3.1 MB)
PNG_COMPRESSION = 1


def _draw_one(spec: FigureSpec, folder: Path, pdf: bool) -> str:
    """Draw one figure into ``folder`` (PNG at :data:`PNG_DPI`, and a PDF); returns its name.

    The panels are placed by :func:`~recepfl.report.layout.fixed_layout` from the sizes of their
    tick labels and titles (no layout engine: constrained layout measured every tick label three
    times a figure; ~40 % less drawing CPU). The PNG is printed by the Agg canvas itself, not by
    ``Figure.savefig`` (which draws once with drawing disabled, then again). The minor ticks of the
    log axes are drawn as one line of marks each (:func:`~recepfl.report.plot.freeze_minor_ticks`;
    docs/report.md, "Drawing time")."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = plot(spec, fixed=True)
    fig.set_dpi(PNG_DPI)
    freeze_minor_ticks(fig)
    canvas = FigureCanvasAgg(fig)
    fixed_layout(fig, canvas.get_renderer())
    canvas.print_png(folder / f"{spec.name}.png", pil_kwargs={"compress_level": PNG_COMPRESSION})
    if pdf:
        fig.savefig(folder / f"{spec.name}.pdf")
    return spec.name   # the figure is dropped, not cleared: Figure.clear() rebuilds every Axes (~5 % of a draw)


def _draw(specs, folder: Path, pdf: bool, progress) -> None:
    for spec in specs:
        if progress:
            progress(f"report: {spec.name}")
        _draw_one(spec, folder, pdf)


def drawing_cost(spec: FigureSpec) -> float:
    """A relative estimate of a figure's drawing time: one for the figure, one per panel (its Axes and
    Tick artists, laid out by :func:`~recepfl.report.layout.fixed_layout`), and a panel for every 40
    curves (measured: 0.05–0.07 s of CPU a unit on the sample study, log axes or not)."""
    return 1 + len(spec.panels) + sum(len(p.series) for p in spec.panels) / 40


def _draw_in_parallel(specs, folder: Path, pdf: bool, progress, workers: int) -> None:
    """Draw the figures on ``workers`` forked processes (matplotlib draws in one thread; the
    figures are independent; :class:`recepfl.forking.ForkedJobs`: the specs inherited, not
    pickled). Each worker takes the next figure when it is done, the costliest first
    (:func:`drawing_cost`), so the processes finish together. matplotlib's figure and Agg modules
    are imported before the fork, once. A figure that fails fails the report (its exception is
    raised here); a worker that dies or hangs is one :class:`~recepfl.forking.WorkerError` line."""
    import matplotlib.backends.backend_agg  # noqa: F401  (imported once, inherited by the workers)
    import matplotlib.figure  # noqa: F401

    from ..forking import ForkedJobs

    order = sorted(specs, key=drawing_cost, reverse=True)
    with ForkedJobs(lambda spec: _draw_one(spec, folder, pdf), order, workers, "report",
                    "rerun with --workers 1 (figures drawn in one process)") as jobs:
        for _, name in jobs.results():
            if progress:
                progress(f"report: {name}")


def write_report(study_folder: str | os.PathLike, output: str | os.PathLike, progress=None, pdf: bool = False,
                 workers: int | None = None) -> ReportResult:
    """Compute, plot and store the report of a study folder into ``output`` (replaced atomically).

    Parameters
    ----------
    pdf : also a PDF of every figure (beside the PNG; about as long again to draw).
    workers : processes drawing the figures (default: the available CPUs; 1 draws in this
        process; forked workers need the ``fork`` start method, else one process draws, and so
        does a process with other threads running, with a warning: :func:`recepfl.forking.fork_hazard`).
    """
    import multiprocessing as mp
    import warnings

    from ..errors import RecepflWarning
    from ..forking import fork_hazard, hazard_warning

    study = load_study(study_folder)
    output = Path(output)
    with atomic_folder(output, "report", [study.folder]) as tmp:   # refuses a folder it did not write
        built = build_report(study, pdf=pdf)
        for name, table in built.tables.items():
            table.to_csv(tmp / f"{name}.csv", index=False, float_format="%.5g")   # 5 significant digits
        workers = max(1, min(available_cores() if workers is None else int(workers), len(built.specs)))
        if workers > 1 and "fork" in mp.get_all_start_methods() and (threads := fork_hazard()):
            warnings.warn(hazard_warning("report", threads, "the figures are drawn in this process"), RecepflWarning,
                          stacklevel=2)
            workers = 1
        if workers > 1 and "fork" in mp.get_all_start_methods():
            _draw_in_parallel(built.specs, tmp, pdf, progress, workers)
        else:
            _draw(built.specs, tmp, pdf, progress)
        (tmp / "index.html").write_text(built.index)
    return ReportResult(output, built.figures, list(built.tables), built.notes, built.verdicts)
