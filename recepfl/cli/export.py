"""``recepfl export modal.h5 --fn HZ --zeta Z -o DIR``: the controller for a real-time target."""

from __future__ import annotations

import click

from .options import (FiniteFloat, StageCommand, actuated_dofs_option, command_line, config_option, emit_json,
                      input_argument, json_option, loop_options, rig_actuated_dofs, stage, warn)


@click.command(name="export", cls=StageCommand)
@input_argument("modal_path", "MODAL.h5")
@click.option("-o", "--output", "output", required=True, type=click.Path(file_okay=False),
              help="Folder for controller.json, controller.h, controller.c and controller.mat (created).")
@click.option("--fn", required=True, type=FiniteFloat(min=0, min_open=True),
              help="Assigned natural frequency of the actuated DOF, Hz.")
@click.option("--zeta", required=True, type=FiniteFloat(min=0), help="Assigned damping ratio.")
@click.option("--design", type=click.Choice(["paper", "compensated"]), default="paper", show_default=True,
              help="paper: eqs (22)-(25); compensated: the sampled-loop compensated design (issue 15).")
@actuated_dofs_option("Actuated DOFs (labels), e.g. 1 or 1,2 (default [loop] actuated_dofs of --config, else 1).",
                      default=None)
@config_option(dest="config_path", help="Rig file whose [loop] table gives the defaults of the loop options (as simulate reads it).")
@loop_options
@click.option("--verify-sim", "sim_path", type=click.Path(dir_okay=False),
              help="sim.h5 of recepfl simulate (the same loop, plant the --config rig): rerun its case of the same "
                   "f_n, ζ from the exported JSON alone and require the stored x, u to 1e-12; kept as 'verification'.")
@click.option("--force", is_flag=True, help="Export even a design predicted unstable.")
@json_option
@stage
def command(modal_path, output, fn, zeta, design, actuated_dofs, config_path, loop, sim_path, force, as_json):
    """Export the controller for a real-time target: JSON, C99, MATLAB.

    Gains of eqs (22)-(25) from the dynamic-stiffness fit of modal.h5, the loop as built (rate,
    velocity estimator, filter, delay, force limit), the closed loop predicted around the same
    measured model, and its margins. Refuses a design predicted unstable unless --force.
    """
    from .. import control, realtime, store

    from ..rig import load_rig

    from ..outputs import check_folder_output

    check_folder_output(output, "export", [modal_path, config_path, sim_path], replace=False)  # before any work
    if sim_path is not None and config_path is None:
        raise click.UsageError("--verify-sim needs --config RIG.toml (the rig the simulation ran on)")
    rig = load_rig(config_path) if config_path is not None else None
    table = rig.section("loop") if rig is not None else {}
    loop_config = control.loop_from_table({k: v for k, v in table.items() if k != "actuated_dofs"},
                                          where=f"{config_path or 'defaults'} [loop]", **loop)
    actuated = rig_actuated_dofs(actuated_dofs, table, config_path, store.read(modal_path, "modal")["modal/dofs"])
    target = realtime.design_target(modal_path, fn, zeta, loop=loop_config,
                                    actuated_dofs=actuated, design=design,
                                    nonlinearity=rig.nonlinearity if rig is not None else None)
    check = None
    if sim_path is not None:
        if not target.prediction.stable and not force:  # refuse before a simulation is run
            realtime.export(target, output)
        check = realtime.verify_against_sim(target, rig, sim_path)
    paths = realtime.export(target, output, force=force, command=command_line(), verification=check)
    pred, mar = target.prediction, target.margins
    if not pred.stable:
        warn(f"exported a design predicted UNSTABLE (max |z| = {pred.spectral_radius:.6f}) because of --force")
    if as_json:
        emit_json({"output": str(output), "files": [str(p) for p in paths.values()], "stable": pred.stable,
                   "fn_predicted": pred.fn, "zeta_predicted": pred.zeta, "poles": pred.poles,
                   "spectral_radius": mar.spectral_radius, "gain_margin": [mar.gain_lower, mar.gain_upper],
                   "delay_margin_samples": mar.delay_margin, "verification": check})
        return
    loop_config = target.loop
    click.echo(f"{output}: {', '.join(paths)}")
    click.echo(f"  {loop_config.rate:g} Hz, actuated DOF(s) {target.actuated_dofs}, filter "
               f"{'none' if loop_config.filter == 'none' else f'butter{loop_config.filter_order}@{loop_config.filter_cutoff:g}Hz on the {loop_config.filter_place}'}"
               f", delay {loop_config.delay_samples}, force limit "
               f"{'none' if loop_config.force_limit is None else f'{loop_config.force_limit:g} N'}")
    if check is not None:
        click.echo(f"  from the JSON alone: case {check['case']} of {sim_path} reproduced "
                   f"{'bit for bit' if check['bit_identical'] else 'to 1e-12'} (max |Δx| = {check['max_abs_dx_m']:.3g} m, "
                   f"max |Δu| = {check['max_abs_du_n']:.3g} N, {check['samples']} samples)")
    for r, dof in enumerate(target.actuated_dofs):
        click.echo(f"  DOF {dof}: assigned f_n {target.controller.fn[r]:g} Hz, ζ {target.controller.zeta[r]:g} → "
                   f"predicted {pred.fn[r]:.4f} Hz, ζ {pred.zeta[r]:.4f}")
    if not pred.stable:
        click.echo(f"  predicted UNSTABLE: max |z| = {mar.spectral_radius:.9f}, max Re s = {mar.max_real_part:.4g} rad/s")
        return
    gm = f"{mar.gain_lower:.4g}" if mar.gain_lower is not None else "<0.01"
    gu = f"{mar.gain_upper:.4g}" if mar.gain_upper is not None else ">100"
    click.echo(f"  predicted stable: max |z| = {mar.spectral_radius:.9f}, slowest decay {mar.max_real_part:.4g} rad/s, "
               f"gain margin {gm} … {gu}, delay margin "
               f"{mar.delay_margin if mar.delay_margin is not None else '≥32'} sample(s)")
