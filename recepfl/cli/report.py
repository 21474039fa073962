"""``recepfl report DIR -o report/``: figures, tables and index.html from the stage files in DIR."""

import click

from .options import emit_json, json_option, progress, stage


@click.command(name="report")
@click.argument("folder", type=click.Path(file_okay=False))
@click.option("-o", "--output", "output", required=True, type=click.Path(file_okay=False),
              help="Report folder: new, empty, or an earlier recepfl report (replaced atomically; a folder holding anything else is refused, never removed).")
@click.option("--pdf", is_flag=True, help="Also a PDF of every figure (beside the PNG; about as long again to draw).")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Processes drawing the figures [the available CPUs].")
@json_option
@stage
def command(folder, output, pdf, workers, as_json):
    """Figures (PNG, with --pdf also PDF), tables (CSV) and index.html of a study folder.

    FOLDER holds any of frf.h5, modal.h5, sweep.h5, zerodyn.h5, sim.h5; a missing file drops its
    figures with a note in the index.
    """
    import matplotlib

    matplotlib.use("Agg")  # a batch run: no display needed (the library itself selects no backend)
    from ..outputs import check_folder_output
    from ..report import write_report

    check_folder_output(output, "report", [folder])
    result = write_report(folder, output, progress=progress, pdf=pdf, workers=workers)
    if as_json:
        emit_json({"folder": str(result.folder), "figures": result.figures, "tables": result.tables,
                   "notes": result.notes,
                   "verdicts": [{"topic": v.topic, "ok": v.ok, "text": v.text} for v in result.verdicts]})
        return
    click.echo(f"{result.folder}/index.html: {len(result.figures)} figures, {len(result.tables)} tables")
    for v in result.verdicts:
        mark = {True: "ok ", False: "BAD", None: " - "}[v.ok]
        click.echo(f"  [{mark}] {v.topic}: {v.text}")
    for note in result.notes:
        click.echo(f"  note: {note}")
