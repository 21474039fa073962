"""``recepfl simulate RIG.toml --controller modal.h5 -o sim.h5``: closed-loop virtual hammer tests."""

from __future__ import annotations

import click

from ..outputs import check_output
from .options import (FiniteFloat, StageCommand, actuated_dofs_option, case_options, check_cases_given, command_line, emit_json,
                      input_argument, json_option, loop_options, output_option, progress_bar, rig_actuated_dofs, stage,
                      warn)


@click.command(name="simulate", cls=StageCommand)
@input_argument("rig_path", "RIG.toml")
@click.option("--controller", "controller_path", required=True, type=click.Path(dir_okay=False),
              help="modal.h5 with the dynamic-stiffness fit (/modal/dynamic_stiffness) the gains come from.")
@output_option
@case_options()
@click.option("--continuous", is_flag=True, help="Continuous controller folded into the plant (no sampling).")
@loop_options
@click.option("--design", "design_kind", type=click.Choice(["paper", "compensated"]), default="paper", show_default=True,
              help="paper: eqs 22-25 (continuous-time cancellation); compensated: the gains on the actuated DOF "
                   "solved so that the sampled loop as built (ZOH, differences, filter, delay, shaker) has the "
                   "assigned pole exactly (on the controller's modal model).")
@click.option("--below-gap", type=FiniteFloat(min=0, max=1, max_open=True), default=0.0, show_default=True,
              help="Also hit with the peak forces scaled by this factor (e.g. 0.01), small enough to keep the gaps "
                   "open: the linear loop's identified pole, beside the gap-closing hits' (0 = no second series).")
@click.option("--workers", type=click.IntRange(min=1), default=None, help="Cases in parallel (default: the available cores).")
@actuated_dofs_option("Actuated DOFs, as numbered in the controller file (default: the rig's [loop] actuated_dofs, "
                      "else 1).", default=None)
@click.option("--zerodyn", "zerodyn_path", type=click.Path(dir_okay=False),
              help="zerodyn.h5 of the same model and actuated DOFs (refused otherwise): its stability verdict "
                   "is shown beside the results (stored as zerodyn_stable).")
@click.option("--open-loop/--no-open-loop", default=True, show_default=True,
              help="Also run the same hits with the controller off (/sim/open_loop).")
@json_option
@stage
def command(rig_path, controller_path, output, fn, zeta, matrix_path, continuous, loop, design_kind, below_gap,
            workers, actuated_dofs, zerodyn_path, open_loop, as_json):
    """Closed-loop virtual hammer tests of the gap rig with the receptance-based controller.

    Gains of eqs (22)–(25) from the controller file's dynamic-stiffness fit; five hits at DOF 1
    per case, H1 of the closed loop, identified f_n and ζ against the assigned and the
    sampled-data prediction. Writes sim.h5.
    """
    from .. import closedloop
    from ..api import ModalFit, ZeroDynamics, design
    from ..api.simulate import write_simulation
    from ..modal import require_controller_data
    from ..rig import load_rig

    check_cases_given(fn, zeta, matrix_path, required=True)
    if continuous and loop["rate"] is not None:
        raise click.UsageError("--rate and --continuous exclude each other")
    check_output(output, [rig_path, controller_path, matrix_path, zerodyn_path], kind="sim")
    rig = load_rig(rig_path)
    modal = ModalFit.from_h5(controller_path)
    require_controller_data(modal.file, "simulate")
    zd = ZeroDynamics.from_h5(zerodyn_path) if zerodyn_path is not None else None
    zerodyn_stable = None if zd is None else zd.stable
    cases = [(fn, zeta)] if matrix_path is None else closedloop.load_matrix(matrix_path)
    actuated = rig_actuated_dofs(actuated_dofs, rig.section("loop"), rig_path, modal.dofs)
    controller = design(modal, *cases[0], loop={"continuous": continuous or None, **loop}, actuated=actuated,
                        kind=design_kind)

    def named_before_simulation(controllers):
        unstable = closedloop.unstable_cases(controllers)
        if unstable:
            named = ", ".join(f"{f:g} Hz / ζ {z:g}" for f, z in unstable)
            warn(f"the {design_kind} design cannot stabilise {len(unstable)} {'case' if len(unstable) == 1 else 'cases'} "
                 f"on the controller's model (gaps open): {named} — simulated and flagged, no ζ is reported for them")

    inputs = [rig_path, controller_path] + [p for p in (matrix_path, zerodyn_path) if p]
    # each case goes to the file as it finishes (the memory does not grow with the matrix)
    with progress_bar("simulate", "cases") as on_done:
        run = write_simulation(output, rig, controller, matrix=cases, workers=workers, open_loop=open_loop,
                               zerodyn=zd, on_done=on_done, below_gap=below_gap,
                               on_designed=named_before_simulation, inputs=inputs, command=command_line())
    table, setup = run["summary"], run["setup"]
    attrs = {"sim": run["attrs"]}
    n_cases = len(cases)
    n_div = int(table["diverged"].sum())
    n_sat = int(table["saturated"].sum())
    if as_json:
        rows = [{k: table[k][i] for k in table} for i in range(n_cases)]
        emit_json({"output": output, "cases": n_cases, "saturated": n_sat, "diverged": n_div,
                   "zerodyn_stable": zerodyn_stable, "loop": attrs["sim"], "summary": rows})
        return
    click.echo(f"{output}: {n_cases} case(s), {setup.loop.rate:g} Hz"
               f"{' continuous' if setup.loop.continuous else ''}, actuator {setup.loop.actuator}, "
               f"filter {attrs['sim']['filter']}, design {design_kind}, saturated {n_sat}, diverged {n_div}"
               + ("" if zerodyn_stable is None else f", zero dynamics {'stable' if zerodyn_stable else 'UNSTABLE'}"))
    click.echo("  fn_ass  zeta_ass |  fn_pred zeta_pred |   fn_id  zeta_id  dzeta/zeta  zeta_logdec | sat  max|u| N")
    for i in range(n_cases):
        row = {k: table[k][i] for k in table}
        flag = " DIVERGED" if row["diverged"] else ""
        click.echo(f"  {row['fn_assigned']:6.2f}  {row['zeta_assigned']:8.4f} | {row['fn_predicted']:8.3f} "
                   f"{row['zeta_predicted']:9.4f} | {row['fn_identified']:7.3f} {row['zeta_identified']:8.4f} "
                   f"{row['zeta_identified'] / row['zeta_assigned'] - 1 if row['zeta_assigned'] > 0 else float('nan'):+10.1%} "
                   f"{row['zeta_logdec']:12.4f} | {'yes' if row['saturated'] else ' no'} {row['max_abs_u']:8.2f}{flag}")

