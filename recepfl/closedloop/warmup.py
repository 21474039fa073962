"""Compile the numba kernels into numba's on-disk cache ahead of ``recepfl simulate`` and ``synth``.

``python -m recepfl.closedloop.warmup RIG.toml [loop|stepped]`` runs a few samples of every kernel the
simulate stage uses on the rig's size, hammer DOF and actuated DOFs (the flat kernel of the ideal loop, the filtered
kernel of the loop as built, the continuous kernel of the open loop) and one period of the stepped
sine of ``recepfl synth --stepped-sine`` (:func:`recepfl.steppedsynth.warm_up`), so that
``make report`` compiles each of them once, in two jobs beside the first stages (import, fit,
sweep; :data:`PARTS`): the simulate and synth stages wait for their part and load them from the
cache. The plant's step (``recepfl.plantstep``) is compiled once here for all of them. Nothing
is written but numba's cache; the result of the short runs is thrown away.
"""

from __future__ import annotations

import sys

import numpy as np


#: the parts of the warm-up, each a job of make report: ``loop`` compiles the plant's step
#: (recepfl.plantstep, ≈ 6 s of the ≈ 16 s) and the three closed-loop kernels, so that the
#: simulate stages can start; ``stepped`` then loads the plant's step from the cache and compiles
#: the stepped sine (synth waits for it)
PARTS = ("loop", "stepped")


def warm(rig, parts=PARTS) -> None:
    """Run every kernel of ``parts`` (:data:`PARTS`) a few samples on ``rig`` (compiles or loads each once)."""
    from .. import control, steppedsynth
    from ..modal import fit_dynamic_stiffness
    from .config import HammerConfig, SimSetup
    from .hits import prepare, run_open_loop, simulate_hits

    unknown = set(parts) - set(PARTS)
    if unknown:
        raise ValueError(f"no warm-up part {sorted(unknown)}: the parts are {', '.join(PARTS)}")
    if "stepped" in parts:
        steppedsynth.warm_up(rig)
    if "loop" not in parts:
        return
    freq = np.linspace(0.5, 40.0, 200)
    dyn = fit_dynamic_stiffness(freq, rig.receptance(freq))
    # the rig's own hammer and actuated DOFs: the kernels are compiled for the rig's size and
    # for the force entries that can be non-zero (simulation.forced_dofs), as simulate runs them
    dof = int(rig.section("hammer").get("dof", 1)) - 1
    actuated = np.atleast_1d(np.asarray(rig.section("loop").get("actuated_dofs", [1]), dtype=int)) - 1
    hammer = HammerConfig(dof=dof, peak_forces=(10.0,), record=1e-3, fmax=50.0, band=(2.0, 40.0))
    # the ideal loop and the loop as built of pipelines/study.toml (a 1st-order velocity filter, the
    # LoopConfig defaults): the filtered kernel is compiled for the filter's states per channel
    # (mtok), so a study with another filter order or place compiles it again in its stage
    for loop in (control.LoopConfig(), control.LoopConfig(filter="butter", force_limit=3.0)):
        setup = prepare(SimSetup(rig, dyn, loop, hammer=hammer, actuated=actuated))
        simulate_hits(setup, setup.controller(16.0, 0.1))
    run_open_loop(prepare(SimSetup(rig, dyn, control.LoopConfig(), hammer=hammer)))


def main(argv: list[str]) -> int:
    from ..rig import load_rig

    if len(argv) not in (1, 2) or (len(argv) == 2 and argv[1] not in PARTS):
        print(f"usage: python -m recepfl.closedloop.warmup RIG.toml [{'|'.join(PARTS)}]", file=sys.stderr)
        return 2
    warm(load_rig(argv[0]), argv[1:] or PARTS)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
