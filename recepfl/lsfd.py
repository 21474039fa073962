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
                    synthesise: bool = True, weight=None) -> Constants:
    """Least-squares residues (LSFD) of the K FRFs ``H`` (F, K) for the poles ``poles`` (P,).

    The design columns are scaled to unit norm, so that the conditioning does not depend on
    units; the constants are returned in the units of ``H`` (receptance: m/N·rad/s).
    ``fast`` solves the (2P × 2P) normal equations instead of an SVD least squares — for the
    stabilisation diagram, where residues are compared between orders at the 1 % level.
    ``synthesise=False`` leaves ``synthesised`` None (the diagram needs only the residues).
    ``weight`` (F,) weighs the lines (:func:`recepfl.band.line_weight`: the error of the measured quantity).
    """
    freq = np.asarray(freq, dtype=float)
    H = np.asarray(H, dtype=complex)
    A = lsfd_design(freq, poles, residuals=residuals)
    if A.shape[0] <= A.shape[1]:
        raise FitError(f"{freq.size} lines cannot determine {A.shape[1]} real modal constants per FRF")
    F = freq.size
    rows = np.ones(2 * F) if weight is None else np.concatenate([weight, weight])
    column_scale = np.linalg.norm(A * rows[:, None], axis=0)
    column_scale[column_scale == 0] = 1.0
    A_scaled = A * (rows[:, None] / column_scale)
    coef = None
    if fast:
        # Aᵀ[Re H; Im H] as two products: the stacked right-hand side (2F, K) is never formed
        q = rows[:F, None]
        try:
            coef = np.linalg.solve(A_scaled.T @ A_scaled,
                                   A_scaled[:F].T @ (q * H.real) + A_scaled[F:].T @ (q * H.imag))
        except np.linalg.LinAlgError:
            coef = None
    if coef is None:
        coef, *_ = np.linalg.lstsq(A_scaled, np.vstack([H.real, H.imag]) * rows[:, None], rcond=None)
    coef = coef / column_scale[:, None]
    P = np.asarray(poles).size
    residues = coef[0 : 2 * P : 2] + 1j * coef[1 : 2 * P : 2]
    lower = coef[2 * P] if residuals else None
    upper = coef[2 * P + 1] if residuals else None
    synthesised = None
    if synthesise:
        fitted = A @ coef
        synthesised = fitted[:F] + 1j * fitted[F:]
    return Constants(residues=residues, lower=lower, upper=upper, synthesised=synthesised)


def normalised_error(H, H_fit, axis=0, weight=None) -> np.ndarray:
    """‖q (H − H_fit)‖ / ‖q H‖ along ``axis`` (the frequency lines, axis 0 when ``weight`` q (F,) is given)."""
    if weight is not None:
        q = np.asarray(weight).reshape((-1,) + (1,) * (np.ndim(H) - 1))
        H, H_fit = q * H, q * H_fit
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
    kind : "column" (the inputs are among the outputs: one or several measured columns),
        "row" (the outputs are among the inputs: roving hammer, one or several accelerometers),
        "matrix" (square, outputs = inputs) or "transfer" (no driving point: poles and measured
        residues only, no full matrix)
    reference : index (from 0, into ``dofs``) of the first driving-point DOF q (−1 for "transfer")
    references : indices into the measured references (the in-axis of a column, the out-axis of a
        row) that are driving points, i.e. usable as reference for R_j = r rᵀ / r_q
    """

    dofs: np.ndarray
    kind: str
    reference: int
    references: tuple = ()

    @property
    def driving_point(self) -> bool:
        return self.kind != "transfer"


def measured_layout(out_dofs, in_dofs, where: str = "") -> Layout:
    """Classify the measured FRFs: columns (inputs ⊂ outputs), rows (outputs ⊂ inputs), the square
    matrix, or transfer FRFs without a usable driving point (poles-only fit)."""
    out_dofs = [int(d) for d in np.asarray(out_dofs).ravel()]
    in_dofs = [int(d) for d in np.asarray(in_dofs).ravel()]
    if len(set(out_dofs)) != len(out_dofs) or len(set(in_dofs)) != len(in_dofs):
        raise FitError(f"{where}repeated DOF numbers in out_dofs {out_dofs} or in_dofs {in_dofs}")
    if sorted(out_dofs) == sorted(in_dofs):
        return Layout(np.asarray(out_dofs), "matrix", 0, tuple(range(len(in_dofs))))
    if set(in_dofs) <= set(out_dofs):
        return Layout(np.asarray(out_dofs), "column", out_dofs.index(in_dofs[0]), tuple(range(len(in_dofs))))
    if set(out_dofs) <= set(in_dofs):
        return Layout(np.asarray(in_dofs), "row", in_dofs.index(out_dofs[0]), tuple(range(len(out_dofs))))
    return Layout(np.asarray(sorted(set(out_dofs) | set(in_dofs))), "transfer", -1, ())


def residue_matrices(residues, layout: Layout, ref_dofs=None) -> np.ndarray:
    """Full symmetric R_j (P, n, n) from the residues of the measured FRFs.

    Parameters
    ----------
    residues : (P, n_out, n_in) complex, residues of the measured FRFs
    layout : from :func:`measured_layout`
    ref_dofs : DOF numbers of the measured references (in_dofs of columns, out_dofs of rows)

    Columns or rows: R_j = r_j r_jᵀ / r_qj (rank one, reciprocity), r_j the measured vector of the
    reference q with the largest |r_qj| / ‖r_j‖ for that mode. Matrix: (R_j + R_jᵀ)/2.
    """
    residues = np.asarray(residues, dtype=complex)
    if layout.kind == "matrix":
        return 0.5 * (residues + np.swapaxes(residues, 1, 2))
    if layout.kind == "transfer":
        raise FitError("no driving point measured: the full residue matrices cannot be built")
    vectors = np.moveaxis(residues, 2, 1) if layout.kind == "column" else residues   # (P, refs, n)
    dofs = list(map(int, layout.dofs))
    if ref_dofs is None:
        ref_dofs = [dofs[layout.reference]] if vectors.shape[1] == 1 else None
        if ref_dofs is None:
            raise FitError("residue_matrices needs the reference DOFs of several measured rows/columns")
    q = np.asarray([dofs.index(int(d)) for d in ref_dofs])
    P = vectors.shape[0]
    driving = vectors[:, np.arange(q.size), q]                        # (P, refs)
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.abs(driving) / np.linalg.norm(vectors, axis=2)
    best = np.argmax(np.nan_to_num(share), axis=1)                     # (P,)
    r = vectors[np.arange(P), best]                                    # (P, n)
    d = driving[np.arange(P), best]
    if np.any(np.abs(d) == 0):
        raise FitError("a driving-point residue is zero: the mode is not excited or not seen at the reference DOF")
    return r[:, :, None] * r[:, None, :] / d[:, None, None]


def mode_shapes(R, reference: int) -> np.ndarray:
    """Mode shapes (P, n) from full R: ψ_j = R_j[:, q_j] / √R_j[q_j, q_j] (a_j = 1), q_j the DOF with the
    largest |R_j[q, q]| where the ``reference`` DOF is a node (|R_j[q, q]| below 10⁻⁶ of the largest)."""
    R = np.asarray(R, dtype=complex)
    diag = np.abs(np.diagonal(R, axis1=1, axis2=2))                  # (P, n)
    q = np.where(diag[:, reference] >= 1e-6 * diag.max(axis=1), reference, np.argmax(diag, axis=1))
    P = R.shape[0]
    return R[np.arange(P), :, q] / np.sqrt(R[np.arange(P), q, q])[:, None]


def full_matrix(H, layout: Layout, H_synth, out_dofs=None, in_dofs=None) -> np.ndarray:
    """The full receptance matrix (F, n, n): measured entries (and their reciprocal), the rest synthesised.

    Used for the inverse of the *measured* receptance of Figure 6 when only rows or columns were
    measured: entries not measured (nor reachable by reciprocity) are taken from eq (2).
    """
    full = np.array(H_synth, dtype=complex, copy=True)
    H = np.asarray(H, dtype=complex)
    if layout.kind == "matrix":
        return H.copy()
    dofs = list(map(int, layout.dofs))
    if out_dofs is None or in_dofs is None:
        q = layout.reference
        column = H[:, :, 0] if layout.kind == "column" else H[:, 0, :]
        full[:, :, q] = column
        full[:, q, :] = column
        return full
    rows = [dofs.index(int(d)) for d in out_dofs]
    cols = [dofs.index(int(d)) for d in in_dofs]
    full[:, np.ix_(rows, cols)[0], np.ix_(rows, cols)[1]] = H
    full[:, np.ix_(cols, rows)[0], np.ix_(cols, rows)[1]] = np.swapaxes(H, 1, 2)
    return full
