"""recepfl — receptance-based input–output partial feedback linearisation.

A library first, a thin CLI on top. The public API (objects in, objects out; the paper's names)::

    import recepfl
    frf = recepfl.read_frf("sample_data/frf_bin.uff")          # FRFMatrix (DOFs, quantity, window, coherence)
    modal = recepfl.fit(frf, band=(3, 25), modes=3)            # ModalFit (eq 2, dynamic stiffness)
    nl = recepfl.GapFriction(dof=3, gap=35e-6, k2=1722.6, eps=0.3954)
    sw = recepfl.sweep(modal, nl)                              # Sweep: H_nl(X, iω), eq 13
    zd = recepfl.zero_dynamics(sw, actuated=[1])               # ZeroDynamics: .stable, .margin (eq 26)
    ctl = recepfl.design(modal, fn=16, zeta=0.1)               # Controller (eqs 22–25)
    res = recepfl.simulate("pipelines/gap_rig.toml", ctl)      # ClosedLoopResult
    nlid = recepfl.identify(modal, "build/stepped/stepped.uff", nl_dof=3)   # IdentifiedNonlinearity: gap, k2, eps
    rb = recepfl.robust(frf, nl, samples=200)                  # Robustness: P(zero dynamics unstable)

Every result has a short repr, ``.plot(ax=None)`` and ``.to_h5(path)`` / ``Type.from_h5(path)``
(the stage files of the contract). ``import recepfl`` stays light: the names are imported on
first use from the modules listed in :data:`PUBLIC` (add a name there to extend the API).

Modules, one per stage: :mod:`recepfl.io` (import), :mod:`recepfl.modal` (eq 2),
:mod:`recepfl.rfp` / :mod:`recepfl.fit` (modal fitting), :mod:`recepfl.nonlinear` (eqs 5–13),
:mod:`recepfl.zerodyn` (eqs 14–20, 26), :mod:`recepfl.control` (eqs 22–25),
:mod:`recepfl.closedloop` and :mod:`recepfl.simulation` (the gap rig in closed loop),
:mod:`recepfl.report` (figures and tables), :mod:`recepfl.realtime` (the controller exported
for a real-time target: JSON, C99, MATLAB; ``recepfl.export``), :mod:`recepfl.store` (the HDF5 contract files),
:mod:`recepfl.rig` (the reference rig), :mod:`recepfl.tomlfile` (the TOML reader),
:mod:`recepfl.uncertainty` (how sure the verdict is: populations of plausible tests on Dask;
``recepfl.robust``).
"""

from __future__ import annotations

import importlib
import sys
import types

__version__ = "0.1.0"

#: public name → module that defines it (imported on first access, PEP 562). To add a function
#: or class to the API, define it in its own module and add one line here.
PUBLIC: dict[str, str] = {
    "read_frf": "recepfl.api.frf",
    "FRFMatrix": "recepfl.api.frf",
    "fit": "recepfl.api.modal",
    "ModalFit": "recepfl.api.modal",
    "GapFriction": "recepfl.api.sweep",
    "sweep": "recepfl.api.sweep",
    "Sweep": "recepfl.api.sweep",
    "zero_dynamics": "recepfl.api.zerodyn",
    "ZeroDynamics": "recepfl.api.zerodyn",
    "design": "recepfl.api.control",
    "Controller": "recepfl.api.control",
    "simulate": "recepfl.api.simulate",
    "ClosedLoopResult": "recepfl.api.simulate",
    "export": "recepfl.realtime",
    "identify": "recepfl.api.identify",
    "IdentifiedNonlinearity": "recepfl.api.identify",
    "robust": "recepfl.api.robust",
    "Robustness": "recepfl.api.robust",
}

__all__ = ["__version__", *PUBLIC]


def __getattr__(name: str):
    module = PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'recepfl' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # cached: the next access is a plain attribute
    return value


def __dir__():
    return sorted(set(globals()) | set(PUBLIC))


class _Package(types.ModuleType):
    """The recepfl package: an API name that is also a submodule's name (``recepfl.fit`` the
    function, ``recepfl/fit.py`` the module) stays the API name when the submodule is imported.

    The submodule is still ``sys.modules["recepfl.fit"]`` (``from recepfl.fit import fit_frf``
    works); only ``import recepfl.fit`` followed by ``recepfl.fit.fit_frf`` does not.
    """

    def __setattr__(self, name, value):
        if name in PUBLIC and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
