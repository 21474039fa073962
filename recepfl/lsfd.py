"""Modal constants with chosen poles: least squares in the frequency domain (LSFD), eq (2).

With the poles λ_j fixed, every FRF of eq (2),

    H_k(iω) = Σ_j R_kj/(iω − λ_j) + R_kj*/(iω − λ_j*)  [ + L_k/(iω)² + U_k ],

is linear in the real and imaginary parts of its residues R_kj (and in the real lower and
upper residuals L_k, U_k). One real design matrix serves all FRFs: a single least-squares
solve with K right-hand sides, vectorised over the frequency lines.

A measured row or column is enough for the full symmetric residue matrices: with r_j the
residue column at reference DOF q (driving point r_qj measured), R_j = r_j r_jᵀ / r_qj
(eq 2 with R_j = ψ_j ψ_jᵀ / a_j, reciprocity), and the mode shapes normalised from the
driving point are ψ_j = r_j / √r_qj (a_j = 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import FitError


def lsfd_design(freq, poles, *, residuals: bool = False) -> np.ndarray:
    """The real design matrix of eq (2) with fixed poles.

    Parameters
    ----------
    freq : (F,) Hz
    poles : (P,) complex, rad/s, Im > 0
    residuals : add the columns of the lower (1/s²) and upper (constant) residuals

    Returns
    -------
    A : (2F, 2P [+ 2]) real; rows [Re; Im] of the lines, columns (Re R_j, Im R_j)… [, L, U]
    """
    s = 2j * np.pi * np.asarray(freq, dtype=float)[:, None]
    poles = np.asarray(poles, dtype=complex)[None, :]
    F, P = s.shape[0], poles.shape[1]
    direct = 1.0 / (s - poles)
    mirror = 1.0 / (s - poles.conj())
    # R = a + i b:  a (1/(s−λ) + 1/(s−λ*)) + b (i/(s−λ) − i/(s−λ*)), written straight into [Re; Im] rows
    both, odd = direct + mirror, direct - mirror          # i·odd = −Im odd + i Re odd
    A = np.empty((2 * F, 2 * P + (2 if residuals else 0)))
    A[:F, 0:2 * P:2], A[F:, 0:2 * P:2] = both.real, both.imag
    A[:F, 1:2 * P:2], A[F:, 1:2 * P:2] = -odd.imag, odd.real
    if residuals:
        omega2 = (2 * np.pi * np.asarray(freq, dtype=float)) ** 2
        with np.errstate(divide="ignore"):
            A[:F, 2 * P] = np.where(omega2 == 0, 0.0, -1.0 / np.where(omega2 == 0, 1.0, omega2))  # 1/s² = −1/ω²
        A[F:, 2 * P] = 0.0
        A[:F, 2 * P + 1], A[F:, 2 * P + 1] = 1.0, 0.0
    return A


@dataclass
class Constants:
    """Residues of the measured FRFs with fixed poles.

    Attributes
    ----------
    residues : (P, K) complex, residue of pole j in FRF k
    lower, upper : (K,) real or None, residual terms
    synthesised : (F, K) complex, eq (2) with these constants on the fitted lines (None if not asked)
    """

    residues: np.ndarray
    lower: np.ndarray | None
    upper: np.ndarray | None
    synthesised: np.ndarray


def modal_constants(freq, H, poles, *, residuals: bool = False, fast: bool = False,
                    synthesise: bool = True) -> Constants:
    """Least-squares residues (LSFD) of the K FRFs ``H`` (F, K) for the poles ``poles`` (P,).

    The design columns are scaled to unit norm, so that the conditioning does not depend on
    units; the constants are returned in the units of ``H`` (receptance: m/N·rad/s).
    ``fast`` solves the (2P × 2P) normal equations instead of an SVD least squares — for the
    stabilisation diagram, where residues are compared between orders at the 1 % level.
    ``synthesise=False`` leaves ``synthesised`` None (the diagram needs only the residues).
    """
    freq = np.asarray(freq, dtype=float)
    H = np.asarray(H, dtype=complex)
    A = lsfd_design(freq, poles, residuals=residuals)
    if A.shape[0] <= A.shape[1]:
        raise FitError(f"{freq.size} lines cannot determine {A.shape[1]} real modal constants per FRF")
    column_scale = np.linalg.norm(A, axis=0)
    column_scale[column_scale == 0] = 1.0
    rhs = np.vstack([H.real, H.imag])
    A_scaled = A / column_scale
    coef = None
    if fast:
        try:
            coef = np.linalg.solve(A_scaled.T @ A_scaled, A_scaled.T @ rhs)
        except np.linalg.LinAlgError:
            coef = None
    if coef is None:
        coef, *_ = np.linalg.lstsq(A_scaled, rhs, rcond=None)
    coef = coef / column_scale[:, None]
    P = np.asarray(poles).size
    residues = coef[0 : 2 * P : 2] + 1j * coef[1 : 2 * P : 2]
    lower = coef[2 * P] if residuals else None
    upper = coef[2 * P + 1] if residuals else None
    synthesised = None
    if synthesise:
        fitted = A @ coef
        F = freq.size
        synthesised = fitted[:F] + 1j * fitted[F:]
    return Constants(residues=residues, lower=lower, upper=upper, synthesised=synthesised)


def normalised_error(H, H_fit, axis=0) -> np.ndarray:
    """‖H − H_fit‖ / ‖H‖ along ``axis`` (the frequency lines)."""
    num = np.sqrt(np.sum(np.abs(H - H_fit) ** 2, axis=axis))
    den = np.sqrt(np.sum(np.abs(H) ** 2, axis=axis))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 0, num / den, np.inf)


@dataclass
class Layout:
    """Which part of the receptance matrix was measured, and how it expands to the full one.

    Attributes
    ----------
    dofs : (n,) int, DOF numbers (from 1) of the full matrix
    kind : "column", "row" or "matrix"
    reference : index (from 0, into ``dofs``) of the driving-point DOF q
    """

    dofs: np.ndarray
    kind: str
    reference: int


def measured_layout(out_dofs, in_dofs, where: str = "") -> Layout:
    """Classify the measured FRFs: a full column (all outputs, one input), a row, or the matrix.

    A column or row must contain its driving point; any other pattern is a :class:`FitError`.
    """
    out_dofs = [int(d) for d in np.asarray(out_dofs).ravel()]
    in_dofs = [int(d) for d in np.asarray(in_dofs).ravel()]
    if len(set(out_dofs)) != len(out_dofs) or len(set(in_dofs)) != len(in_dofs):
        raise FitError(f"{where}repeated DOF numbers in out_dofs {out_dofs} or in_dofs {in_dofs}")
    if sorted(out_dofs) == sorted(in_dofs):
        return Layout(np.asarray(out_dofs), "matrix", 0)
    if len(in_dofs) == 1 and in_dofs[0] in out_dofs:
        return Layout(np.asarray(out_dofs), "column", out_dofs.index(in_dofs[0]))
    if len(out_dofs) == 1 and out_dofs[0] in in_dofs:
        return Layout(np.asarray(in_dofs), "row", in_dofs.index(out_dofs[0]))
    raise FitError(
        f"{where}the FRFs (outputs DOF {out_dofs} × inputs DOF {in_dofs}) are neither a row nor a column "
        "with its driving point nor a square matrix: cannot build the symmetric residue matrices"
    )


def residue_matrices(residues, layout: Layout) -> np.ndarray:
    """Full symmetric R_j (P, n, n) from the residues of the measured FRFs.

    Parameters
    ----------
    residues : (P, n_out, n_in) complex, residues of the measured FRFs
    layout : from :func:`measured_layout`

    Column or row: R_j = r_j r_jᵀ / r_qj (rank one, reciprocity). Matrix: (R_j + R_jᵀ)/2.
    """
    residues = np.asarray(residues, dtype=complex)
    if layout.kind == "matrix":
        return 0.5 * (residues + np.swapaxes(residues, 1, 2))
    r = residues[:, :, 0] if layout.kind == "column" else residues[:, 0, :]
    driving = r[:, layout.reference]
    if np.any(np.abs(driving) == 0):
        raise FitError("a driving-point residue is zero: the mode is not excited or not seen at the reference DOF")
    return r[:, :, None] * r[:, None, :] / driving[:, None, None]


def mode_shapes(R, reference: int) -> np.ndarray:
    """Mode shapes (P, n) normalised from the driving point: ψ_j = R_j[:, q] / √R_j[q, q] (a_j = 1)."""
    R = np.asarray(R, dtype=complex)
    return R[:, :, reference] / np.sqrt(R[:, reference, reference])[:, None]


def full_matrix(H, layout: Layout, H_synth) -> np.ndarray:
    """The full receptance matrix (F, n, n): measured entries (and their reciprocal), the rest synthesised.

    Used for the inverse of the *measured* receptance of Figure 6 when only a row or column was
    measured: entries not measured (nor reachable by reciprocity) are taken from eq (2).
    """
    full = np.array(H_synth, dtype=complex, copy=True)
    H = np.asarray(H, dtype=complex)
    q = layout.reference
    if layout.kind == "matrix":
        return H.copy()
    column = H[:, :, 0] if layout.kind == "column" else H[:, 0, :]
    full[:, :, q] = column
    full[:, q, :] = column
    return full
