"""Writing the exported controller: all files or none.

:func:`export` refuses a design predicted unstable (:class:`~recepfl.errors.UnstableError`)
unless ``force``; it renders every file in memory first, then writes each to a temporary file in
the target folder and renames them, so that a failed export leaves no partial set.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from ..errors import ConfigError, UnstableError
from ..outputs import atomic_folder, check_folder_output
from . import c99
from .design import TargetController, as_target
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


def render(target: TargetController, command: str | None = None, verification: dict | None = None) -> dict:
    """The bytes of every exported file (:data:`FILES`), and the JSON document under ``"doc"``."""
    doc = to_document(target, command)
    if verification is not None:
        doc["verification"] = verification
    mat = io.BytesIO()
    write_mat(mat, doc)
    return {"controller.json": (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode(),
            "controller.h": c99.header(target, doc).encode(),
            "controller.c": c99.source(target, doc).encode(),
            "controller.mat": mat.getvalue(), "doc": doc}


def export(target: TargetController, folder, *, force: bool = False, command: str | None = None,
           verification: dict | None = None) -> dict[str, Path]:
    """Write controller.json, controller.h, controller.c and controller.mat into ``folder``.

    Parameters
    ----------
    target : from :func:`recepfl.realtime.design_target` or :func:`recepfl.realtime.load`, or the
        public API's controller of ``recepfl.design(...)`` (:func:`~recepfl.realtime.design.as_target`)
    folder : created if missing (its parent must exist)
    force : export a design predicted unstable (the JSON says ``"stable": false``)
    command : the command line recorded in the files (default ``recepfl`` + ``sys.argv[1:]``)
    verification : the result of :func:`recepfl.realtime.verify_against_sim`, stored as the
        document's ``verification``

    Returns
    -------
    {file name: path} of the written files

    Examples
    --------
    >>> import tempfile, pathlib, recepfl
    >>> modal = recepfl.fit(recepfl.read_frf("sample_data/frf_bin.uff"), band=(3, 25), modes=3)
    >>> ctl = recepfl.design(modal, fn=16, zeta=0.1)
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     sorted(recepfl.export(ctl, pathlib.Path(tmp) / "ctl"))
    ['controller.c', 'controller.h', 'controller.json', 'controller.mat']
    """
    target = as_target(target)
    if not target.prediction.stable and not force:
        raise UnstableError(unstable_message(target))
    if target.prediction.stable:
        import warnings

        from ..errors import RecepflWarning
        from .design import margin_doubts

        mar = target.margins
        for doubt in margin_doubts(mar.gain_lower, mar.gain_upper, mar.delay_margin, target.loop.delay_samples):
            warnings.warn(doubt, RecepflWarning, stacklevel=2)
    folder = check_folder_output(folder, "export", replace=False)   # refuses a folder of others' files
    try:
        files = render(target, command, verification)
    except ValueError as exc:  # a non-finite number on its way into JSON or C
        raise ConfigError(f"cannot export: {exc}") from None
    with atomic_folder(folder, "export", replace=False) as tmp:
        for name in FILES:
            (tmp / name).write_bytes(files[name])
    return {name: folder / name for name in FILES}


__all__ = ["FILES", "export", "render", "unstable_message"]
