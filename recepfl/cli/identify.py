"""``recepfl identify modal.h5 STEPPED... --nl-dof D -o nl.h5``: gap, k2 and ε from stepped-sine tests."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import click

from .. import nlident, store
from ..errors import DataError
from ..steppeddata import read_stepped
from .options import (FiniteFloat, StageCommand, command_line, emit_json, input_argument, json_option, output_option,
                      progress, stage, warn)


def write_text_atomically(path: Path, text: str) -> None:
    """Write a small text file through a temporary file in the same folder."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as handle:
            handle.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


@click.command(name="identify", cls=StageCommand)
@input_argument("modal_file", "MODAL.h5")
@click.argument("stepped", metavar="STEPPED...", nargs=-1, required=True, type=click.Path(dir_okay=False))
@output_option
@click.option("--nl-dof", required=True, type=click.IntRange(min=1), help="The nonlinear DOF (a DOF label of the modal model).")
@click.option("--law", type=click.Choice(sorted(nlident.LAWS)), default="gap", show_default=True,
              help="Force law fitted to the describing-function points: gap (gap, k2, eps), deadzone (gap, k2), "
                   "cubic (k3), friction (Coulomb mu).")
@click.option("--bootstrap", type=click.IntRange(0, 100000), default=200, show_default=True,
              help="Refits over steps drawn with replacement, for the bootstrap intervals (0: none).")
@click.option("--confidence", type=FiniteFloat(min=0.5, max=0.999), default=0.95, show_default=True,
              help="Level of the intervals.")
@click.option("--harmonics", type=click.IntRange(0, 49), default=21, show_default=True,
              help="Highest odd harmonic of the nonlinear DOF's motion the fit allows for (0 or 1: the plain "
                   "describing function).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Seed of the bootstrap.")
@click.option("--reference", "reference", type=click.Path(dir_okay=False),
              help="A TOML with a [nonlinearity] table (the rig file) to compare the identified values with; "
                   "stored in nl.h5 and shown by the report.")
@click.option("--toml", "toml_path", type=click.Path(dir_okay=False),
              help="Where to write the [nonlinearity] TOML snippet for sweep --config [OUTPUT with .toml].")
@json_option
@stage
def command(modal_file, stepped, output, nl_dof, law, bootstrap, confidence, harmonics, seed, reference, toml_path,
            as_json):
    """Identify the nonlinearity at --nl-dof from stepped-sine tests (docs/nonlinear.md).

    The describing function N(X) of every step comes from the receptance identity (eq 13 solved
    for N) with the linear modal model of MODAL.h5; the chosen law is fitted to those points
    with intervals. Writes nl.h5 and, for the gap laws, the [nonlinearity] snippet.
    """
    from ..api import ModalFit, identify
    from ..outputs import check_output, check_text_output

    out = Path(output)
    snippet_path = Path(toml_path) if toml_path else out.with_suffix(".toml")
    inputs = [modal_file, *stepped] + ([reference] if reference else [])
    check_output(out, inputs, kind="nl")     # before the identification: nothing of the user's replaced
    check_text_output(snippet_path, nlident.SNIPPET_HEAD, [*inputs, out])   # a rig file given as --toml
    fitted = ModalFit.from_h5(modal_file)
    data = read_stepped(stepped)
    progress(f"identify: {data.freq.size} steps driven at DOF {data.force_dof}, measured at DOFs "
             f"{data.dofs.tolist()}; {law} law at DOF {nl_dof}")
    identified = identify(fitted, data, nl_dof, law, reference=reference, bootstrap=bootstrap, confidence=confidence,
                          seed=seed, harmonics=tuple(range(3, harmonics + 1, 2)), warn=False)   # printed below
    result = identified.result
    for line in result.warnings:
        warn(line)
    datasets, attrs = identified.file.datasets, {"nl": dict(identified.attrs)}
    snippet = refused = None
    if result.law in ("gap", "deadzone"):
        try:
            snippet = result.snippet(f"from {', '.join(stepped)} and {modal_file}")
        except DataError as exc:
            refused = str(exc)
            warn(f"no TOML snippet written: {exc}")
    attrs["nl"]["toml"] = str(snippet_path) if snippet else ""
    store.write(output, "nl", datasets, group_attrs=attrs, inputs=inputs, command=command_line())
    if snippet:
        write_text_atomically(snippet_path, snippet)
    elif snippet_path.is_file() and snippet_path.read_text(errors="replace").startswith(nlident.SNIPPET_HEAD):
        snippet_path.unlink()       # an earlier run's table must not stand beside this run's nl.h5
        warn(f"{snippet_path}: the [nonlinearity] table of an earlier identify removed (this run writes none)")
    fit = result.fit
    summary = {"output": str(output), "toml": str(snippet_path) if snippet else None, "law": law,
               "nl_dof": nl_dof, "identified": result.identified, "passed_on": result.identified and not refused,
               "steps": int(data.freq.size),
               "values": result.values, "warnings": result.warnings,
               "amplitude_range": [float(result.points.amplitude.min()), float(result.points.amplitude.max())],
               "prediction_error_max": result.check["max"], "prediction_error_rms": result.check["rms"]}
    if fit is not None and result.identified:
        summary["ci_jacobian"] = dict(zip(fit.law.params, fit.ci_jacobian.tolist()))
        summary["ci_bootstrap"] = dict(zip(fit.law.params, fit.ci_bootstrap.tolist()))
    if as_json:
        emit_json(summary)
        return
    # a law fitted but refused for sweep --config (it misses the steps, eps < 0) is not "identified"
    state = ("NOT identified" if not result.identified else
             "fitted but NOT passed on (no [nonlinearity] table: see the warning)" if refused else "identified")
    click.echo(f"identify: {data.freq.size} steps, X {summary['amplitude_range'][0]:.3g}–"
               f"{summary['amplitude_range'][1]:.3g} m; {law} law at DOF {nl_dof} {state} → {output}")
    if fit is not None and result.identified:
        pct = int(round(100 * confidence))
        for k, (name, unit) in enumerate(zip(fit.law.params, fit.law.units)):
            lo, hi = fit.ci_bootstrap[k]
            ref = attrs["nl"].get(f"reference_{name}")
            versus = f"; {reference}: {ref:.6g} ({100 * (fit.params[k] / ref - 1):+.2f} %)" if ref else ""
            click.echo(f"  {name} = {fit.params[k]:.6g} {unit}  ({pct} % bootstrap [{lo:.6g}, {hi:.6g}]{versus})")
        click.echo(f"  predicted H_nl(X) against the measured steps: max {100 * result.check['max']:.2f} %, "
                   f"rms {100 * result.check['rms']:.2f} %")
    if snippet:
        click.echo(f"  [nonlinearity] for sweep --config: {snippet_path}")
