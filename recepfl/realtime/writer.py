"""Writing the exported controller (all files or none) and simulating it from the export.

:func:`export` refuses a design predicted unstable (:class:`~recepfl.errors.UnstableError`)
unless ``force``; it renders every file in memory first, then writes each to a temporary file in
the target folder and renames them, so that a failed export leaves no partial set.
:func:`simulate_exported` closes the exported controller (from :func:`recepfl.realtime.load`,
i.e. from ``controller.json`` alone) around the gap rig in the simulator's compiled kernel.
"""

from __future__ import annotations

import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from ..errors import ConfigError, InputFileError, UnstableError
from . import c99
from .design import TargetController
from .document import to_document
from .matfile import write_mat

#: the files of an export, in the order they are written
FILES = ("controller.json", "controller.h", "controller.c", "controller.mat")


def unstable_message(target: TargetController) -> str:
    pred = target.prediction
    worst = pred.poles[np.argmax(pred.poles.real)] if pred.poles.size else np.nan
    return (f"the design is predicted unstable (max |z| = {pred.spectral_radius:.6f} > 1, pole "
            f"{worst.real:+.3g}{worst.imag:+.3g}j rad/s at {abs(worst) / (2 * np.pi):.3g} Hz); "
            "export refused — change f_n, ζ or the loop, or pass --force to export it anyway")


def render(target: TargetController, command: str | None = None) -> dict[str, bytes]:
    """The bytes of every exported file (:data:`FILES`), and the JSON document under ``"doc"``."""
    doc = to_document(target, command)
    mat = io.BytesIO()
    write_mat(mat, doc)
    return {"controller.json": (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode(),
            "controller.h": c99.header(target, doc).encode(),
            "controller.c": c99.source(target, doc).encode(),
            "controller.mat": mat.getvalue(), "doc": doc}


def export(target: TargetController, folder, *, force: bool = False, command: str | None = None) -> dict[str, Path]:
    """Write controller.json, controller.h, controller.c and controller.mat into ``folder``.

    Parameters
    ----------
    target : from :func:`recepfl.realtime.design_target` (or :func:`recepfl.realtime.load`)
    folder : created if missing (its parent must exist)
    force : export a design predicted unstable (the JSON says ``"stable": false``)
    command : the command line recorded in the files (default ``recepfl`` + ``sys.argv[1:]``)

    Returns
    -------
    {file name: path} of the written files
    """
    if not target.prediction.stable and not force:
        raise UnstableError(unstable_message(target))
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputFileError(f"{folder}: exists and is not a folder")
    if not folder.parent.is_dir():
        raise InputFileError(f"{folder}: the parent folder {folder.parent} does not exist")
    try:
        files = render(target, command)
    except ValueError as exc:  # a non-finite number on its way into JSON or C
        raise ConfigError(f"cannot export: {exc}") from None
    folder.mkdir(exist_ok=True)
    temps: dict[str, str] = {}
    umask = os.umask(0)
    os.umask(umask)
    try:
        for name in FILES:
            fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=folder)
            temps[name] = tmp
            with os.fdopen(fd, "wb") as handle:
                handle.write(files[name])
            os.chmod(tmp, 0o666 & ~umask)
        for name in FILES:
            os.replace(temps.pop(name), folder / name)
    finally:
        for tmp in temps.values():
            if os.path.exists(tmp):
                os.unlink(tmp)
    return {name: folder / name for name in FILES}


def simulate_exported(target: TargetController, rig, *, hammer=None, sensors=None) -> dict:
    """The closed-loop hammer hits of the rig with the exported controller (gains, filter,
    delay, force limit and actuator of ``target``), run by the simulator's compiled kernel.

    Parameters
    ----------
    target : typically :func:`recepfl.realtime.load` of a controller.json
    rig : the plant (:class:`~recepfl.rig.Rig`), with its [hammer] and [sensors] tables unless
        ``hammer`` / ``sensors`` (:class:`~recepfl.closedloop.HammerConfig`, ``SensorConfig``) are given

    Returns
    -------
    the dict of :func:`recepfl.closedloop.simulate_hits`: x (hits, T, n) m, u (hits, T) N, …
    """
    from .. import closedloop

    if [int(d) for d in target.dofs] != [int(d) for d in rig.dofs]:
        raise ConfigError(f"the exported controller measures DOFs {list(target.dofs)}, the rig has "
                          f"DOFs {[int(d) for d in rig.dofs]}")
    nl = rig.nonlinearity
    if nl is not None and (nl.dof - 1) in target.controller.actuated.tolist():
        raise ConfigError(f"the rig's nonlinearity sits on the actuated DOF {nl.dof}: the exported controller "
                          "does not cancel it (the simulator's would)")
    where = str(rig.path) if getattr(rig, "path", None) else "rig"
    hammer = hammer or closedloop.hammer_from_table(rig.section("hammer"), rig.n, where=f"{where} [hammer]")
    sensors = sensors or closedloop.sensors_from_table(rig.section("sensors"), where=f"{where} [sensors]")
    setup = closedloop.prepare(closedloop.SimSetup(rig, None, target.loop, hammer, sensors,
                                                   target.controller.actuated))
    return closedloop.simulate_hits(setup, target.controller)


__all__ = ["FILES", "export", "render", "simulate_exported", "unstable_message"]
