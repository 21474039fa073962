"""Frequency domain of the virtual hammer tests: the H1 estimate, the common-pole rational fit
and the identification of the assigned mode, the logarithmic decrement (section 6, Fig. 13).
"""

from __future__ import annotations

import math

import numpy as np

from .. import control
from ..errors import FitError
from ..modal import natural_frequency_damping
from ..ratfit import rational_fraction_fit
from ..spectra import h1_from_spectra


def h1_estimate(x, f, dt, fmax, force_spectrum=None):
    """H1 estimate of the receptances from the hits, vectorised over hits and lines
    (:func:`recepfl.spectra.h1_from_spectra` on the spectra of the sampled records).

    H1_j(ω) = Σ_h F_h* X_hj / Σ_h |F_h|²,  γ²_j = |Σ F* X_j|² / (Σ|F|² Σ|X_j|²).

    Parameters
    ----------
    x : (hits, T, n) m, responses
    f : (hits, T) N, the hammer force
    dt : s; fmax : Hz, highest kept line
    force_spectrum : optional (hits, T//2 + 1) complex, ``np.fft.rfft(f, axis=1)`` when already
        known (the hits are the same in every case of a matrix: :func:`_force_spectrum`)

    Returns
    -------
    freq : (F,) Hz, H : (F, n) complex m/N, coherence : (F, n)
    """
    T = x.shape[1]
    X = np.fft.rfft(x, axis=1)
    Fk = np.fft.rfft(f, axis=1) if force_spectrum is None else force_spectrum
    freq = np.fft.rfftfreq(T, dt)
    keep = freq <= fmax
    X, Fk, freq = X[:, keep], Fk[:, keep], freq[keep]
    H, coherence, _ = h1_from_spectra(Fk, X)
    # the force is held over each sample and x sampled at its start: a half-sample advance
    H = H * np.exp(1j * np.pi * freq * dt)[:, None]
    return freq, H, np.nan_to_num(coherence)


def fit_common_poles(freq, H, order: int, iterations: int = 20) -> np.ndarray:
    """Poles of a common-denominator rational fit of several FRFs (Sanathanan–Koerner,
    :func:`recepfl.ratfit.rational_fraction_fit`, every FRF scaled to unit rms first).

    H_r(s) ≈ b_r(s)/a(s), deg a = ``order`` (monic), deg b_r = order − 1, in the scaled
    variable s/ω_max; each iteration solves one real linear least-squares problem weighted by
    1/|a_prev|, the columns of every FRF scaled to unit rms.

    Parameters
    ----------
    freq : (F,) Hz; H : (F, r) complex; order : even number of poles

    Returns
    -------
    poles : (order,) complex, rad/s
    """
    freq = np.asarray(freq, dtype=float)
    H = np.asarray(H, dtype=complex).reshape(freq.size, -1)
    H = H / np.sqrt(np.mean(np.abs(H) ** 2, axis=0))
    fit = rational_fraction_fit(freq, H[:, :, None], None, iterations=iterations, order=order)
    return np.sort_complex(fit.all_roots)


def identify_assigned_mode(freq, H11, fn_assigned, zeta_assigned, n_internal: int, band, internal=(),
                           target=None, order: int | None = None) -> dict:
    """Identified f_n, ζ of the assigned mode from the closed-loop H11 (section 6, Fig. 13).

    Sampled, the cancellation of eq (22) is inexact and the ``n_internal`` internal modes leak
    into H11 (about 15.3 Hz on the reference rig): the fit allows for them, a rational fit of
    order 2(1 + n_internal) (:func:`fit_common_poles`) of H11 over ``band``; the assigned mode
    is the fitted pole nearest ``target`` in the s-plane — the sampled-data *prediction* of the
    assigned mode (rad/s; default the assigned μ): the pole nearest the assignment would bias
    the answer toward the target exactly when the loop misses it — after the poles nearest the
    known internal modes ``internal`` (rad/s; the zero dynamics of the controller's own
    receptance model) are set aside (:func:`recepfl.control.assigned_mode_of`). A plain one-mode fit over the
    same band is returned beside it (``fn_onemode``, ``zeta_onemode``): the bias that the
    leak causes.

    ``order`` (default 2(1 + n_internal)) raises the order of the leak-aware fit, e.g. to the
    number of predicted closed-loop poles in the band (:func:`fit_order`): a filter adds real
    poles that H11 shows.

    A real ``target`` (ζ ≥ 1 assigned: two real poles) has no mode in H11 to identify: NaN (the
    fit's nearest oscillating pole is another mode, the 15.3 Hz internal one on the reference rig).

    Returns
    -------
    dict with fn, zeta (Hz, –), fn_onemode, zeta_onemode, poles (complex rad/s, Im > 0)
    """
    freq = np.asarray(freq)
    sel = (freq >= band[0]) & (freq <= band[1])
    out = {"fn": np.nan, "zeta": np.nan, "fn_onemode": np.nan, "zeta_onemode": np.nan,
           "poles": np.zeros(0, complex)}
    order = max(int(order or 0), 2 * (1 + n_internal))
    if sel.sum() < 2 * order + 4:
        raise FitError(f"too few frequency lines in the band {band} Hz to identify the closed loop")
    data = np.asarray(H11)[sel, None]
    if not np.all(np.isfinite(data)):
        return out
    from ..control import assigned_poles

    if target is None:
        target = assigned_poles(fn_assigned, zeta_assigned)[0]
    if not abs(np.imag(target)) > 1e-9 * abs(target):
        return out      # an overdamped assignment (two real poles): no mode to identify, the nearest is another
    for key, fit_order_ in (("", order), ("_onemode", 2)):
        poles = fit_common_poles(freq[sel], data, fit_order_)
        poles = poles[(poles.imag > 0) & (poles.real < 0)]
        if poles.size == 0:
            continue
        best = control.assigned_mode_of(poles, [target], internal if key == "" else ())[0]
        fn, zeta = natural_frequency_damping(best)
        out["fn" + key], out["zeta" + key] = float(fn), float(zeta)
        if not key:
            out["poles"] = np.sort_complex(poles)
    return out


#: relative spread (max/min − 1) above which the three ζ estimates (and the two f_n) disagree
AGREEMENT = 0.02


def identification_agrees(result: dict, tolerance: float = AGREEMENT) -> bool:
    """Do the leak-aware fit, the one-mode fit and the logarithmic decrement agree?

    ζ: ``zeta_identified``, ``zeta_onemode`` and ``zeta_logdec`` (where it exists) within
    ``tolerance`` relative spread; f_n: ``fn_identified`` and ``fn_onemode`` likewise. False
    when the case was not identified.
    """
    def spread(values):
        v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
        return float(v.max() / v.min() - 1) if v.size and v.min() > 0 else np.inf

    if not (np.isfinite(result["zeta_identified"]) and np.isfinite(result["fn_identified"])):
        return False
    zetas = (result["zeta_identified"], result["zeta_onemode"], result["zeta_logdec"])
    fns = (result["fn_identified"], result["fn_onemode"])
    return bool(spread(zetas) <= tolerance and spread(fns) <= tolerance)


def fit_order(predicted_poles, fmax: float) -> int:
    """Number of predicted closed-loop poles (Im ≥ 0; a complex pole counts with its conjugate)
    below ``fmax`` Hz: the order of a rational fit of H11 that leaves none of them out."""
    p = np.asarray(predicted_poles, complex)
    p = p[np.abs(p) < 2 * np.pi * fmax]
    return int(np.sum(np.where(np.abs(p.imag) > 1e-6, 2, 1)))


def log_decrement_damping(x1, dt, start: int = 0, cycles: int = 8, floor: float = 0.05) -> float:
    """ζ from the logarithmic decrement of the free decay of z1.

    Successive positive peaks p_0, p_1, … after ``start`` (down to ``floor`` × p_0, at most
    ``cycles``); δ is the least-squares slope of −ln p_i over i and ζ = δ/√(4π² + δ²).
    NaN when fewer than two peaks stand out (heavily damped cases).
    """
    z = np.asarray(x1[start:], dtype=float)
    if z.size < 3:
        return np.nan
    interior = (z[1:-1] > z[:-2]) & (z[1:-1] >= z[2:]) & (z[1:-1] > 0)
    idx = np.flatnonzero(interior) + 1
    if idx.size < 2:
        return np.nan
    peaks = z[idx]
    first = int(np.argmax(peaks))
    peaks = peaks[first:]
    peaks = peaks[: np.argmax(peaks < floor * peaks[0]) or peaks.size][: cycles + 1]
    if peaks.size < 2:
        return np.nan
    i = np.arange(peaks.size)
    delta = -np.polyfit(i, np.log(peaks), 1)[0]
    return float(delta / math.sqrt(4 * math.pi**2 + delta**2))
