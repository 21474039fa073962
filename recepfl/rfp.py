"""Global rational-fraction-polynomial (RFP) fit of a set of FRFs: poles over model orders.

Richardson & Formenti (IMAC 1, 1982; global form IMAC 3, 1985). Every FRF of the matrix is
written as a ratio of polynomials in s = iω with **one common denominator**,

    H_k(s) ≈ N_k(s) / D(s),      D(s) = Σ_{i=0}^{2N} d_i φ_i(s)        (k = 1 … K FRFs)

whose 2N roots are the poles λ_j, λ_j* of eq (2). The linearised residual
e_k = N_k − H_k D is minimised in least squares over the band.

Conditioning (Forsythe orthogonal polynomials). With x = ω/ω_max the basis is
φ_i(s) = iⁱ p_i(x), where p_i are real polynomials orthonormal on the band lines, of the
parity of i (Forsythe's recurrence for the point set {±x_f}, i.e. the FRF extended to
negative frequencies by H(−iω) = H(iω)*). Stacking real and imaginary parts, the columns of
[Re Φ; Im Φ] are then orthonormal, and real coefficients d_i give a real-coefficient D(s)
(poles in conjugate pairs). Because the numerator basis is orthonormal, each FRF's numerator
is eliminated exactly (a_k = Φᵀ H_k Φ d), leaving one small real least-squares problem for
the common denominator; its roots are the eigenvalues of the comrade matrix of the
recurrence — no monomial coefficients are ever formed.
"""

from __future__ import annotations

from dataclasses import dataclass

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


def numerator_degree(n_modes: int, residuals: bool, power: int = 0) -> int:
    """Numerator degree for a 2N-pole denominator: 2N − 1 (strictly proper), + 2 with residuals, + p for
    the measured quantity s^p H (mobility p = 1, accelerance p = 2)."""
    return 2 * n_modes - 1 + (2 if residuals else 0) + int(power)


def check_supported(n_lines: int, n_frf: int, n_modes: int, residuals: bool, where: str = "",
                    power: int = 0) -> None:
    """Raise :class:`FitError` unless ``n_lines`` lines of ``n_frf`` FRFs over-determine the order.

    Unknowns: the 2N denominator coefficients plus (m + 1) numerator coefficients per FRF;
    equations: 2 real ones per line per FRF.
    """
    m = numerator_degree(n_modes, residuals, power)
    equations = 2 * n_lines * n_frf
    unknowns = 2 * n_modes + (m + 1) * n_frf
    if equations <= unknowns or max(m, 2 * n_modes) + 1 > 2 * n_lines:
        raise FitError(
            f"{where}{n_lines} frequency lines × {n_frf} FRF(s) give {equations} equations, but a "
            f"{n_modes}-mode RFP fit has {unknowns} unknowns: widen the band or lower the order"
        )


def _whitened(B, C, weighted_basis):
    """L⁻¹ C_k for B = Qwᵀ Qw = L Lᵀ (Cholesky; QR of Qw = ``weighted_basis()`` if B is numerically not
    positive definite).

    C : (n+1, K, m+1) → (n+1, K, m+1), so that Σ_k C_kᵀ B⁻¹ C_k = S Sᵀ with S the result flattened.
    """
    from scipy.linalg import solve_triangular

    try:
        lower = np.linalg.cholesky(B)
    except np.linalg.LinAlgError:
        lower = np.linalg.qr(weighted_basis(), mode="r").T
    shape = C.shape
    Y = solve_triangular(lower, C.reshape(-1, shape[-1]).T, lower=True)
    return Y.T.reshape(shape)


def model_orders(orders) -> np.ndarray:
    """Sorted distinct model orders (numbers of modes, each ≥ 1) as an int array."""
    orders = np.asarray(sorted(set(int(o) for o in orders)), dtype=int)
    if orders.size == 0 or orders[0] < 1:
        raise FitError("the model orders must be at least 1")
    return orders


@dataclass
class OrderPoles:
    """The poles of every model order of one global RFP run.

    Attributes
    ----------
    orders : (O,) int, number of modes (complex pole pairs) N of the denominator
    poles : list of (≤ N,) complex arrays, roots with Im > 0 sorted by frequency, rad/s
    """

    orders: np.ndarray
    poles: list


def global_rfp(freq, H, orders, *, residuals: bool = False, iterations: int = 2,
               start_weight: str = "data", power: int = 0) -> OrderPoles:
    """Global RFP (Richardson & Formenti) with a common denominator, for each model order.

    The linearised residual N_k − H_k D weighs each line by |D(iω)| ≈ 1/|H|, i.e. it fits a
    relative error and lets noise at the antiresonances and off-resonance lines steer the
    poles. ``iterations`` > 1 re-weights the lines by 1/|D_prev(iω)| (Sanathanan–Koerner), so
    that the minimised quantity tends to the output error Σ_k ‖N_k/D − H_k‖²: robust to
    additive (H1-type) noise.

    Parameters
    ----------
    freq : (F,) Hz, the lines of the band
    H : (F, K) complex, the K FRFs (receptance, m/N; any consistent unit)
    orders : iterable of int, numbers of modes N (denominator degree 2N)
    residuals : allow two extra numerator terms (out-of-band modes)
    iterations : linear solves per order (1: the starting weights only; ≥ 2: Sanathanan–Koerner
        re-weighting by 1/|D| of the previous solve of the same order)
    start_weight : "data" (default): the first solve of every order weighs the lines by the RMS
        |H(iω)| over the FRFs, ≈ 1/|D| up to the slowly varying numerators, one shared weight
        whose leading blocks serve all orders; "unit": the plain linearised RFP
    power : ``H`` is the measured quantity s^p H_receptance (0, 1, 2): the numerators are p degrees
        higher, so that the fit is made on what was measured (:mod:`recepfl.band`)

    Returns
    -------
    OrderPoles, roots with Im > 0 of each order (the caller keeps those in the band).
    """
    freq = np.asarray(freq, dtype=float)
    H = np.asarray(H, dtype=complex)
    orders = model_orders(orders)
    F, K = H.shape
    n_top = int(orders[-1])
    degree = max(2 * n_top, numerator_degree(n_top, residuals, power))
    basis = forsythe_basis(2 * np.pi * freq, degree)
    # each FRF scaled to unit RMS, so that every FRF weighs the same in the common denominator
    scale = np.sqrt(np.mean(np.abs(H) ** 2, axis=0))
    Hn = H / scale[None, :]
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
    data_same = np.column_stack([np.sum(np.abs(Hn) ** 2, axis=1), np.ones(F), Hn.real])  # (F, K + 2)
    data_diff = Hn.imag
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
        if np.all(weight == 1.0):  # Forsythe: B = I for unit weights
            return gram, C
        B = same_moments[:cols, :cols, 1] * even_mask[:cols, :cols]
        return gram, _whitened(B, C, lambda: np.concatenate([weight, weight])[:, None] * Q[:, :cols])

    def solve(gram, Y, n, m):
        """Denominator coefficients d (d_n = 1) of the reduced normal equations at one order."""
        S = Y[: n + 1, :, : m + 1].reshape(n + 1, -1)
        normal = gram[: n + 1, : n + 1] - S @ S.T
        # rows and columns equilibrated before the small solve
        diag = np.sqrt(np.abs(np.diag(normal)))
        diag[diag == 0] = 1.0
        scaled = normal / np.outer(diag, diag)
        coef = np.linalg.lstsq(scaled[:n, :n], -scaled[:n, n], rcond=None)[0] * diag[n] / diag[:n]
        return np.append(coef, 1.0)

    def reweighted(d, n):
        absD = np.abs(basis.phi[:, : n + 1] @ d)
        if not (np.all(absD > 0) and np.all(np.isfinite(absD))):
            return None
        weight = 1.0 / absD
        return weight / np.sqrt(np.mean(weight**2))

    L_rows = L_cols = L
    if start_weight == "data":
        # |H|_rms(ω) ≈ |N|/|D| ∝ 1/|D| up to the slowly varying numerators: a first guess of the
        # Sanathanan–Koerner weight, shared by all orders (leading blocks again)
        first_weight = np.sqrt(np.mean(np.abs(Hn) ** 2, axis=1))
        first_weight = first_weight / np.sqrt(np.mean(first_weight**2))
    elif start_weight == "unit":
        first_weight = np.ones(F)
    else:
        raise ValueError(f"start_weight must be 'data' or 'unit', not {start_weight!r}")
    start = blocks(first_weight, L_rows, L_cols)
    poles = []
    for n_modes in orders:  # loop over model orders and re-weightings, each step vectorised over lines
        n = 2 * int(n_modes)
        m = numerator_degree(int(n_modes), residuals, power)
        d = solve(*start, n, m)
        # each order starts unweighted: the weights of another order would carry its spurious poles
        for _ in range(int(iterations) - 1):
            weight = reweighted(d, n)
            if weight is None:
                break
            d = solve(*blocks(weight, n + 1, m + 1), n, m)
        roots = denominator_roots(basis, d)
        roots = roots[roots.imag > 0]
        poles.append(roots[np.argsort(roots.imag)])
    return OrderPoles(orders=orders, poles=poles)
