"""``recepfl fit``: measured receptances → the modal model of eq (2) and the dynamic stiffness.

Steps (issues 3 and 9):

0. the band (given, or chosen from the data) and the line weights of the measured quantity
   (accelerance, mobility or receptance: :mod:`.band`), so that every line counts for its noise;
1. LSCF poles in the z-domain (:mod:`.lscf`; or global RFP, :mod:`.rfp`) with a common denominator
   over all FRFs, model orders 1 … N_max;
2. stabilisation diagram, clustering of the stable poles across orders and choice of the physical
   poles (:mod:`.stabilisation`); poles whose peaks do not rise above the fit residual are dropped;
3. optional refinement of the chosen poles: nonlinear least squares of eq (2) against the data
   with the residues projected out (variable projection), started from the RFP poles;
4. modal constants (LSFD, optional residuals), full symmetric R_j = r rᵀ / r_q, mode shapes
   (:mod:`.lsfd`);
5. window correction of the poles, Re λ → Re λ + σ_w (DESIGN.md point 1). An exponential
   window e^(−σ_w t) on the measured signals turns the measured quantity Q(s) = s^p H(s)
   (p = 0 receptance, 1 mobility, 2 accelerance) into Q(s + σ_w); after conversion to
   receptance the data are H_meas(iω) = ((iω + σ_w)/iω)^p H(iω + σ_w). The factor is divided
   out first (exact), so that the fit sees H(iω + σ_w): poles moved by −σ_w, residues
   unchanged. Left in, it would tilt every residue's phase by ≈ −2σ_w/ω_j (accelerance), which
   the inverse receptance reads as a wrong damping matrix;
6. checks before anything is written: the fit error of the measured quantity per FRF under
   ``max_error`` (else refused, naming the worst FRFs), passive driving points (:mod:`.passivity`:
   an inverted one is refused with ``--flip-force`` as the fix);
7. when a driving point and as many modes as DOFs allow it, the synthesised full receptance matrix
   (eq 2) and its inverse fitted as m s² + c s + k per entry (DESIGN.md point 7, Figure 6); else
   poles, f_n, ζ and the measured residues only. BLAS is pinned to one thread for the whole fit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import FitError
from .lsfd import (Layout, full_matrix, measured_layout, modal_constants, mode_shapes, normalised_error,
                   residue_matrices)
from .modal import ModalModel, fit_dynamic_stiffness, natural_frequency_damping, to_datasets
from .lscf import lscf_poles
from .refine import refine_poles
from .rfp import check_supported, global_rfp
from .stabilisation import Diagram, Tolerances, build_diagram, choose_poles

#: default highest model order (modes): the rig's 3 modes are stable from order 3 on; the default
#: grows with --modes / --near (2 × wanted + 6) for bands with more modes
DEFAULT_MAX_ORDER = 12
DEFAULT_MAX_ERROR = 0.2
#: ceiling of the default order (a dense band asks 2 × peaks + 10)
MAX_DEFAULT_ORDER = 80
#: a mode's modelled peak must stand this far above the fit residual around it
NOISE_FACTOR = 3.0


@dataclass
class FitResult:
    """Everything ``recepfl fit`` writes to modal.h5.

    Attributes
    ----------
    model : ModalModel, window-corrected poles, full symmetric residues (P, n, n)
    freq : (Fb,) Hz, the fitted lines (the band)
    H : (Fb, n_out, n_in) measured receptance on the band
    H_fit : (Fb, n_out, n_in) eq (2) with the fitted (window-affected) poles and the window factor,
        directly comparable with the measured ``H`` (Figure 5)
    fit_error : (n_out, n_in) normalised error per FRF over the band
    mode_error : (P,) normalised error of all FRFs within ±3 half-power bandwidths of each mode
    dynamic_stiffness : (m, c, k) (n, n) each, fitted to the inverse of the synthesised matrix, or None
        when that matrix is singular (fewer modes than DOFs)
    """

    model: ModalModel
    freq: np.ndarray
    H: np.ndarray
    H_fit: np.ndarray
    out_dofs: np.ndarray
    in_dofs: np.ndarray
    layout: Layout
    diagram: Diagram
    chosen: np.ndarray
    fit_error: np.ndarray
    mode_error: np.ndarray
    mode_shapes: np.ndarray
    dynamic_stiffness: tuple
    band: tuple
    dynamic_stiffness_band: tuple
    window_decay: float
    window_quantity: str
    tolerances: Tolerances
    residuals: bool
    warnings: list = field(default_factory=list)
    quantity: str = "receptance"
    measured_residues: np.ndarray | None = None
    modal_mass: np.ndarray | None = None
    driving_dofs: list = field(default_factory=list)
    controller_note: str = ""
    band_note: str = ""

    @property
    def controller_ready(self) -> bool:
        """True when modal.h5 carries the dynamic stiffness the controller needs."""
        return self.dynamic_stiffness is not None

    @property
    def fn(self):
        return self.model.fn

    @property
    def zeta(self):
        return self.model.zeta

    def summary(self) -> dict:
        """The ``--json`` summary: f_n, ζ and fit error per mode, plus per-FRF errors."""
        return {
            "modes": [{"fn": float(f), "zeta": float(z), "fit_error": float(e)}
                      for f, z, e in zip(self.fn, self.zeta, self.mode_error)],
            "fit_error": self.fit_error,
            "band": list(self.band),
            "window_decay": self.window_decay,
            "quantity": self.quantity,
            "band_note": self.band_note,
            "layout": self.layout.kind,
            "controller_ready": self.controller_ready,
            "warnings": list(self.warnings),
        }

    def datasets(self) -> tuple[dict, dict]:
        """(datasets, group_attrs) for ``store.write(path, "modal", …)``."""
        import json

        data = to_datasets(self.model, self.freq, self.dynamic_stiffness)
        if self.mode_shapes is not None:
            data["modal/mode_shapes"] = self.mode_shapes
        if self.modal_mass is not None and len(self.driving_dofs):
            data["modal/driving_point_modal_mass"] = self.modal_mass
            data["modal/driving_point_dofs"] = np.asarray(self.driving_dofs, dtype=np.int64)
        data.update({
            "modal/measured_residues": self.measured_residues,
            "modal/stabilisation/orders": self.diagram.orders.astype(np.int64),
            "modal/stabilisation/poles": self.diagram.poles,
            "modal/stabilisation/status": self.diagram.status.astype(np.int8),
            "modal/stabilisation/chosen": self.chosen.astype(np.int64),
            "modal/stabilisation/cluster": self.diagram.cluster_labels(self.chosen),
            "modal/fit_error": self.fit_error,
            "modal/mode_fit_error": self.mode_error,
            "modal/out_dofs": self.out_dofs.astype(np.int64),
            "modal/in_dofs": self.in_dofs.astype(np.int64),
            "modal/H_fit": self.H_fit,
        })
        attrs = {
            "modal": {
                "band": [float(b) for b in self.band],
                "window_decay": float(self.window_decay),
                "window_quantity": self.window_quantity,
                "warnings": json.dumps(list(self.warnings)),
                "layout": self.layout.kind,
                "reference_dof": int(self.layout.dofs[self.layout.reference]) if self.layout.driving_point else -1,
                "residuals": bool(self.residuals),
                "quantity_fitted": self.quantity,
                "controller_ready": bool(self.controller_ready),
                "controller_note": self.controller_note,
                "tolerances": json.dumps({"freq": self.tolerances.freq, "damping": self.tolerances.damping,
                                          "residue": self.tolerances.residue,
                                          "min_stable": self.tolerances.min_stable}),
                "H_fit": "eq (2) with the fitted poles before the window correction, window factor applied "
                         "(compare with /frf/H)",
            },
        }
        if self.dynamic_stiffness is not None:
            attrs["modal/dynamic_stiffness"] = {"band": [float(b) for b in self.dynamic_stiffness_band]}
        return data, attrs


def select_band(freq, band, where: str = "") -> np.ndarray:
    """Boolean mask of the lines in ``band`` (Hz); a band outside the data is a :class:`FitError`."""
    fmin, fmax = float(band[0]), float(band[1])
    if not fmin < fmax:
        raise FitError(f"{where}band {fmin:g}–{fmax:g} Hz is empty: FMIN must be below FMAX")
    if fmax < freq[0] or fmin > freq[-1]:
        raise FitError(f"{where}band {fmin:g}–{fmax:g} Hz lies outside the data ({freq[0]:g}–{freq[-1]:g} Hz)")
    return (freq >= fmin) & (freq <= fmax)


def _within_data(freq, band, option: str) -> tuple[tuple[float, float], list[str]]:
    """``band`` cut to the lines the data hold, and a note when it reached more than a line
    spacing beyond them: a band stored as fitted up to 2500 Hz on data that end at 64 Hz would
    tell every later stage (sweep's extrapolation warning, the report) that the model holds there."""
    lo, hi = max(band[0], float(freq[0])), min(band[1], float(freq[-1]))
    spacing = float(np.median(np.diff(freq))) if freq.size > 1 else 0.0
    if band[0] >= freq[0] - spacing and band[1] <= freq[-1] + spacing:
        return (lo, hi), []
    return (lo, hi), [f"{option} {band[0]:g}–{band[1]:g} Hz reaches beyond the data ({freq[0]:g}–{freq[-1]:g} Hz): "
                      f"fitted, and stored, as {lo:g}–{hi:g} Hz"]


def check_frf(freq, H, out_dofs, in_dofs, where: str = "") -> None:
    """Reject NaN/inf, all-zero FRFs and a non-increasing frequency axis (one :class:`FitError`)."""
    if freq.ndim != 1 or freq.size < 2 or not np.all(np.diff(freq) > 0):
        raise FitError(f"{where}/frf/freq must be strictly increasing")
    if not np.isfinite(freq).all():
        raise FitError(f"{where}/frf/freq holds NaN or inf")
    bad = ~np.isfinite(H).all(axis=0)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise FitError(f"{where}the FRF H{int(out_dofs[i])},{int(in_dofs[j])} holds NaN or inf values")
    zero = ~(np.abs(H) > 0).any(axis=0)
    if zero.any():
        i, j = np.argwhere(zero)[0]
        raise FitError(f"{where}the FRF H{int(out_dofs[i])},{int(in_dofs[j])} is zero on every line")


def _signal_subspace(Q, H, rank: int):
    """More FRFs than ``rank`` (2 × the highest order + 4, all a model of that order can represent):
    their leading real singular combinations, for the pole estimator and the diagram.

    Real combinations of FRFs are FRFs of the same poles; each FRF is scaled to unit RMS first so
    that a weak one is not lost. The modal constants are fitted to every FRF afterwards.
    Returns (Q, H) compressed alike (F, rank), or the inputs when there are not more than ``rank``.
    """
    if Q.shape[1] <= rank:
        return Q, H
    scale = np.sqrt(np.mean(np.abs(Q) ** 2, axis=0))
    scale[scale == 0] = 1.0
    Qn, Hn = Q / scale, H / scale
    _, _, vt = np.linalg.svd(np.vstack([Qn.real, Qn.imag]), full_matrices=False)
    return Qn @ vt[:rank].T, Hn @ vt[:rank].T


def _mode_errors(freq, H, H_fit, poles, weight=None) -> np.ndarray:
    """Normalised error (measured quantity) of all FRFs within ±3 half-power bandwidths (≥ 2 lines) of each mode."""
    fn, zeta = natural_frequency_damping(poles)
    df = np.median(np.diff(freq)) if freq.size > 1 else 0.0
    half = np.maximum(3 * np.abs(zeta) * fn, 2 * df)
    window = np.abs(freq[None, :] - fn[:, None]) <= half[:, None]  # (P, F)
    q2 = np.ones(freq.size) if weight is None else np.asarray(weight) ** 2
    diff = np.abs(H - H_fit).reshape(freq.size, -1) ** 2
    ref = np.abs(H).reshape(freq.size, -1) ** 2
    num = window @ (q2 * diff.sum(axis=1))
    den = window @ (q2 * ref.sum(axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, np.sqrt(num / den), np.nan)


def below_noise(freq, Q, Q_fit, poles, residues, power: int) -> np.ndarray:
    """(P,) True for modes whose modelled peak |R ω^p / σ| stays below ``NOISE_FACTOR`` × the RMS fit
    residual |Q − Q_fit| within ±5 % of f_n in every FRF: a pole fitted to noise, not a resonance."""
    omega = np.abs(poles)
    peak = np.abs(residues) * (omega ** power / np.maximum(-poles.real, np.finfo(float).tiny))[:, None]  # (P, K)
    f = omega / (2 * np.pi)
    near = np.abs(freq[None, :] - f[:, None]) <= 0.05 * f[:, None]          # (P, F)
    level = np.abs(Q - Q_fit) ** 2
    background = np.array([np.sqrt(np.mean(level[row], axis=0)) if row.any() else np.zeros(level.shape[1])
                           for row in near])                                  # (P, K): a loop over modes
    return ~np.any(peak > NOISE_FACTOR * background, axis=1)


def count_peaks(freq, Q) -> int:
    """Resonance peaks of the RMS measured quantity (F, K): local maxima standing 6 dB above their
    surroundings (prominence 10 dB) on a 3-line smoothed log spectrum (close modes count once: the
    default order allows six modes per peak). Sets the default model order."""
    from scipy.signal import find_peaks

    level = np.sqrt(np.mean(np.abs(Q) ** 2, axis=1))
    level = np.convolve(np.pad(level, 1, mode="edge"), np.ones(3) / 3, mode="valid")
    db = 20 * np.log10(np.maximum(level, np.finfo(float).tiny))
    peaks, _ = find_peaks(db, prominence=10.0)
    return int(peaks.size)


def fit_frf(freq, H, out_dofs, in_dofs, *, band=None, max_order: int | None = None, modes: int | None = None,
            near=None, tolerances: Tolerances | None = None, residuals: bool | None = None,
            dynamic_stiffness_band=None, window_decay: float = 0.0, window_quantity: str = "receptance",
            quantity: str | None = None, coherence=None, force_spectrum=None, refine: bool = True,
            max_error: float = DEFAULT_MAX_ERROR, method: str = "lscf", where: str = "") -> FitResult:
    """Fit the modal model of eq (2) to measured receptances, on the measured quantity.

    Parameters
    ----------
    freq : (F,) Hz
    H : (F, n_out, n_in) complex, receptance in m/N (any layout: rows, columns, the square matrix,
        or transfer FRFs only — then poles, f_n, ζ and measured residues, no controller data)
    out_dofs, in_dofs : DOF numbers from 1
    band : (fmin, fmax) Hz; default chosen from the data (:func:`recepfl.band.automatic_band`)
    max_order : highest model order, in modes (denominator degree 2N); default
        max(12, 2 × (``modes`` or len(``near``)) + 6, 6 × peaks in the band + 10), at most 80,
        lowered to what the lines support
    modes : keep this many modes (the most stable clusters)
    near : frequencies (Hz): pick the stable poles nearest to them (overrides ``modes``)
    tolerances : stabilisation tolerances
    residuals : lower and upper residual terms; default on for an automatic band, off for a given one
    dynamic_stiffness_band : (fmin, fmax) Hz of the m s² + c s + k fit; default ``band``
    window_decay : σ_w (1/s) of an exponential window on the response; added to Re λ
    window_quantity : the quantity the window was applied to (frf.h5 ``quantity_measured``)
    quantity : the measured quantity the fit weighs the lines for (default ``window_quantity``)
    coherence : (F, n_out, n_in) or None;  force_spectrum : (F, n_in) or None — for the automatic band
    refine : refine the RFP poles by nonlinear least squares of eq (2)
    max_error : normalised fit error (measured quantity, per FRF over the band) above which the fit is
        refused (:class:`FitError` naming the worst FRFs)
    method : pole estimator of the stabilisation diagram: "lscf" (z-domain, :mod:`recepfl.lscf`; default)
        or "rfp" (Laplace-domain global RFP, :mod:`recepfl.rfp`)
    where : prefix of error messages (the input file)
    """
    from threadpoolctl import threadpool_limits

    # one BLAS thread: the same poles on every machine (issue 9, point 6)
    with threadpool_limits(limits=1):
        return _fit(freq, H, out_dofs, in_dofs, band=band, max_order=max_order, modes=modes, near=near,
                    tolerances=tolerances, residuals=residuals, dynamic_stiffness_band=dynamic_stiffness_band,
                    window_decay=window_decay, window_quantity=window_quantity, quantity=quantity,
                    coherence=coherence, force_spectrum=force_spectrum, refine=refine, max_error=max_error,
                    method=method, where=where)


def _fit(freq, H, out_dofs, in_dofs, *, band, max_order, modes, near, tolerances, residuals,
         dynamic_stiffness_band, window_decay, window_quantity, quantity, coherence, force_spectrum, refine,
         max_error, method, where) -> FitResult:
    from .band import automatic_band, line_weight, quantity_power, resonances
    from .passivity import check_driving_points, not_passive_message, polarity_message, quantity_mismatch

    tolerances = tolerances or Tolerances()
    if method not in ("lscf", "rfp"):
        raise FitError(f"{where}unknown pole estimator {method!r}: lscf or rfp")
    freq = np.asarray(freq, dtype=float)
    H = np.asarray(H, dtype=complex)
    out_dofs = np.asarray(out_dofs).astype(int).ravel()
    in_dofs = np.asarray(in_dofs).astype(int).ravel()
    if H.ndim != 3 or H.shape != (freq.size, out_dofs.size, in_dofs.size):
        raise FitError(f"{where}/frf/H has shape {H.shape}, expected ({freq.size}, {out_dofs.size}, {in_dofs.size})")
    check_frf(freq, H, out_dofs, in_dofs, where)
    if not np.isfinite(window_decay) or window_decay < 0:
        raise FitError(f"{where}window_decay must be a finite σ_w ≥ 0 (1/s), got {window_decay}")
    window_power = quantity_power(window_quantity)
    power = quantity_power(quantity or window_quantity)
    window_factor = np.ones(freq.size, complex)
    if window_decay > 0 and window_power > 0:
        s = 2j * np.pi * np.where(freq > 0, freq, 1.0)  # a 0 Hz line cannot be corrected: refused if in the band
        window_factor = np.where(freq > 0, ((s + window_decay) / s) ** window_power, np.nan)
    layout = measured_layout(out_dofs, in_dofs, where)
    if layout.kind == "matrix" and not np.array_equal(out_dofs, in_dofs):
        perm = [list(in_dofs).index(d) for d in out_dofs]
        H, in_dofs = H[:, :, perm], in_dofs[perm]
        coherence = None if coherence is None else np.asarray(coherence)[:, :, perm]
        force_spectrum = None if force_spectrum is None else np.asarray(force_spectrum)[:, perm]

    notes = []
    if band is None:
        auto = automatic_band(freq, H, coherence, force_spectrum)
        band = auto.band
        notes.append(f"band {band[0]:g}–{band[1]:g} Hz chosen from the data ({'; '.join(auto.reasons)}); "
                     "--band FMIN FMAX to choose another")
        residuals = True if residuals is None else residuals
    else:
        band = (float(band[0]), float(band[1]))
        residuals = False if residuals is None else residuals
    sel = select_band(freq, band, where)
    band, beyond = _within_data(freq, band, "--band")
    fb, Hb, factor_b = freq[sel], H[sel], window_factor[sel]
    if not np.isfinite(factor_b).all():
        raise FitError(f"{where}the band holds the 0 Hz line of a windowed {window_quantity} measurement, which has "
                       "no receptance: start the band above 0 Hz")
    n_frf = out_dofs.size * in_dofs.size
    Hk = (Hb / factor_b[:, None, None]).reshape(fb.size, n_frf)  # H(iω + σ_w), window factor divided out
    if not (np.abs(Hk) > 0).any(axis=0).all():
        raise FitError(f"{where}an FRF is zero on every line of the band {band[0]:g}–{band[1]:g} Hz")
    if power > 0 and fb[0] <= 0:
        raise FitError(f"{where}the band starts at 0 Hz, where {quantity or window_quantity} has no receptance: "
                       "start it above 0 Hz")
    weight = line_weight(fb, power)
    Qk = Hk * (1j * 2 * np.pi * fb[:, None]) ** power        # the measured quantity (window removed)
    check_supported(fb.size, n_frf, 1, residuals, where=f"{where}band {band[0]:g}–{band[1]:g} Hz: ", power=power)
    if max_order is None:
        wanted = len(near) if near is not None else (modes or 0)
        max_order = min(max(DEFAULT_MAX_ORDER, 2 * wanted + 6, 6 * count_peaks(fb, Qk) + 10), MAX_DEFAULT_ORDER)
        max_order = max(max_order, 2 * wanted + 6)
        while max_order > 1:
            try:
                check_supported(fb.size, n_frf, max_order, residuals, power=power)
                break
            except FitError:
                max_order -= 1
    else:
        if max_order < 1:
            raise FitError(f"{where}--max-order must be at least 1, got {max_order}")
        check_supported(fb.size, n_frf, max_order, residuals, power=power,
                        where=f"{where}--max-order {max_order} in band {band[0]:g}–{band[1]:g} Hz: ")
    if modes is not None and modes > max_order:
        raise FitError(f"{where}--modes {modes} exceeds the highest model order {max_order}")

    def diagram_and_choice(estimator, Q=Qk, Hm=Hk):
        if estimator == "lscf":
            Qd, Hd = _signal_subspace(Q, Hm, 2 * max_order + 4)
            orders = lscf_poles(fb, Qd, range(1, max_order + 1), scale_frfs=Qd is Q)
        else:
            Hd = Hm
            orders = global_rfp(fb, Q, range(1, max_order + 1), residuals=residuals, power=power)
        diagram = build_diagram(fb, Hd, orders, band, tolerances, residuals=residuals, weight=weight)
        return diagram, choose_poles(diagram, tolerances, modes=modes, near=near, where=where,
                                     resolution=float(np.median(np.diff(fb))))

    try:
        diagram, (poles, chosen, chosen_notes) = diagram_and_choice(method)
    except FitError as exc:
        # the z-domain model needs more orders than a Laplace-domain one for the same modes: at a
        # low --max-order the RFP may still find them
        try:
            if method != "lscf":
                raise
            diagram, (poles, chosen, chosen_notes) = diagram_and_choice("rfp")
            method = "rfp"
        except FitError:
            _refuse_conjugated(lambda: diagram_and_choice(method, np.conj(Qk), np.conj(Hk)), where)
            if notes and near is None:
                raise FitError(f"{exc} [{notes[0].split(' (')[0]}]") from None
            raise exc from None
    warnings = beyond + list(chosen_notes)
    if refine:
        poles, rejected = refine_poles(fb, Hk, poles, residuals=residuals, weight=weight)
        for lam in poles[rejected]:
            warnings.append(f"the refinement of the pole at {abs(lam) / (2 * np.pi):.4g} Hz wandered off; "
                            f"kept the {method.upper()} value")
        order = np.argsort(np.abs(poles))
        poles, chosen = poles[order], chosen[order]
    constants = modal_constants(fb, Hk, poles, residuals=residuals, weight=weight)
    if near is None and modes is None:
        weak = below_noise(fb, Qk, constants.synthesised * (2j * np.pi * fb[:, None]) ** power, poles,
                           constants.residues, power)
        if weak.any() and not weak.all():
            warnings.append("dropped pole(s) at " + ", ".join(f"{abs(p) / (2 * np.pi):.4g}" for p in poles[weak])
                            + f" Hz: their peaks stand less than {NOISE_FACTOR:g}× above the fit residual (noise) around them")
            poles, chosen = poles[~weak], chosen[~weak]
            constants = modal_constants(fb, Hk, poles, residuals=residuals, weight=weight)
        missed = _missed_resonances(fb, Hk, poles, resonances)
        if missed.size:
            warnings.append("no fitted mode at the resonance(s) at " + ", ".join(f"{f:.4g}" for f in missed)
                            + f" Hz (peaks standing {20:g} dB above the lines an octave below): missed modes; fit "
                            "again with --near (the fitted f_n and these) or --modes N")
    H_fit = constants.synthesised.reshape(Hb.shape) * factor_b[:, None, None]
    residue_measured = constants.residues.reshape(poles.size, out_dofs.size, in_dofs.size)

    fit_error = normalised_error(Hb, H_fit, axis=0, weight=weight)
    mode_error = _mode_errors(fb, Hb, H_fit, poles, weight)
    bad = np.argwhere(fit_error > max_error)
    if bad.size:
        worst = sorted(((fit_error[i, j], out_dofs[i], in_dofs[j]) for i, j in bad), reverse=True)[:3]
        names = ", ".join(f"H{o},{i} ({e:.2g})" for e, o, i in worst)
        raise FitError(f"{where}fit error above {max_error:g} in {len(bad)} FRF(s), worst {names}, in "
                       f"{band[0]:g}–{band[1]:g} Hz ({poles.size} modes): choose the band with --band FMIN FMAX, "
                       "then --max-order or --near F1,F2,...")

    off, turned = quantity_mismatch(poles, constants.residues)
    if off.size:
        names = ", ".join(f"H{out_dofs[k // in_dofs.size]},{in_dofs[k % in_dofs.size]}" for k in off[:6])
        raise FitError(f"{where}{off.size} FRF(s) ({names}{', …' if off.size > 6 else ''}) have residues about "
                       f"{np.median(turned):.0f}° off those of a receptance in every mode: of another quantity than "
                       "their records say (a velocity stored as acceleration, or the reverse); give those records "
                       "their ordinate type (8, 11, 12) and import again")
    check = check_driving_points(poles, residue_measured, out_dofs, in_dofs)
    if check.inverted:
        raise FitError(polarity_message(check, where))
    controller_note = ""
    if check.not_passive:
        controller_note = not_passive_message(check)
    elif not layout.driving_point:
        controller_note = (f"no driving point among outputs {list(map(int, out_dofs))} × inputs "
                           f"{list(map(int, in_dofs))}: poles, f_n, ζ and measured residues only, no controller data")

    corrected = poles + window_decay  # DESIGN.md point 1: Re λ → Re λ + σ_w, residues unchanged
    fn_c, zeta_c = natural_frequency_damping(corrected)
    if np.any(zeta_c <= 0):
        raise FitError(f"{where}the window correction σ_w = {window_decay:g} 1/s leaves a mode at "
                       f"{fn_c[zeta_c <= 0][0]:.4g} Hz with no damping: check the window_decay attribute")
    ds_band = band if dynamic_stiffness_band is None else (float(dynamic_stiffness_band[0]),
                                                           float(dynamic_stiffness_band[1]))
    if dynamic_stiffness_band is not None and ds_band[0] < ds_band[1]:
        select_band(freq, ds_band, where)   # a band outside the data: refused
        ds_band, beyond_ds = _within_data(freq, ds_band, "--dynamic-stiffness-band")
        warnings.extend(beyond_ds)
    dynamic_stiffness = None
    shapes = None
    if layout.driving_point:
        R = residue_matrices(residue_measured, layout, in_dofs if layout.kind == "column" else out_dofs)
        shapes = mode_shapes(R, layout.reference)
        lower = upper = None
        if residuals:
            lower = _residual_matrix(constants.lower.reshape(out_dofs.size, in_dofs.size), layout, out_dofs, in_dofs)
            upper = _residual_matrix(constants.upper.reshape(out_dofs.size, in_dofs.size), layout, out_dofs, in_dofs)
        model = ModalModel(poles=corrected, residues=R, dofs=layout.dofs, lower=lower, upper=upper,
                           meta={"window_decay": window_decay})
        if controller_note:
            pass
        elif poles.size < layout.dofs.size:
            controller_note = (f"no dynamic stiffness: {poles.size} mode(s) on {layout.dofs.size} DOFs give a singular "
                               "receptance matrix (a fit with as many modes as DOFs is needed for the controller)")
        else:
            ds_sel = select_band(freq, ds_band, where) & (freq > 0)
            if ds_sel.sum() < 3:
                raise FitError(f"{where}the dynamic-stiffness band {ds_band[0]:g}–{ds_band[1]:g} Hz holds fewer "
                               "than 3 lines")
            H_synth = model.receptance(freq[ds_sel])
            condition = np.linalg.cond(H_synth)
            if np.all(np.isfinite(condition)) and condition.max() < 1e10:
                dynamic_stiffness = fit_dynamic_stiffness(freq[ds_sel], H_synth)
                diag = np.array([np.diag(a) for a in dynamic_stiffness])
                mass_eigen = np.linalg.eigvalsh(0.5 * (dynamic_stiffness[0] + dynamic_stiffness[0].T))
                damping_eigen = np.linalg.eigvalsh(0.5 * (dynamic_stiffness[1] + dynamic_stiffness[1].T))
                if not (np.all(diag[0] > 0) and np.all(diag[2] > 0)):
                    dynamic_stiffness = None
                    controller_note = ("no dynamic stiffness: the m s² + c s + k fit gives a non-positive diagonal mass "
                                       "or stiffness (not a passive structure in this band)")
                elif mass_eigen.min() <= 0:
                    dynamic_stiffness = None
                    controller_note = (f"no dynamic stiffness: the fitted mass matrix is not positive definite "
                                       f"(eigenvalue {mass_eigen.min():.3g} kg; not a passive structure in this band)")
                elif damping_eigen.min() < -1e-6 * max(abs(damping_eigen).max(), np.finfo(float).tiny):
                    warnings.append(f"the fitted damping matrix has a negative eigenvalue ({damping_eigen.min():.3g} "
                                    "N s/m): the model adds energy along one direction; check the band and the ζ "
                                    "of the modes")
            else:
                controller_note = (f"no dynamic stiffness: the synthesised {layout.dofs.size}×{layout.dofs.size} "
                                   f"receptance of {poles.size} mode(s) is singular (fit more modes, or --residuals)")
    else:
        model = ModalModel(poles=corrected, residues=None, dofs=layout.dofs, meta={"window_decay": window_decay})
    if controller_note:
        warnings.append(controller_note)
    return FitResult(model=model, freq=fb, H=Hb, H_fit=H_fit, out_dofs=out_dofs, in_dofs=in_dofs, layout=layout,
                     diagram=diagram, chosen=chosen, fit_error=fit_error, mode_error=mode_error, mode_shapes=shapes,
                     dynamic_stiffness=dynamic_stiffness, band=band, dynamic_stiffness_band=ds_band,
                     window_decay=float(window_decay), window_quantity=window_quantity, tolerances=tolerances,
                     residuals=residuals, warnings=warnings, quantity=quantity or window_quantity,
                     measured_residues=residue_measured, modal_mass=check.modal_mass, driving_dofs=check.dofs,
                     controller_note=controller_note, band_note=notes[0] if notes else "")


def _missed_resonances(freq, H, poles, resonances) -> np.ndarray:
    """The resonances the data show plainly (:func:`recepfl.band.resonances` of the accelerance ω²H,
    whatever was measured) with no fitted pole within two lines or 0.5 % of them: modes the automatic
    choice left out (the real free beam's 51.5 Hz mode between two 1 Hz lines; 851 and 4470 Hz of the
    real hammer hits of ``shared/real_frf``), which the fit error over all lines hardly sees."""
    peaks = resonances(freq, (2 * np.pi * freq)[:, None] ** 2 * H)
    if not peaks.size:
        return peaks
    fitted = np.abs(poles) / (2 * np.pi)
    tolerance = np.maximum(2 * float(np.median(np.diff(freq))), 0.005 * peaks)
    near = np.abs(peaks[:, None] - fitted[None, :]).min(axis=1, initial=np.inf) <= tolerance if fitted.size \
        else np.zeros(peaks.size, bool)
    return peaks[~near]


def _refuse_conjugated(conjugate_fit, where: str) -> None:
    """After a fit found no mode: a :class:`FitError` that says so when the complex conjugates of the
    FRFs give modes (``conjugate_fit()`` returns without a FitError). Conjugated data — a tool of the
    e^{−iωt} sign convention, Im H > 0 at a resonance — have the poles mirrored to negative damping,
    so the diagram holds no physical pole: "no mode in the band" sent the user after the band."""
    try:
        _, (poles, _, _) = conjugate_fit()
    except FitError:
        return
    fn = ", ".join(f"{abs(p) / (2 * np.pi):.4g}" for p in poles[:4]) + (", …" if poles.size > 4 else "")
    raise FitError(f"{where}no mode with positive damping, but the complex conjugates of the FRFs have {poles.size} "
                   f"({fn} Hz): the data follow the opposite sign convention (e^{{-iωt}}: Im H > 0 at the "
                   "resonances; or time records run backwards): import FRF files again with --conjugate")


def _residual_matrix(values, layout: Layout, out_dofs, in_dofs) -> np.ndarray:
    """(n, n) residual term: measured entries and their reciprocal, zero elsewhere."""
    n = layout.dofs.size
    if layout.kind == "matrix":
        return 0.5 * (values + values.T)
    dofs = list(map(int, layout.dofs))
    rows = [dofs.index(int(d)) for d in out_dofs]
    cols = [dofs.index(int(d)) for d in in_dofs]
    full = np.zeros((n, n))
    full[np.ix_(rows, cols)] = values
    full[np.ix_(cols, rows)] = values.T
    return full


def inverse_receptances(frf_H, modal_model: ModalModel, freq, layout: Layout, out_dofs=None, in_dofs=None):
    """Figure 6: inverse of the measured (completed by eq 2 where not measured) and of the synthesised matrix.

    Returns
    -------
    Z_measured, Z_synthesised : (F, n, n) complex dynamic stiffness, N/m
    """
    H_synth = modal_model.receptance(freq)
    return (np.linalg.inv(full_matrix(frf_H, layout, H_synth, out_dofs, in_dofs)), np.linalg.inv(H_synth))
