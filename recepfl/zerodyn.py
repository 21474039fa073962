"""Normal form, zero dynamics and their stability over amplitude (eqs 14–20, 26).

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
import scipy.linalg

from .ratfit import RationalFit, rational_fraction_fit  # public here too (the fit of eq 26)
from .errors import DataError, FitError
from .nonlinear import GapDescribingFunction, check_amplitudes

__all__ = [
    "check_actuated",
    "normal_form_order",
    "normal_form",
    "zero_dynamics_receptance",
    "state_space",
    "residue_rank_defect",
    "RESIDUE_RANK_RTOL",
    "invariant_zeros",
    "real_within_roundoff",
    "exact_zero_dynamics_poles",
    "RationalFit",
    "rational_fraction_fit",
    "rfp_zero_dynamics_poles",
    "match_poles",
    "stability_verdict",
    "ZeroDynamics",
    "analyse_zero_dynamics",
]


def check_actuated(actuated_dofs, n: int, dofs=None) -> np.ndarray:
    """Indices (from 0) of the actuated DOFs given as DOF labels (``dofs``, default 1..n)."""
    from .dofs import index_of

    dofs = np.arange(1, n + 1) if dofs is None else np.asarray(dofs, dtype=int)
    numbers = [int(d) for d in np.atleast_1d(actuated_dofs)]
    if not numbers:
        raise DataError("need at least one actuated DOF")
    if len(set(numbers)) != len(numbers):
        raise DataError(f"actuated DOFs {numbers} repeat a DOF")
    index = index_of(numbers, dofs, "actuated DOF")
    if len(index) >= n:
        raise DataError(f"actuating all {n} DOFs leaves no zero dynamics")
    return index


def normal_form_order(n: int, actuated) -> np.ndarray:
    """The permutation of eqs (17)–(18) for collocated inputs: actuated DOFs first, then the rest."""
    actuated = list(actuated)
    return np.asarray(actuated + [i for i in range(n) if i not in actuated])


def normal_form(H, actuated):
    """H̃ = T H Tᵀ of eq (20) with T the permutation of :func:`normal_form_order`.

    Parameters
    ----------
    H : (…, n, n) complex receptance
    actuated : indices (from 0) of the actuated DOFs (m of them)

    Returns
    -------
    H_tilde : (…, n, n), the first m rows/columns the actuated DOFs (block 11)
    """
    order = normal_form_order(np.shape(H)[-1], actuated)
    return np.asarray(H)[..., order[:, None], order[None, :]]


def zero_dynamics_receptance(H, actuated):
    """The zero-dynamics receptance of eq (26): H̃22 − H̃21 H̃11⁻¹ H̃12, vectorised.

    Parameters
    ----------
    H : (…, n, n) complex receptance (e.g. (A, F, n, n) from the sweep)
    actuated : indices (from 0) of the m actuated DOFs

    Returns
    -------
    H_zd : (…, p, p) complex, p = n − m, ordered as the un-actuated DOFs ascending
    """
    m = len(actuated)
    Ht = normal_form(H, actuated)
    H11, H12 = Ht[..., :m, :m], Ht[..., :m, m:]
    H21, H22 = Ht[..., m:, :m], Ht[..., m:, m:]
    if m == 1:
        return H22 - H21 * (H12 / H11)
    return H22 - H21 @ np.linalg.solve(H11, H12)


# ------------------------------------------------------------------ exact: invariant zeros


#: singular values of a residue below this fraction of its largest are dropped (fit noise):
#: eq (2) has R_j = ψ_j ψ_jᵀ / a_j, rank one, and a fitted residue is rank one plus noise
#: (σ₂/σ₁ ≈ 1e-4 for the sample hammer test). Keeping the noise would make the realisation
#: non-minimal, and its decoupling zeros (at the modal poles) would pass for zero-dynamics poles.
RESIDUE_RANK_RTOL = 1e-2


def residue_rank_defect(model, rtol: float = RESIDUE_RANK_RTOL) -> float:
    """Largest dropped singular value of a residue relative to its largest one (0 for rank one)."""
    worst = 0.0
    for R in model.residues:
        S = np.linalg.svd(R, compute_uv=False)
        dropped = S[S <= rtol * S[0]]
        if dropped.size and S[0] > 0:
            worst = max(worst, float(dropped.max() / S[0]))
    return worst


def _rank_factor(R, rtol=RESIDUE_RANK_RTOL):
    """R ≈ c b with c (n, r), b (r, n) from the SVD, r the rank at ``rtol``."""
    U, S, Vh = np.linalg.svd(R)
    r = int(np.sum(S > rtol * max(S[0], np.finfo(float).tiny))) if S.size else 0
    root = np.sqrt(S[:r])
    return U[:, :r] * root, root[:, None] * Vh[:r]


def state_space(model, rank_rtol: float = RESIDUE_RANK_RTOL):
    """A complex state-space realisation (A, B, C, D) of the modal model of eq (2).

    Each residue R_j = c_j b_j (rank factor at ``rank_rtol``: one column for a rank-one
    R_j = ψψᵀ/a_j) gives the states ξ̇ = λ_j ξ + b_j f and its conjugate; the upper residual
    is D, the lower residual L/s² a double integrator. Input: the n forces; output: the n
    displacements.

    Returns
    -------
    A : (N, N) complex, B : (N, n), C : (n, N), D : (n, n)
    """
    blocks_a, blocks_b, blocks_c = [], [], []
    n = model.residues.shape[1]
    for lam, R in zip(model.poles, model.residues):
        for value, residue in ((lam, R), (np.conj(lam), np.conj(R))):
            c, b = _rank_factor(residue, rank_rtol)
            blocks_a.append(value * np.eye(c.shape[1]))
            blocks_b.append(b)
            blocks_c.append(c)
    if model.lower is not None and np.any(model.lower):
        c, b = _rank_factor(np.asarray(model.lower, complex), 1e-9)
        r = c.shape[1]
        blocks_a.append(np.block([[np.zeros((r, r)), np.eye(r)], [np.zeros((r, r)), np.zeros((r, r))]]))
        blocks_b.append(np.vstack([np.zeros((r, n)), b]))
        blocks_c.append(np.hstack([c, np.zeros((n, r))]))
    A = scipy.linalg.block_diag(*blocks_a).astype(complex)
    B = np.vstack(blocks_b).astype(complex)
    C = np.hstack(blocks_c).astype(complex)
    D = np.zeros((n, n), complex) if model.upper is None else np.asarray(model.upper, complex)
    return A, B, C, D


def invariant_zeros(realisation, actuated, nl_dof=None, stiffness=0.0, damping=0.0):
    """Invariant zeros of the actuated channels with N(s) = k + s c fed back at ``nl_dof``.

    With f = E_a u_a − (k + s c) e_d y_d (the describing function as a spring and damper at the
    nonlinear DOF, H_nl⁻¹ = H⁻¹ + N e eᵀ) the zeros are the finite generalised eigenvalues of
    the Rosenbrock pencil in (ξ, u_a, y_d):

        (A − s I) ξ + B E_a u_a − (k + s c) B e_d y_d = 0
        C_d ξ + D_d E_a u_a − ((k + s c) D_dd + 1) y_d = 0
        C_a ξ + D_a E_a u_a − (k + s c) D_ad y_d   = 0      (outputs y_a = 0)

    Returns
    -------
    zeros : (Z,) complex, rad/s, all finite zeros (both halves of the plane)
    """
    A, B, C, D = realisation
    N, n = A.shape[0], B.shape[1]
    actuated = np.asarray(actuated)
    m = actuated.size
    Ea = np.eye(n)[:, actuated]
    d = 0 if nl_dof is None else int(nl_dof)
    if nl_dof is None:
        stiffness = damping = 0.0
    ed = np.eye(n)[:, d]
    Bd, Dd = B @ ed, D @ ed
    size = N + m + 1
    M0 = np.zeros((size, size), complex)
    M1 = np.zeros((size, size), complex)
    M0[:N, :N] = A
    M0[:N, N:N + m] = B @ Ea
    M0[:N, -1] = -stiffness * Bd
    M0[N, :N] = C[d]
    M0[N, N:N + m] = D[d] @ Ea
    M0[N, -1] = -stiffness * Dd[d] - 1.0
    M0[N + 1:, :N] = C[actuated]
    M0[N + 1:, N:N + m] = D[actuated] @ Ea
    M0[N + 1:, -1] = -stiffness * Dd[actuated]
    M1[:N, :N] = -np.eye(N)
    M1[:N, -1] = -damping * Bd
    M1[N, -1] = -damping * Dd[d]
    M1[N + 1:, -1] = -damping * Dd[actuated]
    # balance the columns of u_a and y_d against the state columns (residues are ~1e-3)
    scale = np.ones(size)
    for j in range(N, size):
        column = np.abs(np.concatenate([M0[:, j], M1[:, j]])).max()
        scale[j] = 1.0 / column if column > 0 else 1.0
    M0, M1 = M0 * scale, M1 * scale
    alpha, beta = scipy.linalg.eig(M0, -M1, right=False, homogeneous_eigvals=True)
    finite = np.abs(beta) > 1e-9 * np.hypot(np.abs(alpha), np.abs(beta))
    zeros = alpha[finite] / beta[finite]
    bound = 1e3 * max(np.abs(np.diag(A)).max(), 1.0)
    zeros = zeros[np.abs(zeros) < bound]
    return real_within_roundoff(zeros, M0, -M1)


#: backward error of the QZ algorithm, in units of the machine epsilon times the pencil norm
#: (LAPACK's bound is a modest multiple of the size; 10 × size is a safe multiple of it)
QZ_BACKWARD_FACTOR = 10.0


def real_within_roundoff(zeros, P0, P1):
    """The zeros whose imaginary part is round-off, made exactly real (Im = 0).

    The pencil P0 − s P1 is that of a real system (H(s*) = H(s)*; the complex realisation of
    eq (2) holds every mode with its conjugate), so its zeros are real or come in conjugate
    pairs. QZ returns a real zero with an imaginary part of round-off size and either sign; with
    Im > 0 it would pass for a zero-dynamics pole (an artefact zero at +5·10⁴ rad/s of a fit
    whose residues do not sum to zero flips the verdict to unstable). A zero z is taken as real
    when both hold:

    * it is a candidate: nearer its own mirror than the mirror of any other zero (2 |Im z| less
      than the distance to every other zero's conjugate: a zero of a conjugate pair has its
      partner's mirror within round-off, a single real zero has none), or so near the axis that
      it may be a multiple real zero split by round-off (|Im z| ≤ u^(1/3) (|z| + ‖P0‖/‖P1‖), the
      split of a zero of multiplicity ≤ 3). This only spares the cost of the bound for the
      zeros plainly off the axis; the decision is the next test;
    * |Im z| is within its first-order error bound,
      u · QZ_BACKWARD_FACTOR · size · (‖P0‖₂ + |z| ‖P1‖₂) / |yᴴ P1 x|,
      with x, y the unit right and left null vectors of P0 − z P1 (the condition number of a
      simple generalised eigenvalue, Stewart & Sun, *Matrix Perturbation Theory*, VI.2; the
      bound grows without limit for a multiple zero, whose split by round-off is then real).

    Parameters
    ----------
    zeros : (Z,) complex, rad/s
    P0, P1 : (N, N) complex, the pencil (zeros are the finite s with det(P0 − s P1) = 0)

    Returns
    -------
    zeros : (Z,) complex, the same values with Im = 0 exactly where the zero is real
    """
    zeros = np.array(zeros, dtype=complex)
    if zeros.size == 0:
        return zeros
    mirrors = np.abs(zeros[:, None] - np.conj(zeros)[None, :])
    np.fill_diagonal(mirrors, np.inf)
    n0, n1 = np.linalg.norm(P0, 2), np.linalg.norm(P1, 2)
    near_axis = np.abs(zeros.imag) <= np.cbrt(np.finfo(float).eps) * (np.abs(zeros) + n0 / max(n1, np.finfo(float).tiny))
    candidates = (2.0 * np.abs(zeros.imag) < mirrors.min(axis=1)) | near_axis
    u = np.finfo(float).eps * QZ_BACKWARD_FACTOR * P0.shape[0]
    for i in np.flatnonzero(candidates & (zeros.imag != 0)):
        z = zeros[i]
        U, _, Vh = np.linalg.svd(P0 - z * P1)
        y, x = U[:, -1], Vh[-1].conj()
        gap = abs(y.conj() @ P1 @ x)
        error = u * (n0 + abs(z) * n1) / gap if gap > 0 else np.inf
        if abs(z.imag) <= error:
            zeros[i] = complex(z.real, 0.0)
    return zeros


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
    realisation = state_space(model)
    order = np.argsort(X, kind="stable")
    dof = None if nonlinearity is None else nonlinearity.dof

    def solve(x, omega):
        if nonlinearity is None:
            return invariant_zeros(realisation, actuated)
        k = float(nonlinearity.stiffness.describing_function(x))
        c = float(nonlinearity.friction.equivalent_damping(x, omega)) if omega else 0.0
        return invariant_zeros(realisation, actuated, dof, k, c)

    start = _upper_zeros(solve(X[order[0]], 0.0))     # none: (A, 0) (the real zeros: real_zeros_in_band)
    branches = start.copy()
    poles = np.full((X.size, start.size), np.nan + 0j)
    for a in order:
        for k, guess in enumerate(branches):
            if not np.isfinite(guess):
                continue
            lam = guess
            for _ in range(max_iter):
                zeros = solve(X[a], abs(lam.imag))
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
    realisation = state_space(model)
    out = np.full(X.size, -np.inf)
    for a, x in enumerate(X):
        if nonlinearity is None:
            zeros = invariant_zeros(realisation, actuated)
        else:
            k = float(nonlinearity.stiffness.describing_function(x))
            zeros = invariant_zeros(realisation, actuated, nonlinearity.dof, k, 0.0)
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
