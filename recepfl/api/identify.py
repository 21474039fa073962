"""``recepfl.identify``: a :class:`~recepfl.api.modal.ModalFit` and stepped-sine tests in,
:class:`IdentifiedNonlinearity` out (nl.h5 of ``recepfl identify``)."""

from __future__ import annotations

import math
import os


from .. import modal as _modal, nlident, steppeddata, store
from .base import StageResult, draw_spec_panel, in_memory, warn_lines


class IdentifiedNonlinearity(StageResult):
    """The nonlinearity identified from stepped-sine tests: the describing function per step (eq 13
    solved for N), the fitted law with its intervals, and the check of H_nl against the steps (nl.h5).

    Attributes
    ----------
    values : dict
        The law's parameters (``gap`` m, ``k2`` N/m, ``eps`` for the gap law); NaN where not identified.
    identified : bool
        The data reach beyond the gap (else k2 and ε are refused, see ``warnings``).
    nonlinearity : GapFriction
        The identified gap law, ready for :func:`recepfl.sweep` (gap law only).
    warnings : list of str

    Made by :func:`recepfl.identify` (an example there).
    """

    KIND = "nl"

    def __init__(self, file, result=None):
        super().__init__(file)
        self.result = result  #: the :class:`recepfl.nlident.Identification` when computed in this session

    identified = property(lambda self: bool(self.attrs["identified"]))
    law = property(lambda self: str(self.attrs["law"]))
    nl_dof = property(lambda self: int(self.attrs["nl_dof"]))

    @property
    def values(self) -> dict:
        names = [str(n) for n in self.file["nl/param_names"]]
        return dict(zip(names, (float(v) for v in self.file["nl/params"])))

    @property
    def nonlinearity(self):
        """The identified law as a :class:`~recepfl.api.sweep.GapFriction` (the gap law, identified)."""
        from ..errors import DataError
        from .sweep import GapFriction

        if self.law != "gap" or not self.identified:
            raise DataError(f"no gap law identified ({self.law}, identified {self.identified}): "
                            + "; ".join(self.warnings))
        if float(self.attrs.get("prediction_error_rms", 0.0)) > nlident.PREDICTION_TOLERANCE:
            raise DataError("; ".join(w for w in self.warnings if "reproduces the measured steps" in w))
        v = self.values
        return GapFriction(dof=self.nl_dof, gap=v["gap"], k2=v["k2"], eps=v["eps"])

    def snippet(self, comment: str = "") -> str:
        """The ``[nonlinearity]`` TOML table that ``recepfl sweep --config`` reads (gap laws only)."""
        if self.result is None:
            raise ValueError("snippet() needs the identification of this session (recepfl identify writes nl.toml)")
        return self.result.snippet(comment)

    def __repr__(self) -> str:
        values = ", ".join(f"{k} = {v:.4g}" + (" m" if k == "gap" else " N/m" if k == "k2" else "")
                           for k, v in self.values.items() if math.isfinite(v))
        rms = float(self.attrs.get("prediction_error_rms", math.nan))
        head = f"IdentifiedNonlinearity: {self.law} law at DOF {self.nl_dof} from {self.file['nl/freq'].size} steps"
        if not self.identified:
            return f"{head}: not identified ({len(self.warnings)} warning(s))"
        doubt = " — not passed on" if rms > nlident.PREDICTION_TOLERANCE else ""
        return f"{head}: {values}; H_nl within {100 * rms:.2f} % rms of the steps{doubt}"

    def plot(self, ax=None, part: str = "real") -> list:
        """The report's identified-nonlinearity figure: Re N (``part="real"``) or Im N (``"imag"``) of
        every step against X with the fitted law, or the check of H_nl (``"check"``).

        Returns
        -------
        list of matplotlib Line2D
        """
        from ..report.figures_identify import figure_identified

        parts = {"real": 0, "imag": 1, "check": 2}
        if part not in parts:
            raise ValueError(f"part is one of {', '.join(parts)}, not {part!r}")
        return draw_spec_panel(figure_identified(self._study()), parts[part], ax)


def _reference_attrs(reference, nl_dof: int) -> dict:
    """The ``reference_*`` attributes of nl.h5: the values to compare with (a rig file's
    ``[nonlinearity]`` table or a GapFriction); a warning when they sit at another DOF."""
    import warnings

    from ..errors import ConfigError, RecepflWarning
    from ..tomlfile import read_table
    from .sweep import GapFriction

    if isinstance(reference, GapFriction):
        ref, dof, where = {"gap": reference.gap, "k2": reference.k2, "eps": reference.eps}, reference.dof, repr(reference)
    else:
        table = read_table(reference, "nonlinearity", "reference")
        keys = {"gap": "gap" if "gap" in table else "gap_right", "k2": "k2", "eps": "eps", "dof": "dof"}
        try:
            ref = {name: float(table[key]) for name, key in keys.items() if key in table and name != "dof"}
            dof = int(table.get("dof", nl_dof))
        except (TypeError, ValueError):
            raise ConfigError(f"{reference}: [nonlinearity] gap, k2, eps and dof must be numbers") from None
        where = str(reference)
    if dof != nl_dof:
        warnings.warn(f"{where}: its nonlinearity is at DOF {dof}, identified at DOF {nl_dof}", RecepflWarning,
                      stacklevel=3)
    return {**{f"reference_{k}": float(v) for k, v in ref.items()}, "reference": where}


def identify(modal, stepped, nl_dof: int, law: str = "gap", *, reference=None, warn: bool = True,
             **options) -> IdentifiedNonlinearity:
    """Identify the nonlinearity at ``nl_dof`` from stepped-sine tests (docs/nonlinear.md).

    Parameters
    ----------
    modal : ModalFit, recepfl.modal.ModalModel or path of a modal.h5
        The linear structure (the hammer test).
    stepped : SteppedSineData, SteppedSineTest or path(s) of stepped-sine UFF58/CSV files
        The first harmonics of force and responses per step.
    nl_dof : int
        The nonlinear DOF, a DOF label of the model.
    law : str
        ``gap`` (gap, k2, eps), ``deadzone``, ``cubic`` or ``friction``.
    reference : GapFriction or path of a rig TOML, optional
        Values to compare with (its ``[nonlinearity]`` table): stored beside the identified ones
        and drawn by :meth:`IdentifiedNonlinearity.plot`.
    warn : bool, default True
        Each of ``result.warnings`` — what ``recepfl identify`` prints as warning lines (the data
        never reach the gap, k2 and eps poorly determined, a law that misses the steps …) — as a
        :class:`~recepfl.errors.RecepflWarning`.
    **options
        ``bootstrap``, ``confidence``, ``seed``, ``harmonics`` of :func:`recepfl.nlident.identify`.

    Returns
    -------
    IdentifiedNonlinearity

    Examples
    --------
    >>> import recepfl
    >>> from recepfl.rig import load_rig
    >>> from recepfl.steppedsynth import SteppedSineConfig, run_stepped_sine
    >>> stepped = run_stepped_sine(load_rig("pipelines/gap_rig.toml"), SteppedSineConfig(steps=9, directions=["up"]))
    >>> modal = recepfl.fit(recepfl.read_frf("sample_data/frf_bin.uff"), band=(3, 25), modes=3)
    >>> nlid = recepfl.identify(modal, stepped, nl_dof=3, bootstrap=50)
    >>> nlid
    IdentifiedNonlinearity: gap law at DOF 3 from 30 steps: gap = 3.5...e-05 m, k2 = 172... N/m, eps = 0.39...; H_nl within ...% rms of the steps
    >>> nlid.nonlinearity   # the rig file's: gap 3.5e-05, k2 1722.6, eps 0.3954
    GapFriction(dof=3, gap=3.50...e-05, k2=172..., eps=0.394...)
    """
    from ..steppedsynth import SteppedSineTest
    from .modal import ModalFit

    if isinstance(modal, (str, bytes, os.PathLike)):
        modal = _modal.from_stored(store.read(modal, "modal"))
    elif isinstance(modal, ModalFit):
        modal = modal.model
    elif not isinstance(modal, _modal.ModalModel):     # an FRFMatrix raised AttributeError 'dofs'
        raise TypeError(f"identify() takes a ModalFit (recepfl.fit), a ModalModel or the path of a modal.h5, "
                        f"not {type(modal).__name__}")
    if isinstance(stepped, SteppedSineTest):
        stepped = steppeddata.SteppedSineData(stepped.freq, stepped.force, stepped.response, stepped.sensor_dofs,
                                              stepped.force_dof, stepped.sweep)
    elif not isinstance(stepped, steppeddata.SteppedSineData):
        stepped = steppeddata.read_stepped(stepped)
    result = nlident.identify(modal, stepped, nl_dof, law, **options)
    warn_lines(result.warnings, warn)
    datasets, attrs = nlident.to_datasets(result)
    if reference is not None:
        attrs["nl"].update(_reference_attrs(reference, nl_dof))
    return IdentifiedNonlinearity(in_memory("nl", datasets, attrs), result=result)
