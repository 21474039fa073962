"""Store a report: PNG + PDF per figure, CSV per table and ``index.html``; the output folder is
replaced atomically, and only when it is new, empty or an earlier report (:mod:`recepfl.outputs`)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from ..outputs import atomic_folder
from .figures import compute_figures
from .index import render_index
from .plot import plot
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


def build_report(study: Study) -> Built:
    """Compute every figure, table and verdict of ``study`` and render index.html (nothing drawn or written)."""
    notes = [f"{k}.h5 missing in {study.folder}" for k in study.missing()]
    tables, table_notes = compute_tables(study)
    specs, figure_notes = compute_figures(study)
    notes += table_notes + figure_notes
    found = verdicts(study, tables)
    return Built(study, specs, tables, notes, found, render_index(study, specs, tables, found, notes))


def write_report(study_folder: str | os.PathLike, output: str | os.PathLike, progress=None) -> ReportResult:
    """Compute, plot and store the report of a study folder into ``output`` (replaced atomically)."""
    study = load_study(study_folder)
    output = Path(output)
    with atomic_folder(output, "report", [study.folder]) as tmp:   # refuses a folder it did not write
        built = build_report(study)
        for name, table in built.tables.items():
            table.to_csv(tmp / f"{name}.csv", index=False, float_format="%.5g")   # 5 significant digits
        for spec in built.specs:
            if progress:
                progress(f"report: {spec.name}")
            fig = plot(spec)
            fig.savefig(tmp / f"{spec.name}.png", dpi=110)
            fig.savefig(tmp / f"{spec.name}.pdf")
        (tmp / "index.html").write_text(built.index)
    return ReportResult(output, built.figures, list(built.tables), built.notes, built.verdicts)
