"""Closed-loop virtual hammer tests of the gap rig (paper section 6, DESIGN.md points 8–9).

The non-smooth rig is advanced exactly between events by :mod:`recepfl.simulation`
(``plant_step``); this module closes the loop around it at the controller rate, compiled with
numba (a numpy call per step costs ~10 µs, a compiled step well under a µs):

    sample x_k ─▶ pre (differentiation, filter) ─▶ law [Kx Kv] (+ f_nl cancellation)
               ─▶ post (command filter, delay) ─▶ saturator ─▶ actuator (ideal | PD + shaker)
               ─▶ mean force over the sample, held constant ─▶ plant_step over dt

The linear blocks are those of :func:`recepfl.control.loop_blocks`, so that the prediction of
:func:`recepfl.control.predict` and the simulation describe the same loop. ``continuous`` folds
u = Gx q + Gv q̇ into the plant instead (no sampling), t, x, u still stored at the controller
rate.

A virtual test (:func:`run_case`) is five hits at DOF 1 of different strengths (half-sine
pulses from the rig file's [hammer] table, strong enough to close the gaps), 10 s records, an
H1 estimate of the closed-loop receptances H11 and H13 (:func:`h1_estimate`), a fit of H11 that
allows for the internal modes that leak into it (:func:`identify_assigned_mode`) and a
logarithmic decrement of z1 (:func:`log_decrement_damping`). Divergence (a state beyond
:data:`DIVERGENCE_BOUND` or a response that grows) is detected in the kernel: the run stops,
the case is flagged, no NaN trace is stored.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numba
import numpy as np

from . import control
from .errors import ConfigError, FitError
from .modal import natural_frequency_damping
from .simulation import build_plant, plant_step, region_of

#: |q| beyond this (m) means the loop diverged (the rig's gaps are tens of µm, a hit moves it ≲ 1 mm)
DIVERGENCE_BOUND = 0.05


# ---------------------------------------------------------------------------------------------
# configuration: [hammer], [sensors]
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HammerConfig:
    """Virtual impact hammer ([hammer] table).

    dof : hit DOF, from 0 (files and TOML: from 1)
    peak_forces : (hits,) N, peak of each half-sine hit (the five averages)
    duration : s, pulse duration
    record : s, record length from the moment of impact
    fmax : Hz, highest stored frequency line of the H1 estimates
    band : (fmin, fmax) Hz, band of the identification fit of H11
    """

    dof: int = 0
    peak_forces: tuple = (10.0, 12.5, 15.0, 17.5, 20.0)
    duration: float = 2.0e-3
    record: float = 10.0
    fmax: float = 50.0
    band: tuple = (2.0, 40.0)


@dataclass(frozen=True)
class SensorConfig:
    """Displacement sensors ([sensors] table): white noise of ``noise_rms`` m on every DOF."""

    noise_rms: float = 0.0
    seed: int = 0


def hammer_from_table(table: dict, n: int, where: str = "[hammer]") -> HammerConfig:
    """:class:`HammerConfig` from the rig file's [hammer] table (defaults close the gaps)."""
    known = {"dof", "peak_forces", "duration", "record", "fmax", "band"}
    unknown = set(table) - known
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
    try:
        dof = int(table.get("dof", 1))
        peaks = tuple(float(p) for p in table.get("peak_forces", HammerConfig.peak_forces))
        duration = float(table.get("duration", HammerConfig.duration))
        record = float(table.get("record", HammerConfig.record))
        fmax = float(table.get("fmax", HammerConfig.fmax))
        band = tuple(float(b) for b in table.get("band", HammerConfig.band))
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: dof, peak_forces, duration, record, fmax, band must be numbers") from None
    if not 1 <= dof <= n:
        raise ConfigError(f"{where}: dof = {dof} is outside the rig's DOFs 1..{n}")
    if not peaks or any(p <= 0 for p in peaks):
        raise ConfigError(f"{where}: peak_forces must be a non-empty list of positive forces (N)")
    if duration <= 0 or record <= duration or fmax <= 0:
        raise ConfigError(f"{where}: need duration > 0, record > duration and fmax > 0")
    if len(band) != 2 or not 0 <= band[0] < band[1] <= fmax:
        raise ConfigError(f"{where}: band must be [fmin, fmax] inside 0..fmax")
    return HammerConfig(dof - 1, peaks, duration, record, fmax, band)


def sensors_from_table(table: dict, where: str = "[sensors]") -> SensorConfig:
    """:class:`SensorConfig` from the rig file's [sensors] table."""
    unknown = set(table) - {"noise_rms", "seed"}
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
    try:
        cfg = SensorConfig(float(table.get("noise_rms", 0.0)), int(table.get("seed", 0)))
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: noise_rms and seed must be numbers") from None
    if cfg.noise_rms < 0:
        raise ConfigError(f"{where}: noise_rms must be ≥ 0")
    return cfg


def half_sine_force(peak: float, duration: float, dt: float, samples: int) -> np.ndarray:
    """A half-sine hit as held samples: the exact mean of F sin(πt/τ) over each sample.

    Returns
    -------
    f : (samples,) N; its sum times dt is the pulse impulse 2Fτ/π exactly.
    """
    t0 = np.arange(samples) * dt
    a = np.minimum(t0, duration)
    b = np.minimum(t0 + dt, duration)
    return peak * duration / (math.pi * dt) * (np.cos(math.pi * a / duration) - np.cos(math.pi * b / duration))


# ---------------------------------------------------------------------------------------------
# compiled kernels
# ---------------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _ss_step(A, B, C, D, state, inp, out, scratch):
    """out = C state + D inp; state ← A state + B inp (scratch: len(state)).

    Called, not inlined: inlined into the kernel (numba ``inline="always"``) the loop with a
    filter or shaker took 160–280 ns a step instead of 120–220 ns (the same results).
    """
    for i in range(out.shape[0]):
        acc = 0.0
        for j in range(state.shape[0]):
            acc += C[i, j] * state[j]
        for j in range(inp.shape[0]):
            acc += D[i, j] * inp[j]
        out[i] = acc
    for i in range(state.shape[0]):
        acc = 0.0
        for j in range(state.shape[0]):
            acc += A[i, j] * state[j]
        for j in range(inp.shape[0]):
            acc += B[i, j] * inp[j]
        scratch[i] = acc
    for i in range(state.shape[0]):
        state[i] = scratch[i]

@numba.njit(cache=True)
def _gain(D, inp, out):
    """out = D inp."""
    for i in range(out.shape[0]):
        acc = 0.0
        for j in range(inp.shape[0]):
            acc += D[i, j] * inp[j]
        out[i] = acc


@numba.njit(cache=True, inline="always")
def _gap_force(x, v, gap_left, gap_right, k2, eps):
    """f_K + f_C of eqs (7)–(8)."""
    if x >= gap_right:
        fk = k2 * (x - gap_right)
    elif x <= -gap_left:
        fk = k2 * (x + gap_left)
    else:
        return 0.0
    sv = 1.0 if v > 0 else (-1.0 if v < 0 else 0.0)
    return fk + eps * abs(fk) * sv

@numba.njit(cache=True)
def _sampled_kernel(plant, region, f_ext, hammer_dof, actuated, Ap, Bp, Cp, Dp, law, Aq, Bq, Cq, Dq,
            As, Bs, Cs, Ds, cancel_row, nl, force_limit, noise, dt, bound, x_out, u_out):
    """One hit of the sampled loop; returns (steps done, saturated, max |demand|)."""
    n = x_out.shape[1]
    na = actuated.shape[0]
    y = np.zeros(2 * n)
    meas = np.zeros(n)
    sig = np.zeros(2 * n)
    w = np.zeros(na)
    ucmd = np.zeros(na)
    usat = np.zeros(na)
    fact = np.zeros(na)
    force = np.zeros(n)
    p = np.zeros(Ap.shape[0])
    q = np.zeros(Aq.shape[0])
    a = np.zeros(As.shape[0])
    sp = np.zeros(Ap.shape[0])
    sq = np.zeros(Aq.shape[0])
    sa = np.zeros(As.shape[0])
    noisy = noise.shape[0] == x_out.shape[0]
    post_dynamic = Aq.shape[0] > 0
    act_dynamic = As.shape[0] > 0
    saturated = False
    demand = 0.0
    steps = x_out.shape[0]
    for k in range(steps):
        for i in range(n):
            x_out[k, i] = y[i]
            meas[i] = y[i]
        if noisy:
            for i in range(n):
                meas[i] += noise[k, i]
        _ss_step(Ap, Bp, Cp, Dp, p, meas, sig, sp)
        for r in range(na):
            acc = 0.0
            for j in range(2 * n):
                acc += law[r, j] * sig[j]
            w[r] = acc
        if cancel_row >= 0:
            d = int(nl[0])
            w[cancel_row] += _gap_force(sig[d], sig[n + d], nl[1], nl[2], nl[3], nl[4])
        if post_dynamic:
            _ss_step(Aq, Bq, Cq, Dq, q, w, ucmd, sq)
        else:  # a static block (no filter, no delay): a plain gain, much cheaper
            _gain(Dq, w, ucmd)
        for r in range(na):
            demand = max(demand, abs(ucmd[r]))
            usat[r] = ucmd[r]
            if force_limit > 0 and abs(ucmd[r]) > force_limit:
                saturated = True
                usat[r] = force_limit if ucmd[r] > 0 else -force_limit
        if act_dynamic:
            _ss_step(As, Bs, Cs, Ds, a, usat, fact, sa)
        else:
            _gain(Ds, usat, fact)
        u_out[k] = fact[0]
        # only the hammer and actuated entries of the force are ever non-zero
        force[hammer_dof] = f_ext[k]
        for r in range(na):
            if actuated[r] == hammer_dof:
                force[hammer_dof] += fact[r]
            else:
                force[actuated[r]] = fact[r]
        region = plant_step(plant, y, region, force, dt)
        for i in range(n):
            if not (abs(y[i]) < bound):  # also catches NaN
                return k + 1, saturated, demand
    return steps, saturated, demand

def _is_differentiation(blocks, n: int) -> bool:
    """True when the pre block of :func:`recepfl.control.loop_blocks` is the plain backward
    difference (no sensor or velocity filter): state x_{k−1}, Ap = 0, Bp = I, the top rows
    [0 | I] and the bottom rows diagonal, so that :func:`_static_kernel` computes it exactly."""
    Ap, Bp, Cp, Dp = blocks[:4]
    eye = np.eye(n)
    if Ap.shape != (n, n) or Bp.shape != (n, n) or Cp.shape != (2 * n, n) or Dp.shape != (2 * n, n):
        return False
    return bool(np.all(Ap == 0) and np.array_equal(Bp, eye) and np.all(Cp[:n] == 0)
                and np.array_equal(Dp[:n], eye)
                and np.array_equal(Cp[n:], np.diag(np.diag(Cp[n:])))
                and np.array_equal(Dp[n:], np.diag(np.diag(Dp[n:]))))


@numba.njit(cache=True)
def _static_kernel(plant, region, f_ext, hammer_dof, actuated, Cp, Dp, law, Dq, Ds, cancel_row, nl,
                   force_limit, noise, dt, bound, x_out, u_out):
    """:func:`_sampled_kernel` for a loop without filter, delay or actuator dynamics.

    The pre block is the plain backward difference (:func:`_is_differentiation`): x̂ = x_k,
    v̂ = Cp x_{k−1} + Dp x_k on the diagonals; post and actuator are the gains Dq, Ds. The
    same products and sums as the generic kernel minus its exact zeros (bit-identical
    results), written out flat, without helper calls and loops over the block shapes: about
    140 ns a step against 180 ns for the generic kernel on the same loop (and 260 ns when its
    helpers were inlined), the plant step alone being about 110 ns (RESULTS.md, simulate).
    """
    n = x_out.shape[1]
    na = actuated.shape[0]
    y = np.zeros(2 * n)
    prev = np.zeros(n)
    sig = np.zeros(2 * n)
    w = np.zeros(na)
    usat = np.zeros(na)
    fact = np.zeros(na)
    force = np.zeros(n)
    noisy = noise.shape[0] == x_out.shape[0]
    saturated = False
    demand = 0.0
    steps = x_out.shape[0]
    for k in range(steps):
        for i in range(n):
            xi = y[i]
            x_out[k, i] = xi
            if noisy:
                xi += noise[k, i]
            sig[i] = Dp[i, i] * xi
            sig[n + i] = Cp[n + i, i] * prev[i] + Dp[n + i, i] * xi
            prev[i] = xi
        for r in range(na):
            acc = 0.0
            for j in range(2 * n):
                acc += law[r, j] * sig[j]
            w[r] = acc
        if cancel_row >= 0:
            d = int(nl[0])
            w[cancel_row] += _gap_force(sig[d], sig[n + d], nl[1], nl[2], nl[3], nl[4])
        for r in range(na):
            uc = 0.0
            for j in range(na):
                uc += Dq[r, j] * w[j]
            demand = max(demand, abs(uc))
            if force_limit > 0 and abs(uc) > force_limit:
                saturated = True
                uc = force_limit if uc > 0 else -force_limit
            usat[r] = uc
        for r in range(na):
            acc = 0.0
            for j in range(na):
                acc += Ds[r, j] * usat[j]
            fact[r] = acc
        u_out[k] = fact[0]
        force[hammer_dof] = f_ext[k]
        for r in range(na):
            if actuated[r] == hammer_dof:
                force[hammer_dof] += fact[r]
            else:
                force[actuated[r]] = fact[r]
        region = plant_step(plant, y, region, force, dt)
        for i in range(n):
            if not (abs(y[i]) < bound):  # also catches NaN
                return k + 1, saturated, demand
    return steps, saturated, demand


@numba.njit(cache=True)
def _continuous_kernel(plant, region, f_ext, hammer_dof, dt, bound, y_out):
    """One hit of a plant with the feedback folded in; returns the steps done."""
    n = y_out.shape[1] // 2
    y = np.zeros(2 * n)
    force = np.zeros(n)
    steps = y_out.shape[0]
    for k in range(steps):
        for i in range(2 * n):
            y_out[k, i] = y[i]
        force[hammer_dof] = f_ext[k]
        region = plant_step(plant, y, region, force, dt)
        for i in range(n):
            if not (abs(y[i]) < bound):
                return k + 1
    return steps



def kernels():
    """The compiled (cached) loop kernels: (sampled, continuous)."""
    return _sampled_kernel, _continuous_kernel


# ---------------------------------------------------------------------------------------------
# frequency domain: H1 and identification
# ---------------------------------------------------------------------------------------------
def h1_estimate(x, f, dt, fmax, force_spectrum=None):
    """H1 estimate of the receptances from the hits, vectorised over hits and lines.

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
    Sfx = np.einsum("hf,hfj->fj", Fk.conj(), X)
    Sff = np.sum(np.abs(Fk) ** 2, axis=0)
    Sxx = np.sum(np.abs(X) ** 2, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        H = Sfx / Sff[:, None]
        coherence = np.abs(Sfx) ** 2 / (Sff[:, None] * Sxx)
    # the force is held over each sample and x sampled at its start: a half-sample advance
    H = H * np.exp(1j * np.pi * freq * dt)[:, None]
    return freq, H, np.nan_to_num(coherence)


def fit_common_poles(freq, H, order: int, iterations: int = 20) -> np.ndarray:
    """Poles of a common-denominator rational fit of several FRFs (Sanathanan–Koerner).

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
    w0 = 2 * np.pi * freq.max()
    s = 2j * np.pi * freq / w0
    F, r = H.shape
    powers = s[:, None] ** np.arange(order + 1)[None, :]        # (F, order+1)
    weight = np.ones(F)
    a = None
    for _ in range(iterations):
        rows = []
        rhs = []
        nb = order
        for col in range(r):
            block = np.zeros((F, order + r * nb), dtype=complex)
            block[:, :order] = -H[:, col, None] * powers[:, :order]
            block[:, order + col * nb: order + (col + 1) * nb] = powers[:, :nb]
            rows.append(block * weight[:, None])
            rhs.append(H[:, col] * powers[:, order] * weight)
        A = np.vstack(rows)
        b = np.concatenate(rhs)
        A = np.vstack([A.real, A.imag])
        b = np.concatenate([b.real, b.imag])
        sol, *_ = np.linalg.lstsq(A, b, rcond=None)
        a_new = np.concatenate([sol[:order], [1.0]])
        denom = powers @ a_new
        weight = 1.0 / np.maximum(np.abs(denom), 1e-300)
        roots = np.sort_complex(np.roots(a_new[::-1]))
        if a is not None and np.max(np.abs(roots - previous)) <= 1e-9 * np.max(np.abs(roots)):
            break
        a, previous = a_new, roots
    return roots * w0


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
    from .control import assigned_poles

    if target is None:
        target = assigned_poles(fn_assigned, zeta_assigned)[0]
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


# ---------------------------------------------------------------------------------------------
# one case, the matrix
# ---------------------------------------------------------------------------------------------
@dataclass
class SimSetup:
    """Everything a case needs that does not depend on the assigned f_n, ζ."""

    rig: object
    dyn_stiffness: tuple
    loop: control.LoopConfig
    hammer: HammerConfig = field(default_factory=HammerConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    actuated: np.ndarray = field(default_factory=lambda: np.array([0]))
    plant: object = None
    design: str = "paper"
    model: object = None
    below_gap: float = 0.0

    def controller(self, fn: float, zeta: float) -> control.Controller:
        """The case's controller: design ``design`` ("paper" or "compensated",
        :func:`recepfl.design.design_for_loop`) for this loop, its prediction made on the
        controller's own plant model (``model``, a ModalModel; default the dynamic stiffness)."""
        from .design import design_for_loop

        model = self.model if self.model is not None else self.dyn_stiffness
        return design_for_loop(self.design, self.dyn_stiffness, model, self.actuated, fn, zeta, self.loop,
                               self.rig.nonlinearity)

    @property
    def samples(self) -> int:
        return int(round(self.hammer.record * self.loop.rate))

    def forces(self, scale: float = 1.0) -> np.ndarray:
        """(hits, T) N, the held hammer force of every hit (peak forces × ``scale``)."""
        T = self.samples
        pulse = min(T, int(math.ceil(self.hammer.duration / self.loop.dt)) + 1)
        out = np.zeros((len(self.hammer.peak_forces), T))
        for h, peak in enumerate(self.hammer.peak_forces):
            out[h, :pulse] = half_sine_force(peak * scale, self.hammer.duration, self.loop.dt, pulse)
        return out


def _build_plant(rig, dt, feedback=None):
    return build_plant(rig, dt, feedback=feedback)


def _region(plant, y):
    return region_of(plant, y)


def prepare(setup: SimSetup) -> SimSetup:
    """Build the gap-open plant of a sampled loop once and compile the kernels."""
    if not setup.loop.continuous and setup.plant is None:
        setup.plant = _build_plant(setup.rig, setup.loop.dt)
    kernels()
    return setup


def _grows(x, T) -> bool:
    """A response that ends larger than it started: the loop is unstable even if bounded."""
    tenth = max(T // 10, 1)
    return bool(np.max(np.abs(x[-tenth:])) > np.max(np.abs(x[:tenth])))


def simulate_hits(setup: SimSetup, controller: control.Controller | None, scale: float = 1.0) -> dict:
    """Five (``peak_forces``) hits of the loop (or the open rig with ``controller=None``).

    Returns
    -------
    dict with x (hits, T, n) m, u (hits, T) N (applied actuator force), f_ext (hits, T) N,
    saturated (bool), max_abs_u (N, peak applied force), max_demand (N, peak commanded force
    before the saturator), diverged (bool), steps (hits,) steps completed, gap_closed (bool:
    the nonlinear DOF moved beyond its gap in some hit); ``scale`` multiplies the peak forces
    """
    loop = setup.loop
    n = setup.rig.n
    T = setup.samples
    forces = setup.forces(scale)
    hits = forces.shape[0]
    sampled_kernel, continuous_kernel = kernels()
    x = np.zeros((hits, T, n))
    u = np.zeros((hits, T))
    steps = np.zeros(hits, dtype=int)
    saturated = False
    demand = 0.0
    if controller is None or loop.continuous:
        if controller is None:
            plant = setup.plant if setup.plant is not None and not loop.continuous else _build_plant(setup.rig, loop.dt)
            gains = None
        else:
            rig = control.continuous_rig(setup.rig) if controller.cancel_row >= 0 else setup.rig
            plant = _build_plant(rig, loop.dt, feedback=controller.feedback_matrices())
            gains = controller
        for h in range(hits):
            y = np.zeros((T, 2 * n))
            region = _region(plant, np.zeros(2 * n))
            steps[h] = continuous_kernel(plant, region, forces[h], setup.hammer.dof, loop.dt, DIVERGENCE_BOUND, y)
            x[h] = y[:, :n]
            if gains is not None:
                uu = y @ np.hstack([gains.Kx, gains.Kv]).T
                if gains.cancel_row >= 0:
                    nl = gains.nonlinearity
                    d = nl.dof - 1
                    uu[:, gains.cancel_row] += nl.stiffness_force(y[:, d]) + nl.friction_force(y[:, d], y[:, n + d])
                u[h] = uu[:, 0]
                demand = max(demand, float(np.max(np.abs(uu))))
        if gains is not None and loop.force_limit is not None:
            saturated = demand > loop.force_limit   # flagged only: a continuous loop has no saturator
    else:
        blocks = control.loop_blocks(controller, loop)
        nl = setup.rig.nonlinearity
        nl_params = (np.array([nl.dof - 1, nl.gap_left, nl.gap_right, nl.k2, nl.eps], dtype=float)
                     if nl is not None else np.zeros(5))
        limit = loop.force_limit if loop.force_limit is not None else -1.0
        rng = np.random.default_rng(setup.sensors.seed)
        actuated = controller.actuated.astype(np.int64)
        # no filter in the pre block, no command filter, delay or shaker: the flat kernel
        static = _is_differentiation(blocks, n) and blocks.Aq.shape[0] == 0 and blocks.As.shape[0] == 0
        for h in range(hits):
            noise = (rng.normal(0.0, setup.sensors.noise_rms, (T, n)) if setup.sensors.noise_rms > 0
                     else np.zeros((1, n)))
            region = _region(setup.plant, np.zeros(2 * n))
            common = (setup.plant, region, forces[h], setup.hammer.dof, actuated)
            tail = (controller.cancel_row, nl_params, limit, noise, loop.dt, DIVERGENCE_BOUND, x[h], u[h])
            if static:
                steps[h], sat, dem = _static_kernel(*common, blocks.Cp, blocks.Dp, blocks.law, blocks.Dq,
                                                    blocks.Ds, *tail)
            else:
                steps[h], sat, dem = sampled_kernel(*common, *blocks, *tail)
            saturated |= bool(sat)
            demand = max(demand, float(dem))
    diverged = bool(np.any(steps < T)) or any(_grows(x[h, :, i], T) for h in range(hits) for i in range(n))
    nl = setup.rig.nonlinearity
    gap_closed = bool(nl is not None and (np.max(x[:, :, nl.dof - 1]) > nl.gap_right
                                          or np.min(x[:, :, nl.dof - 1]) < -nl.gap_left))
    return {"x": x, "u": u, "f_ext": forces, "saturated": bool(saturated), "gap_closed": gap_closed,
            "max_abs_u": float(np.max(np.abs(u))) if controller is not None else 0.0,
            "max_demand": demand, "diverged": diverged, "steps": steps}


def run_case(setup: SimSetup, fn: float, zeta: float, controller: control.Controller | None = None) -> dict:
    """A virtual closed-loop hammer test for one assigned (f_n, ζ): gains, prediction, hits, H1, fit.

    Returns a dict of the per-case datasets (t, x, u, f_ext of the strongest hit; freq, H11,
    H13, coherence11; Kx, Kv, poles_model) and the summary row (fn/zeta assigned, predicted,
    identified, one-mode, log-decrement, saturated, max_abs_u, diverged, stable_predicted,
    design_stable, design_margin, gap_closed, identification_agrees, and with
    ``setup.below_gap`` the pole identified from hits that keep the gaps open).
    """
    controller = controller if controller is not None else setup.controller(fn, zeta)
    pred = control.predict(setup.rig.M, setup.rig.C, setup.rig.K, controller, setup.loop)
    run = simulate_hits(setup, controller)
    result = _analyse(setup, run, fn, zeta, pred)
    stable_model = controller.stable_predicted
    result.update(Kx=controller.Kx, Kv=controller.Kv, poles_model=controller.predicted_poles,
                  design_margin=controller.margin,
                  design_stable=pred.stable if stable_model is None else stable_model)
    below = {"fn_identified": np.nan, "zeta_identified": np.nan, "gap_closed": False}
    if setup.below_gap > 0:
        below = _analyse(setup, simulate_hits(setup, controller, setup.below_gap), fn, zeta, pred)
    result.update(fn_below_gap=below["fn_identified"], zeta_below_gap=below["zeta_identified"],
                  below_gap_closed=bool(below["gap_closed"]))
    return result


def _analyse(setup, run, fn, zeta, pred=None) -> dict:
    hammer = setup.hammer
    dt = setup.loop.dt
    d = hammer.dof
    strongest = int(np.argmax(hammer.peak_forces))
    T = setup.samples
    x = run["x"]
    result = {
        "t": np.arange(T) * dt, "x": x[strongest], "u": run["u"][strongest], "f_ext": run["f_ext"][strongest],
        "saturated": run["saturated"], "max_abs_u": run["max_abs_u"], "max_demand": run["max_demand"],
        "diverged": run["diverged"], "fn_assigned": fn, "zeta_assigned": zeta, "gap_closed": run["gap_closed"],
    }
    if run["diverged"]:
        last = int(np.min(run["steps"]))
        for key in ("t", "u", "f_ext"):
            result[key] = result[key][:last]
        result["x"] = result["x"][:last]
    n = setup.rig.n
    third = min(2, n - 1)
    if run["diverged"]:
        freq = np.zeros(0)
        H = np.zeros((0, n), complex)
        coh = np.zeros((0, n))
    else:
        freq, H, coh = h1_estimate(x, run["f_ext"], dt, hammer.fmax, _force_spectrum(setup, run["f_ext"]))
    result.update(freq=freq, H11=H[:, d], H13=H[:, third], coherence11=coh[:, d])
    ident = {"fn": np.nan, "zeta": np.nan, "fn_onemode": np.nan, "zeta_onemode": np.nan}
    logdec = np.nan
    if fn is not None and not run["diverged"]:
        n_internal = n - setup.actuated.size
        try:
            internal = control.zero_dynamics_poles(*setup.dyn_stiffness, setup.actuated)
            if internal.size != n_internal:  # a fit of the actuated rows only: nearest-μ rule
                internal = ()
            target = pred.assigned[0] if pred is not None and np.isfinite(pred.assigned[0]) else None
            order = fit_order(pred.poles, hammer.band[1]) if pred is not None else None
            ident = identify_assigned_mode(freq, H[:, d], fn, zeta, n_internal, hammer.band, internal,
                                           target=target, order=order)
        except FitError:
            pass
        pulse_end = int(math.ceil(hammer.duration / dt))
        logdec = log_decrement_damping(x[strongest, :, d], dt, start=pulse_end)
    if pred is not None and not pred.stable:  # no ζ for a loop predicted unstable: there is none to claim
        ident = dict.fromkeys(ident, np.nan)
    result.update(fn_identified=ident["fn"], zeta_identified=ident["zeta"],
                  fn_onemode=ident["fn_onemode"], zeta_onemode=ident["zeta_onemode"], zeta_logdec=logdec)
    result["identification_agrees"] = identification_agrees(result)
    if pred is not None:
        result.update(fn_predicted=float(pred.fn[0]), zeta_predicted=float(pred.zeta[0]),
                      stable_predicted=pred.stable, poles_predicted=pred.poles)
    return result


_FORCE_SPECTRA: dict = {}


def _force_spectrum(setup: SimSetup, f_ext) -> np.ndarray:
    """rfft of the hits' force (hits, T//2 + 1): the same in every case, computed once per
    process for each hammer and rate (a quarter of the FFT work of an H1 estimate)."""
    key = (setup.hammer, setup.loop.dt)
    cached = _FORCE_SPECTRA.get(key)
    if cached is None or cached[0].shape != f_ext.shape or not np.array_equal(cached[0], f_ext):
        cached = _FORCE_SPECTRA[key] = (np.array(f_ext), np.fft.rfft(f_ext, axis=1))
    return cached[1]


def _histories(setup: SimSetup) -> tuple[np.ndarray, np.ndarray]:
    """(t (T,), f_ext (T,)) of the stored (strongest) hit, the same for every case."""
    strongest = int(np.argmax(setup.hammer.peak_forces))
    return np.arange(setup.samples) * setup.loop.dt, setup.forces()[strongest]


def run_open_loop(setup: SimSetup) -> dict:
    """The same five hits on the rig with the controller off (t, x, f_ext, freq, H11, H13)."""
    with _one_blas_thread():
        return _analyse(setup, simulate_hits(setup, None), None, None)


_WORKER_SETUP: SimSetup | None = None


def _one_blas_thread():
    """A context limiting BLAS to one thread: the fits solve many small least-squares problems,
    which a multi-threaded BLAS on a busy machine makes ~25× slower (optional dependency)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover
        import contextlib

        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def _worker_init():
    global _WORKER_LIMIT
    _WORKER_LIMIT = _one_blas_thread()
    _WORKER_LIMIT.__enter__()


def _worker(case):
    """One case in a worker; t and f_ext are left out of the result sent back (the parent
    knows them, :func:`_histories`): a third fewer bytes to pickle and unpickle."""
    result = run_case(_WORKER_SETUP, case[1], case[2], case[3])
    del result["t"], result["f_ext"]
    return case[0], result


def run_matrix(setup: SimSetup, cases: Sequence[tuple[float, float]], workers: int = 1,
               on_done: Callable[[int, int], None] | None = None,
               controllers: Sequence[control.Controller] | None = None) -> list[dict]:
    """Every (f_n, ζ) case, in parallel on ``workers`` processes (fork: the compiled kernels and
    the plant are inherited), results in the order of ``cases``; ``on_done(done, total)``
    reports progress; ``controllers`` (from :func:`design_cases`) saves designing them again."""
    global _WORKER_SETUP
    prepare(setup)
    check_cases(setup, cases)
    if controllers is None:
        controllers = design_cases(setup, cases)  # an unreachable assignment fails here, before any hit
    results: list[dict | None] = [None] * len(cases)
    jobs = [(i, fn, zeta, ctl) for i, ((fn, zeta), ctl) in enumerate(zip(cases, controllers))]
    workers = max(1, min(int(workers), len(cases)))
    if workers == 1 or "fork" not in mp.get_all_start_methods():
        with _one_blas_thread():
            for done, job in enumerate(jobs, 1):
                results[job[0]] = run_case(setup, job[1], job[2], job[3])
                if on_done:
                    on_done(done, len(jobs))
        return results
    _WORKER_SETUP = setup
    try:
        with mp.get_context("fork").Pool(workers, initializer=_worker_init) as pool:
            t, f_ext = _histories(setup)
            for done, (i, res) in enumerate(pool.imap_unordered(_worker, jobs), 1):
                last = res["x"].shape[0]  # shorter when the loop diverged
                res["t"], res["f_ext"] = t[:last].copy(), f_ext[:last].copy()
                results[i] = res
                if on_done:
                    on_done(done, len(jobs))
    finally:
        _WORKER_SETUP = None
    return results


def check_cases(setup: SimSetup, cases: Sequence[tuple[float, float]]) -> None:
    """Bad input fails before any work starts: f_n, ζ of every case, the rate against Nyquist."""
    for fn, zeta in cases:
        control.pole_assignment_gains(fn, zeta)
    if cases:
        control.check_rate(setup.loop, rig_modes_hz(setup.rig), max(fn for fn, _ in cases))


def design_cases(setup: SimSetup, cases: Sequence[tuple[float, float]]) -> list[control.Controller]:
    """The controller of every case (``setup.design``), before any simulation: an assignment the
    design cannot reach raises :class:`recepfl.design.UnreachableError` naming it; the cases it
    cannot stabilise are the ones whose ``stable_predicted`` is False (:func:`unstable_cases`)."""
    return [setup.controller(fn, zeta) for fn, zeta in cases]


def unstable_cases(controllers: Sequence[control.Controller]) -> list[tuple[float, float]]:
    """(f_n, ζ) of the designs predicted unstable on the controller's own model (gaps open)."""
    return [(float(c.fn[0]), float(c.zeta[0])) for c in controllers if c.stable_predicted is False]


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


# ---------------------------------------------------------------------------------------------
# sim.h5
# ---------------------------------------------------------------------------------------------
#: summary columns of sim.h5 (contract first, then the agreed extras, then this module's own)
SUMMARY_COLUMNS = ("fn_assigned", "zeta_assigned", "fn_identified", "zeta_identified", "saturated", "max_abs_u",
                   "fn_predicted", "zeta_predicted", "zeta_logdec", "diverged",
                   "fn_onemode", "zeta_onemode", "stable_predicted", "max_demand",
                   "design_stable", "design_margin", "gap_closed", "identification_agrees",
                   "fn_below_gap", "zeta_below_gap", "below_gap_closed")
BOOL_COLUMNS = ("saturated", "diverged", "stable_predicted", "design_stable", "gap_closed",
                "identification_agrees", "below_gap_closed")
CASE_DATASETS = ("t", "x", "u", "f_ext", "freq", "H11", "H13", "coherence11", "Kx", "Kv")


def summary_table(results: Sequence[dict]) -> dict[str, np.ndarray]:
    """The summary columns (C,) of a list of :func:`run_case` results."""
    table = {}
    for name in SUMMARY_COLUMNS:
        values = [r[name] for r in results]
        dtype = bool if name in BOOL_COLUMNS else float
        table[name] = np.asarray(values, dtype=dtype)
    return table


def loop_attrs(setup: SimSetup) -> dict:
    """Group attributes of /sim: how the loop was built."""
    loop = setup.loop
    return {"rate": loop.rate, "continuous": loop.continuous, "actuator": loop.actuator,
            "filter": loop.filter if loop.filter == "none" else f"{loop.filter}{loop.filter_order}@{loop.filter_cutoff:g}Hz",
            "filter_order": loop.filter_order, "filter_cutoff": loop.filter_cutoff,
            "filter_place": loop.filter_place, "delay_samples": loop.delay_samples,
            "force_limit": loop.force_limit if loop.force_limit is not None else 0.0,
            "actuated_dofs": (setup.actuated + 1).tolist(), "hammer_dof": setup.hammer.dof + 1,
            "peak_forces": list(setup.hammer.peak_forces), "pulse_duration": setup.hammer.duration,
            "record": setup.hammer.record, "noise_rms": setup.sensors.noise_rms,
            "design": setup.design, "below_gap_scale": setup.below_gap,
            "plant_model": "modal model" if setup.model is not None else "dynamic stiffness"}


def sim_datasets(results: Sequence[dict], open_loop: dict | None = None) -> tuple[dict, dict]:
    """(datasets, group_attrs) of sim.h5 for ``store.write(path, "sim", …)`` (DESIGN.md contract)."""
    data = {f"sim/summary/{k}": v for k, v in summary_table(results).items()}
    attrs: dict[str, dict] = {}
    for k, r in enumerate(results):
        for name in CASE_DATASETS:
            data[f"sim/cases/{k}/{name}"] = np.asarray(r[name])
        for name in ("poles_predicted", "poles_model"):
            if name in r:
                data[f"sim/cases/{k}/{name}"] = np.asarray(r[name], complex)
        attrs[f"sim/cases/{k}"] = {"fn_assigned": float(r["fn_assigned"]), "zeta_assigned": float(r["zeta_assigned"])}
    if not results:
        attrs["sim/cases"] = {}
    if open_loop is not None:
        for name in ("t", "x", "f_ext", "freq", "H11", "H13", "coherence11"):
            data[f"sim/open_loop/{name}"] = np.asarray(open_loop[name])
    return data, attrs


# ---------------------------------------------------------------------------------------------
# inputs
# ---------------------------------------------------------------------------------------------
def load_matrix(path) -> list[tuple[float, float]]:
    """The (f_n, ζ) cases of a test-matrix TOML file ([matrix] fn = [...] Hz, zeta = [...]):
    every f_n with every ζ, f_n-major (``pipelines/test_matrix.toml``)."""
    import tomllib
    from pathlib import Path

    from .errors import InputFileError

    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: no such test-matrix file")
    try:
        table = tomllib.loads(path.read_text()).get("matrix")
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    if not isinstance(table, dict) or "fn" not in table or "zeta" not in table:
        raise ConfigError(f"{path}: needs a [matrix] table with lists fn (Hz) and zeta")
    try:
        fns = [float(v) for v in np.atleast_1d(table["fn"])]
        zetas = [float(v) for v in np.atleast_1d(table["zeta"])]
    except (TypeError, ValueError):
        raise ConfigError(f"{path}: [matrix] fn and zeta must be lists of numbers") from None
    cases = [(fn, z) for fn in fns for z in zetas]
    for fn, z in cases:
        try:
            control.pole_assignment_gains(fn, z)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None
    return cases


def setup_from_rig(rig, modal_stored, design: str = "paper", below_gap: float = 0.0, peak_forces=None,
                   **loop_overrides) -> SimSetup:
    """A :class:`SimSetup` from the rig (its [hammer], [sensors], [loop] tables) and a read modal.h5.

    ``loop_overrides`` (rate, continuous, filter, force_limit, actuator, …; None = keep the
    rig file's value) win over [loop]. ``design`` is "paper" or "compensated" (the plant model
    of the compensated design and of every prediction the controller makes is the file's modal
    model); ``below_gap`` > 0 adds a second series of hits scaled by it that should keep the
    gaps open; ``peak_forces`` (N) overrides [hammer]. Raises a clear error when the controller
    file has no dynamic-stiffness fit or the rate is below the rig's Nyquist rate.
    """
    from .design import DESIGNS
    from .modal import from_stored

    if design not in DESIGNS:
        raise ConfigError(f"the design must be one of {', '.join(DESIGNS)}, got {design!r}")
    if not (np.isfinite(below_gap) and 0 <= below_gap < 1):
        raise ConfigError(f"the below-gap scale of the hits must lie in [0, 1), got {below_gap}")
    where = str(rig.path) if rig.path else "rig"
    table = rig.section("loop")
    actuated = np.atleast_1d(np.asarray(table.pop("actuated_dofs", [1]), dtype=int)) - 1
    if np.any(actuated < 0) or np.any(actuated >= rig.n) or np.unique(actuated).size != actuated.size:
        raise ConfigError(f"{where}: [loop] actuated_dofs must be distinct DOFs in 1..{rig.n}")
    loop = control.loop_from_table(table, where=f"{where} [loop]", **loop_overrides)
    dyn = control.dynamic_stiffness_from_stored(modal_stored, rig.n)
    hammer_table = rig.section("hammer")
    if peak_forces is not None:
        hammer_table = {**hammer_table, "peak_forces": list(peak_forces)}
    hammer = hammer_from_table(hammer_table, rig.n, where=f"{where} [hammer]")
    sensors = sensors_from_table(rig.section("sensors"), where=f"{where} [sensors]")
    return SimSetup(rig, dyn, loop, hammer, sensors, actuated, design=design, model=from_stored(modal_stored),
                    below_gap=float(below_gap))


def rig_modes_hz(rig) -> np.ndarray:
    """Natural frequencies (Hz) of the rig with the gaps open and closed (for the Nyquist check)."""
    from .modal import modal_from_mck

    out = [modal_from_mck(rig.M, rig.C, rig.K).fn]
    if rig.nonlinearity is not None:
        out.append(modal_from_mck(rig.M, rig.C, rig.closed_stiffness()).fn)
    return np.concatenate(out)


def reference_loop(setup: SimSetup, controller: control.Controller, peak: float, samples: int,
                   plant_advance: str = "solve_ivp") -> dict:
    """Slow reference of one sampled hit: the loop stepped in Python with numpy.

    The controller blocks are applied with numpy matrix products; the plant is advanced over
    each sample either by scipy ``solve_ivp`` with event detection, restarted at every sample
    (``plant_advance="solve_ivp"``, :func:`recepfl.simulation.simulate_solve_ivp`) or by the
    compiled ``plant_step`` called from Python (``"numpy"``). Tests and benchmarks only.

    Returns
    -------
    dict with x (samples, n), u (samples,)
    """
    from .simulation import simulate_solve_ivp

    loop = setup.loop
    n = setup.rig.n
    dt = loop.dt
    blk = control.loop_blocks(controller, loop)
    f_ext = half_sine_force(peak, setup.hammer.duration, dt, samples)
    nl = setup.rig.nonlinearity
    p = np.zeros(blk.Ap.shape[0])
    q = np.zeros(blk.Aq.shape[0])
    a = np.zeros(blk.As.shape[0])
    y = np.zeros(2 * n)
    region = _region(setup.plant, y)
    limit = loop.force_limit
    x_out = np.zeros((samples, n))
    u_out = np.zeros(samples)
    for k in range(samples):
        x_out[k] = y[:n]
        meas = y[:n].copy()
        sig = blk.Cp @ p + blk.Dp @ meas
        p = blk.Ap @ p + blk.Bp @ meas
        w = blk.law @ sig
        if controller.cancel_row >= 0:
            d = nl.dof - 1
            w[controller.cancel_row] += nl.stiffness_force(sig[d]) + nl.friction_force(sig[d], sig[n + d])
        ucmd = blk.Cq @ q + blk.Dq @ w
        q = blk.Aq @ q + blk.Bq @ w
        if limit is not None:
            ucmd = np.clip(ucmd, -limit, limit)
        fact = blk.Cs @ a + blk.Ds @ ucmd
        a = blk.As @ a + blk.Bs @ ucmd
        u_out[k] = fact[0]
        force = np.zeros(n)
        force[setup.hammer.dof] += f_ext[k]
        force[controller.actuated] += fact
        if plant_advance == "solve_ivp":
            y = simulate_solve_ivp(setup.rig, dt, dt, force=force[None, :], y0=y)["y"][-1]
        else:
            region = plant_step(setup.plant, y, region, force, dt)
    return {"x": x_out, "u": u_out}
