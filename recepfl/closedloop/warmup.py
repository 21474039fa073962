"""Compile the numba kernels into numba's on-disk cache ahead of ``recepfl simulate`` and ``synth``.

``python -m recepfl.closedloop.warmup RIG.toml [plant|ideal|built|stepped|loop]`` runs a few samples of every kernel the
simulate stage uses on the rig's size, hammer DOF and actuated DOFs (the flat kernel of the ideal loop, the filtered
kernel of the loop as built, the continuous kernel of the open loop) and one period of the stepped
sine of ``recepfl synth --stepped-sine`` (:func:`recepfl.steppedsynth.warm_up`), so that
``make report`` compiles each of them once, in jobs beside the first stages (import, fit,
sweep; :data:`PARTS`): the simulate and synth stages wait for their part and load them from the
cache. The plant's step (``recepfl.plantstep``) is compiled once here for all of them. Nothing
is written but numba's cache; the result of the short runs is thrown away.
"""

from __future__ import annotations

import sys

import numpy as np


#: the parts of the warm-up, each a job of make report. ``plant`` compiles the plant's step
#: (recepfl.plantstep); then, each loading it from the cache, ``ideal`` the kernels of the ideal
#: sampled loop and of the open-loop hits (every simulate stage runs those), ``built`` the filtered
#: kernel of the loop as built (sim_loop.h5, sim_comp.h5) and ``stepped`` the stepped sine
#: (synth): three jobs that run beside each other and beside the first stages
PARTS = ("plant", "ideal", "built", "stepped")
#: ``loop``: the plant and both closed-loop parts, in one job
ALIASES = {"loop": ("plant", "ideal", "built")}


def warm(rig, parts=PARTS) -> None:
    """Run every kernel of ``parts`` (:data:`PARTS`, or an alias of :data:`ALIASES`) a few samples on
    ``rig`` (compiles or loads each once)."""
    from .. import control, steppedsynth
    from ..modal import fit_dynamic_stiffness
    from ..simulation import plant_step_called, region_of, stepper_arrays
    from .config import HammerConfig, SimSetup
    from .hits import prepare, run_open_loop, simulate_hits

    parts = {p for part in parts for p in ALIASES.get(part, (part,))}
    unknown = parts - set(PARTS)
    if unknown:
        raise ValueError(f"no warm-up part {sorted(unknown)}: the parts are {', '.join(PARTS)}")
    if "stepped" in parts:
        steppedsynth.warm_up(rig)
    if not parts & {"plant", "ideal", "built"}:
        return
    freq = np.linspace(0.5, 40.0, 200)
    dyn = fit_dynamic_stiffness(freq, rig.receptance(freq))
    # the rig's own hammer and actuated DOFs: the kernels are compiled for the rig's size and
    # for the force entries that can be non-zero (simulation.forced_dofs), as simulate runs them
    dof = int(rig.section("hammer").get("dof", 1)) - 1
    actuated = np.atleast_1d(np.asarray(rig.section("loop").get("actuated_dofs", [1]), dtype=int)) - 1
    hammer = HammerConfig(dof=dof, peak_forces=(10.0,), record=1e-3, fmax=50.0, band=(2.0, 40.0))
    if "plant" in parts:     # the plant's step, called from Python with the types the kernels pass
        plant = prepare(SimSetup(rig, dyn, control.LoopConfig(), hammer=hammer)).plant
        y = np.zeros(2 * rig.n)
        plant_step_called(plant, y, region_of(plant, y), np.zeros(rig.n), plant.dt)
        stepper_arrays(plant, plant.dt)
    if "ideal" in parts:     # the open-loop hits of every simulate stage run the continuous kernel
        run_open_loop(prepare(SimSetup(rig, dyn, control.LoopConfig(), hammer=hammer)))
    # the ideal loop and the loop as built of pipelines/study.toml (a 1st-order velocity filter, the
    # LoopConfig defaults): the filtered kernel is compiled for the filter's states per channel
    # (mtok), so a study with another filter order or place compiles it again in its stage
    for part, loop in (("ideal", control.LoopConfig()), ("built", control.LoopConfig(filter="butter", force_limit=3.0))):
        if part in parts:
            setup = prepare(SimSetup(rig, dyn, loop, hammer=hammer, actuated=actuated))
            simulate_hits(setup, setup.controller(16.0, 0.1))


def main(argv: list[str]) -> int:
    from ..rig import load_rig

    from ..errors import RecepflError

    usage = f"usage: python -m recepfl.closedloop.warmup RIG.toml [{'|'.join(PARTS + tuple(ALIASES))}]"
    if len(argv) not in (1, 2):
        print(usage, file=sys.stderr)
        return 2
    if len(argv) == 2 and argv[1] not in PARTS + tuple(ALIASES):
        print(f"error: no warm-up part {argv[1]!r}\n{usage}", file=sys.stderr)
        return 2
    try:
        rig = load_rig(argv[0])
    except RecepflError as exc:   # one line, as the recepfl commands say it
        print(f"error: {exc}", file=sys.stderr)
        return 1
    warm(rig, argv[1:] or PARTS)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
