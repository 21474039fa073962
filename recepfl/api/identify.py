"""``recepfl.identify``: the nonlinearity identified from stepped-sine tests (``recepfl identify``)."""

from __future__ import annotations

import os

from .. import modal as _modal, nlident, steppeddata, store


def identify(modal, stepped, nl_dof: int, law: str = "gap", **options) -> "nlident.Identification":
    """Identify the nonlinearity at ``nl_dof`` from stepped-sine tests (docs/nonlinear.md).

    Parameters
    ----------
    modal : a :class:`recepfl.ModalFit`, a :class:`recepfl.modal.ModalModel` or the path of a modal.h5
        (the linear structure: the hammer test)
    stepped : a :class:`recepfl.steppeddata.SteppedSineData` or the path(s) of stepped-sine UFF58/CSV files
    nl_dof : the nonlinear DOF, a DOF label of the model
    law : ``gap`` (gap, k2, eps), ``deadzone``, ``cubic`` or ``friction``
    options : ``bootstrap``, ``confidence``, ``seed``, ``harmonics`` of :func:`recepfl.nlident.identify`

    Returns
    -------
    :class:`recepfl.nlident.Identification`: ``.values``, ``.fit`` (``.ci_jacobian``,
    ``.ci_bootstrap``), ``.points``, ``.check``, ``.warnings``, ``.snippet()``, ``.to_h5(path)``.
    """
    if isinstance(modal, (str, bytes, os.PathLike)):
        modal = _modal.from_stored(store.read(modal, "modal"))
    elif hasattr(modal, "model") and not isinstance(modal, _modal.ModalModel):
        modal = modal.model
    if not isinstance(stepped, steppeddata.SteppedSineData):
        stepped = steppeddata.read_stepped(stepped)
    return nlident.identify(modal, stepped, nl_dof, law, **options)
