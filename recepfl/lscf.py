"""Least-squares complex-frequency (LSCF) poles: common denominator in the z-domain, all orders at once.

Guillaume, Verboven, Vanlanduit, Van der Auweraer, Peeters (IMAC 21, 2003; the estimator under
PolyMAX). Each FRF is a ratio of polynomials in Ω(ω) = e^(−iωΔt), Δt = 1/(2 f_max),

    Q_k(ω) ≈ N_k(Ω) / D(Ω),      N_k = Σ_{j=0}^{n} β_kj Ω^j,   D = Σ_{j=0}^{n} α_j Ω^j   (real α, β)

with one denominator for all K FRFs. The linearised residual ε_k = W (N_k − Q_k D) gives normal
equations with Toeplitz blocks (for one weight W per line, shared by the FRFs)

    R[i, j] = Re Σ_f W² e^{iω_fΔt(i−j)},   S_k[i, j] = −Re Σ_f W² Q_k e^{iω_fΔt(i−j)},
    T_k[i, j] = Re Σ_f W² |Q_k|² e^{iω_fΔt(i−j)},

so only 2n+1 moments per FRF are summed over the lines (one matrix product). The numerators
are eliminated, M = Σ_k (T_k − S_kᵀ R⁻¹ S_k), and D solves M α = 0 with α_n = 1. With the
Cholesky factor R = L Lᵀ and Y_k = L⁻¹ S_k, the leading (n+1)-blocks of L and Y_k are those of
every lower order, so all orders come from one factorisation: M_n = T_n − Σ_{i ≤ n} Y_k[i]ᵀ Y_k[i]
restricted to the leading block, a cumulative sum over rows i. Roots Ω_r of D give the poles
λ = −ln(Ω_r)/Δt. The z-domain basis keeps high orders well conditioned on wide bands, where a
Laplace-domain polynomial basis loses the small modes; the numerators have the degree of the
denominator, so out-of-band modes are absorbed without residual terms.

The poles feed the stabilisation diagram (:mod:`recepfl.stabilisation`); their damping, biased
by the linearisation, is corrected by the refinement of :func:`recepfl.refine.refine_poles`.
"""

from __future__ import annotations

import numpy as np

from .rfp import OrderPoles, model_orders


def lscf_poles(freq, Q, orders, *, weight=None, scale_frfs: bool = True) -> OrderPoles:
    """LSCF poles of every order in ``orders`` (numbers of modes N, denominator degree 2N).

    Parameters
    ----------
    freq : (F,) Hz, the band lines
    Q : (F, K) complex FRFs in the measured quantity
    orders : iterable of int, numbers of modes N
    weight : (F,) real line weight W (default 1)
    scale_frfs : scale each FRF to unit RMS (off for FRFs already combined into their singular subspace,
        whose sizes are their weights)

    Returns
    -------
    OrderPoles, poles with Im > 0 and Re < 0 of each order sorted by frequency (rad/s).
    """
    freq = np.asarray(freq, dtype=float)
    Q = np.asarray(Q, dtype=complex)
    orders = model_orders(orders)
    F, K = Q.shape
    top = 2 * int(orders[-1])
    dt = 1.0 / (2.0 * freq[-1])
    Qn = Q / np.sqrt(np.mean(np.abs(Q) ** 2, axis=0))[None, :] if scale_frfs else Q
    w2 = np.ones(F) if weight is None else np.asarray(weight, dtype=float) ** 2
    lags = np.arange(-top, top + 1)
    E = np.exp(1j * np.outer(2 * np.pi * freq * dt, lags))           # (F, 2·top + 1)
    r = (w2 @ E).real                                                # (2top+1,)
    s = -(E.T @ (w2[:, None] * Qn)).real                             # (2top+1, K)
    t = (E.T @ (w2 * np.sum(np.abs(Qn) ** 2, axis=1))).real          # summed over FRFs
    i, j = np.indices((top + 1, top + 1))
    toeplitz = i - j + top
    R = r[toeplitz]
    S = np.moveaxis(s[toeplitz], 2, 0)                               # (K, top+1, top+1)
    T = t[toeplitz]
    try:
        L = np.linalg.cholesky(R)
    except np.linalg.LinAlgError:
        L = np.linalg.cholesky(R + 1e-12 * np.trace(R) / R.shape[0] * np.eye(R.shape[0]))
    from scipy.linalg import solve_triangular

    Y = solve_triangular(L, np.moveaxis(S, 0, 1).reshape(top + 1, -1), lower=True)   # (top+1, K·(top+1))
    Y = Y.reshape(top + 1, K, top + 1)
    # rows' outer products summed over FRFs, then cumulated over rows: C[i] = Σ_{rows ≤ i} Σ_k y yᵀ
    C = np.cumsum(np.matmul(np.transpose(Y, (0, 2, 1)), Y), axis=0)   # (top+1, top+1, top+1)
    poles = []
    for n_modes in orders:  # loop over model orders (a small solve and eigenproblem each)
        n = 2 * int(n_modes)
        M = T[: n + 1, : n + 1] - C[n, : n + 1, : n + 1]
        diag = np.sqrt(np.abs(np.diag(M)))
        diag[diag == 0] = 1.0
        scaled = M / np.outer(diag, diag)
        try:
            alpha = np.linalg.solve(scaled[:n, :n], -scaled[:n, n]) * diag[n] / diag[:n]
        except np.linalg.LinAlgError:
            alpha = np.linalg.lstsq(scaled[:n, :n], -scaled[:n, n], rcond=None)[0] * diag[n] / diag[:n]
        # roots of D(Ω) = Σ α_j Ω^j (α_n = 1): eigenvalues of the companion matrix
        companion = np.zeros((n, n))
        companion[0, :] = -alpha[::-1]
        companion[1:, :-1] = np.eye(n - 1)
        roots = np.linalg.eigvals(companion)
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = -np.log(roots.astype(complex)) / dt
        keep = np.isfinite(lam) & (lam.imag > 0) & (lam.real < 0)
        lam = lam[keep]
        poles.append(lam[np.argsort(lam.imag)])
    return OrderPoles(orders=orders, poles=poles)
