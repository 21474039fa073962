"""The common-denominator rational fraction fit (Sanathanan–Koerner): one implementation, for the
modal fit's global RFP over many model orders (:func:`recepfl.rfp.global_rfp`, the stabilisation
diagram), the zero-dynamics poles of the paper (:func:`recepfl.zerodyn.rfp_zero_dynamics_poles`,
eq 26) and the identification of the closed loop (:func:`recepfl.closedloop.fit_common_poles`).

Every FRF is written as a ratio of polynomials in s = iω with **one common denominator**,

    H_k(s) ≈ N_k(s) / D(s),      D(s) = Σ_{i=0}^{n} d_i φ_i(s)        (k = 1 … K FRFs)

and the linearised residual e_k = w (N_k − H_k D) is minimised in least squares over the lines,
first with the weights w of the start (unit, or ≈ 1/|D| from the data), then re-weighted by
w = 1/|D_prev(iω)| (Sanathanan–Koerner), so that the minimised quantity tends to the output
error Σ_k ‖N_k/D − H_k‖².

Conditioning (Forsythe orthogonal polynomials). With x = ω/ω_max the basis is
φ_i(s) = iⁱ p_i(x), where p_i are real polynomials orthonormal on the lines, of the parity of
i (Forsythe's recurrence for the point set {±x_f}, i.e. the FRF extended to negative
frequencies by H(−iω) = H(iω)*). Stacking real and imaginary parts, the columns of
[Re Φ; Im Φ] are then orthonormal, and real coefficients d_i give a real-coefficient D(s)
(poles in conjugate pairs). Each FRF's numerator is eliminated exactly, leaving one small real
least-squares problem for the common denominator (fixed d_n = 1: D monic up to a constant),
whose roots are the eigenvalues of the comrade matrix of the recurrence — no monomial
coefficients are ever formed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import FitError


@dataclass
class ForsytheBasis:
    """Orthogonal polynomials φ_i(s) = iⁱ p_i(ω/ω_max) on a set of frequency lines.

    Attributes
    ----------
    phi : (F, L) complex, φ_i at s = iω_f, i = 0 … L−1
    recurrence : (L, L−1) real, s/ω_max · φ_i = Σ_j recurrence[j, i] φ_j  (upper Hessenberg)
    omega_max : rad/s, the frequency scale
    """

    phi: np.ndarray
    recurrence: np.ndarray
    omega_max: float

    @property
    def stacked(self) -> np.ndarray:
        """(2F, L) real [Re φ; Im φ], orthonormal columns."""
        return np.vstack([self.phi.real, self.phi.imag])

    def evaluate(self, s) -> np.ndarray:
        """(S, L) complex φ_i at any Laplace points ``s`` (rad/s), from the recurrence:
        φ_{i+1} = (s/ω_max φ_i − Σ_{j≤i} recurrence[j, i] φ_j) / recurrence[i+1, i]."""
        x = np.atleast_1d(np.asarray(s, dtype=complex)) / self.omega_max
        L = self.phi.shape[1]
        out = np.empty((x.size, L), dtype=complex)
        out[:, 0] = self.phi[0, 0]
        for i in range(L - 1):  # loop over degrees, each step vectorised over the points
            out[:, i + 1] = (x * out[:, i] - out[:, : i + 1] @ self.recurrence[: i + 1, i]) / self.recurrence[i + 1, i]
        return out


def forsythe_basis(omega, degree: int) -> ForsytheBasis:
    """Forsythe orthogonal polynomials up to ``degree`` on the lines ``omega`` (rad/s).

    p_{i+1} is x p_i orthogonalised (twice, for round-off) against the earlier p_j of its
    parity and normalised so that Σ_f p_i(x_f)² = 1 (positive lines only; even/odd products
    vanish on the mirrored set, so this is the Forsythe orthonormality). The loop runs over
    polynomial degrees, each step vectorised over all lines.
    """
    omega = np.asarray(omega, dtype=float)
    omega_max = float(np.max(np.abs(omega)))
    x = omega / omega_max
    F = x.size
    L = degree + 1
    p = np.zeros((F, L))
    hx = np.zeros((L + 1, L))  # x p_i = Σ_j hx[j, i] p_j
    p[:, 0] = 1.0 / np.sqrt(F)
    for i in range(L - 1):
        v = x * p[:, i]
        same = np.arange((i + 1) % 2, i + 1, 2)  # earlier polynomials of the parity of i + 1
        for _ in range(2):
            c = p[:, same].T @ v
            v = v - p[:, same] @ c
            hx[same, i] += c
        beta = np.linalg.norm(v)
        if not np.isfinite(beta) or beta <= 1e-13 * np.sqrt(F):
            raise FitError(f"the band holds too few distinct lines ({F}) for a polynomial of degree {degree}")
        hx[i + 1, i] = beta
        p[:, i + 1] = v / beta
    powers = 1j ** np.arange(L)
    phi = p * powers[None, :]
    # s/ω_max φ_i = i x iⁱ p_i = Σ_j i^(i+1−j) hx[j, i] φ_j; the exponent is even wherever hx ≠ 0
    j, i = np.indices((L, L - 1))
    recurrence = np.real(1j ** ((i + 1 - j) % 4)) * hx[:L, : L - 1]
    return ForsytheBasis(phi=phi, recurrence=recurrence, omega_max=omega_max)


def denominator_roots(basis: ForsytheBasis, d) -> np.ndarray:
    """Roots in s (rad/s) of D(s) = Σ_i d_i φ_i(s), from the comrade matrix of the recurrence.

    With row vector p = [φ_0 … φ_{n−1}], s/ω_max p = p A at a root of D, where A is the leading
    n×n block of the recurrence with its last column corrected by φ_n = −Σ_{i<n} d_i φ_i / d_n.
    """
    d = np.asarray(d, dtype=float)
    n = d.size - 1
    A = basis.recurrence[:n, :n].copy()
    A[:, n - 1] -= basis.recurrence[n, n - 1] * d[:n] / d[n]
    return np.linalg.eigvals(A) * basis.omega_max


def _whitened(B, C, weighted_basis):
    """L⁻¹ C_k for B = Qwᵀ Qw = L Lᵀ (Cholesky; QR of Qw = ``weighted_basis()`` if B is numerically not
    positive definite).

    C : (n+1, K, m+1) → (n+1, K, m+1), so that Σ_k C_kᵀ B⁻¹ C_k = S Sᵀ with S the result flattened.
    The triangular solve is the LAPACK call of ``scipy.linalg.solve_triangular`` (trtrs, on the
    factor in Fortran order, as it makes it), without its wrapper: the same numbers bit for bit at a
    third of the cost on these few-row systems (the re-weighting loop calls it once a solve).
    """
    from scipy.linalg import lapack

    try:
        lower = np.linalg.cholesky(B)
    except np.linalg.LinAlgError:
        lower = np.linalg.qr(weighted_basis(), mode="r").T
    shape = C.shape
    rhs = C.reshape(-1, shape[-1]).T
    if not (np.isfinite(rhs).all() and np.isfinite(lower).all()):
        raise ValueError("array must not contain infs or NaNs")
    if lower.flags.f_contiguous:
        Y, info = lapack.dtrtrs(lower, rhs, lower=1)
    else:   # C order: the transposed (upper) system, as solve_triangular solves it
        Y, info = lapack.dtrtrs(lower.T, rhs, lower=0, trans=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular matrix: resolution failed at diagonal {info - 1}")
    return Y.T.reshape(shape)


def _norm(x) -> float:
    """‖x‖₂ of a real vector, as ``np.linalg.norm`` computes it (√(x·x)) without its wrapper."""
    return math.sqrt(x.dot(x))


def common_denominators(freq, H, degrees, *, iterations: int = 2, start_weight: str = "data",
                        tol: float = 0.0, until=None) -> tuple[ForsytheBasis, list[np.ndarray]]:
    """The common denominator D of the FRFs ``H`` for each (denominator, numerator) degree pair.

    Parameters
    ----------
    freq : (F,) Hz, the lines
    H : (F, K) complex, the K FRFs (each weighs as given: scale them first to weigh alike)
    degrees : sequence of (n, m), denominator degree n ≥ 1 and numerator degree m ≥ 0
    iterations : linear solves per pair (1: the starting weights only; ≥ 2: Sanathanan–Koerner
        re-weighting by 1/|D| of the previous solve of the same pair)
    start_weight : "data": the first solve weighs the lines by the RMS |H(iω)| over the FRFs,
        ≈ 1/|D| up to the slowly varying numerators, one shared weight whose leading blocks
        serve all pairs; "unit": the plain linearised fit (Levy)
    tol : stop re-weighting a pair once its coefficients change by less than ``tol`` (relative)
    until : optional ``until(k, basis, previous, d) -> bool`` of the pair's index ``k`` in
        ``degrees`` and the coefficients of two successive solves: True stops re-weighting that
        pair (a criterion on what the caller wants of the fit, e.g. one pole settled, beside ``tol``)

    Returns
    -------
    basis : the :class:`ForsytheBasis` of the lines, up to the highest degree
    d : list of (n + 1,) real coefficients of D in that basis (d_n = 1), one per pair
    """
    freq = np.asarray(freq, dtype=float)
    H = np.asarray(H, dtype=complex)
    F = H.shape[0]
    degrees = [(int(n), int(m)) for n, m in degrees]
    basis = forsythe_basis(2 * np.pi * freq, max(max(n, m) for n, m in degrees))
    # φ_i = iⁱ p_i with real p_i, so every inner product of stacked (real, imaginary) vectors is a
    # real moment Σ_f w_f² X(f) p_i(f) p_j(f) times Re or Im of i^(j−i): with a = (j − i) mod 4,
    #   ⟨w H_k φ_i, w φ_j⟩ = +Σ w² Re H_k p_i p_j (a = 0), +Σ w² Im H_k p_i p_j (1), − … (2, 3),
    #   ⟨w φ_i, w φ_j⟩ and Σ_k ⟨w H_k φ_i, w H_k φ_j⟩: Σ w² (1 or Σ_k |H_k|²) p_i p_j for even a, 0 for odd.
    # So the Gram sum over FRFs collapses to one moment, and all moments of one weight are one
    # product of the pair basis p_i p_j (i ≤ j, formed once) with the weighted data columns.
    p = (basis.phi * (1j ** -np.arange(basis.phi.shape[1]))[None, :]).real  # exact: a product with ±1, ±i
    L = p.shape[1]
    a = (np.arange(L)[None, :] - np.arange(L)[:, None]) % 4
    sign_cross = np.array([1.0, 1.0, -1.0, -1.0])[a]   # ⟨H_k φ_i, φ_j⟩: sign of the Re/Im moment
    even_mask = np.array([1.0, 0.0, -1.0, 0.0])[a]     # Re i^(j−i)
    i_pair, j_pair = np.triu_indices(L)
    by_degree = np.lexsort((i_pair, j_pair))   # sorted by max(i, j) = j: each order's pairs are a prefix
    i_pair, j_pair = i_pair[by_degree], j_pair[by_degree]
    same = (j_pair - i_pair) % 2 == 0
    i_same, j_same, i_diff, j_diff = i_pair[same], j_pair[same], i_pair[~same], j_pair[~same]
    p_rows = np.ascontiguousarray(p.T)         # (L, F): the pair products gather whole rows
    pairs_same = p_rows[i_same] * p_rows[j_same]   # (pairs, F) real
    pairs_diff = p_rows[i_diff] * p_rows[j_diff]
    data_same = np.column_stack([np.sum(np.abs(H) ** 2, axis=1), np.ones(F), H.real])  # (F, K + 2)
    data_diff = H.imag
    Q = basis.stacked

    def moment_matrix(size, i, j, values):
        """Symmetric (size, size, columns) array from its upper-triangle pairs (zero elsewhere)."""
        full = np.zeros((size, size, values.shape[1]))
        full[i, j] = values
        full[j, i] = values
        return full

    def blocks(weight, rows, cols):
        """Σ_k G_kᵀG_k and the whitened C_k = L⁻¹ Qᵀ G_k for the weights: leading blocks serve every order.

        G_k = stacked(w H_k φ_i) and Q = stacked(w φ_j) are never formed (moments above). The
        Cholesky factor of a leading block of B = Qwᵀ Qw is the leading block of B's factor,
        and L⁻¹ is lower triangular, so prefixes of the whitened C give every lower order's term.
        """
        size = max(rows, cols)
        n_same, n_diff = np.searchsorted(j_same, size), np.searchsorted(j_diff, size)
        weight2 = (weight**2)[:, None]
        same_moments = moment_matrix(size, i_same[:n_same], j_same[:n_same],
                                     pairs_same[:n_same] @ (weight2 * data_same))
        diff_moments = moment_matrix(size, i_diff[:n_diff], j_diff[:n_diff],
                                     pairs_diff[:n_diff] @ (weight2 * data_diff))
        gram = same_moments[:rows, :rows, 0] * even_mask[:rows, :rows]
        # same-parity moments vanish at odd (j − i) and the others at even: their sum holds both
        C = np.transpose((same_moments[:rows, :cols, 2:] + diff_moments[:rows, :cols]), (0, 2, 1))
        C = C * sign_cross[:rows, None, :cols]
        if (weight == 1.0).all():  # Forsythe: B = I for unit weights
            return gram, C
        B = same_moments[:cols, :cols, 1] * even_mask[:cols, :cols]
        return gram, _whitened(B, C, lambda: np.concatenate([weight, weight])[:, None] * Q[:, :cols])

    def solve(gram, Y, n, m):
        """Denominator coefficients d (d_n = 1) of the reduced normal equations at one order."""
        S = Y[: n + 1, :, : m + 1].reshape(n + 1, -1)
        normal = gram[: n + 1, : n + 1] - S @ S.T
        # rows and columns equilibrated before the small solve
        diag = np.sqrt(np.abs(normal.diagonal()))
        diag[diag == 0] = 1.0
        scaled = normal / (diag[:, None] * diag[None, :])
        coef = np.linalg.lstsq(scaled[:n, :n], -scaled[:n, n], rcond=None)[0] * diag[n] / diag[:n]
        return np.concatenate([coef, [1.0]])

    def reweighted(d, n):
        absD = np.abs(basis.phi[:, : n + 1] @ d)
        if not ((absD > 0).all() and np.isfinite(absD).all()):
            return None
        weight = 1.0 / absD
        return weight / math.sqrt(np.add.reduce(weight * weight) / weight.size)   # unit rms

    if start_weight == "data":
        # |H|_rms(ω) ≈ |N|/|D| ∝ 1/|D| up to the slowly varying numerators: a first guess of the
        # Sanathanan–Koerner weight, shared by all orders (leading blocks again)
        first_weight = np.sqrt(np.mean(np.abs(H) ** 2, axis=1))
        first_weight = first_weight / np.sqrt(np.mean(first_weight**2))
    elif start_weight == "unit":
        first_weight = np.ones(F)
    else:
        raise ValueError(f"start_weight must be 'data' or 'unit', not {start_weight!r}")
    start = blocks(first_weight, L, L)
    out = []
    for k, (n, m) in enumerate(degrees):  # loop over degree pairs and re-weightings, each vectorised over lines
        d = solve(*start, n, m)
        # each pair starts from the shared weights: those of another order would carry its spurious poles
        for _ in range(int(iterations) - 1):
            weight = reweighted(d, n)
            if weight is None:
                break
            previous, d = d, solve(*blocks(weight, n + 1, m + 1), n, m)
            if tol and _norm(d - previous) <= tol * _norm(d):
                break
            if until is not None and until(k, basis, previous, d):
                break
        out.append(d)
    return basis, out


@dataclass
class RationalFit:
    """H(s) ≈ Nᵢⱼ(s) / D(s), one common denominator (poles) for every entry.

    Attributes
    ----------
    poles : (P,) complex, rad/s, Im > 0, sorted by frequency
    all_roots : (n,) complex, all roots of D
    numerator : (p, q, m + 1) real coefficients of Nᵢⱼ in the basis φ of ``basis``
    denominator : (n + 1,) real coefficients of D in that basis (d_n = 1)
    basis : the :class:`ForsytheBasis` of the fitted lines (ω_max: ``basis.omega_max``)
    error : float, normalised residual ‖H − N/D‖ / ‖H‖ over the fitted lines
    """

    poles: np.ndarray
    all_roots: np.ndarray
    numerator: np.ndarray
    denominator: np.ndarray
    basis: ForsytheBasis
    error: float = field(default=np.nan)

    def __call__(self, s):
        """The fitted H at Laplace points ``s`` (F,): (F, p, q)."""
        phi = self.basis.evaluate(s)
        den = phi[:, : self.denominator.size] @ self.denominator
        num = np.einsum("fk,pqk->fpq", phi[:, : self.numerator.shape[-1]], self.numerator)
        return num / den[:, None, None]


def rational_fraction_fit(freq, H, n_modes: int | None, numerator_order: int | None = None,
                          iterations: int = 30, tol: float = 1e-10, *, order: int | None = None) -> RationalFit:
    """Common-denominator rational fraction fit of FRFs (SISO or MIMO), Sanathanan–Koerner.

    Fits Hᵢⱼ(iω) ≈ Nᵢⱼ(iω)/D(iω) with D of degree 2·``n_modes`` and real coefficients (so that
    the poles come in conjugate pairs), by :func:`common_denominators` from unit weights (the
    Levy problem, then weighted by the previous denominator) until it converges; the numerators
    are then the least-squares ones for that D, weighted by 1/|D|.

    Parameters
    ----------
    freq : (F,) Hz
    H : (F,) or (F, p, q) complex FRFs
    n_modes : number of pole pairs
    numerator_order : default (denominator degree) − 1
    iterations, tol : at most this many iterations, until the denominator changes by less than
        ``tol`` (relative)
    order : denominator degree, when it is not 2·``n_modes`` (odd: a real pole among the pairs)

    Returns
    -------
    RationalFit
    """
    freq = np.asarray(freq, dtype=float)
    H = np.asarray(H, dtype=complex)
    if H.ndim == 1:
        H = H[:, None, None]
    keep = np.isfinite(H).all(axis=(1, 2)) & np.isfinite(freq)
    freq, H = freq[keep], H[keep]
    order = 2 * int(n_modes) if order is None else int(order)
    nb = order - 1 if numerator_order is None else int(numerator_order)
    F, p, q = H.shape
    if order < 1 or F < order + nb + 2:
        raise FitError(f"a rational fraction fit of order {order} needs more than {order + nb + 1} lines, got {F}")
    h = H.reshape(F, p * q)
    from .limits import one_blas_thread

    with one_blas_thread():   # small products: threads only wait on each other
        basis, (den,) = common_denominators(freq, h, [(order, nb)], iterations=iterations, start_weight="unit",
                                            tol=tol)
    D = basis.phi[:, : order + 1] @ den
    weight = 1.0 / np.abs(D)
    A = weight[:, None] * basis.phi[:, : nb + 1]
    rhs = (weight * D)[:, None] * h
    numerator = np.linalg.lstsq(np.vstack([A.real, A.imag]), np.vstack([rhs.real, rhs.imag]), rcond=None)[0].T
    roots = denominator_roots(basis, den)
    upper = roots[roots.imag > 0]
    upper = upper[np.argsort(np.abs(upper))]
    fitted = (basis.phi[:, : nb + 1] @ numerator.T) / D[:, None]
    error = float(np.linalg.norm(fitted - h) / np.linalg.norm(h))
    return RationalFit(upper, roots, numerator.reshape(p, q, nb + 1), den, basis, error)
