"""recepfl — receptance-based input–output partial feedback linearisation.

A library first, a thin CLI on top. One module per pipeline stage:

- :mod:`recepfl.io` — import of hammer-test data (UFF58, CSV, time histories) and ``synth``
- :mod:`recepfl.modal` — modal model of eq (2): synthesis, exact modal data of an M, C, K model
- :mod:`recepfl.rfp` — rational-fraction-polynomial fitting and the stabilisation diagram
- :mod:`recepfl.nonlinear` — describing functions (eqs 5–12) and Sherman–Morrison (eq 13)
- :mod:`recepfl.zerodyn` — normal form and zero dynamics (eqs 14–20, 26)
- :mod:`recepfl.control` — the control law (eqs 22–25)
- :mod:`recepfl.simulation` — time-domain model of the gap rig in closed loop
- :mod:`recepfl.report` — figures and tables
- :mod:`recepfl.store` — the HDF5 contract files
- :mod:`recepfl.rig` — the reference rig (TOML) as M, C, K and its exact receptance
"""

__version__ = "0.1.0"


def identify(modal, stepped, nl_dof, law="gap", **options):
    """Identify the nonlinearity at ``nl_dof`` from stepped-sine tests (``recepfl identify``).

    ``modal``: a :class:`recepfl.modal.ModalModel` or the path of a modal.h5; ``stepped``: a
    :class:`recepfl.steppeddata.SteppedSineData` or the path(s) of stepped-sine UFF58/CSV files;
    ``nl_dof``: a DOF label of the model; ``options``: those of :func:`recepfl.nlident.identify`
    (``bootstrap``, ``confidence``, ``seed``, ``harmonics``). Returns a
    :class:`recepfl.nlident.Identification` (``.values``, ``.fit``, ``.points``, ``.warnings``).
    """
    from . import modal as _modal, nlident, steppeddata, store

    if isinstance(modal, (str, bytes)) or hasattr(modal, "__fspath__"):
        modal = _modal.from_stored(store.read(modal, "modal"))
    if not isinstance(stepped, steppeddata.SteppedSineData):
        stepped = steppeddata.read_stepped(stepped)
    return nlident.identify(modal, stepped, nl_dof, law, **options)
