"""``recepfl.fit``: an :class:`~recepfl.api.frf.FRFMatrix` in, a :class:`ModalFit` out (modal.h5)."""

from __future__ import annotations


import numpy as np

from ..dofs import entry_name
from .base import StageResult, draw_spec_panel, in_memory, panel_index, warn_lines


class ModalFit(StageResult):
    """The fitted modal model of eq (2) and the dynamic stiffness m s² + c s + k: modal.h5.

    Attributes
    ----------
    poles : (P,) ndarray
        Window-corrected poles λ_j, rad/s, Im λ_j > 0.
    fn, zeta : (P,) ndarray
        Natural frequencies (Hz) and damping ratios of the poles.
    dofs : (n,) ndarray of int
        DOF numbers of the model.
    model : recepfl.modal.ModalModel
        Poles and residues; ``model.receptance(freq)`` synthesises eq (2).
    dynamic_stiffness : tuple of (n, n) ndarray, or None
        (m, c, k) fitted to the inverse receptance (Fig. 6); the controller's gains come from it.
    frf : FRFMatrix or None
        The measurement it was fitted to, when known (drawn by :meth:`plot`).

    Examples
    --------
    >>> import recepfl
    >>> frf = recepfl.read_frf("sample_data/frf_bin.uff")
    >>> modal = recepfl.fit(frf, band=(3, 25), modes=3)
    >>> modal
    ModalFit: 3 modes 7.59, 11.16, 17.73 Hz (ζ 0.48, 0.7, 1.1 %), DOFs [1, 2, 3], band 3–25 Hz, window σ_w = 0.0936166 1/s corrected
    >>> round(float(modal.dynamic_stiffness[0][0, 0]), 2)  # m11 of the fit m s² + c s + k, kg
    1.4
    """

    KIND = "modal"

    def __init__(self, file, frf=None, result=None):
        super().__init__(file)
        self.frf = frf
        self.result = result  #: the :class:`recepfl.fit.FitResult` when fitted in this session

    poles = property(lambda self: self.file["modal/poles"])
    fn = property(lambda self: self.file["modal/fn"])
    zeta = property(lambda self: self.file["modal/zeta"])
    dofs = property(lambda self: self.file["modal/dofs"].astype(int))

    @property
    def model(self):
        from ..modal import from_stored

        return from_stored(self.file)

    @property
    def dynamic_stiffness(self):
        if "modal/dynamic_stiffness/m" not in self.file:
            return None
        return tuple(np.asarray(self.file[f"modal/dynamic_stiffness/{x}"], float) for x in "mck")

    @property
    def band(self):
        band = self.attrs.get("band")
        return None if band is None else tuple(float(b) for b in band)

    @property
    def window_decay(self) -> float:
        return float(self.attrs.get("window_decay", 0.0) or 0.0)

    def receptance(self, freq) -> np.ndarray:
        """Eq (2) on ``freq`` (Hz): (F, n, n) m/N, rows and columns in the order of :attr:`dofs`."""
        return self.model.receptance(np.asarray(freq, float))

    def __repr__(self) -> str:
        fn = ", ".join(f"{f:.4g}" for f in self.fn)
        zeta = ", ".join(f"{100 * z:.2g}" for z in self.zeta)
        band = "" if self.band is None else f", band {self.band[0]:g}–{self.band[1]:g} Hz"
        window = f", window σ_w = {self.window_decay:g} 1/s corrected" if self.window_decay else ""
        return f"ModalFit: {self.fn.size} modes {fn} Hz (ζ {zeta} %), DOFs {self.dofs.tolist()}{band}{window}"

    def plot(self, ax=None, entry=None) -> list:
        """The report's Figure 5 panel of one entry: measured against synthesised (eq 2) receptance.

        Without the measurement (a ModalFit read from modal.h5 alone) the Figure 6 panel of the
        first actuated row is drawn instead: Re Z₁₁ of the synthesis and the m s² + c s + k fit.

        Parameters
        ----------
        ax : matplotlib Axes, optional
        entry : (out_dof, in_dof), optional
            DOF numbers; default the first driving point measured.

        Returns
        -------
        list of matplotlib Line2D
        """
        from ..report.figures_fit import figure_dynamic_stiffness, figure_frf_fit

        if self.frf is None:
            spec = figure_dynamic_stiffness(self._study())
            d = int(self.dofs[0])
            return draw_spec_panel(spec, panel_index(spec, entry_name("Re Z", d, d)), ax)
        spec = figure_frf_fit(self._study(frf=self.frf))
        if entry is None:
            common = [d for d in self.frf.out_dofs if d in self.frf.in_dofs]
            entry = (common[0], common[0]) if common else (self.frf.out_dofs[0], self.frf.in_dofs[0])
        return draw_spec_panel(spec, panel_index(spec, entry_name("H", *entry)), ax)


def fit(frf, band=None, modes=None, *, near=None, max_order=None, tolerances=None, residuals=None,
        dynamic_stiffness_band=None, refine=True, max_error=None, progress=None, warn=True) -> ModalFit:
    """Modal fit of an :class:`FRFMatrix` (``recepfl fit``): LSCF poles, clustering, LSFD, checks.

    The window σ_w and the quantity it acted on come from ``frf`` (they cannot be forgotten); the
    lines are weighed for that measured quantity, and its coherence and force spectrum (H1 imports)
    set the automatic band.

    Parameters
    ----------
    frf : FRFMatrix
    band : (fmin, fmax), optional
        Fitted band, Hz; default chosen from the data (``result.band_note`` says how).
    modes : int, optional
        Keep this many of the most stable modes.
    near : list of float, optional
        Pick the stable poles nearest these frequencies (Hz) instead.
    max_order, tolerances, residuals, dynamic_stiffness_band, refine, max_error
        As the options of ``recepfl fit`` (:func:`recepfl.fit.fit_frf`).
    warn : bool, default True
        Each of ``result.warnings`` — what ``recepfl fit`` prints as warning lines (a resonance
        left out, a band beyond the data, no controller data and why …) — as a
        :class:`~recepfl.errors.RecepflWarning`.

    Returns
    -------
    ModalFit

    Examples
    --------
    >>> import recepfl
    >>> modal = recepfl.fit(recepfl.read_frf("sample_data/frf_bin.uff"), band=(3, 25), modes=3)
    >>> modal.fn.round(2)
    array([ 7.59, 11.16, 17.73])
    """
    from ..fit import DEFAULT_MAX_ERROR, fit_frf
    from .frf import FRFMatrix

    if not isinstance(frf, FRFMatrix):
        raise TypeError(f"fit() takes an FRFMatrix (recepfl.read_frf), not {type(frf).__name__}")
    where = f"{frf.file.path}: " if str(frf.file.path) != "<memory>" else ""
    if progress:
        progress(f"fit: {frf.file.path}: {frf.freq.size} lines, outputs {frf.out_dofs.tolist()} × "
                 f"inputs {frf.in_dofs.tolist()}")
    result = fit_frf(frf.freq, frf.H, frf.out_dofs, frf.in_dofs, band=band, max_order=max_order, modes=modes,
                     near=near, tolerances=tolerances, residuals=residuals, coherence=frf.coherence,
                     force_spectrum=frf.file.get("frf/force_spectrum"),
                     dynamic_stiffness_band=dynamic_stiffness_band, window_decay=frf.window_decay,
                     window_quantity=frf.quantity, refine=refine,
                     max_error=DEFAULT_MAX_ERROR if max_error is None else max_error, where=where)
    warn_lines(result.warnings, warn)
    datasets, attrs = result.datasets()
    return ModalFit(in_memory("modal", datasets, attrs), frf=frf, result=result)
