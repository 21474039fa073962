"""Refinement of chosen poles: nonlinear least squares of eq (2) with the residues projected out.

Moved out of :mod:`recepfl.fit` (step 3 there); :func:`refine_poles` is re-exported by it.
"""

from __future__ import annotations

import numpy as np

from .lsfd import lsfd_design


def refine_poles(freq, H, poles, *, residuals: bool = False, max_shift: float = 0.05, tol: float = 1e-10,
                 max_iterations: int = 50, weight=None):
    """Nonlinear least-squares refinement of the poles of eq (2), residues projected out.

    Minimises Σ_k ‖H_k − A(λ) A(λ)⁺ H_k‖² (variable projection; FRFs scaled to unit RMS) over
    Re λ_j, Im λ_j, starting from the RFP poles, by Levenberg–Marquardt with Kaufman's
    Jacobian J = −(I − A A⁺) (∂A/∂λ) A⁺H, where eq (2) gives ∂/∂λ R/(s − λ) = R/(s − λ)².
    The damped Gauss–Newton step solves the 2P × 2P system (JᵀJ + μ diag JᵀJ) δ = −Jᵀr; it stops
    when a step changes the parameters (|λ_j|-scaled) by less than ``tol`` or the cost by less than
    ``tol`` relative, after at most ``max_iterations`` steps.
    A pole that moves by more than ``max_shift`` |λ| (a sign that the optimum is another mode or
    noise) keeps its RFP value. ``weight`` (F,) weighs the lines (the measured quantity's error).
    More FRFs than 2P + 4 are compressed first to their leading singular subspace (the signal of
    P modes and the residuals), which leaves the minimiser but for noise.

    Returns
    -------
    poles : (P,) complex;  rejected : (P,) bool, True where the refined value was rejected
    """
    poles = np.asarray(poles, dtype=complex)
    H = np.asarray(H, dtype=complex)
    q = np.ones(np.shape(H)[0]) if weight is None else np.asarray(weight, dtype=float)
    Hq = H * q[:, None]
    Hn = Hq / np.sqrt(np.mean(np.abs(Hq) ** 2, axis=0))[None, :]
    rank = 2 * np.size(poles) + 4
    if Hn.shape[1] > rank:
        # many FRFs: keep their signal subspace (each mode spans 2 real dimensions, residuals 2 more);
        # real combinations of FRFs are FRFs of the same poles, so the cost is unchanged but for noise
        _, _, vt = np.linalg.svd(np.vstack([Hn.real, Hn.imag]), full_matrices=False)
        Hn = Hn @ vt[:rank].T
    rhs = np.vstack([Hn.real, Hn.imag])   # (2F, K)
    rows = np.concatenate([q, q])[:, None]
    F, K = Hn.shape
    P = poles.size
    s = 2j * np.pi * np.asarray(freq, dtype=float)
    scale = np.abs(poles)

    def unpack(x):
        return (x[0::2] + 1j * x[1::2]) * scale

    def evaluate(x):
        """Projected residual r (2F, K), cost ‖r‖², and what the Jacobian needs."""
        A = lsfd_design(freq, unpack(x), residuals=residuals) * rows
        Q, Rq = _orthonormal(A)
        Qh = Q.T @ rhs
        r = rhs - Q @ Qh
        return r, float(np.sum(r**2)), (Q, Rq, Qh)

    def jacobian(x, factors):
        """Kaufman's J (2F·K, 2P), the lines × FRFs flattened as the residual."""
        Q, Rq, Qh = factors
        coef = np.linalg.solve(Rq, Qh)                       # A⁺ H: (2P [+2], K)
        R = coef[0:2 * P:2] + 1j * coef[1:2 * P:2]           # residues (P, K)
        lam = unpack(x)
        d2 = (1.0 / (s[:, None] - lam[None, :])) ** 2 * scale * q[:, None]        # (F, P)
        m2 = (1.0 / (s[:, None] - lam.conj()[None, :])) ** 2 * scale * q[:, None]
        direct, mirror = d2[:, None, :] * R.T[None], m2[:, None, :] * R.conj().T[None]  # (F, K, P)
        # ∂(model_k)/∂Re λ_j and ∂/∂Im λ_j, times the parameter scale |λ_j|
        d_re, d_im = direct + mirror, 1j * (direct - mirror)
        V = np.empty((2 * F, K, P, 2))
        V[:F, :, :, 0], V[F:, :, :, 0] = d_re.real, d_re.imag
        V[:F, :, :, 1], V[F:, :, :, 1] = d_im.real, d_im.imag
        V = V.reshape(2 * F, K * 2 * P)
        return -(V - Q @ (Q.T @ V)).reshape(2 * F * K, 2 * P)

    x = np.column_stack([poles.real / scale, poles.imag / scale]).ravel()
    r, cost, factors = evaluate(x)
    damping = 1e-3
    for _ in range(int(max_iterations)):  # Levenberg–Marquardt iterations (each vectorised over lines)
        J = jacobian(x, factors)
        normal = J.T @ J
        gradient = J.T @ r.ravel()
        diag = np.maximum(np.diag(normal), 1e-300)
        accepted = False
        while damping < 1e12:
            try:
                step = -np.linalg.solve(normal + damping * np.diag(diag), gradient)
            except np.linalg.LinAlgError:
                damping *= 10.0
                continue
            x_new = x + step
            r_new, cost_new, factors_new = evaluate(x_new)
            if np.isfinite(cost_new) and cost_new <= cost:
                accepted = True
                break
            damping *= 10.0
        if not accepted:
            break
        small_step = np.linalg.norm(step) <= tol * (np.linalg.norm(x) + tol)
        small_gain = cost - cost_new <= tol * cost
        x, r, cost, factors = x_new, r_new, cost_new, factors_new
        damping = max(damping / 10.0, 1e-12)
        if small_step or small_gain:
            break
    refined = unpack(x)
    rejected = (np.abs(refined - poles) > max_shift * scale) | (refined.imag <= 0) | (refined.real >= 0)
    return np.where(rejected, poles, refined), rejected


def _orthonormal(A):
    """A = Q R with orthonormal Q (2F, n): from the Cholesky factor of the column-scaled Gram matrix
    (a tall QR costs 10× more), by QR when that factor is ill conditioned (close or weak poles)."""
    from scipy.linalg import solve_triangular

    scale = np.linalg.norm(A, axis=0)
    scale[scale == 0] = 1.0
    As = A / scale
    try:
        L = np.linalg.cholesky(As.T @ As)
        d = np.diag(L)
        if d.min() > 1e-4 * d.max():
            Q = solve_triangular(L, As.T, lower=True).T
            return Q, L.T * scale[None, :]
    except np.linalg.LinAlgError:
        pass
    return np.linalg.qr(A)
