"""``recepfl import FILE... -o frf.h5``."""

import click

from .. import io, units
from ..api.frf import from_import
from ..outputs import check_output
from .options import (DofList, FiniteFloat, command_line, dof_map_option, emit_json, json_option, output_option,
                      progress, stage, warn_all)


@click.command(name="import")
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False))
@output_option
@dof_map_option(help="Which UFF node and direction is which DOF (e.g. 101:3=1,102:3=2; a negative DIR says the "
                     "DOF points along the negative axis). Default: DOF = node number when all records share "
                     "one direction.")
@click.option("--dofs", type=DofList(), metavar="D1,D2,...", help="Keep only these DOFs; each must be in the data.")
@click.option("--reciprocity", is_flag=True, help="Fill missing entries H[i,j] from measured H[j,i] "
              "(a measured row or column then gives the reciprocal ones).")
@click.option("--ignore-unmapped", is_flag=True, help="Skip records the DOF map does not cover (default: error).")
@click.option("--resample", is_flag=True, help="Interpolate FRFs with different frequency axes onto the "
              "finest common one (default: error).")
@click.option("--window-decay", type=FiniteFloat(min=0), metavar="SIGMA",
              help="Decay σ_w (1/s) of the exponential window the FRF files were made with; recorded in "
                   "frf.h5 for the fit to correct the poles. Default: read from recepfl-written files, else 0.")
@click.option("--exp-window", type=FiniteFloat(min=0), default=0.0, show_default=True, metavar="SIGMA",
              help="Time records: apply the exponential window exp(-SIGMA t) to force and responses.")
@click.option("--force-window", type=FiniteFloat(min=0), metavar="SECONDS",
              help="Time records: force window length after the pulse (default: 5 % of the record; 0 = no force window).")
@click.option("--units", "unit_label", metavar="LABEL",
              help="Unit of the data, replacing the files' labels: an FRF ratio RESPONSE/FORCE (g/N, in/s^2/lbf, "
                   "mm/s/N) or a response unit alone (g, m/s2); see docs/import.md for the table. Needed when "
                   "a file's label is not in the table.")
@click.option("--force-sensitivity", type=FiniteFloat(min=0, min_open=True), metavar="N_PER_V",
              help="Sensitivity of a force channel recorded in V or mV (newtons per volt).")
@click.option("--response-sensitivity", type=FiniteFloat(min=0, min_open=True), metavar="SI_PER_V",
              help="Sensitivity of a response channel recorded in V or mV (m, m/s or m/s² per volt).")
@click.option("--flip-force", is_flag=True,
              help="Invert the sign of every force channel (a hammer or charge amplifier wired with the "
                   "opposite polarity: the fit refuses such data, since its driving points are not passive).")
@click.option("--flip-force-at", type=DofList(), metavar="D1,D2,...",
              help="Invert the sign of the force channels at these reference DOFs only.")
@click.option("--conjugate", is_flag=True,
              help="Complex-conjugate every FRF record: files of a tool with the opposite sign convention "
                   "(e^{-iωt}, Im H > 0 at resonances), which the fit refuses naming this option.")
@click.option("--records", type=click.Choice(["frf", "time"]),
              help="Files holding both a test's FRFs and its time records (an export of the FRFs with the raw "
                   "hits): read the FRF records only (frf) or the time records only (time, H1 of the hits). "
                   "Default: both, refused where they measure the same entry.")
@json_option
@stage
def command(files, output, dof_map, dofs, reciprocity, ignore_unmapped, resample, window_decay, exp_window,
            force_window, unit_label, force_sensitivity, response_sensitivity, flip_force, flip_force_at, conjugate,
            records, as_json):
    """Hammer-test data (UFF58 FRF or time sets, ascii or binary; CSV) to frf.h5 (receptance, m/N).

    Accelerance and mobility are converted to receptance from the UFF58 ordinate data type
    (H = -A/ω², H = Y/(iω); the 0 Hz line is dropped). Time records of force and responses
    give the H1 estimate averaged over the hits, with coherence. Several files merge into one
    matrix.
    """
    check_output(output, files, kind="frf")
    if unit_label is not None and units.parse_ratio(unit_label) is None and units.lookup(unit_label) is None:
        raise click.BadParameter(f"{unit_label!r} is not in recepfl's unit table ({units.known_labels()})",
                                 param_hint="--units")
    options = io.ImportOptions(
        dof_map=io.DofMap.parse(dof_map) if dof_map else None,
        dofs=dofs,
        reciprocity=reciprocity, ignore_unmapped=ignore_unmapped, resample=resample,
        window_decay=window_decay, exp_window=exp_window, force_window=force_window, units=unit_label,
        force_sensitivity=force_sensitivity, response_sensitivity=response_sensitivity, flip_force=flip_force,
        flip_force_at=flip_force_at, conjugate=conjugate, records=records,
    )
    matrix = io.import_files(files, options, progress=progress)
    from_import(matrix, where=str(files[0])).to_h5(output, inputs=files, command=command_line(),
                                                   digests=matrix.input_sha256)
    warn_all(matrix.warnings)
    summary = matrix.summary()
    summary["output"] = output
    if as_json:
        emit_json(summary)
        return
    coh = "" if summary["min_coherence"] is None else f", min coherence {summary['min_coherence']:.3f}"
    click.echo(f"{output}: receptance {len(summary['out_dofs'])}×{len(summary['in_dofs'])} "
               f"(outputs {summary['out_dofs']}, inputs {summary['in_dofs']}), {summary['lines']} lines "
               f"{summary['fmin']:g}–{summary['fmax']:g} Hz, from {summary['quantity_measured']} "
               f"({summary['estimator']}), window decay {summary['window_decay']:g} 1/s{coh}")
