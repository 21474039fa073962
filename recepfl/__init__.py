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
- :mod:`recepfl.uncertainty` — how sure the verdict is: populations of plausible tests on Dask (:func:`robust`)
- :mod:`recepfl.realtime` — the controller exported for a real-time target (JSON, C99, MATLAB)
- :mod:`recepfl.store` — the HDF5 contract files
- :mod:`recepfl.rig` — the reference rig (TOML) as M, C, K and its exact receptance
"""

__version__ = "0.1.0"


def robust(frf, **settings):
    """How sure is the verdict: a population of plausible modal models of the test in ``frf``
    (frf.h5), each fitted and analysed (zero dynamics over amplitude, gains, closed loop), on
    Dask (:func:`recepfl.uncertainty.robust`; docs/robust.md). Returns a
    :class:`~recepfl.uncertainty.RobustResult`."""
    from .uncertainty import robust as _robust

    return _robust(frf, **settings)


def export(target, folder, **options):
    """Write the controller ``target`` for a real-time target into ``folder``:
    controller.json, controller.h, controller.c, controller.mat (:func:`recepfl.realtime.export`;
    ``target`` from :func:`recepfl.realtime.design_target` or :func:`recepfl.realtime.load`)."""
    from .realtime import export as _export

    return _export(target, folder, **options)
