"""The common-denominator rational fraction fit (Sanathanan–Koerner): one implementation for the
zero-dynamics poles of the paper (:func:`recepfl.zerodyn.rfp_zero_dynamics_poles`, eq 26) and
the identification of the closed loop (:func:`recepfl.closedloop.fit_common_poles`).

(The global RFP of the modal fit, :func:`recepfl.rfp.global_rfp`, is the orthogonal-polynomial
form of the same idea over many model orders for the stabilisation diagram.)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import FitError


@dataclass
class RationalFit:
    """H(s) ≈ Nᵢⱼ(s) / D(s), one common monic denominator (poles) for every entry.

    Attributes
    ----------
    poles : (P,) complex, rad/s, Im > 0, sorted by frequency
    all_roots : (2P,) complex, all roots of D
    numerator : (p, q, nb + 1) real coefficients in s/ω₀ ascending
    denominator : (2P + 1,) real coefficients in s/ω₀ ascending (monic)
    omega0 : float, the frequency normalisation, rad/s
    error : float, normalised residual ‖H − N/D‖ / ‖H‖ over the fitted lines
    """

    poles: np.ndarray
    all_roots: np.ndarray
    numerator: np.ndarray
    denominator: np.ndarray
    omega0: float
    error: float = field(default=np.nan)

    def __call__(self, s):
        """The fitted H at Laplace points ``s`` (F,): (F, p, q)."""
        x = np.atleast_1d(np.asarray(s, complex)) / self.omega0
        den = np.polynomial.polynomial.polyval(x, self.denominator)
        powers = x[:, None] ** np.arange(self.numerator.shape[-1])
        return np.einsum("fk,pqk->fpq", powers, self.numerator) / den[:, None, None]


def rational_fraction_fit(freq, H, n_modes: int | None, numerator_order: int | None = None,
                          iterations: int = 30, tol: float = 1e-10, *, order: int | None = None) -> RationalFit:
    """Common-denominator rational fraction fit of FRFs (SISO or MIMO), Sanathanan–Koerner.

    Fits Hᵢⱼ(iω) ≈ Nᵢⱼ(iω)/D(iω) with D monic of degree 2·``n_modes`` and real coefficients
    (so that the poles come in conjugate pairs), by iterating the linearised least-squares
    problem Σ |Nᵢⱼ − Hᵢⱼ D|² / |D_prev|² (the Levy problem weighted by the previous
    denominator). s is normalised by the highest fitted frequency.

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
    omega0 = 2 * np.pi * np.abs(freq).max()
    x = 2j * np.pi * freq / omega0
    powers_b = x[:, None] ** np.arange(nb + 1)          # (F, nb+1)
    powers_a = x[:, None] ** np.arange(order)           # (F, order)
    h = H.reshape(F, p * q).T                           # (E, F)
    E = p * q
    weight = np.ones(F)
    den = previous = None

    def stack(a):                                       # complex (…, F, k) → real (…, 2F, k)
        return np.concatenate([a.real, a.imag], axis=-2)

    # The numerator of each entry is eliminated by projecting on the orthogonal complement of
    # the (common, weighted) numerator basis: only the 2P denominator unknowns stay coupled.
    for _ in range(iterations):
        Q, R = np.linalg.qr(stack(weight[:, None] * powers_b))            # (2F, nb+1)
        lhs = stack(-(weight * h)[:, :, None] * powers_a[None])         # (E, 2F, order)
        rhs = stack(((weight * x**order) * h)[:, :, None])[..., 0]       # (E, 2F)
        lhs_perp = lhs - Q @ np.einsum("fk,efj->ekj", Q, lhs)
        rhs_perp = rhs - np.einsum("fk,ek->ef", Q, np.einsum("fk,ef->ek", Q, rhs))
        d, *_ = np.linalg.lstsq(lhs_perp.reshape(-1, order), rhs_perp.reshape(-1), rcond=None)
        den = np.concatenate([d, [1.0]])
        numerator = np.linalg.solve(R, np.einsum("fk,ef->ke", Q, rhs - lhs @ d)).T   # (E, nb+1)
        weight = 1.0 / np.abs(np.polynomial.polynomial.polyval(x, den))
        weight /= weight.max()
        if previous is not None and np.linalg.norm(den - previous) <= tol * np.linalg.norm(den):
            break
        previous = den
    roots = np.polynomial.polynomial.polyroots(den) * omega0
    upper = roots[roots.imag > 0]
    upper = upper[np.argsort(np.abs(upper))]
    fit = RationalFit(upper, roots, numerator.reshape(p, q, nb + 1), den, omega0)
    fitted = fit(2j * np.pi * freq).reshape(F, E).T
    fit.error = float(np.linalg.norm(fitted - h) / np.linalg.norm(h))
    return fit
