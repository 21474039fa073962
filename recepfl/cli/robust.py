"""``recepfl robust frf.h5 --config RIG.toml -o robust.h5``: how sure is the verdict (docs/robust.md)."""

from __future__ import annotations

import json

import click

from .options import (StageCommand, actuated_dofs_option, amplitudes_option, band_option, case_options,
                      check_cases_given, command_line, config_option, dof_map_option, emit_json, input_argument,
                      json_option, max_order_option, modes_option, near_option, output_option, progress,
                      rig_actuated_dofs, stage, warn)


def _scheduler(ctx, param, value):
    if value is not None and "://" not in value:
        raise click.BadParameter(f"give the scheduler's address as tcp://HOST:PORT, got {value!r}")
    return value


@click.command(name="robust", cls=StageCommand)
@input_argument("frf_file", "FRF.h5")
@output_option
@config_option(help="Rig TOML: its [nonlinearity] table (the zero dynamics over amplitude) and, for --closed-loop, "
                     "the rig ([rig], [loop]) the prediction closes the loop around.")
@click.option("--samples", type=click.IntRange(min=1), default=200, show_default=True, help="Population size.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Root seed: sample i uses numpy SeedSequence(SEED, spawn_key=(i,)).")
@click.option("--method", type=click.Choice(["auto", "coherence", "bootstrap"]), default="auto", show_default=True,
              help="coherence: perturb the FRFs by the H1 noise model (1-γ²)/(2nγ²)|H|²; bootstrap: resample the "
                   "hits of the time records and recompute H1; auto: bootstrap when frf.h5 is an H1 of time records.")
@click.option("--averages", type=click.IntRange(min=1), help="n of the noise model: hits averaged per FRF "
              "[the /frf attribute averages].")
@click.option("--time-records", multiple=True, type=click.Path(dir_okay=False),
              help="Time-record files to bootstrap [the inputs frf.h5 was imported from].")
@dof_map_option(help="The import's --dof-map, for the bootstrap.")
@band_option(help="Fitted band in Hz (as recepfl fit).")
@modes_option
@near_option
@max_order_option("Highest model order (as recepfl fit).")
@click.option("--refine/--no-refine", default=True, show_default=True, help="Nonlinear refinement of the poles.")
@amplitudes_option("Zero-dynamics amplitudes X1,X2,... or START:STOP:N in m [24 points 0.2 g–20 g, dense above "
                   "the gap].")
@actuated_dofs_option("Actuated (= measured, collocated) DOFs: 1 or 1,2 (default [loop] actuated_dofs of --config, "
                      "else 1).", default=None)
@case_options(zero_damping=True)
@click.option("--closed-loop", is_flag=True, help="Sampled-data prediction of every case's closed loop on the "
              "--config rig ([loop] table: rate, filter, actuator).")
@click.option("--simulate", is_flag=True, help="Also the virtual closed-loop hammer tests of every case "
              "(expensive: for a cluster).")
@click.option("--workers", type=click.IntRange(min=1), help="Processes of the local Dask cluster [the available cores]; a run whose work ends before "
              "such a cluster would have started it is computed in this process (the same numbers).")
@click.option("--scheduler", callback=_scheduler, metavar="tcp://HOST:PORT",
              help="Run on an existing Dask scheduler instead of a local cluster.")
@click.option("--batch", type=click.IntRange(min=1), help="Samples per Dask task [≥ 1 s of work, ≥ 8 tasks per worker]; given, the run is on Dask "
              "even when small.")
@json_option
@stage
def command(frf_file, output, config, samples, seed, method, averages, time_records, dof_map, band, modes, near,
            max_order, refine, amplitudes, actuated_dofs, fn, zeta, matrix_path, closed_loop, simulate, workers,
            scheduler, batch, as_json):
    """A population of plausible modal models of one hammer test, and what it says about the verdict.

    Per sample: the fit of eq (2), the zero-dynamics poles of eq (26) over amplitude, the gains of
    eqs (22)–(25) and, with --closed-loop, the sampled-data prediction of each assigned case.
    Writes per-sample values, quantiles and P(zero dynamics unstable) with its interval.
    """
    import numpy as np

    from .. import store
    from ..nonlinear import check_amplitudes, nonlinearity_from_settings
    from ..outputs import check_output
    from ..rig import load_rig
    from ..api import robust
    from ..limits import available_cores
    from .. import tomlfile
    from .sweep import read_nonlinearity_table

    check_cases_given(fn, zeta, matrix_path, required=False)
    simulate_loop = closed_loop or simulate
    if simulate_loop and config is None:
        raise click.UsageError("--closed-loop needs --config RIG.toml (the plant)")
    if simulate_loop and fn is None and matrix_path is None:
        raise click.UsageError("--closed-loop needs the assigned cases: --fn HZ --zeta Z or --matrix FILE")
    if scheduler and workers:
        warn("--workers is ignored with --scheduler (the cluster has its own workers)")
    check_output(output, [frf_file, config, matrix_path, *time_records], kind="robust")
    frf = store.read(frf_file, "frf")
    dofs = np.union1d(frf["frf/out_dofs"], frf["frf/in_dofs"]).astype(int)
    # as simulate and export: the rig file's [loop] actuated_dofs when --actuated-dofs is not given
    # (robust used DOF 1 beside a rig actuated at DOF 4, and said nothing of it)
    # (a --config of a [nonlinearity] table only is no rig file: read as TOML)
    loop_table = tomlfile.load(config, "config").get("loop", {}) if config else {}
    actuated_dofs = rig_actuated_dofs(actuated_dofs, loop_table if isinstance(loop_table, dict) else {}, config, dofs)
    nl = None
    if config:
        nl = nonlinearity_from_settings(read_nonlinearity_table(config), dofs=dofs, where=str(config))
    X = check_amplitudes(amplitudes, "--amplitudes") if amplitudes is not None else None
    cases = [(fn, zeta)] if fn is not None else (_load_matrix(matrix_path) if matrix_path else [])
    rig = load_rig(config) if simulate_loop else None
    workers = workers or available_cores()
    progress(f"robust: {frf_file}: {samples} samples, "
             + (f"scheduler {scheduler}" if scheduler else f"{workers} local worker(s)"))
    population = robust(frf, nl, samples=samples, actuated=actuated_dofs, rig=rig, cases=cases,
                        workers=workers, scheduler=scheduler, batch=batch,
                        progress=True, method=method, averages=averages, time_records=time_records or None,
                        dof_map=dof_map, band=band, modes=modes, near=near, max_order=max_order, refine=refine,
                        amplitudes=X, simulate=simulate, seed=seed, warn=False)   # printed below
    result = population.result
    for message in result.warnings:
        warn(message)
    datasets, attrs = population.file.datasets, {"robust": dict(population.attrs)}
    inputs = [frf_file] + [p for p in (config, matrix_path) if p] + list(time_records)
    attrs[""] = {"robust_run": json.dumps(result.info.as_dict())}   # how it ran: provenance, not results
    store.write(output, "robust", datasets, group_attrs=attrs, inputs=inputs, command=command_line())
    if as_json:
        emit_json(result.summary())
        return
    u = result.unstable
    info = result.info
    where = ("in this process" if info.scheduler == "in-process"
             else f"{info.tasks} tasks of {info.batch} on {info.workers} worker(s)")
    click.echo(f"{output}: {result.samples} samples ({attrs['robust']['method']}), {u.n} fitted; "
               f"{where} in {info.wall_seconds:.1f} s")
    q = datasets
    level = round(100 * attrs["robust"]["interval_level"])
    for j, f0 in enumerate(result.nominal["fn"]):
        fi, zi = q["robust/summary/fn_interval"][:, j], 100 * q["robust/summary/zeta_interval"][:, j]
        click.echo(f"  mode {j + 1}: f_n = {_span(f0, fi)} Hz, zeta = {_span(100 * result.nominal['zeta'][j], zi)} % "
                   f"({level} % intervals)")
    at = f"actuated DOF{'s' if len(actuated_dofs) > 1 else ''} {', '.join(str(d) for d in actuated_dofs)}"
    click.echo(f"  zero dynamics ({at}) {'stable' if result.nominal['zd_stable'] else 'UNSTABLE'} for the measured "
               f"FRF; P(unstable at some amplitude) = {u.text()}")
    for c, p in zip(cases, result.closed_loop_unstable()):   # every case asked for, P = 0 too
        click.echo(f"  closed loop {c[0]:g} Hz, zeta {c[1]:g}: P(predicted unstable) = {p.text()}")


def _span(value: float, ends) -> str:
    """``value [low, high]`` with enough significant digits to tell the ends apart (at least 4)."""
    import math

    low, high = float(ends[0]), float(ends[1])
    width = abs(high - low)
    if not all(map(math.isfinite, (value, low, high))) or width == 0 or value == 0:
        return f"{value:.4g} [{low:.4g}, {high:.4g}]"
    digits = min(max(4, math.ceil(math.log10(abs(value) / width)) + 1), 12)
    return f"{value:.{digits}g} [{low:.{digits}g}, {high:.{digits}g}]"


def _load_matrix(path):
    """The assigned cases of a test-matrix TOML (recepfl.closedloop, imported only when asked for:
    with numba and scipy.signal it costs seconds of start-up)."""
    from ..closedloop import load_matrix

    return load_matrix(path)
