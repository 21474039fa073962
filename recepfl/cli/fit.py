"""``recepfl fit frf.h5 -o modal.h5``."""

import click

from ..outputs import check_output
from .options import (FiniteFloat, StageCommand, band_option, command_line, emit_json, input_argument, json_option,
                      max_order_option, modes_option, near_option, output_option, progress, stage, warn_all)


@click.command(name="fit", cls=StageCommand)
@input_argument("path", "FRF.h5")
@output_option
@band_option(help="Fitted band in Hz (default: chosen from the data, from half the first resonance to where the "
                  "force spectrum or coherence falls off; printed).")
@max_order_option("Highest model order, in modes (denominator degree 2N); default max(12, 2×(--modes or the "
                  "number of --near)+6), lowered to what the lines support. Raise it for bands with many modes.")
@modes_option
@near_option
@click.option("--tol-freq", type=FiniteFloat(min=0, min_open=True), default=0.01, show_default=True,
              help="Stabilisation: relative change of f_n between orders.")
@click.option("--tol-damping", type=FiniteFloat(min=0, min_open=True), default=0.05, show_default=True,
              help="Stabilisation: relative change of ζ between orders.")
@click.option("--tol-residue", type=FiniteFloat(min=0, min_open=True), default=0.05, show_default=True,
              help="Stabilisation: relative change of the residue vector between orders.")
@click.option("--min-stable", type=click.IntRange(min=1), default=3, show_default=True,
              help="A mode must be stable in this many orders.")
@click.option("--residuals/--no-residuals", default=None,
              help="Lower and upper residual terms (for bands that do not hold every mode); default: on for the "
                   "automatic band, off with --band.")
@band_option("--dynamic-stiffness-band",
             help="Band of the m s² + c s + k fit of the inverse receptance (default: the fit band).")
@click.option("--refine/--no-refine", default=True, show_default=True,
              help="Refine the chosen poles by nonlinear least squares of eq (2).")
@click.option("--max-error", type=FiniteFloat(min=0, min_open=True), default=0.2, show_default=True,
              help="Refuse the fit when an FRF's normalised error (of the measured quantity, over the band) "
                   "exceeds this.")
@json_option
@stage
def command(path, output, band, max_order, modes, near, tol_freq, tol_damping, tol_residue, min_stable,
            residuals, dynamic_stiffness_band, refine, max_error, as_json):
    """Modal fit of FRF.h5: poles, residues (eq 2), dynamic stiffness.

    The lines are weighed for the measured quantity (accelerance, mobility or receptance, from frf.h5);
    poles are chosen by clustering the stable poles of all orders; driving points must be passive.
    """
    from ..api import FRFMatrix, fit
    from ..stabilisation import Tolerances

    check_output(output, [path], kind="modal")
    frf = FRFMatrix.from_h5(path)
    frf.window_decay  # a window decay that is not a number is refused before the fit
    modal = fit(frf, band=band, modes=modes, near=near, max_order=max_order,
                tolerances=Tolerances(tol_freq, tol_damping, tol_residue, min_stable), residuals=residuals,
                dynamic_stiffness_band=dynamic_stiffness_band, refine=refine, max_error=max_error, progress=progress,
                warn=False)   # printed below, alike ones grouped
    result = modal.result
    if result.band_note:
        progress(f"fit: {result.band_note}")
    warn_all(result.warnings)
    modal.to_h5(output, inputs=[path], command=command_line())
    if as_json:
        emit_json(result.summary())
        return
    click.echo(f"{output}: {result.fn.size} modes in {result.band[0]:g}–{result.band[1]:g} Hz"
               + (f" (window σ_w = {result.window_decay:g} 1/s corrected)" if result.window_decay else ""))
    for j, (fn, zeta, err) in enumerate(zip(result.fn, result.zeta, result.mode_error), 1):
        click.echo(f"  mode {j}: f_n = {fn:.4f} Hz, zeta = {100 * zeta:.3f} %, fit error {err:.2e}")
    if not result.controller_ready:
        click.echo("  no controller data (dynamic stiffness) in this file: sweep and simulate will refuse it")
