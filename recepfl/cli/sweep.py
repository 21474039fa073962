"""``recepfl sweep modal.h5 -o sweep.h5``: describing-function receptances over amplitude (eqs 5–13)."""

from __future__ import annotations

from pathlib import Path

import click

from .. import tomlfile
from ..api import GapFriction, ModalFit
from ..api.sweep import write_sweep
from ..nonlinear import check_amplitudes, nonlinearity_from_settings
from ..outputs import check_output
from .options import (FiniteFloat, Grid, StageCommand, amplitudes_option, command_line, config_option, emit_json,
                      input_argument, json_option, output_option, progress, stage)

#: the natural default source of the [nonlinearity] table, relative to the working folder
DEFAULT_CONFIG = Path("pipelines/gap_rig.toml")


def read_nonlinearity_table(path) -> dict:
    """The ``[nonlinearity]`` table of a TOML file (``pipelines/gap_rig.toml``)."""
    return tomlfile.read_table(path, "nonlinearity", "config")


@click.command(name="sweep", cls=StageCommand)
@input_argument("modal_file", "MODAL.h5")
@output_option
@config_option(help="TOML file with a [nonlinearity] table (dof, gap, k2, eps) "
                     "[pipelines/gap_rig.toml when it exists here and --nl-dof, --gap, --k2 are not all given].")
@click.option("--nl-dof", type=click.IntRange(min=1), help="DOF of the gap nonlinearity, as numbered in the modal file (the labels of /frf/out_dofs, /modal/dofs) [config].")
@click.option("--gap", type=FiniteFloat(min=0, min_open=True), help="Gap g in m [config].")
@click.option("--k2", type=FiniteFloat(min=0), help="Setting-spring stiffness in N/m [config].")
@click.option("--eps", type=FiniteFloat(min=0, max=1, max_open=True), help="Friction coefficient ε of eq (7), in [0, 1) [config, else 0].")
@amplitudes_option("X1,X2,... or START:STOP:N in m; default 200 points 0.2 g–20 g, dense above g.")
@click.option("--freq", "freq_grid", type=Grid("Hz", minimum=0.0, increasing=True, min_points=2), help="FMIN:FMAX:N in Hz; default the modal file's grid.")
@click.option("--stepped-sine", "rig_file", type=click.Path(dir_okay=False),
              help="Also run the time-domain check on this rig TOML: amplitude-controlled stepped sine at the "
                   "DF resonance of the nonlinear mode, stored in /sweep/stepped_sine.")
@click.option("--stepped-sine-amplitudes", "check_points", type=Grid("m", minimum=0.0),
              help="X1,X2,... in m for --stepped-sine; default 1.5 g, 3 g, 8 g.")
@json_option
@stage
def command(modal_file, output, config, nl_dof, gap, k2, eps, amplitudes, freq_grid, rig_file,
            check_points, as_json):
    """Amplitude-dependent receptances H_nl(X, iω) of eqs (5)–(13) from a modal model.

    The describing function of the gap spring and its friction (dissipative sign, see
    docs/nonlinear.md) is added at the nonlinear DOF by the Sherman–Morrison update (eq 13).
    """
    check_output(output, [modal_file, config, rig_file], kind="sweep")
    fitted = ModalFit.from_h5(modal_file)
    if config is None and None in (nl_dof, gap, k2) and DEFAULT_CONFIG.is_file():
        config = str(DEFAULT_CONFIG)
        progress(f"sweep: nonlinearity from {config} (the default --config)")
    table = read_nonlinearity_table(config) if config else None
    law = nonlinearity_from_settings(table, dof=nl_dof, gap=gap, k2=k2, eps=eps, dofs=fitted.dofs,
                                     where=str(config) if config else "sweep")
    X = check_amplitudes(amplitudes, "--amplitudes") if amplitudes is not None else None
    points = check_amplitudes(check_points, "--stepped-sine-amplitudes") if check_points is not None else None
    nl = GapFriction.from_law(law)
    inputs = [modal_file] + [path for path in (config, rig_file) if path]
    written = write_sweep(output, fitted, nl, amplitudes=X, freq=freq_grid, stepped_sine=rig_file,
                          stepped_sine_amplitudes=points, progress=progress, inputs=inputs,
                          command=command_line())   # H_nl streamed to the file in blocks
    X, freq = written["sweep/amplitude"], written["sweep/freq"]
    check = None
    if rig_file:
        check = {k: written[f"sweep/stepped_sine/{k}"] for k in ("amplitude", "freq", "magnitude_error")}
    summary = {"output": str(output), "amplitudes": int(X.size), "amplitude_range": [float(X.min()), float(X.max())],
               "lines": int(freq.size), "freq_range": [float(freq.min()), float(freq.max())],
               "nl_dof": nl.dof, "gap": nl.gap, "k2": nl.k2, "eps": nl.eps}
    if check is not None:
        summary["stepped_sine"] = {"amplitude": check["amplitude"], "freq": check["freq"],
                                   "magnitude_error": check["magnitude_error"]}
    if as_json:
        emit_json(summary)
        return
    click.echo(f"sweep: {X.size} amplitudes {X.min():.3g}–{X.max():.3g} m × {freq.size} lines "
               f"{freq.min():.4g}–{freq.max():.4g} Hz; gap {nl.gap:.4g} m at DOF {nl.dof}, "
               f"k2 {nl.k2:.5g} N/m, eps {nl.eps:.4g} → {output}")
    if check is not None:
        for x, f, e in zip(check["amplitude"], check["freq"], check["magnitude_error"]):
            click.echo(f"  stepped sine X = {x:.3g} m at {f:.4f} Hz: |H| within {100 * e:.2f} % of the DF receptance")
