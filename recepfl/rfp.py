"""Global rational-fraction-polynomial (RFP) fit of a set of FRFs: poles over model orders.

Richardson & Formenti (IMAC 1, 1982; global form IMAC 3, 1985). Every FRF of the matrix is
written as a ratio of polynomials in s = iω with **one common denominator**,

    H_k(s) ≈ N_k(s) / D(s),      D(s) = Σ_{i=0}^{2N} d_i φ_i(s)        (k = 1 … K FRFs)

whose 2N roots are the poles λ_j, λ_j* of eq (2), for every model order N of the
stabilisation diagram. The fit itself is the one common-denominator rational fit of recepfl,
:func:`recepfl.ratfit.common_denominators` (Forsythe orthogonal polynomials, numerators
eliminated, Sanathanan–Koerner re-weighting); this module sets its degrees (numerator degree
for residuals and the measured quantity), weighs every FRF alike and keeps the poles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import FitError
from .ratfit import common_denominators, denominator_roots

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
    # each FRF scaled to unit RMS, so that every FRF weighs the same in the common denominator
    Hn = H / np.sqrt(np.mean(np.abs(H) ** 2, axis=0))[None, :]
    degrees = [(2 * int(n), numerator_degree(int(n), residuals, power)) for n in orders]
    basis, denominators = common_denominators(freq, Hn, degrees, iterations=iterations, start_weight=start_weight)
    poles = []
    for d in denominators:
        roots = denominator_roots(basis, d)
        roots = roots[roots.imag > 0]
        poles.append(roots[np.argsort(roots.imag)])
    return OrderPoles(orders=orders, poles=poles)
