"""``recepfl import FILE... -o frf.h5``."""

import click

from .. import io, store
from ..outputs import check_output
from .options import (DofList, FiniteFloat, command_line, emit_json, json_option, output_option, progress, stage,
                      warn)


@click.command(name="import")
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False))
@output_option
@click.option("--dof-map", "dof_map", metavar="NODE:DIR=DOF,...",
              help="Which UFF node and direction is which DOF (e.g. 101:3=1,102:3=2; a negative DIR says the "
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
@json_option
@stage
def command(files, output, dof_map, dofs, reciprocity, ignore_unmapped, resample, window_decay, exp_window,
            force_window, as_json):
    """Hammer-test data (UFF58 FRF or time sets, ascii or binary; CSV) to frf.h5 (receptance, m/N).

    Accelerance and mobility are converted to receptance from the UFF58 ordinate data type
    (H = -A/ω², H = Y/(iω); the 0 Hz line is dropped). Time records of force and responses
    give the H1 estimate averaged over the hits, with coherence. Several files merge into one
    matrix.
    """
    check_output(output, files)
    options = io.ImportOptions(
        dof_map=io.DofMap.parse(dof_map) if dof_map else None,
        dofs=dofs,
        reciprocity=reciprocity, ignore_unmapped=ignore_unmapped, resample=resample,
        window_decay=window_decay, exp_window=exp_window, force_window=force_window,
    )
    matrix = io.import_files(files, options, progress=progress)
    store.write(output, "frf", matrix.datasets(), group_attrs=matrix.group_attrs(), inputs=files,
                command=command_line())
    for message in matrix.warnings:
        warn(message)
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
