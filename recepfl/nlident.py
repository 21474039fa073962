"""Identification of the nonlinearity from stepped-sine tests: gap, k2 and ε (``recepfl identify``).

Two steps, as in docs/nonlinear.md ("Identifying the nonlinearity"):

1. **Non-parametric describing function, eq (13) solved for N.** With the linear receptance H of
   the hammer test (the modal model, eq 2) and a measured step (force phasor F at DOF j,
   displacement phasors P_k), every measured FRF H_nl,kj = P_k / F gives one N through the
   Sherman–Morrison identity H_nl,kj = H_kj − N H_kd H_dj / (1 + N H_dd):

       N_k = D_k / (H_kd H_dj − H_dd D_k),      D_k = H_kj − H_nl,kj.

   The FRFs of one step must agree (the cross-check); they are combined with weights 1/σ_k² from
   the sensitivity of N_k to a relative error of H_nl,kj, σ_k ∝ |H_kd H_dj| |H_nl,kj| /
   |H_kd H_dj − H_dd D_k|². The amplitude X of the step is |P_d|, the first harmonic of the
   displacement at the nonlinear DOF (relative to ground, across the gap), measured, or, when
   DOF d is not measured, reconstructed as |F H_dj / (1 + N H_dd)|.
2. **Parametric fit** of a force law's describing function to the points (X_s, N_s) by weighted
   nonlinear least squares (``scipy.optimize.least_squares``), started from a grid search over the
   gap in which k2 and εk2 enter linearly. Intervals: the Jacobian's (covariance s² (JᵀJ)⁻¹ scaled
   by the residual variance, Student t) and a bootstrap over steps (percentiles of refits on steps
   drawn with replacement).

Laws (:data:`LAWS`, in :mod:`recepfl.nllaws`): ``gap`` (eqs 5–10, dissipative friction sign, docs/nonlinear.md),
``deadzone`` (the same with ε = 0), ``cubic`` (f = k3 x³, N = ¾ k3 X²), ``friction`` (Coulomb
f = μ sign ẋ, N = 4iμ/(πX)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .dofs import index_of
from .errors import DataError
from .nlcheck import linear_mismatch, wrong_dof_hint
from .nllaws import LAWS, Law
from .nonlinear import sherman_morrison_update

__all__ = ["DFPoints", "Law", "LAWS", "FitResult", "Identification", "df_points", "fit_law", "identify",
           "toml_snippet"]


# ---------------------------------------------------------------------------------------------
# step 1: the non-parametric describing function


@dataclass
class DFPoints:
    """The non-parametric describing function, one point per step (and one per step and FRF).

    amplitude (S,) m, X of each step; N (S, m) complex N/m from each measured FRF; sigma (S, m)
    relative standard deviation of each N (arbitrary common scale); N_step (S,) the weighted mean
    over the FRFs; sigma_step (S,); spread (S,) weighted standard deviation of the FRFs' N about
    N_step, N/m; x_source "measured" or "reconstructed"; x_reconstructed (S,) |F H_dj/(1 + N H_dd)|.
    """

    freq: np.ndarray
    amplitude: np.ndarray
    N: np.ndarray
    sigma: np.ndarray
    N_step: np.ndarray
    sigma_step: np.ndarray
    spread: np.ndarray
    x_source: str
    x_reconstructed: np.ndarray
    H_linear: np.ndarray          # (S, n, n) the modal model's receptance at the step frequencies
    index: dict = field(default_factory=dict)   # positions in the model: {"d", "j", "k" (m,)}
    correction: np.ndarray | None = None        # (S,) the harmonics' share of N_step (harmonic_correction)


def df_points(model, data, nl_dof: int) -> DFPoints:
    """The describing function N(X) of every step from eq (13) solved for N (module docstring).

    Parameters
    ----------
    model : :class:`recepfl.modal.ModalModel` of the underlying linear structure (the hammer test)
    data : :class:`recepfl.steppeddata.SteppedSineData`
    nl_dof : the nonlinear DOF, a label of ``model.dofs``

    Returns
    -------
    DFPoints
    """
    d = int(index_of(nl_dof, model.dofs, "the nonlinear DOF")[0])
    j = int(index_of(data.force_dof, model.dofs, "the driven DOF", f"{data.source}: ")[0])
    k = index_of(data.dofs, model.dofs, "the measured DOF", f"{data.source}: ")
    H = model.receptance(data.freq)                                   # (S, n, n)
    Hnl = data.receptance                                             # (S, m)
    Hkj, Hkd = H[:, k, j], H[:, k, d]
    Hdj, Hdd = H[:, d, j][:, None], H[:, d, d][:, None]
    D = Hkj - Hnl
    Q = Hkd * Hdj
    denominator = Q - Hdd * D
    if np.any(np.abs(denominator) == 0):
        raise DataError(f"{data.source}: a measured FRF carries no information on DOF {nl_dof} (H_kd = 0)")
    N = D / denominator
    sigma = np.abs(Q) * np.abs(Hnl) / np.abs(denominator) ** 2
    sigma = np.maximum(sigma, 1e-12 * np.max(sigma))
    w = 1 / sigma**2
    N_step = np.sum(w * N, axis=1) / np.sum(w, axis=1)
    sigma_step = 1 / np.sqrt(np.sum(w, axis=1))
    spread = np.sqrt(np.sum(w * np.abs(N - N_step[:, None]) ** 2, axis=1) / np.sum(w, axis=1))
    recon = np.abs(data.force * H[:, d, j] / (1 + N_step * H[:, d, d]))
    measured = np.flatnonzero(data.dofs == int(nl_dof))
    if measured.size:
        X, source = np.abs(data.response[:, measured[0]]), "measured"
    else:
        X, source = recon, "reconstructed"
    return DFPoints(data.freq, X, N, sigma, N_step, sigma_step, spread, source, recon, H,
                    {"d": d, "j": j, "k": k})


def harmonic_correction(law: Law, params, X, freq, H_dd, harmonics=tuple(range(3, 22, 2)), samples: int = 1024,
                        iterations: int = 12):
    """What the higher harmonics of x_d add to the measured first-harmonic ratio N = Φ₁/P₁.

    The describing function assumes x_d = X sin ωt. On the structure the nonlinear force has odd
    harmonics Φ_h, which feed back through the linear receptance into x_d: P_h = −H_dd(ihω) Φ_h
    (the excitation has only the first harmonic, so this is exact). With P₁ = X fixed (the
    measured first harmonic; its phase only shifts time), x_d = Σ_h Im(P_h e^{ihωt}) is solved by
    fixed-point iteration, and the correction is (Φ₁ − Φ₁⁰)/X, Φ₁⁰ the first harmonic of the force
    for the pure sine on the same time grid (so the grid's error cancels).

    Parameters
    ----------
    law, params : the force law and its parameters
    X : (S,) amplitudes, m; freq : (S,) Hz
    H_dd : (S, len(harmonics)) complex, the linear driving-point receptance at DOF d at h·freq

    Returns
    -------
    (S,) complex, N/m: add to the describing function to get the first-harmonic ratio.
    """
    if not harmonics:
        return np.zeros(np.size(X), dtype=complex)
    X = np.asarray(X, float)[:, None]
    omega = 2 * np.pi * np.asarray(freq, float)[:, None]
    h = np.asarray(harmonics, dtype=int)
    theta = 2 * np.pi * np.arange(samples) / samples
    x1 = X * np.sin(theta)[None, :]
    v1 = X * omega * np.cos(theta)[None, :]

    def first_harmonics(f):
        """(S, 1 + H): Φ_h = (2/M) Σ f i e^{−ihθ} for h = 1 and the harmonics (by FFT)."""
        spectrum = np.fft.rfft(f, axis=-1)
        return 1j * (2 / samples) * spectrum[:, np.concatenate([[1], h])]

    def motion(P):
        """x and ẋ on the grid for x = Im(X e^{iθ}) + Σ_h Im(P_h e^{ihθ}) (by inverse FFT)."""
        Y = np.zeros((P.shape[0], samples // 2 + 1), dtype=complex)
        Y[:, h] = -0.5j * samples * P
        V = np.zeros_like(Y)
        V[:, h] = Y[:, h] * 1j * h[None, :] * omega
        return x1 + np.fft.irfft(Y, n=samples, axis=-1), v1 + np.fft.irfft(V, n=samples, axis=-1)

    phi1_0 = first_harmonics(law.force(x1, v1, params))[:, 0]
    P = np.zeros((X.shape[0], h.size), dtype=complex)
    for _ in range(iterations):
        P_new = -H_dd * first_harmonics(law.force(*motion(P), params))[:, 1:]
        converged = np.max(np.abs(P_new - P)) <= 1e-12 * np.max(X)
        P = P_new
        if converged:
            break
    phi1 = first_harmonics(law.force(*motion(P), params))[:, 0]
    return (phi1 - phi1_0) / X[:, 0]


# ---------------------------------------------------------------------------------------------
# step 2: the parametric fit


@dataclass
class FitResult:
    """A law fitted to the points (X_s, N_s).

    params (P,) the estimate; stderr (P,); ci_jacobian (P, 2) and ci_bootstrap (P, 2) the
    ``confidence`` intervals, each widened on both sides by ``model_error`` (P,) (the numerical
    uncertainty of the harmonic correction, :func:`identify`); covariance (P, P); bootstrap (B, P) the refits; residual (S,) complex
    N_s − N(X_s), N/m; rms_relative the weighted rms residual over the rms |N_s| of the steps with
    N ≠ 0; scale s of the weighted residuals.
    """

    law: Law
    params: np.ndarray
    stderr: np.ndarray
    covariance: np.ndarray
    ci_jacobian: np.ndarray
    ci_bootstrap: np.ndarray
    bootstrap: np.ndarray
    residual: np.ndarray
    rms_relative: float
    scale: float
    confidence: float
    dof: int
    used: np.ndarray
    model_error: np.ndarray | None = None
    point_std: np.ndarray | None = None     #: (S,) the standard deviation of each N_s, N/m (scale / weight)

    def value(self, name: str) -> float:
        return float(self.params[self.law.params.index(name)])


def _solve(law, X, N, w, p0):
    import scipy.optimize   # here, not at the top: every stage imports this module (recepfl.api): 0.4 s

    scale = np.where(np.abs(p0) > 0, np.abs(p0), 1.0)

    def residual(q):
        r = w * (law(X, q * scale) - N)
        return np.concatenate([r.real, r.imag])

    def jac(q):
        J = w[:, None] * law.jacobian(X, q * scale) * scale[None, :]
        return np.concatenate([J.real, J.imag])

    lo, hi = law.bounds
    lo = np.asarray(lo, float) / scale
    hi = np.asarray(hi, float) / scale
    start = np.clip(p0 / scale, lo, hi)
    if not (np.all(np.isfinite(start)) and np.all(np.isfinite(residual(start)))):
        raise DataError("the describing-function points or the start of the fit are not finite")
    with np.errstate(over="ignore", invalid="ignore"):
        try:
            sol = scipy.optimize.least_squares(residual, start, jac=jac, bounds=(lo, hi), method="trf",
                                               xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200)
        except ValueError as exc:   # a residual or Jacobian that overflowed along the way ("infs or NaNs")
            raise DataError(f"the fit of the law did not stay finite ({exc})") from None
    if not np.all(np.isfinite(sol.x)):
        raise DataError("the fit of the law did not stay finite")
    return sol.x * scale, sol


def fit_law(law: Law | str, X, N, sigma=None, *, bootstrap: int = 200, confidence: float = 0.95,
            seed: int = 0, groups=None, model_error=None, sigma_x=None) -> FitResult:
    """Fit a law's describing function to the points (X, N) (module docstring).

    Parameters
    ----------
    law : a :class:`Law` or its name in :data:`LAWS`
    X : (S,) amplitudes, m; N : (S,) complex describing function, N/m
    sigma : (S,) relative standard deviations (weights 1/σ), default equal
    bootstrap : number of bootstrap refits (0: none)
    confidence : level of the intervals
    seed : of the bootstrap draws
    groups : (S,) labels of the units resampled together (default every point its own)
    model_error : (P,) a bound on the parameters' error from the model (added to both intervals)
    sigma_x : (S,) standard deviations of X in the units of ``sigma`` (errors in X: the effective
        variance σ² + |∂N/∂X|² σ_x² weighs each point, with the slope at the estimate)

    Returns
    -------
    FitResult
    """
    law = LAWS[law] if isinstance(law, str) else law
    X = np.asarray(X, float)
    N = np.asarray(N, complex)
    sigma = np.ones(X.size) if sigma is None else np.asarray(sigma, float)
    sigma_x = np.zeros(X.size) if sigma_x is None else np.asarray(sigma_x, float)
    used = np.isfinite(X) & np.isfinite(N) & (X > 0) & np.isfinite(sigma) & (sigma > 0)
    X, N, sigma, sigma_x = X[used], N[used], sigma[used], sigma_x[used]
    P = len(law.params)
    m = 2 * X.size
    if m <= P:
        raise DataError(f"{X.size} step(s) are too few to fit the {law.name} law's {P} parameter(s)")
    w = 1 / sigma
    w = w / np.median(w)
    p0 = law.guess(X, N, w)
    if p0 is None:
        raise DataError("no starting point for the fit: the amplitudes never exceed a gap (all N = 0?)")
    params, sol = _solve(law, X, N, w, p0)
    if np.any(sigma_x > 0):
        norm = np.median(1 / sigma)
        for _ in range(2):
            h = 1e-6
            slope = (law(X * (1 + h), params) - law(X * (1 - h), params)) / (2 * h * X)
            w = 1 / np.sqrt(sigma**2 + np.abs(slope) ** 2 * sigma_x**2) / norm
            params, sol = _solve(law, X, N, w, params)
    r = w * (law(X, params) - N)
    dof = m - P
    s2 = float(np.sum(np.abs(r) ** 2) / dof)
    J = w[:, None] * law.jacobian(X, params)
    J = np.concatenate([J.real, J.imag])
    try:
        covariance = s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        covariance = np.full((P, P), np.nan)
    stderr = np.sqrt(np.clip(np.diag(covariance), 0, None))
    import scipy.special

    t = scipy.special.stdtrit(dof, 0.5 + confidence / 2)     # Student t quantile
    model_error = np.zeros(P) if model_error is None else np.asarray(model_error, float)
    ci_jac = np.column_stack([params - t * stderr - model_error, params + t * stderr + model_error])
    boots = np.full((0, P), np.nan)
    ci_boot = np.full((P, 2), np.nan)
    if bootstrap > 0:
        rng = np.random.default_rng(seed)
        labels = np.arange(X.size) if groups is None else np.asarray(groups)[used]
        units = np.unique(labels)
        members = [np.flatnonzero(labels == u) for u in units]
        rows = []
        for _ in range(int(bootstrap)):
            pick = np.concatenate([members[i] for i in rng.integers(0, units.size, units.size)])
            if 2 * pick.size <= P:
                continue
            try:
                rows.append(_solve(law, X[pick], N[pick], w[pick], params)[0])
            except (ValueError, np.linalg.LinAlgError):
                continue
        boots = np.array(rows) if rows else boots
        if boots.shape[0] >= 10:
            ci_boot = np.percentile(boots, [50 * (1 - confidence), 50 * (1 + confidence)], axis=0).T
            ci_boot = ci_boot + np.column_stack([-model_error, model_error])
    residual = np.full(used.size, np.nan + 0j)
    residual[used] = law(X, params) - N
    point_std = np.full(used.size, np.nan)
    point_std[used] = math.sqrt(s2) / w
    active = np.abs(N) > 0
    rms_rel = float(np.sqrt(np.mean(np.abs(r[active]) ** 2) / np.mean(np.abs(w[active] * N[active]) ** 2))) \
        if np.any(active) else math.nan
    return FitResult(law, params, stderr, covariance, ci_jac, ci_boot, boots, residual, rms_rel, math.sqrt(s2),
                     confidence, dof, used, model_error, point_std)


# ---------------------------------------------------------------------------------------------
# the whole identification


@dataclass
class Identification:
    """What :func:`identify` found (``recepfl identify`` stores it in nl.h5).

    points : :class:`DFPoints`; fit : :class:`FitResult`; identified : True when the law's
    parameters are identified (for the gap laws: the data reach beyond the gap); values :
    {name: value} (NaN where not identified); warnings : one line each; check : the identified
    model's H_nl(X) against the measured steps, {"H_model" (S, m), "error" (S, m) relative,
    "max", "rms"}; nl_dof, force_dof : labels; law : name.
    """

    data: object
    points: DFPoints
    fit: FitResult
    identified: bool
    values: dict
    warnings: list
    check: dict
    nl_dof: int
    law: str
    gap_lower_bound: float = math.nan

    def snippet(self, comment: str = "") -> str:
        """The ``[nonlinearity]`` TOML table that ``recepfl sweep --config`` reads (gap laws only)."""
        return toml_snippet(self, comment)

    def to_h5(self, path, inputs=(), command: str | None = None):
        """Write nl.h5 (the contract of docs/nonlinear.md)."""
        from . import store

        datasets, attrs = to_datasets(self)
        return store.write(path, "nl", datasets, group_attrs=attrs, inputs=inputs, command=command)


#: a step "shows the nonlinearity" when |N_s| exceeds this many of its standard deviations
DETECTION_SIGMAS = 5.0
#: a gap law whose H_nl misses the measured steps by more than this (rms, relative) is not passed on
PREDICTION_TOLERANCE = 0.1


def identify(model, data, nl_dof: int, law: str = "gap", *, bootstrap: int = 200, confidence: float = 0.95,
             seed: int = 0, harmonics=tuple(range(3, 22, 2))) -> Identification:
    """Identify the nonlinearity at ``nl_dof`` from stepped-sine data and the linear modal model.

    Parameters
    ----------
    model : :class:`recepfl.modal.ModalModel` of the linear structure (modal.h5 of the hammer test)
    data : :class:`recepfl.steppeddata.SteppedSineData` (``read_stepped``)
    nl_dof : the nonlinear DOF, a label of the model's DOFs
    law : ``gap`` (gap, k2, ε), ``deadzone``, ``cubic`` or ``friction`` (:data:`LAWS`)
    bootstrap : refits over resampled steps for the bootstrap intervals
    confidence : level of the intervals (0.95)
    seed : of the bootstrap
    harmonics : odd harmonics of x_d the fit allows for (:func:`harmonic_correction`); () for the
        plain describing function

    Returns
    -------
    Identification
    """
    if law not in LAWS:
        raise DataError(f"unknown law {law!r}; known: {', '.join(LAWS)}")
    points = df_points(model, data, nl_dof)
    # noise model: every phasor carries noise of a common relative level σ_r; then N_s (from the
    # ratios P/F: response and force noise) has σ_N = √2 sigma_step σ_r and X = |P_d| has σ_X = X σ_r
    X, N = points.amplitude, points.N_step
    sigma = math.sqrt(2.0) * points.sigma_step
    sigma_x = X if points.x_source == "measured" else np.zeros(X.size)
    warnings = []
    harmonics = tuple(int(h) for h in harmonics)
    d = points.index["d"]
    H_dd = (np.stack([model.receptance(points.freq * h)[:, d, d] for h in harmonics], axis=1) if harmonics
            else np.zeros((X.size, 0), dtype=complex))
    correction = np.zeros(X.size, dtype=complex)
    try:
        fit = fit_law(law, X, N, sigma, bootstrap=0, confidence=confidence, sigma_x=sigma_x)
        for _ in range(6 if harmonics else 0):      # the correction depends a little on the parameters
            correction = harmonic_correction(LAWS[law], fit.params, X, points.freq, H_dd, harmonics)
            if not np.all(np.isfinite(correction)):
                # the fixed point diverged: a law fitted to no nonlinear force (the wrong DOF, say),
                # whose harmonics grow without bound through H_dd — no fit, as below
                raise DataError(f"the harmonic correction of the {law} law at DOF {nl_dof} diverged")
            previous = fit.params
            fit = fit_law(law, X, N - correction, sigma, bootstrap=0, confidence=confidence, sigma_x=sigma_x)
            if np.all(np.abs(fit.params - previous) <= 1e-7 * np.maximum(np.abs(previous), 1e-300)):
                break
        if harmonics:
            # the numerical uncertainty of the correction: the same fit with half the harmonics
            coarse = harmonics[:max(1, len(harmonics) // 2)]
            rough = harmonic_correction(LAWS[law], fit.params, X, points.freq, H_dd[:, :len(coarse)], coarse)
            model_error = np.abs(fit_law(law, X, N - rough, sigma, bootstrap=0, sigma_x=sigma_x).params - fit.params)
        else:
            model_error = np.zeros(len(LAWS[law].params))
        fit = fit_law(law, X, N - correction, sigma, bootstrap=bootstrap, confidence=confidence, seed=seed,
                      model_error=model_error, sigma_x=sigma_x)
        points.correction = correction
    except DataError:
        if law not in ("gap", "deadzone"):
            raise
        fit = None
    if fit is not None:
        detected = np.abs(N) > DETECTION_SIGMAS * fit.point_std
        values = {name: float(v) for name, v in zip(LAWS[law].params, fit.params)}
    else:
        detected = np.zeros(X.size, dtype=bool)
        values = {name: math.nan for name in LAWS[law].params}
    identified = True
    lower = math.nan
    if law in ("gap", "deadzone"):
        gap = values["gap"]
        above = X > gap
        if fit is None or not np.any(detected) or np.count_nonzero(above) < len(LAWS[law].params):
            # nothing nonlinear at this DOF: the law of another DOF of the model may explain the
            # steps (the nonlinearity put on the wrong DOF, where "test at higher force levels"
            # would send the user back to the rig for nothing)
            hint = wrong_dof_hint(model, data, nl_dof, law, math.inf)
            if hint:
                raise DataError(f"{data.source}: no {law} law at DOF {nl_dof} explains the steps{hint}")
            mismatch = linear_mismatch(points, data)
            if mismatch:      # "never reach the gap" means N = 0: H_nl = H within the noise
                raise DataError(f"{mismatch}; fix the data (or --nl-dof, MODAL.h5) and identify again")
            identified = False
            lower = float(np.max(X))
            warnings.append(f"the data never reach the gap: no step shows a nonlinear force above the noise "
                            f"(largest amplitude X = {lower:.4g} m at DOF {nl_dof}); the gap is larger than that "
                            f"and k2{', eps' if law == 'gap' else ''} cannot be identified — test at higher force levels")
            values = {name: (lower if name == "gap" else math.nan) for name in values}
        elif np.max(X) < 1.5 * gap:
            warnings.append(f"the largest amplitude is only {np.max(X) / gap:.2f} × the identified gap: k2 and eps "
                            "rest on little data (see their intervals)")
        if identified and law == "gap" and values["eps"] < 0:
            warnings.append(f"the friction term is not dissipative (eps = {values['eps']:.4g} < 0: energy would "
                            "be fed into the structure); check the phase of the force and response channels")
    if identified and fit.rms_relative > 0.1:
        warnings.append(f"the {law} law fits the describing-function points poorly (rms residual "
                        f"{100 * fit.rms_relative:.1f} % of |N|); try another --law")
    spread_rel = points.spread / np.maximum(np.abs(N), 1e-300)
    bad = detected & (spread_rel > 0.1)
    if points.N.shape[1] > 1 and np.count_nonzero(bad) > 0.2 * max(np.count_nonzero(detected), 1):
        warnings.append(f"the FRFs disagree on N at {np.count_nonzero(bad)} of {np.count_nonzero(detected)} steps "
                        "(more than 10 %): the modal model may not describe the linear structure")
    check = predicted_check(points, LAWS[law], fit.params if identified else None, data)
    if identified and law in ("gap", "deadzone") and check["rms"] <= PREDICTION_TOLERANCE:
        # within the tolerance here, but ten times better at another DOF: the law fitted at this DOF
        # is the other DOF's nonlinearity seen through the structure, and would be handed on (nl.toml)
        # at the wrong DOF
        hint = wrong_dof_hint(model, data, nl_dof, law, check["rms"])
        if hint:
            raise DataError(f"{data.source}: the {law} law at DOF {nl_dof} reproduces the steps within "
                            f"{100 * check['rms']:.2g} % rms{hint}: the nonlinearity is at that DOF")
    if identified and law in ("gap", "deadzone") and check["rms"] > PREDICTION_TOLERANCE:
        hint = wrong_dof_hint(model, data, nl_dof, law, check["rms"])
        below = X < values["gap"]       # N = 0 there: the steps' linear part must be the model's
        mismatch = None if hint or np.count_nonzero(below) < 3 else linear_mismatch(points, data, below)
        if mismatch:
            raise DataError(f"{mismatch} (the steps below the fitted gap); fix the data (or MODAL.h5) and identify again")
        warnings.append(f"the identified {law} law at DOF {nl_dof} reproduces the measured steps only within "
                        f"{100 * check['rms']:.0f} % rms (max {100 * check['max']:.0f} %): not passed on (no "
                        f"[nonlinearity] table){hint}")
    return Identification(data, points, fit, identified, values, warnings, check, int(nl_dof), law, lower)


def predicted_check(points: DFPoints, law: Law, params, data) -> dict:
    """The identified model's H_nl(X_s, iω_s) of eq (13) against the measured steps.

    The model's first-harmonic N is the law's describing function plus the harmonics' share
    (``points.correction``, at the identified parameters).

    error (S, m) = |H_model − H_measured| / |H_measured|; ``max`` and ``rms`` over the steps.
    """
    measured = data.receptance
    if params is None:
        return {"H_model": np.full(measured.shape, np.nan + 0j), "error": np.full(measured.shape, np.nan),
                "max": math.nan, "rms": math.nan}
    Nm = law(points.amplitude, params)
    if points.correction is not None:
        Nm = Nm + points.correction
    idx = points.index
    # eq (13) with each step's own N at its own frequency: N as (1, S) against H (S, n, n)
    H_model = sherman_morrison_update(points.H_linear, Nm[None, :], idx["d"])[0][:, idx["k"], idx["j"]]
    error = np.abs(H_model - measured) / np.abs(measured)
    return {"H_model": H_model, "error": error, "max": float(np.max(error)),
            "rms": float(np.sqrt(np.mean(error**2)))}


#: the first line of every [nonlinearity] snippet identify writes (how an earlier one is recognised)
SNIPPET_HEAD = "# [nonlinearity] identified by recepfl identify (stepped-sine describing function, eq 13)"


def toml_snippet(result: Identification, comment: str = "") -> str:
    """``[nonlinearity]`` table of the identified gap law (docs/nonlinear.md); DataError otherwise."""
    if result.law not in ("gap", "deadzone"):
        raise DataError(f"the {result.law} law has no [nonlinearity] table: recepfl sweep models the gap law")
    if not result.identified:
        raise DataError("the nonlinearity was not identified: no [nonlinearity] table to write")
    if result.check["rms"] > PREDICTION_TOLERANCE:
        raise DataError(f"the identified law reproduces the measured steps only within {100 * result.check['rms']:.0f} % "
                        f"rms (more than {100 * PREDICTION_TOLERANCE:.0f} %): no [nonlinearity] table to write")
    v = result.values
    eps = v.get("eps", 0.0)
    if eps < 0:
        raise DataError(f"eps = {eps:.4g} < 0 is not dissipative: sweep refuses it; no [nonlinearity] table written")
    fit = result.fit
    lines = [SNIPPET_HEAD]
    if comment:
        lines.append(f"# {comment}")
    pct = int(round(100 * fit.confidence))
    for name, unit in zip(fit.law.params, fit.law.units):
        k = fit.law.params.index(name)
        lo, hi = fit.ci_bootstrap[k]
        jl, jh = fit.ci_jacobian[k]
        lines.append(f"# {name}: {pct} % interval bootstrap [{lo:.6g}, {hi:.6g}], Jacobian [{jl:.6g}, {jh:.6g}] {unit}")
    lines += ["[nonlinearity]", f"dof = {result.nl_dof}", f"gap = {v['gap']!r}", f"k2 = {v['k2']!r}",
              f"eps = {float(eps)!r}"]
    return "\n".join(lines) + "\n"


def to_datasets(result: Identification) -> tuple[dict, dict]:
    """The nl.h5 datasets and group attributes of an identification (docs/nonlinear.md, "nl.h5")."""
    data, points, fit = result.data, result.points, result.fit
    law = LAWS[result.law]
    P = len(law.params)
    nan2 = np.full((P, 2), np.nan)
    datasets = {
        "nl/freq": data.freq, "nl/force": data.force, "nl/response": data.response, "nl/dofs": data.dofs,
        "nl/sweep": data.sweep, "nl/amplitude": points.amplitude, "nl/N": points.N, "nl/sigma": points.sigma,
        "nl/N_step": points.N_step, "nl/sigma_step": points.sigma_step, "nl/spread": points.spread,
        "nl/amplitude_reconstructed": points.x_reconstructed,
        "nl/correction": points.correction if points.correction is not None else np.zeros(points.amplitude.size, complex),
        "nl/param_names": np.array(law.params), "nl/param_units": np.array(law.units),
        "nl/params": np.array([result.values[name] for name in law.params]),
        "nl/ci_jacobian": fit.ci_jacobian if fit is not None and result.identified else nan2,
        "nl/ci_bootstrap": fit.ci_bootstrap if fit is not None and result.identified else nan2,
        "nl/check/H_measured": data.receptance, "nl/check/H_model": result.check["H_model"],
        "nl/check/error": result.check["error"],
    }
    if fit is not None:
        datasets.update({"nl/stderr": fit.stderr, "nl/covariance": fit.covariance, "nl/residual": fit.residual,
                         "nl/model_error": fit.model_error if fit.model_error is not None else np.zeros(P)})
        if fit.bootstrap.size:
            datasets["nl/bootstrap"] = fit.bootstrap
    X = points.amplitude
    curve = np.geomspace(max(X.min(), 1e-3 * X.max()), X.max(), 400)
    datasets["nl/curve/amplitude"] = curve
    datasets["nl/curve/N"] = (law(curve, fit.params) if fit is not None and result.identified
                              else np.full(curve.size, np.nan + 0j))
    attrs = {"nl": {
        "law": result.law, "nl_dof": result.nl_dof, "force_dof": int(data.force_dof),
        "identified": bool(result.identified), "x_source": points.x_source,
        "gap": result.values.get("gap", math.nan), "k2": result.values.get("k2", math.nan),
        "eps": result.values.get("eps", 0.0 if result.law == "deadzone" else math.nan),
        "gap_lower_bound": result.gap_lower_bound,
        "confidence": fit.confidence if fit is not None else math.nan,
        "rms_relative_residual": fit.rms_relative if fit is not None else math.nan,
        "prediction_error_max": result.check["max"], "prediction_error_rms": result.check["rms"],
        "n_bootstrap": int(fit.bootstrap.shape[0]) if fit is not None else 0,
        "warnings": list(result.warnings),
        "friction_sign": "dissipative: N = N_K + i (2 eps k2 / pi)(1 - g/X)^2 (paper eqs 9, 12: -i)",
    }}
    for name in ("cubic", "friction"):
        if result.law == name:
            attrs["nl"].update({k: result.values[k] for k in law.params})
    return datasets, attrs
