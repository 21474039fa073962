"""``recepfl synth RIG.toml -o DIR``."""

import click

from .. import synth
from ..outputs import MARKER, atomic_folder, check_folder_output
from ..rig import load_rig
from .options import FiniteFloat, emit_json, json_option, progress, stage


@click.command(name="synth")
@click.argument("rig_file", type=click.Path(dir_okay=False))
@click.option("-o", "--output", "output", required=True, type=click.Path(file_okay=False),
              help="Output folder (created; files are written to a temporary folder first and moved in "
                   "only when all are complete).")
@click.option("--seed", type=click.IntRange(min=0), help="Random seed (default: [synth] seed, else 1).")
@click.option("--hits", type=click.IntRange(1, 100), help="Hits per hammer DOF (default: [synth] hits, else 5).")
@click.option("--noise", type=FiniteFloat(min=0), help="Noise std of every channel (accelerometers and "
              "force) as a fraction of its peak (default: [synth] noise and force_noise, else 3e-6).")
@click.option("--stepped-sine", "stepped", is_flag=True,
              help="Instead: a force-controlled stepped-sine test of the nonlinear rig ([stepped_sine] table): "
                   "stepped.uff, stepped.csv and stepped.json in DIR (docs/import.md).")
@json_option
@stage
def command(rig_file, output, seed, hits, noise, stepped, as_json):
    """Virtual hammer test of the linear rig: roving hammer, accelerometers on every mass.

    Writes time histories (time_ascii.uff, time_bin.uff), H1 accelerance FRFs with coherence
    (frf_ascii.uff, frf_bin.uff, frf.csv) and synth.json into DIR. The settings come from the
    [synth] table of RIG.toml. With --stepped-sine: the stepped-sine test of the nonlinear rig
    instead (the [stepped_sine] table), on the exact time-domain plant.
    """
    rig = load_rig(rig_file)
    if stepped:
        return _stepped(rig, rig_file, output, seed, noise, as_json)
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


def _stepped(rig, rig_file, output, seed, noise, as_json):
    import json

    from .. import steppeddata, steppedsynth

    config = steppedsynth.SteppedSineConfig.from_table(rig.section("stepped_sine"), where=f"{rig_file}: [stepped_sine]")
    if seed is not None:
        config.seed = seed
    if noise is not None:
        config.noise = config.force_noise = noise
    config.validate(rig.n, f"{rig_file}: [stepped_sine]")
    out = check_folder_output(output, "synth", [rig_file], replace=False)
    test = steppedsynth.run_stepped_sine(rig, config, progress=progress)
    data = steppeddata.SteppedSineData(test.freq, test.force, test.response, test.sensor_dofs, test.force_dof,
                                       test.sweep, "synth")
    labels = {}
    for number in sorted(set(test.sweep.tolist())):
        row = int(list(test.sweep).index(number))
        labels[number] = f"sweep {number} {test.level[row]:.4g} N {'up' if test.direction[row] > 0 else 'down'}"

    def write(folder):
        info = {"rig": str(rig_file), **test.info(), "levels_N": sorted(set(test.level.tolist())),
                "band_hz": [float(test.freq.min()), float(test.freq.max())],
                "true": {"dof": rig.nonlinearity.dof, "gap": rig.nonlinearity.gap_right, "k2": rig.nonlinearity.k2,
                         "eps": rig.nonlinearity.eps}}
        path = folder / "stepped.json"
        path.write_text(json.dumps(info, indent=2) + "\n")
        written = [steppeddata.write_stepped_uff(folder / "stepped.uff", data, labels),
                   steppeddata.write_stepped_csv(folder / "stepped.csv", data,
                                                 comment=f"recepfl synth --stepped-sine {rig_file}"), path]
        # the folder's marker (recepfl.outputs): a later run may overwrite what this one wrote
        (folder / MARKER).write_text(json.dumps({"command": "synth", "files": [p.name for p in written]}) + "\n")
        return written

    with atomic_folder(out, "synth", [rig_file], replace=False) as tmp:
        written = write(tmp)
    files = [str(out / p.name) for p in written]
    summary = {"output": str(output), "files": files, "steps": int(test.freq.size), "dropped_steps": test.dropped,
               "force_dof": test.force_dof, "sensor_dofs": test.sensor_dofs, "noise": config.noise,
               "levels": sorted(set(test.level.tolist())), "seed": config.seed}
    if as_json:
        emit_json(summary)
        return
    click.echo(f"{output}: stepped sine at DOF {test.force_dof}, {len(summary['levels'])} force levels "
               f"{min(summary['levels']):.3g}–{max(summary['levels']):.3g} N, {test.freq.size} steps "
               f"{test.freq.min():.4g}–{test.freq.max():.4g} Hz"
               + (f" ({test.dropped} not settled, left out)" if test.dropped else ""))
    for path in files:
        click.echo(f"  {path}")
