"""The fitted band when the user gives none (``recepfl fit`` without ``--band``), and the line weights.

Fit weighting (issue 9). The fit works on receptance H but weighs every line by
q(ω) = ω^p / rms(ω^p) with p the power of the measured quantity Q = (iω)^p H (0 receptance,
1 mobility, 2 accelerance; frf.h5 attribute ``quantity_measured``). A least-squares error
Σ q² |H − H_fit|² is then the error of the measured quantity, Σ |Q − Q_fit|² up to one
constant, so each line counts for its (measurement) noise and not for the 1/ω² of the
conversion: on a hammer test in accelerance, converted receptance at 1 Hz is a hundred
times the resonance peak, made of noise divided by ω².

Automatic band. Lines below the first resonance carry little but the conversion's
amplification of noise and the rigid-body line; a hammer's force spectrum falls off at high
frequency, and with it the coherence. Without ``--band`` the band is

* from half the first resonance: the first peak of the RMS accelerance ω²H over the FRFs
  (whatever was measured: flat below the first flexible mode of a free-free structure) that stands at least 20 dB (a factor 10) above the median level of the lines an octave
  below it (at least 8 lines), on a spectrum smoothed over 3 lines — looked for, and the band begun, no lower than the
  first line where the coherence (median over the FRFs, smoothed) reaches 0.8: a hammer
  test's lowest lines are often noise, and noise has peaks too;
* to the first line where the force spectrum (frf.h5 ``/frf/force_spectrum``, H1 imports)
  has fallen 20 dB below its level at the lowest lines, or where the coherence (median over
  the FRFs, smoothed over 1 % of the lines) falls below 0.8 for good; else the last line.

The chosen band and its reasons are returned for the message the CLI prints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: power p of s in the measured quantity Q = s^p H
POWERS = {"receptance": 0, "mobility": 1, "accelerance": 2}

PEAK_DB = 20.0          #: a resonance stands this far above the lines below it
FORCE_DROP_DB = 20.0    #: the force spectrum may fall this far before the band ends
MIN_COHERENCE = 0.8     #: the band ends where the smoothed coherence stays below this
BELOW_LINES = 8         #: a resonance is compared with at least this many lines below it


def quantity_power(quantity: str) -> int:
    """p of a measured quantity; a mix (``accelerance+mobility``) takes the highest."""
    parts = [q for q in str(quantity).split("+") if q]
    if not parts or any(q not in POWERS for q in parts):
        from .errors import FitError

        raise FitError(f"unknown measured quantity {quantity!r}; expected one of {', '.join(POWERS)}")
    return max(POWERS[q] for q in parts)


def line_weight(freq, power: int) -> np.ndarray:
    """q(ω) = ω^p normalised to unit RMS on ``freq`` (Hz): the weight of each line (module docstring)."""
    omega = 2 * np.pi * np.asarray(freq, dtype=float)
    q = np.abs(omega) ** int(power)
    rms = np.sqrt(np.mean(q**2))
    return q / rms if rms > 0 else np.ones_like(q)


@dataclass
class AutoBand:
    """The automatic band and why: ``band`` (fmin, fmax) Hz, ``reasons`` (text for the user)."""

    band: tuple
    reasons: list


def _smooth(x, width: int) -> np.ndarray:
    width = max(int(width), 1)
    if width == 1:
        return np.asarray(x, dtype=float)
    kernel = np.ones(width) / width
    padded = np.pad(np.asarray(x, dtype=float), (width // 2, width - 1 - width // 2), mode="edge")
    return np.convolve(padded, kernel, mode="valid")


def resonances(freq, Q) -> np.ndarray:
    """Frequencies (Hz) of the peaks of the RMS |Q| (F, K) whose top line stands ``PEAK_DB`` above the
    median of the lines an octave below (:func:`_octave_below`): the resonances the data show plainly."""
    from scipy.signal import find_peaks

    freq = np.asarray(freq, dtype=float)
    raw = np.maximum(np.sqrt(np.mean(np.abs(Q) ** 2, axis=1)), np.finfo(float).tiny)
    db = 20 * np.log10(np.maximum(_smooth(raw, 3), np.finfo(float).tiny))
    # a resonance 20 dB above the median below it rises at least that much above its own valley:
    # prominence prunes the noise's thousands of local maxima before the medians are taken
    peaks, _ = find_peaks(db, prominence=PEAK_DB / 2)
    found = []
    for k in peaks[(peaks >= 3) & (peaks < freq.size - 1)]:  # a loop over the few prominent peaks
        # a resonance narrower than a line (ζ = 0.025 % at 51.5 Hz on 1 Hz lines: a half-power width
        # of 0.026 Hz) is one line high: the 3-line smoothing lowers its top by up to 10 dB, so the
        # top is read off the lines themselves; noise cannot stand 20 dB above its median (a Rayleigh
        # amplitude exceeds 10 × its median with probability e^{−69})
        at = k - 1 + int(np.argmax(raw[k - 1: k + 2]))
        if 20 * np.log10(raw[at]) - np.median(db[_octave_below(freq, k): k]) >= PEAK_DB:
            found.append(freq[at])
    return np.asarray(found, dtype=float)


def first_resonance(freq, Q) -> float | None:
    """Frequency (Hz) of the first of the :func:`resonances`, or None."""
    found = resonances(freq, Q)
    return float(found[0]) if found.size else None


def _octave_below(freq, k: int) -> int:
    """First index of the lines an octave below line k (at least ``BELOW_LINES`` of them, or all).

    The level a resonance must stand above is the median of these lines, not of every line below:
    a free-free structure's receptance (or mobility) falls as 1/ω² (1/ω) from its rigid-body modes,
    and the median over all lines, set by that rising wall at the lowest lines, hid the first
    flexible mode (the real free beam as receptance: the band began at 71 Hz, above its 51.5 Hz mode).
    """
    start = int(np.searchsorted(freq, 0.5 * freq[k]))
    return max(0, min(start, k - BELOW_LINES))


def automatic_band(freq, H, coherence=None, force_spectrum=None) -> AutoBand:
    """Band for the fit from the data (module docstring).

    Parameters
    ----------
    freq : (F,) Hz;  H : (F, n_out, n_in) receptance
    coherence : (F, n_out, n_in) or None
    force_spectrum : (F, n_in) force autospectrum of an H1 estimate, or None
    """
    freq = np.asarray(freq, dtype=float)
    H = np.asarray(H)
    reasons = []
    fmin, fmax = float(freq[0]), float(freq[-1])
    bottom, top = 0, freq.size - 1
    if force_spectrum is not None:
        spectrum = np.mean(np.asarray(force_spectrum, dtype=float).reshape(freq.size, -1), axis=1)
        smooth = _smooth(spectrum, max(freq.size // 100, 1))
        reference = np.median(smooth[: max(freq.size // 50, 3)])
        if reference > 0:
            below = np.flatnonzero(smooth < reference * 10 ** (-FORCE_DROP_DB / 10))
            if below.size:
                top = min(top, int(below[0]))
                reasons.append(f"the force spectrum falls {FORCE_DROP_DB:g} dB at {freq[top]:.4g} Hz")
    if coherence is not None:
        coh = _smooth(np.median(np.asarray(coherence, dtype=float).reshape(freq.size, -1), axis=1),
                      max(freq.size // 100, 1))
        good = np.flatnonzero(coh[: top + 1] >= MIN_COHERENCE)
        if good.size and good[-1] < top:
            top = int(good[-1])
            reasons.append(f"the coherence stays below {MIN_COHERENCE:g} above {freq[top]:.4g} Hz")
        if good.size and good[0] > 0:
            bottom = int(good[0])
            fmin = float(freq[bottom])
    fmax = float(freq[top])
    # the first resonance is looked for in the accelerance ω²H whatever was measured: flat below the
    # first flexible mode of a free-free structure (its receptance and mobility rise as 1/ω², 1/ω
    # towards 0 Hz from the rigid-body modes), rising for a grounded one
    accelerance = (2 * np.pi * freq)[:, None] ** 2 * H.reshape(freq.size, -1)
    first = first_resonance(freq[bottom: top + 1], accelerance[bottom: top + 1])
    if first is not None and 0.5 * first > fmin:
        fmin = float(freq[np.searchsorted(freq, 0.5 * first)])
        reasons.insert(0, f"from half the first resonance ({first:.4g} Hz)")
    elif bottom > 0:
        reasons.insert(0, f"from {fmin:.4g} Hz, where the coherence reaches {MIN_COHERENCE:g}")
    if not reasons:
        reasons.append("all lines")
    return AutoBand(band=(fmin, fmax), reasons=reasons)
