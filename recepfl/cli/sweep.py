"""``recepfl sweep modal.h5 -o sweep.h5``: describing-function receptances over amplitude (eqs 5–13)."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from .. import tomlfile
from ..errors import DataError
from ..nonlinear import check_amplitudes, nonlinearity_from_settings
from .options import command_line, emit_json, json_option, output_option, progress, stage



#: the natural default source of the [nonlinearity] table, relative to the working folder
DEFAULT_CONFIG = Path("pipelines/gap_rig.toml")


def parse_grid(text: str, what: str) -> np.ndarray:
    """``X1,X2,...`` or ``START:STOP:N`` (N points, linear) as an array."""
    try:
        if ":" in text:
            start, stop, count = text.split(":")
            count = int(count)
            if count < 1:
                raise ValueError
            return np.linspace(float(start), float(stop), count)
        return np.array([float(v) for v in text.split(",") if v.strip()])
    except ValueError:
        raise DataError(f"{what} {text!r}: give X1,X2,... or START:STOP:N") from None


def parse_freq(text: str) -> np.ndarray:
    """``FMIN:FMAX:N`` in Hz, 0 ≤ FMIN < FMAX, N ≥ 2."""
    parts = text.split(":")
    try:
        if len(parts) != 3:
            raise ValueError
        fmin, fmax, count = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise DataError(f"--freq {text!r}: give FMIN:FMAX:N") from None
    if not (np.isfinite(fmin) and np.isfinite(fmax) and 0 <= fmin < fmax and count >= 2):
        raise DataError(f"--freq {text!r}: need 0 ≤ FMIN < FMAX and N ≥ 2")
    return np.linspace(fmin, fmax, count)


def read_nonlinearity_table(path) -> dict:
    """The ``[nonlinearity]`` table of a TOML file (``pipelines/gap_rig.toml``)."""
    return tomlfile.read_table(path, "nonlinearity", "config")


@click.command(name="sweep")
@click.argument("modal_file", metavar="MODAL.h5", type=click.Path(dir_okay=False))
@output_option
@click.option("--config", "config", type=click.Path(dir_okay=False),
              help="TOML file with a [nonlinearity] table (dof, gap, k2, eps) "
                   "[pipelines/gap_rig.toml when it exists here and --nl-dof, --gap, --k2 are not all given].")
@click.option("--nl-dof", type=int, help="DOF (from 1) of the gap nonlinearity [config].")
@click.option("--gap", type=float, help="Gap g in m [config].")
@click.option("--k2", type=float, help="Setting-spring stiffness in N/m [config].")
@click.option("--eps", type=float, help="Friction coefficient ε of eq (7), in [0, 1) [config, else 0].")
@click.option("--amplitudes", help="X1,X2,... or START:STOP:N in m; default 200 points 0.2 g–20 g, dense above g.")
@click.option("--freq", "freq_text", help="FMIN:FMAX:N in Hz; default the modal file's grid.")
@click.option("--stepped-sine", "rig_file", type=click.Path(dir_okay=False),
              help="Also run the time-domain check on this rig TOML: amplitude-controlled stepped sine at the "
                   "DF resonance of the nonlinear mode, stored in /sweep/stepped_sine.")
@click.option("--stepped-sine-amplitudes", "check_amplitudes_text",
              help="X1,X2,... in m for --stepped-sine; default 1.5 g, 3 g, 8 g.")
@json_option
@stage
def command(modal_file, output, config, nl_dof, gap, k2, eps, amplitudes, freq_text, rig_file,
            check_amplitudes_text, as_json):
    """Amplitude-dependent receptances H_nl(X, iω) of eqs (5)–(13) from a modal model.

    The describing function of the gap spring and its friction (dissipative sign, see
    docs/nonlinear.md) is added at the nonlinear DOF by the Sherman–Morrison update (eq 13).
    """
    from ..api import GapFriction, ModalFit, sweep

    fitted = ModalFit.from_h5(modal_file)
    n = fitted.dofs.size
    if config is None and None in (nl_dof, gap, k2) and DEFAULT_CONFIG.is_file():
        config = str(DEFAULT_CONFIG)
        progress(f"sweep: nonlinearity from {config} (the default --config)")
    table = read_nonlinearity_table(config) if config else None
    law = nonlinearity_from_settings(table, dof=nl_dof, gap=gap, k2=k2, eps=eps, n=n,
                                     where=str(config) if config else "sweep")
    X = (check_amplitudes(parse_grid(amplitudes, "--amplitudes"), "--amplitudes") if amplitudes else None)
    points = (check_amplitudes(parse_grid(check_amplitudes_text, "--stepped-sine-amplitudes"),
                               "--stepped-sine-amplitudes") if check_amplitudes_text else None)
    result = sweep(fitted, GapFriction.from_law(law, fitted.dofs), amplitudes=X,
                   freq=parse_freq(freq_text) if freq_text else None, stepped_sine=rig_file,
                   stepped_sine_amplitudes=points, progress=progress)
    X, freq, nl = result.amplitude, result.freq, result.nonlinearity
    check = None
    if rig_file:
        check = {k: result.file[f"sweep/stepped_sine/{k}"] for k in ("amplitude", "freq", "magnitude_error")}
    inputs = [modal_file] + [path for path in (config, rig_file) if path]
    result.to_h5(output, inputs=inputs, command=command_line())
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
