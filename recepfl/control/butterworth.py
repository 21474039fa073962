"""The digital Butterworth low-pass of the loop as second-order sections, and a section's state
space: the closed forms, so that the stages with a filtered loop do not import scipy.signal for
them (≈ 0.8–1 s of CPU at every start, scipy 1.17 parsing its docstrings; six processes of
``make report``). ``tests/test_butterworth.py`` holds both to ``scipy.signal.butter`` and
``scipy.signal.tf2ss``.
"""

from __future__ import annotations

import math

import numpy as np


def lowpass_sections(order: int, cutoff: float, rate: float) -> np.ndarray:
    """Butterworth low-pass of ``order`` at ``cutoff`` Hz for a sample rate ``rate`` Hz, by the
    bilinear transform with the cut-off prewarped, as second-order sections (rows
    b0 b1 b2 1 a1 a2, z⁻¹ polynomials).

    The analog poles ω_w e^{iπ(2m + N + 1)/(2N)}, m = 0 … N−1, with ω_w = 2 f_s tan(π f_c / f_s),
    map to z = (2 f_s + s)/(2 f_s − s); the N zeros lie at z = −1. Each conjugate pair is one
    section a = (1, −2 Re p, |p|²), and an odd order's real pole a = (1, −p, 0) (with a zero at
    z = 0 beside the N at −1, so that every section is of second order); each pole pair takes
    the two zeros nearest to it, from the pair nearest the unit circle on. The sections run from
    the pole farthest from the unit circle to the nearest, and the first carries the gain of the
    bilinear map, which makes H(1) = 1: the layout ``scipy.signal.butter(…, output="sos")`` gives.
    """
    N = int(order)
    fs2 = 2.0 * float(rate)
    warped = fs2 * math.tan(math.pi * float(cutoff) / float(rate))
    m = np.arange(N)
    analog = warped * np.exp(1j * np.pi * (2 * m + N + 1) / (2 * N))
    z = (fs2 + analog) / (fs2 - analog)
    upper = z[:N // 2]          # m < N/2: the poles above the real axis (angles in (π/2, π))
    # the zeros: N at z = −1, and for an odd order one at z = 0 that makes every section second
    # order. From the pair nearest the unit circle (the last section) back to the first, each
    # pole takes the two free zeros nearest to it; the real pole (odd order, m = (N − 1)/2, the
    # farthest) the two left
    free = [-1.0] * N + [0.0] * (N % 2)
    rows = []
    for p in upper[np.argsort(np.abs(1.0 - np.abs(upper)))]:
        z1 = min(free, key=lambda q: abs(p - q))
        free.remove(z1)
        z2 = min(free, key=lambda q: abs(p - q))
        free.remove(z2)
        rows.insert(0, [1.0, -(z1 + z2), z1 * z2, 1.0, -2.0 * p.real, abs(p) ** 2])
    if N % 2:
        z1, z2 = free
        rows.insert(0, [1.0, -(z1 + z2), z1 * z2, 1.0, -float(z[N // 2].real), 0.0])
    sos = np.array(rows, dtype=float)
    # the gain of the bilinear map, ω_w^N / Π(2 f_s − s_m) (real to rounding): H(1) = 1 without the
    # cancellation of 1 + a1 + a2 ≈ 0 in a section near z = 1 (a low cut-off against the rate)
    sos[0, :3] *= (warped ** N / np.prod(fs2 - analog)).real
    return sos


def section_state_space(section):
    """(A, B, C, D) of one section b(z⁻¹)/a(z⁻¹) (b0 b1 b2 1 a1 a2) in controller canonical form,
    two states: A = [[−a1, −a2], [1, 0]], B = [1, 0]ᵀ, C = [b1 − b0 a1, b2 − b0 a2], D = b0
    (the form of ``scipy.signal.tf2ss``)."""
    b0, b1, b2, a0, a1, a2 = (float(v) for v in section)
    b0, b1, b2, a1, a2 = b0 / a0, b1 / a0, b2 / a0, a1 / a0, a2 / a0
    A = np.array([[-a1, -a2], [1.0, 0.0]])
    B = np.array([[1.0], [0.0]])
    C = np.array([[b1 - b0 * a1, b2 - b0 * a2]])
    D = np.array([[b0]])
    return A, B, C, D
