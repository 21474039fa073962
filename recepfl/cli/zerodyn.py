"""``recepfl zerodyn sweep.h5 -o zerodyn.h5``: zero-dynamics poles over amplitude and the verdict."""

from __future__ import annotations

import click
import numpy as np

from ..api import Sweep, zero_dynamics
from ..limits import check_rfp_modes
from ..zerodyn import METHODS
from ..outputs import check_output
from .options import (StageCommand, actuated_dofs_option, check_actuated_dofs, band_option, command_line, emit_json, input_argument,
                      json_option, output_option, progress, stage, warn)


@click.command(name="zerodyn", cls=StageCommand)
@input_argument("sweep_file", "SWEEP.h5")
@output_option
@actuated_dofs_option()
@click.option("--method", type=click.Choice(METHODS), default="both", show_default=True,
              help="exact: invariant zeros of the modal state space with the describing function fed back; "
                   "rfp: rational fraction fit of the zero-dynamics FRF (the paper's); both: both, they must agree.")
@click.option("--rfp-modes", type=click.IntRange(min=1), default=None, help="Pole pairs of the fit [modes of the model minus actuated DOFs].")
@band_option(help="Band of the rfp fit in Hz [the whole grid].")
@click.option("--fail-unstable", is_flag=True, help="Exit with status 3 when the zero dynamics are unstable.")
@json_option
@stage
def command(sweep_file, output, actuated_dofs, method, rfp_modes, band, fail_unstable, as_json):
    """Zero dynamics of eq (26) over amplitude: FRFs, poles and whether they are stable for all X."""
    check_output(output, [sweep_file], kind="zerodyn")
    check_rfp_modes(rfp_modes)
    sweep = Sweep.from_h5(sweep_file)
    check_actuated_dofs(actuated_dofs, sweep.dofs)
    zd = zero_dynamics(sweep, actuated_dofs, method=method, modes=rfp_modes, band=band,
                       progress=progress, warn=warn)
    zd.to_h5(output, inputs=[sweep_file], command=command_line())
    result = zd.result
    group = result.attributes()
    v = result.verdict
    fn = np.abs(result.poles) / (2 * np.pi)
    summary = {"output": str(output), "stable": v["stable"], "max_real_part": v["max_real_part"],
               "worst_amplitude": v["worst_amplitude"], "min_damping_ratio": v["min_damping_ratio"],
               "min_damping_amplitude": v["min_damping_amplitude"], "actuated_dofs": group["actuated_dofs"],
               "method": method, "amplitudes": int(result.amplitudes.size),
               "fn_range": [[float(np.nanmin(c)), float(np.nanmax(c))] for c in fn.T],
               "rfp_frequency_difference": result.rfp_frequency_difference,
               "rfp_damping_difference": result.rfp_damping_difference,
               "zeros_outside_band": result.zeros_outside_band, "real_zero_max": result.real_zero_max}
    if as_json:
        emit_json(summary)
    else:
        verdict = "STABLE for all amplitudes" if v["stable"] else "UNSTABLE"
        click.echo(f"zerodyn: actuated DOFs {group['actuated_dofs']}, {result.amplitudes.size} amplitudes: {verdict}")
        click.echo(f"  max Re(pole) = {v['max_real_part']:.4g} rad/s at X = {v['worst_amplitude']:.4g} m; "
                   f"smallest damping ratio {100 * v['min_damping_ratio']:.3f} % at X = {v['min_damping_amplitude']:.4g} m")
        for k, (lo, hi) in enumerate(summary["fn_range"], 1):
            click.echo(f"  pole {k}: {lo:.4f}–{hi:.4f} Hz over amplitude")
        if result.zeros_outside_band:
            click.echo(f"  {result.zeros_outside_band} invariant zero(s) outside the fitted band {result.verdict_band[0]:.4g}–"
                       f"{result.verdict_band[1]:.4g} Hz left out (artefacts of the truncated modal model)")
        if result.real_zero_max >= 0:
            click.echo(f"  a real zero in the right half-plane at {result.real_zero_max:.4g} rad/s "
                       "(non-minimum phase: is the actuated DOF measured where it is driven?)")
        if method == "both":
            click.echo(f"  fit vs exact: {100 * result.rfp_frequency_difference:.3f} % in frequency, "
                       f"{100 * result.rfp_damping_difference:.3f} %-points in damping")
        click.echo(f"  → {output}")
    if fail_unstable and not v["stable"]:
        raise SystemExit(3)
