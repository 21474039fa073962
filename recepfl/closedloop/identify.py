"""Frequency domain of the virtual hammer tests: the H1 estimate, the common-pole rational fit
and the identification of the assigned mode, the logarithmic decrement (section 6, Fig. 13).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.fft

from .. import control
from ..errors import FitError
from ..modal import natural_frequency_damping
from ..ratfit import common_denominators, denominator_roots
from ..spectra import h1_from_spectra


def h1_estimate(x, f, dt, fmax, force_spectrum=None, channels=None):
    """H1 estimate of the receptances from the hits, vectorised over hits and lines
    (:func:`recepfl.spectra.h1_from_spectra` on the spectra of the sampled records).

    H1_j(ω) = Σ_h F_h* X_hj / Σ_h |F_h|²,  γ²_j = |Σ F* X_j|² / (Σ|F|² Σ|X_j|²).

    Parameters
    ----------
    x : (hits, T, n) m, responses
    f : (hits, T) N, the hammer force
    dt : s; fmax : Hz, highest kept line
    force_spectrum : optional (hits, T//2 + 1) complex, ``scipy.fft.rfft(f, axis=1)`` when already
        known (the hits are the same in every case of a matrix: :func:`_force_spectrum`)
    channels : optional indices into the last axis of ``x``: only these responses (default all)

    Returns
    -------
    freq : (F,) Hz, H : (F, n) complex m/N, coherence : (F, n) (n: ``len(channels)``)
    """
    T = x.shape[1]
    channels = range(x.shape[2]) if channels is None else channels
    freq = np.fft.rfftfreq(T, dt)
    lines = int(np.count_nonzero(freq <= fmax))  # the lines up to fmax: a prefix of freq
    # scipy.fft's pocketfft: the same values bit for bit as numpy.fft's, in half the time at
    # T = 10⁵ (benchmarks/bench_simulate.py, the H1 part of the matrix). Channels evenly spaced
    # (DOFs 1 and 3 of the matrix) are one call on a strided view of x, not a copy: one
    # transform's scratch and one output instead of one per channel, 0.36 → 0.32 s CPU for the
    # H1 of the 39 cases (~15 % fewer page faults; interleaved, load 6), the same bits. Others one
    # channel at a time, each full spectrum dropped before the next is made: two alive at once
    # (4 MB each at T = 10⁵) cost fresh pages, ~1,400 page faults a channel, which made the H1 of
    # a case 2.4× slower (15.6 → 6.4 ms CPU)
    channels = list(channels)
    step = channels[1] - channels[0] if len(channels) > 1 else 1
    if step > 0 and channels == list(range(channels[0], channels[-1] + 1, step)):
        X = scipy.fft.rfft(x[:, :, channels[0]:channels[-1] + 1:step], axis=1)[:, :lines]
    else:
        X = np.empty((x.shape[0], lines, len(channels)), complex)
        for i, c in enumerate(channels):
            X[:, :, i] = scipy.fft.rfft(x[:, :, c], axis=1)[:, :lines]
    Fk = scipy.fft.rfft(f, axis=1) if force_spectrum is None else force_spectrum
    Fk, freq = Fk[:, :lines], freq[:lines]
    H, coherence, _ = h1_from_spectra(Fk, X)
    # the force is held over each sample and x sampled at its start: a half-sample advance
    H = H * np.exp(1j * np.pi * freq * dt)[:, None]
    return freq, H, np.nan_to_num(coherence)


def fit_common_poles(freq, H, order: int, iterations: int = 20) -> np.ndarray:
    """Poles of a common-denominator rational fit of several FRFs (Sanathanan–Koerner,
    :func:`recepfl.ratfit.common_denominators`, every FRF scaled to unit rms first).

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
    return _common_poles(freq, H, [order], iterations)[0]


def _common_poles(freq, H, orders, iterations: int = 20, until=None) -> list[np.ndarray]:
    """:func:`fit_common_poles` at each of ``orders`` on the same lines: one Forsythe basis and
    one set of starting moments (:func:`recepfl.ratfit.common_denominators`), the denominators
    only (no numerators: the poles are the answer), each order converged to 1e-10 (relative) in
    at most ``iterations`` solves, as :func:`recepfl.ratfit.rational_fraction_fit` does, or
    stopped earlier by ``until`` (that of :func:`~recepfl.ratfit.common_denominators`)."""
    freq = np.asarray(freq, dtype=float)
    H = np.asarray(H, dtype=complex).reshape(freq.size, -1)
    keep = np.isfinite(H).all(axis=1) & np.isfinite(freq)
    freq, H = freq[keep], H[keep]
    orders = [int(o) for o in orders]
    if min(orders) < 1 or freq.size < 2 * max(orders) + 1:
        raise FitError(f"a rational fraction fit of order {max(orders)} needs more than {2 * max(orders)} lines, "
                       f"got {freq.size}")
    H = H / np.sqrt(np.mean(np.abs(H) ** 2, axis=0))
    basis, dens = common_denominators(freq, H, [(o, o - 1) for o in orders], iterations=iterations,
                                      start_weight="unit", tol=1e-10, until=until)
    return [np.sort_complex(denominator_roots(basis, d)) for d in dens]


#: relative change of the assigned mode's f_n and ζ between two solves of the leak-aware fit at
#: which it stops re-weighting (:func:`identify_assigned_mode`)
SETTLED = 1e-6


def _assigned_mode(poles, target, internal):
    """(f_n Hz, ζ) of the pole of ``poles`` (Im > 0, Re < 0 kept) that realises ``target``
    (:func:`recepfl.control.assigned_mode_of`, ``internal`` set aside), or None when none is left."""
    poles = poles[(poles.imag > 0) & (poles.real < 0)]
    if poles.size == 0:
        return None
    fn, zeta = natural_frequency_damping(control.assigned_mode_of(poles, [target], internal)[0])
    return float(fn), float(zeta)


def _settled(target, internal, rtol: float = SETTLED):
    """The stop of the leak-aware fit's re-weighting (``until`` of
    :func:`recepfl.ratfit.common_denominators`, its first degree pair only): the assigned mode
    (:func:`_assigned_mode`) of two successive solves within ``rtol`` relative in f_n and in ζ."""
    last = {}

    def mode(basis, d):
        if last.get("d") is not d:
            last["d"], last["mode"] = d, _assigned_mode(np.sort_complex(denominator_roots(basis, d)), target, internal)
        return last["mode"]

    def until(k, basis, previous, d):
        if k != 0:
            return False
        before, now = mode(basis, previous), mode(basis, d)
        return (before is not None and now is not None and abs(now[0] - before[0]) <= rtol * now[0]
                and abs(now[1] - before[1]) <= rtol * abs(now[1]))

    return until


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

    The leak-aware fit's Sanathanan–Koerner re-weighting stops when the assigned mode has
    settled: its f_n and ζ change by at most :data:`SETTLED` (10⁻⁶) relative between two
    successive solves (:func:`_settled`), or at the 20-solve cap. Its coefficients never reach
    the 10⁻¹⁰ tolerance on simulated H11 (every case of the test matrix went to the cap, and its
    ζ moved by up to 10⁻⁴ when H1 changed by 10⁻¹⁵: those last digits carried no information).
    On the 39 cases of ``pipelines/test_matrix.toml`` it takes 9.2 solves on average instead of
    20 (five still reach the cap) and moves f_n by ≤ 9·10⁻⁷ and ζ by ≤ 4.9·10⁻⁵ (relative) from
    the capped values; on hits that keep the gaps open it lands on the closed-form pole of the
    sampled loop to 5·10⁻⁶ (``tests/test_closedloop.py``). The one-mode fit stops at its 10⁻¹⁰
    tolerance as before.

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
    both = _common_poles(freq[sel], data, [order, 2], until=_settled(target, internal))
    for key, poles in (("", both[0]), ("_onemode", both[1])):
        mode = _assigned_mode(poles, target, internal if key == "" else ())
        if mode is None:
            continue
        out["fn" + key], out["zeta" + key] = mode
        if not key:
            out["poles"] = np.sort_complex(poles[(poles.imag > 0) & (poles.real < 0)])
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
