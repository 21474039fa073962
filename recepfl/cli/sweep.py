"""``recepfl sweep modal.h5 -o sweep.h5``: describing-function receptances over amplitude (eqs 5–13)."""

from __future__ import annotations

import sys
from pathlib import Path

import click
import numpy as np

from .. import modal, store
from ..errors import ConfigError, DataError, InputFileError
from ..nonlinear import check_amplitudes, default_amplitudes, nonlinear_receptance, nonlinearity_from_settings
from ..rig import load_rig
from ..steppedsine import check_describing_function
from ..outputs import check_output
from .options import FiniteFloat, Grid, command_line, emit_json, json_option, output_option, progress, stage

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


#: the natural default source of the [nonlinearity] table, relative to the working folder
DEFAULT_CONFIG = Path("pipelines/gap_rig.toml")


def read_nonlinearity_table(path) -> dict:
    """The ``[nonlinearity]`` table of a TOML file (``pipelines/gap_rig.toml``)."""
    try:
        with open(path, "rb") as handle:
            config = tomllib.load(handle)
    except FileNotFoundError:
        raise InputFileError(f"{path}: no such config file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    table = config.get("nonlinearity")
    if not isinstance(table, dict) or not table:
        raise ConfigError(f"{path}: no [nonlinearity] table")
    return table


@click.command(name="sweep")
@click.argument("modal_file", metavar="MODAL.h5", type=click.Path(dir_okay=False))
@output_option
@click.option("--config", "config", type=click.Path(dir_okay=False),
              help="TOML file with a [nonlinearity] table (dof, gap, k2, eps) "
                   "[pipelines/gap_rig.toml when it exists here and --nl-dof, --gap, --k2 are not all given].")
@click.option("--nl-dof", type=click.IntRange(min=1), help="DOF of the gap nonlinearity, as numbered in the modal file (the labels of /frf/out_dofs, /modal/dofs) [config].")
@click.option("--gap", type=FiniteFloat(min=0, min_open=True), help="Gap g in m [config].")
@click.option("--k2", type=FiniteFloat(min=0), help="Setting-spring stiffness in N/m [config].")
@click.option("--eps", type=FiniteFloat(min=0, max=1, max_open=True), help="Friction coefficient ε of eq (7), in [0, 1) [config, else 0].")
@click.option("--amplitudes", type=Grid("m", minimum=0.0), help="X1,X2,... or START:STOP:N in m; default 200 points 0.2 g–20 g, dense above g.")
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
    check_output(output, [modal_file, config, rig_file])
    data = store.read(modal_file, "modal")
    model = modal.from_stored(data)
    n = model.residues.shape[1]
    if config is None and None in (nl_dof, gap, k2) and DEFAULT_CONFIG.is_file():
        config = str(DEFAULT_CONFIG)
        progress(f"sweep: nonlinearity from {config} (the default --config)")
    table = read_nonlinearity_table(config) if config else None
    nl = nonlinearity_from_settings(table, dof=nl_dof, gap=gap, k2=k2, eps=eps, dofs=model.dofs,
                                    where=str(config) if config else "sweep")
    X = check_amplitudes(amplitudes, "--amplitudes") if amplitudes is not None else default_amplitudes(nl.gap)
    freq = freq_grid if freq_grid is not None else np.asarray(data["modal/freq"], float)
    progress(f"sweep: {X.size} amplitudes × {freq.size} lines, nonlinearity at DOF {nl.label}")
    H_nl = nonlinear_receptance(model, freq, nl, X)
    N = nl.describing_function(X, 1.0)
    datasets = {k: v for k, v in data.datasets.items() if k.startswith("modal/")}
    datasets.update({"sweep/amplitude": X, "sweep/freq": freq, "sweep/H": H_nl, "sweep/describing_function": N})
    attrs = {"sweep": {"nl_dof": nl.label, "k2": nl.k2, "eps": nl.eps, "gap": nl.gap,
                       "friction_sign": "dissipative: N = N_K + i (2 eps k2 / pi)(1 - g/X)^2 (paper eqs 9, 12: -i)"}}
    for group in ("modal", "modal/dynamic_stiffness"):
        if data.group_attrs(group):
            attrs[group] = data.group_attrs(group)
    check = None
    if rig_file:
        rig = load_rig(rig_file)
        if rig.n != n:
            raise DataError(f"{rig_file}: the rig has {rig.n} DOFs, the modal model {n}")
        if [int(d) for d in model.dofs] != list(range(1, n + 1)):
            raise DataError(f"{rig_file}: the rig's DOFs are 1..{rig.n}, the modal model's {list(map(int, model.dofs))}: "
                            "the stepped-sine check needs a model of the rig's own DOFs")
        points = check_amplitudes(check_points, "--stepped-sine-amplitudes") if check_points is not None else None
        check = check_describing_function(rig.M, rig.C, rig.K, model, nl, points, progress=progress)
        for key in ("amplitude", "freq", "force", "H", "H_df", "magnitude_error", "sticks"):
            datasets[f"sweep/stepped_sine/{key}"] = check[key]
        attrs["sweep/stepped_sine"] = {"force_dof": check["force_dof"] + 1, "rig": str(rig_file)}
    inputs = [modal_file] + [path for path in (config, rig_file) if path]
    store.write(output, "sweep", datasets, group_attrs=attrs, inputs=inputs, command=command_line())
    summary = {"output": str(output), "amplitudes": int(X.size), "amplitude_range": [float(X.min()), float(X.max())],
               "lines": int(freq.size), "freq_range": [float(freq.min()), float(freq.max())],
               "nl_dof": nl.label, "gap": nl.gap, "k2": nl.k2, "eps": nl.eps}
    if check is not None:
        summary["stepped_sine"] = {"amplitude": check["amplitude"], "freq": check["freq"],
                                   "magnitude_error": check["magnitude_error"]}
    if as_json:
        emit_json(summary)
        return
    click.echo(f"sweep: {X.size} amplitudes {X.min():.3g}–{X.max():.3g} m × {freq.size} lines "
               f"{freq.min():.4g}–{freq.max():.4g} Hz; gap {nl.gap:.4g} m at DOF {nl.label}, "
               f"k2 {nl.k2:.5g} N/m, eps {nl.eps:.4g} → {output}")
    if check is not None:
        for x, f, e in zip(check["amplitude"], check["freq"], check["magnitude_error"]):
            click.echo(f"  stepped sine X = {x:.3g} m at {f:.4f} Hz: |H| within {100 * e:.2f} % of the DF receptance")
