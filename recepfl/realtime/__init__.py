"""The controller taken to a real-time target (issue 16): ``recepfl export``.

The gains of eqs (22)–(25) and the loop as built (:mod:`recepfl.control`) leave the pipeline
as three files, written by :func:`export`:

- ``controller.json`` — everything the target needs, documented by ``docs/controller.schema.json``
  (rate, DOFs with units and signs, gains, velocity estimator, filter as second-order sections,
  delay, force limit, the discrete realisation that ``controller.c`` executes, the predicted
  closed-loop poles and margins, the provenance of modal.h5 with its SHA-256);
- ``controller.h`` / ``controller.c`` — dependency-free C99 (:mod:`recepfl.realtime.c99`);
- ``controller.mat`` — the same fields for MATLAB / Simulink (:mod:`recepfl.realtime.matfile`).

The exported controller is the one the simulator runs: its linear blocks are
:func:`recepfl.control.loop_blocks` of the same :class:`~recepfl.control.Controller` and
:class:`~recepfl.control.LoopConfig`, and :func:`load` rebuilds both from ``controller.json``
alone (checking that the stored realisation is what those rebuild), so that
:func:`simulate_exported` drives the compiled closed-loop kernel with the exported numbers
(:func:`verify_against_sim`: against a case of sim.h5).

Usage::

    target = recepfl.realtime.design_target("build/modal.h5", 16.0, 0.1, loop=LoopConfig(filter="butter"))
    recepfl.export(target, "build/ctl")            # refuses a design predicted unstable
    again = recepfl.realtime.load("build/ctl/controller.json")
"""

from __future__ import annotations

from .design import DESIGNS, TargetController, design_target, margins_of
from .document import SCHEMA, from_document, load, to_document
from .verify import simulate_exported, verify_against_sim
from .writer import FILES, export

__all__ = ["DESIGNS", "FILES", "SCHEMA", "TargetController", "design_target", "export", "from_document",
           "load", "margins_of", "simulate_exported", "to_document", "verify_against_sim"]
