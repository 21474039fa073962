"""``recepfl.robust``: an :class:`~recepfl.api.frf.FRFMatrix` in, :class:`Robustness` out (robust.h5).

How sure the verdict is: a population of plausible modal models of one hammer test, each
refitted (eq 2) and analysed (zero dynamics of eq 26, gains of eqs 22–25); the engine is
:func:`recepfl.uncertainty.robust` (on a local Dask cluster, a remote scheduler, or serially).
"""

from __future__ import annotations

import json

import numpy as np

from .base import StageResult, draw_spec_panel, in_memory, warn_lines


class Robustness(StageResult):
    """The population's verdict: per-sample f_n, ζ, zero-dynamics margins and their quantiles,
    P(zero dynamics unstable) with its Clopper–Pearson interval (robust.h5, docs/robust.md).

    Attributes
    ----------
    samples : int
    p_unstable : float
        Share of the fitted samples whose zero dynamics are unstable at some amplitude.
    p_unstable_interval : (float, float)
        Its 95 % Clopper–Pearson interval.
    nominal_stable : bool
        The verdict of the measured FRF itself.
    margin : (S, A) ndarray
        −max Re λ of the zero dynamics per sample and amplitude, rad/s (NaN for a failed sample).

    Made by :func:`recepfl.robust` (an example there).
    """

    KIND = "robust"

    def __init__(self, file, result=None):
        super().__init__(file)
        self.result = result  #: the :class:`recepfl.uncertainty.RobustResult` when computed in this session

    samples = property(lambda self: int(self.attrs["samples"]))
    p_unstable = property(lambda self: float(self.attrs["p_unstable"]))
    p_unstable_interval = property(lambda self: (float(self.attrs["p_unstable_low"]),
                                                 float(self.attrs["p_unstable_high"])))
    nominal_stable = property(lambda self: bool(self.attrs["nominal_stable"]))
    margin = property(lambda self: self.file["robust/zerodyn/margin"])
    amplitude = property(lambda self: self.file["robust/zerodyn/amplitude"])

    def __repr__(self) -> str:
        a = self.attrs
        low, high = self.p_unstable_interval
        return (f"Robustness: {self.samples} samples ({a['method']}), {int(a['valid'])} fitted; measured FRF "
                f"{'STABLE' if self.nominal_stable else 'UNSTABLE'}; P(zero dynamics unstable) = "
                f"{self.p_unstable:.3g} ({int(a['n_unstable'])} of {int(a['valid'])}; "
                f"{100 * float(a['confidence']):.0f} % interval {low:.3g}–{high:.3g})")

    def plot(self, ax=None) -> list:
        """The report's margin figure (beside Figure 9): the zero-dynamics margin over X, median and
        5–95 % band against the measured FRF's.

        Returns
        -------
        list of matplotlib Line2D
        """
        from ..report.figures_robust import figure_robust_margin

        return draw_spec_panel(figure_robust_margin(self._study()), 0, ax)


def robust(frf, nonlinearity=None, *, samples: int = 200, actuated=None, rig=None, cases=None, warn: bool = True,
           **options) -> Robustness:
    """A population of plausible tests of ``frf``, refitted and analysed (``recepfl robust``).

    Parameters
    ----------
    frf : FRFMatrix, or the path of an frf.h5 (or one read, :class:`recepfl.store.StoredFile`)
        The hammer test (its coherence gives the noise model; an H1 of time records is bootstrapped).
    nonlinearity : GapFriction, optional
        The zero dynamics over amplitude need it; without it only the modal spread is computed.
    samples : int
        Population size.
    actuated : list of int, optional
        Actuated (collocated) DOF labels; default the ``[loop] actuated_dofs`` of ``rig``, else [1].
    rig : str, path or recepfl.rig.Rig, optional
        The plant of the closed-loop prediction of ``cases`` (with its ``[loop]``).
    cases : list of (fn, zeta), optional
        Assigned closed-loop cases (Hz, ratio) to predict per sample.
    warn : bool, default True
        Each of ``result.warnings`` — what ``recepfl robust`` prints as warning lines (samples that
        could not be fitted, so probabilities that may be biased …) — as a
        :class:`~recepfl.errors.RecepflWarning`.
    **options
        Of :func:`recepfl.uncertainty.robust`: ``band``, ``modes``, ``near``, ``max_order``,
        ``refine``, ``amplitudes`` (m), ``method``, ``averages``, ``seed``, ``workers``,
        ``scheduler``, ``client``, ``serial``, ``progress``, ``simulate``.

    Returns
    -------
    Robustness

    Examples
    --------
    >>> import recepfl
    >>> frf = recepfl.read_frf("sample_data/frf_bin.uff")
    >>> nl = recepfl.GapFriction.from_toml("pipelines/gap_rig.toml")
    >>> rb = recepfl.robust(frf, nl, samples=4, band=(3, 25), modes=3, max_order=8, amplitudes=[2e-5, 7e-5, 1e-3],
    ...                     serial=True, seed=1)                  # serial: here; else a local or remote Dask cluster
    >>> rb
    Robustness: 4 samples (coherence), 4 fitted; measured FRF STABLE; P(zero dynamics unstable) = 0 (0 of 4; 95 % interval 0–0.602)
    """
    from .. import store
    from ..rig import Rig, load_rig
    from ..uncertainty import robust as run_population
    from .frf import FRFMatrix
    from .sweep import GapFriction

    import os

    if not isinstance(frf, (FRFMatrix, store.StoredFile, str, os.PathLike)):   # a ModalFit: "expected str, bytes …"
        raise TypeError(f"robust() takes an FRFMatrix (recepfl.read_frf) or the path of an frf.h5, not {type(frf).__name__}")
    data = frf.file if isinstance(frf, FRFMatrix) else frf if isinstance(frf, store.StoredFile) else store.read(frf, "frf")
    dofs = np.union1d(data["frf/out_dofs"], data["frf/in_dofs"]).astype(int)
    if isinstance(nonlinearity, GapFriction):
        nonlinearity = nonlinearity.law(dofs)
    if rig is not None and not isinstance(rig, Rig):
        rig = load_rig(rig)
    if actuated is None:   # as simulate: the rig's loop, not DOF 1 beside a rig actuated elsewhere
        actuated = rig.section("loop").get("actuated_dofs", [1]) if rig is not None else [1]
    if "amplitudes" in options and options["amplitudes"] is not None:
        options["amplitudes"] = np.asarray(options["amplitudes"], float)
    result = run_population(data, samples=samples, nonlinearity=nonlinearity, actuated_dofs=list(actuated), rig=rig,
                            cases=list(cases or []), **options)
    warn_lines(result.warnings, warn)
    datasets, attrs = result.to_datasets()
    if result.info is not None:
        attrs[""] = {"robust_run": json.dumps(result.info.as_dict())}
    return Robustness(in_memory("robust", datasets, attrs), result=result)
