"""``recepfl.zero_dynamics``: a :class:`~recepfl.api.sweep.Sweep` in, :class:`ZeroDynamics` out (zerodyn.h5)."""

from __future__ import annotations

import numpy as np

from .base import StageResult, draw_spec_panel, in_memory

#: fit and exact poles must agree within this relative frequency difference (issue 4)
AGREEMENT = 0.005


class ZeroDynamics(StageResult):
    """The zero dynamics of eq (26) over amplitude: FRFs, poles and the stability verdict.

    Attributes
    ----------
    stable : bool
        Every pole has Re λ < 0 at every amplitude.
    margin : float
        −max Re λ over all amplitudes and poles, rad/s (positive when stable).
    poles : (A, P) ndarray
        Zero-dynamics poles (exact invariant zeros, or the fit's with ``method="rfp"``), rad/s.
    amplitude : (A,) ndarray
        m.
    actuated_dofs, dofs : ndarray of int
        The actuated DOFs and the un-actuated ones (the axes of :attr:`H`).
    H : (A, F, p, p) ndarray
        Zero-dynamics receptance of eq (26), m/N.

    Made by :func:`recepfl.zero_dynamics` (an example there).
    """

    KIND = "zerodyn"

    def __init__(self, file, result=None):
        super().__init__(file)
        self.result = result  #: the :class:`recepfl.zerodyn.ZeroDynamics` when computed in this session

    amplitude = property(lambda self: self.file["zerodyn/amplitude"])
    poles = property(lambda self: self.file["zerodyn/poles"])
    freq = property(lambda self: self.file["zerodyn/freq"])
    H = property(lambda self: self.file["zerodyn/H"])

    @property
    def dofs(self) -> np.ndarray:
        dofs = self.file.get("zerodyn/dofs")
        return np.arange(1, self.H.shape[-1] + 1) if dofs is None else np.asarray(dofs).astype(int)

    @property
    def actuated_dofs(self) -> np.ndarray:
        return np.atleast_1d(np.asarray(self.attrs["actuated_dofs"])).astype(int)

    @property
    def stable(self) -> bool:
        return bool(self.attrs["stable"])

    @property
    def margin(self) -> float:
        return -float(self.attrs["max_real_part"])

    @property
    def worst_amplitude(self) -> float:
        return float(self.attrs["worst_amplitude"])

    def __repr__(self) -> str:
        X = self.amplitude
        verdict = "STABLE" if self.stable else "UNSTABLE"
        return (f"ZeroDynamics: {verdict} over X = {X.min():.3g}–{X.max():.3g} m ({X.size} amplitudes), margin "
                f"{self.margin:.4g} rad/s at X = {self.worst_amplitude:.4g} m; actuated DOFs "
                f"{self.actuated_dofs.tolist()}, method {self.attrs.get('method', 'exact')}")

    def plot(self, ax=None, part: str = "real") -> list:
        """The report's Figure 9 panel: Re λ (``part="real"``) or Im λ/2π (``"imag"``) of the poles against X.

        Returns
        -------
        list of matplotlib Line2D
        """
        from ..report.figures_zerodyn import figure_zero_dynamics_poles

        if part not in ("real", "imag"):
            raise ValueError(f"part is 'real' or 'imag', not {part!r}")
        spec = figure_zero_dynamics_poles(self._study())
        return draw_spec_panel(spec, 0 if part == "real" else 1, ax)


def zero_dynamics(sweep, actuated=(1,), method: str = "both", modes: int | None = None, band=None,
                  progress=None, warn=None) -> ZeroDynamics:
    """Zero dynamics of eq (26) over amplitude and whether they are stable for all X (``recepfl zerodyn``).

    Parameters
    ----------
    sweep : Sweep
    actuated : list of int
        Actuated (= measured, collocated) DOF numbers.
    method : {"both", "exact", "rfp"}
        ``exact``: invariant zeros of the modal state space with the describing function fed
        back; ``rfp``: the paper's rational fraction fit of the zero-dynamics FRF; ``both``: both,
        and they must agree within :data:`AGREEMENT` (else a warning).
    modes : int, optional
        Pole pairs of the fit; default the model's modes minus the actuated DOFs.
    band : (fmin, fmax), optional
        Band of the fit, Hz.
    warn : callable(str), optional
        Where the disagreement warning goes (default :func:`warnings.warn`).

    Returns
    -------
    ZeroDynamics

    Examples
    --------
    >>> import recepfl
    >>> frf = recepfl.read_frf("sample_data/frf_bin.uff")
    >>> nl = recepfl.GapFriction.from_toml("pipelines/gap_rig.toml")    # its [nonlinearity] table
    >>> sw = recepfl.sweep(recepfl.fit(frf, band=(3, 25), modes=3), nl, amplitudes=[20e-6, 70e-6, 1e-3])
    >>> zd = recepfl.zero_dynamics(sw, actuated=[1])
    >>> zd.stable, bool(zd.margin > 0)
    (True, True)
    """
    from ..store import model_fingerprint
    from ..zerodyn import analyse_zero_dynamics
    from .sweep import Sweep

    if not isinstance(sweep, Sweep):
        raise TypeError(f"zero_dynamics() takes a Sweep (recepfl.sweep), not {type(sweep).__name__}")
    model = sweep.modal.model
    nl = sweep.nonlinearity
    result = analyse_zero_dynamics(model, nl.law(sweep.dofs), sweep.freq, sweep.H, sweep.amplitude,
                                   list(np.atleast_1d(actuated)), method=method, n_modes=modes, band=band,
                                   progress=progress, model_band=sweep.modal.band)
    if method == "both" and not result.rfp_frequency_difference <= AGREEMENT:
        message = (f"fit and exact zero-dynamics poles differ by {100 * result.rfp_frequency_difference:.2f} % "
                   f"in frequency (more than {100 * AGREEMENT:.1f} %): check the fit band and order"
                   if result.poles.shape[1] else
                   "the exact zero dynamics have only real poles in the band, the rational fraction fit "
                   f"assumes {result.poles_rfp.shape[1]} oscillating mode(s): its poles are not compared")
        if warn is None:
            import warnings

            from ..errors import RecepflWarning

            warnings.warn(message, RecepflWarning, stacklevel=2)
        else:
            warn(message)
    group = result.attributes()
    group.update({"nl_dof": nl.dof, "gap": nl.gap, "k2": nl.k2, "eps": nl.eps,
                  "model_dofs": [int(d) for d in sweep.dofs], "model_fingerprint": model_fingerprint(sweep.file)})
    return ZeroDynamics(in_memory("zerodyn", result.to_datasets(), {"zerodyn": group}), result=result)
