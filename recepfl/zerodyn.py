"""Zero dynamics and their stability over amplitude (eqs 14–20, 26); the normal form and the
invariant zeros themselves are in :mod:`recepfl.normalform`.

The actuated DOFs are the measured outputs (collocated, eqs 14–16), so the normal-form
transformation z = T x of eqs (17)–(18) reduces to a permutation that puts the actuated DOFs
first (the paper's T = I for DOF 1 actuated). With H̃ = T H Tᵀ (eq 20, T orthogonal) the
zero-dynamics receptance of eq (26) is the Schur complement

    H̃22 − H̃21 H̃11⁻¹ H̃12 = ((H̃⁻¹)22)⁻¹,

the receptance of the un-actuated DOFs with the actuated DOFs clamped. Its poles, the
transmission zeros of H̃11, are found two ways that must agree:

* the paper's: a rational-fraction-polynomial fit of the zero-dynamics FRF at every amplitude
  (:func:`rational_fraction_fit`, a small common-denominator SISO/MIMO fit of our own);
* exactly: the invariant zeros of a state-space realisation of the modal model (eq 2) with the
  describing function N(X, s) = N_K + s c_eq (eq 12, dissipative sign) fed back at the
  nonlinear DOF (:func:`invariant_zeros`). The friction term is hysteretic, c_eq = h(X)/|ω|,
  so each pole is solved self-consistently with c_eq taken at its own frequency Im λ and
  tracked along its branch over amplitude (:func:`exact_zero_dynamics_poles`). A zero whose
  imaginary part is within its round-off error bound is real (:func:`real_within_roundoff`),
  never a branch with Im > 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .ratfit import RationalFit, rational_fraction_fit  # public here too (the fit of eq 26)
from .errors import DataError, FitError
from . import normalform
from .nonlinear import GapDescribingFunction, check_amplitudes
from .normalform import (  # noqa: F401  (public here too: the zero dynamics' building blocks)
    RESIDUE_RANK_RTOL, ZeroPencil, check_actuated, invariant_zeros, normal_form, normal_form_order,
    real_within_roundoff, residue_rank_defect, state_space, zero_dynamics_receptance)

__all__ = normalform.__all__ + [
    "exact_zero_dynamics_poles",
    "RationalFit",
    "rational_fraction_fit",
    "rfp_zero_dynamics_poles",
    "match_poles",
    "stability_verdict",
    "ZeroDynamics",
    "analyse_zero_dynamics",
]


def _upper_zeros(zeros):
    """The zeros with Im > 0, sorted by |λ| (natural frequency)."""
    upper = zeros[zeros.imag > 0]
    return upper[np.argsort(np.abs(upper))]


def exact_zero_dynamics_poles(model, nonlinearity: GapDescribingFunction, amplitudes, actuated,
                              tol: float = 1e-11, max_iter: int = 60):
    """Zero-dynamics poles over amplitude from the invariant zeros, each branch self-consistent.

    For every amplitude X the static part N_K(X) and the hysteretic friction h(X) of eqs
    (11)–(12) are fed back at the nonlinear DOF; for a pole near λ the friction acts as the
    damper c_eq = h(X)/|Im λ|, so each pole solves λ = zero(N_K, h/|Im λ|) by fixed-point
    iteration on Im λ (the damping moves the frequency only at second order: it converges in
    a few steps). Branches are tracked from the smallest amplitude up: each starts from its
    pole at the previous amplitude.

    Parameters
    ----------
    model : ModalModel
    nonlinearity : GapDescribingFunction (``dof`` from 0), or None for the linear model
    amplitudes : (A,) m
    actuated : indices (from 0) of the actuated DOFs

    Returns
    -------
    poles : (A, P) complex, rad/s, Im > 0, column k one branch; NaN where a branch was lost
        or its fixed-point iteration did not converge in ``max_iter`` steps
    """
    X = check_amplitudes(amplitudes)
    order = np.argsort(X, kind="stable")
    pencil = ZeroPencil(state_space(model), actuated, None if nonlinearity is None else nonlinearity.dof)
    static = {}                        # N_K(X) of eq (11) and h(X) of eq (12) per amplitude, computed once

    def solve(a, omega):
        if nonlinearity is None:
            return pencil.zeros()
        if a not in static:              # h(X) = c_eq(X, ω = 1): c_eq = h(X)/|ω| is then one division
            static[a] = (float(nonlinearity.stiffness.describing_function(X[a])),
                         float(nonlinearity.friction.equivalent_damping(X[a], 1.0)))
        k, h = static[a]
        return pencil.zeros(k, h / abs(omega) if omega else 0.0)

    start = _upper_zeros(solve(order[0], 0.0))     # none: (A, 0) (the real zeros: real_zeros_in_band)
    branches = start.copy()
    poles = np.full((X.size, start.size), np.nan + 0j)
    for a in order:
        for k, guess in enumerate(branches):
            if not np.isfinite(guess):
                continue
            lam = guess
            for _ in range(max_iter):
                zeros = solve(a, abs(lam.imag))
                zeros = zeros[zeros.imag > 0]
                if zeros.size == 0:
                    lam = np.nan
                    break
                new = zeros[np.argmin(np.abs(zeros - lam))]
                converged = abs(new - lam) <= tol * abs(lam)
                lam = new
                if converged or (nonlinearity is None or nonlinearity.eps == 0):
                    break
            else:
                lam = np.nan          # the self-consistent pole was not found: NaN (contract)
            poles[a, k] = lam
            branches[k] = lam
    return poles


def in_band_branches(poles, band) -> tuple[np.ndarray, int]:
    """The zero-dynamics branches (A, Z) that the fitted model can speak for, and how many other
    zeros were dropped (the most at any amplitude).

    Kept: the branches within the fitted ``band`` (Hz, |λ|/2π). Residues that are not exactly
    rank one (a fit of all 0–64 Hz of the sample data) and lower residual terms add invariant
    zeros near 0 and far above the band (≈ 0.05 Hz, 12 kHz): artefacts of the truncated modal
    model, not zero-dynamics modes (their |Re λ| ≈ 10⁻⁵ rad/s decided the verdict's margin and
    smallest damping ratio). Real zeros never reach here: :func:`real_within_roundoff` makes
    them real, the branches are the zeros with Im > 0, and :func:`real_zeros_in_band` judges the
    real ones (docs/robust.md).
    """
    poles = np.asarray(poles, complex)
    fmin, fmax = band
    with np.errstate(invalid="ignore"):
        hz = np.abs(poles) / (2 * np.pi)
        mode = (hz >= fmin) & (hz <= fmax)
    other = np.isfinite(poles) & ~mode
    kept = np.where(mode, poles, np.nan + 0j)
    columns = np.isfinite(kept).any(axis=0)
    return kept[:, columns], int(other.sum(axis=1).max()) if poles.size else 0


def real_zeros_in_band(model, nonlinearity, amplitudes, actuated, band) -> np.ndarray:
    """Largest real invariant zero (rad/s) within ``band`` (|z|/2π in Hz) at each amplitude; −inf
    where there is none.

    A real zero is a non-oscillating zero-dynamics mode, e^{zt}: one with z > 0 makes the zero
    dynamics unstable although every branch with Im > 0 decays (a non-minimum-phase pair: the
    actuated DOF measured elsewhere than it is driven, a driving-point modal constant of the
    wrong sign). The static part N_K(X) of eq (11) is fed back at the nonlinear DOF; the
    friction's equivalent damping h(X)/ω has no frequency to act at and is left out.

    Parameters
    ----------
    model : ModalModel
    nonlinearity : GapDescribingFunction (``dof`` from 0), or None
    amplitudes : (A,) m
    actuated : indices (from 0) of the actuated DOFs
    band : (fmin, fmax) Hz

    Returns
    -------
    (A,) float
    """
    X = check_amplitudes(amplitudes)
    pencil = ZeroPencil(state_space(model), actuated, None if nonlinearity is None else nonlinearity.dof)
    out = np.full(X.size, -np.inf)
    for a, x in enumerate(X):
        if nonlinearity is None:
            zeros = pencil.zeros()
        else:
            zeros = pencil.zeros(float(nonlinearity.stiffness.describing_function(x)), 0.0)
        real = zeros[(zeros.imag == 0) & (np.abs(zeros) >= 2 * np.pi * band[0]) & (np.abs(zeros) <= 2 * np.pi * band[1])]
        if real.size:
            out[a] = float(real.real.max())
    return out


# ------------------------------------------------------------------ the paper's: RFP fit


def rfp_zero_dynamics_poles(freq, H_zd, n_modes: int, band=None, progress=None):
    """Poles of the zero-dynamics FRFs (A, F, p, p) by :func:`rational_fraction_fit`, per amplitude.

    Returns
    -------
    poles : (A, n_modes) complex, rad/s, Im > 0 sorted by frequency (NaN-padded)
    errors : (A,) normalised fit residuals
    """
    freq = np.asarray(freq, dtype=float)
    H_zd = np.asarray(H_zd, complex)
    if band is not None:
        sel = (freq >= band[0]) & (freq <= band[1])
        if not sel.any():
            raise FitError(f"the fit band {band[0]:g}–{band[1]:g} Hz holds no frequency line")
        freq, H_zd = freq[sel], H_zd[:, sel]
    poles = np.full((H_zd.shape[0], n_modes), np.nan + 0j)
    errors = np.full(H_zd.shape[0], np.nan)
    for a in range(H_zd.shape[0]):
        if progress and a and a % 50 == 0:
            progress(f"zerodyn: fit {a}/{H_zd.shape[0]}")
        fit = rational_fraction_fit(freq, H_zd[a], n_modes)
        found = fit.poles[:n_modes]
        poles[a, :found.size] = found
        errors[a] = fit.error
    return poles, errors


def match_poles(reference, candidates):
    """Reorder ``candidates`` (A, Q) to the columns of ``reference`` (A, P) by nearest assignment.

    Returns (A, P) complex, NaN where no candidate was matched.
    """
    from scipy.optimize import linear_sum_assignment

    reference = np.asarray(reference, complex)
    candidates = np.asarray(candidates, complex)
    out = np.full(reference.shape, np.nan + 0j)
    for a in range(reference.shape[0]):
        ref_ok = np.flatnonzero(np.isfinite(reference[a]))
        cand_ok = np.flatnonzero(np.isfinite(candidates[a]))
        if ref_ok.size == 0 or cand_ok.size == 0:
            continue
        cost = np.abs(reference[a, ref_ok][:, None] - candidates[a, cand_ok][None, :])
        rows, cols = linear_sum_assignment(cost)
        out[a, ref_ok[rows]] = candidates[a, cand_ok[cols]]
    return out


# ------------------------------------------------------------------ verdict


def stability_verdict(amplitudes, poles) -> dict:
    """Stable for all amplitudes when max Re(pole) < 0 over the grid (DESIGN.md point 6).

    Parameters
    ----------
    amplitudes : (A,) m
    poles : (A, P) complex, Im > 0, NaN where not found

    Returns
    -------
    dict with ``stable`` (bool), ``max_real_part`` (rad/s), ``worst_amplitude`` (m),
    ``min_damping_ratio``, ``min_damping_amplitude`` (m), ``poles_found`` (count)
    """
    X = np.asarray(amplitudes, dtype=float)
    poles = np.asarray(poles, complex)
    found = np.isfinite(poles)
    if not found.any():
        raise DataError("no zero-dynamics pole was found at any amplitude")
    real = np.where(found, poles.real, -np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        zeta = np.where(found, -poles.real / np.abs(poles), np.inf)
    # ties within round-off (e.g. every X ≤ g gives the same poles) go to the smallest amplitude
    by_amplitude = np.argsort(X, kind="stable")

    def first(values, pick):
        best = pick(values)
        close = np.abs(values - best) <= 1e-9 * max(abs(best), 1e-300)
        for a in by_amplitude:
            hits = np.flatnonzero(close[a])
            if hits.size:
                return a, hits[0]

    worst = first(real, np.max)
    least = first(zeta, np.min)
    max_real = float(real[worst])
    return {
        "stable": bool(max_real < 0),
        "max_real_part": max_real,
        "worst_amplitude": float(X[worst[0]]),
        "worst_pole": complex(poles[worst]),
        "min_damping_ratio": float(zeta[least]),
        "min_damping_amplitude": float(X[least[0]]),
        "poles_found": int(found.sum()),
    }


# ------------------------------------------------------------------ the whole stage

METHODS = ("exact", "rfp", "both")


@dataclass
class ZeroDynamics:
    """The zero dynamics over amplitude: FRFs (eq 26), poles, verdict.

    Attributes
    ----------
    amplitudes : (A,) m
    freq : (F,) Hz
    H : (A, F, p, p) complex, zero-dynamics receptance of eq (26), m/N
    dofs : (p,) int, the un-actuated DOF numbers (from 1), the axes of ``H``
    actuated_dofs : (m,) int, from 1
    poles : (A, P) complex, the verdict's poles (exact, or the fit's for ``method="rfp"``)
    poles_rfp : (A, P) complex or None, the fit's poles matched to the columns of ``poles``
    fit_error : (A,) normalised residual of the rational fraction fits, or None
    verdict : dict of :func:`stability_verdict`
    method : "exact", "rfp" or "both"
    rfp_frequency_difference : max |Δf|/f between fit and exact poles (``both``), else NaN
    rfp_damping_difference : max |Δζ| between fit and exact poles (``both``), else NaN
    residue_rank_defect : largest singular value dropped from a residue (relative), see
        :data:`RESIDUE_RANK_RTOL`
    verdict_band : (fmin, fmax) Hz the verdict speaks for: the grid within the model's fitted band
    zeros_outside_band : invariant zeros outside ``verdict_band`` (the most at any amplitude),
        left out of ``poles`` and the verdict (:func:`in_band_branches`: artefacts of the truncated model)
    real_zero_max : rad/s, the largest real zero within the grid over amplitude (−inf: none);
        ≥ 0 makes the verdict unstable (:func:`real_zeros_in_band`)
    """

    amplitudes: np.ndarray
    freq: np.ndarray
    H: np.ndarray
    dofs: np.ndarray
    actuated_dofs: np.ndarray
    poles: np.ndarray
    poles_rfp: np.ndarray | None
    fit_error: np.ndarray | None
    verdict: dict
    method: str
    rfp_frequency_difference: float = np.nan
    rfp_damping_difference: float = np.nan
    residue_rank_defect: float = 0.0
    zeros_outside_band: int = 0
    real_zero_max: float = -np.inf
    verdict_band: tuple = (np.nan, np.nan)

    def to_datasets(self) -> dict[str, np.ndarray]:
        """The ``/zerodyn`` datasets of the contract (plus ``dofs``, ``poles_rfp``, ``fit_error``)."""
        data = {
            "zerodyn/amplitude": self.amplitudes,
            "zerodyn/poles": self.poles,
            "zerodyn/freq": self.freq,
            "zerodyn/H": self.H,
            "zerodyn/dofs": self.dofs.astype(np.int64),
        }
        if self.poles_rfp is not None:
            data["zerodyn/poles_rfp"] = self.poles_rfp
            data["zerodyn/fit_error"] = self.fit_error
        return data

    def attributes(self) -> dict:
        """The ``/zerodyn`` group attributes: the verdict and how it was reached."""
        v = self.verdict
        return {
            "stable": v["stable"],
            "max_real_part": v["max_real_part"],
            "worst_amplitude": v["worst_amplitude"],
            "min_damping_ratio": v["min_damping_ratio"],
            "min_damping_amplitude": v["min_damping_amplitude"],
            "actuated_dofs": [int(d) for d in self.actuated_dofs],
            "method": self.method,
            "rfp_frequency_difference": self.rfp_frequency_difference,
            "rfp_damping_difference": self.rfp_damping_difference,
            "residue_rank_defect": self.residue_rank_defect,
            "zeros_outside_band": int(self.zeros_outside_band),
            "real_zero_max": float(self.real_zero_max),
            "verdict_band": [float(b) for b in self.verdict_band],
        }


def analyse_zero_dynamics(model, nonlinearity, freq, H_nl, amplitudes, actuated_dofs,
                          method: str = "both", n_modes: int | None = None, band=None,
                          progress=None, model_band=None) -> ZeroDynamics:
    """Zero-dynamics FRFs (eq 26), their poles over amplitude and the stability verdict.

    Parameters
    ----------
    model : ModalModel of the underlying linear rig (eq 2)
    nonlinearity : GapDescribingFunction (``dof`` from 0) used for H_nl
    freq : (F,) Hz
    H_nl : (A, F, n, n) complex, receptances over amplitude (eq 13)
    amplitudes : (A,) m
    actuated_dofs : DOF numbers (from 1) of the actuated = measured DOFs
    method : "exact" (invariant zeros), "rfp" (rational fraction fit of eq 26) or "both"
    n_modes : pole pairs of the fit; default P − m (modes of the model minus actuated DOFs)
    band : (fmin, fmax) Hz of the fit, default the whole grid
    progress : callable(str) for progress lines, or None
    model_band : (fmin, fmax) Hz the modal model was fitted in, optional: the verdict's band is the
        grid within it

    The verdict is over the poles within the frequency grid (the model's band: it speaks for
    nothing outside it; the zeros outside are counted in ``zeros_outside_band``), and a real
    zero within the grid in the right half-plane makes it unstable.
    """
    if method not in METHODS:
        raise DataError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    X = check_amplitudes(amplitudes)
    freq = np.asarray(freq, dtype=float)
    H_nl = np.asarray(H_nl)
    n = np.asarray(model.dofs).size
    if H_nl.shape != (X.size, freq.size, n, n):  # the axis order is checked, not trusted
        raise DataError(f"H_nl has shape {H_nl.shape}; expected (amplitudes, lines, n, n) = "
                        f"({X.size}, {freq.size}, {n}, {n}) for {X.size} amplitudes, {freq.size} lines and "
                        f"the model's {n} DOFs")
    actuated = check_actuated(actuated_dofs, n, model.dofs)
    if not 0 <= nonlinearity.index < n:
        raise DataError(f"the nonlinear DOF (index {nonlinearity.index}) is outside the model's {n} DOFs")
    if band is not None and method != "exact" and not np.any((freq >= band[0]) & (freq <= band[1])):
        raise FitError(f"the fit band {band[0]:g}–{band[1]:g} Hz holds no frequency line "
                       f"(the grid spans {freq.min():g}–{freq.max():g} Hz)")
    H_zd = zero_dynamics_receptance(H_nl, actuated)
    grid = (float(freq.min()), float(freq.max()))     # the lines the model was fitted on: what it speaks for
    if model_band is not None:                        # a sweep grid wider than the fitted band: the band
        grid = (max(grid[0], float(model_band[0])), min(grid[1], float(model_band[1])))
    dropped = 0
    free = normal_form_order(n, actuated)[len(actuated):]
    exact = None
    if method in ("exact", "both"):
        if progress:
            progress(f"zerodyn: invariant zeros at {X.size} amplitudes")
        exact, dropped = in_band_branches(exact_zero_dynamics_poles(model, nonlinearity, X, actuated), grid)
    fitted = errors = None
    if method in ("rfp", "both"):
        if n_modes is None:          # clamping m DOFs of a P-mode model leaves P − m modes
            n_modes = max(model.poles.size - len(actuated), 1)
        if progress:
            progress(f"zerodyn: rational fraction fits of {n_modes} modes at {X.size} amplitudes")
        fitted, errors = rfp_zero_dynamics_poles(freq, H_zd, n_modes, band, progress)
    freq_diff = damp_diff = np.nan
    if exact is not None and fitted is not None and exact.shape[1]:
        fitted = match_poles(exact, fitted)
        with np.errstate(invalid="ignore"):
            freq_diff = float(np.nanmax(np.abs(np.abs(fitted) / np.abs(exact) - 1)))
            damp_diff = float(np.nanmax(np.abs(fitted.real / np.abs(fitted) - exact.real / np.abs(exact))))
    if exact is None:
        fitted, dropped = in_band_branches(fitted, grid)
    poles = exact if exact is not None else fitted
    real = real_zeros_in_band(model, nonlinearity, X, actuated, grid)   # the RFP fit has only oscillating poles
    if not np.isfinite(poles).any() and not np.isfinite(real).any():
        raise DataError(f"no zero-dynamics pole of the model lies within its band {grid[0]:g}–{grid[1]:g} Hz "
                        f"({dropped} zero(s) of the truncated model outside it): the clamped structure has no "
                        "mode the measurement reached")
    verdict = stability_verdict(X, np.hstack([poles, real.astype(complex)[:, None]]) if np.isfinite(real).any()
                                else poles)
    return ZeroDynamics(
        amplitudes=X, freq=np.asarray(freq, float), H=H_zd, dofs=np.asarray(model.dofs)[free],
        actuated_dofs=np.asarray(model.dofs)[actuated], poles=poles, poles_rfp=fitted, fit_error=errors,
        verdict=verdict, method=method,
        rfp_frequency_difference=freq_diff, rfp_damping_difference=damp_diff,
        residue_rank_defect=residue_rank_defect(model), zeros_outside_band=dropped,
        real_zero_max=float(real.max()), verdict_band=grid,
    )
