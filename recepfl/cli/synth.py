"""``recepfl synth RIG.toml -o DIR``."""

import click

from .. import synth
from ..outputs import atomic_folder, check_folder_output
from ..rig import load_rig
from .options import FiniteFloat, emit_json, json_option, progress, stage


@click.command(name="synth")
@click.argument("rig_file", type=click.Path(dir_okay=False))
@click.option("-o", "--output", "output", required=True, type=click.Path(file_okay=False),
              help="Output folder (created; files are written to a temporary folder first and moved in "
                   "only when all are complete).")
@click.option("--seed", type=int, help="Random seed (default: [synth] seed, else 1).")
@click.option("--hits", type=click.IntRange(1, 100), help="Hits per hammer DOF (default: [synth] hits, else 5).")
@click.option("--noise", type=FiniteFloat(min=0), help="Noise std of every channel (accelerometers and "
              "force) as a fraction of its peak (default: [synth] noise and force_noise, else 3e-6).")
@json_option
@stage
def command(rig_file, output, seed, hits, noise, as_json):
    """Virtual hammer test of the linear rig: roving hammer, accelerometers on every mass.

    Writes time histories (time_ascii.uff, time_bin.uff), H1 accelerance FRFs with coherence
    (frf_ascii.uff, frf_bin.uff, frf.csv) and synth.json into DIR. The settings come from the
    [synth] table of RIG.toml.
    """
    rig = load_rig(rig_file)
    config = synth.SynthConfig.from_table(rig.section("synth"), where=f"{rig_file}: [synth]")
    if seed is not None:
        config.seed = seed
    if hits is not None:
        config.hits = hits
    if noise is not None:
        config.noise = config.force_noise = noise
    config.validate(f"{rig_file}: [synth]", n_dofs=rig.n)
    out = check_folder_output(output, "synth", [rig_file], replace=False)
    progress(f"simulating {len(config.hammer_dofs)}×{config.hits} hits of {config.record_length:g} s "
             f"at {config.sample_rate:g} Hz")
    test = synth.hammer_test(rig, config)
    with atomic_folder(out, "synth", [rig_file], replace=False) as tmp:
        written = synth.write_outputs(test, tmp, rig_path=rig_file)
    files = [str(out / p.name) for p in written]
    summary = {"output": str(out), "files": files, "window_decay": config.window_decay,
               "hits_per_dof": config.hits, "hammer_dofs": config.hammer_dofs, "sensor_dofs": config.sensor_dofs,
               "sample_rate": config.sample_rate, "record_length": config.record_length, "seed": config.seed,
               "noise": config.noise}
    if as_json:
        emit_json(summary)
        return
    click.echo(f"{out}: {len(config.hammer_dofs)} hammer DOFs × {config.hits} hits, "
               f"{config.record_length:g} s at {config.sample_rate:g} Hz; "
               f"FRFs with exponential window σ_w = {config.window_decay:.6g} 1/s")
    for path in files:
        click.echo(f"  {path}")
