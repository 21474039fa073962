"""Time-domain model of the gap rig, advanced exactly between events (DESIGN.md point 8).

The plant is

    M q̈ + C q̇ + K q + f_nl(x, ẋ) = f_ext + u,        x = q_d (the nonlinear DOF d)

with the gap spring of eq (8) and its Coulomb friction of eq (7) at DOF d:

    f_K = k2 (x − g2) for x ≥ g2,  k2 (x + g1) for x ≤ −g1,  0 in between        (eq 8)
    f_C = ε |f_K| sign(ẋ)                                                       (eq 7)

Between events the rig is affine, ẏ = A_r y + B_r f + c_r with y = [q (n), q̇ (n)], in one
of seven regions (``REGION_NAMES``):

====  ===============  =====================================================================
code  name             force at DOF d
====  ===============  =====================================================================
0     open             0 (−g1 < x < g2)
1     right, ẋ > 0     k2 (1 + ε) (x − g2)      (f_K ≥ 0, friction adds)
2     right, ẋ < 0     k2 (1 − ε) (x − g2)
3     left, ẋ > 0      k2 (1 − ε) (x + g1)      (f_K ≤ 0, |f_K| = −f_K)
4     left, ẋ < 0      k2 (1 + ε) (x + g1)
5     stuck right      x frozen at x ≥ g2, ẋ = 0; friction λ holds it while |λ| ≤ ε |f_K|
6     stuck left       x frozen at x ≤ −g1, ẋ = 0
====  ===============  =====================================================================

Sticking is the Filippov sliding mode of the friction law: with ẋ = 0 the friction force is
whatever keeps ẍ = 0,

    λ = wᵀ (f − K q − C q̇) − f_K,    w = M⁻¹ e_d / (e_dᵀ M⁻¹ e_d),

as long as |λ| ≤ ε |f_K|; the other DOFs move with DOF d clamped,
M q̈ = (I − e_d wᵀ)(f − K q − C q̇). When λ leaves the band the mass slides off in the
direction of sign(λ).

How the model is advanced
-------------------------
For every region :func:`build_plant` precomputes

* the transition matrices of the step, Φ = e^{A dt} and Γ = ∫₀^dt e^{Aτ} dτ (applied to B and c),
  from one matrix exponential of an augmented matrix (scipy ``expm``) — a step without an event
  is y ← Φ y + Γ (B f + c);
* an eigendecomposition A = V Λ V⁻¹, so that inside a step the exact solution for a constant
  force (zero-order hold) is available at any t in compiled code:
  y(t) = y₀ + Re Σ_j V_j φ_j(t) γ_j,  γ = V⁻¹ ẏ₀,  φ_j(t) = (e^{λ_j t} − 1)/λ_j.

Each region has two event functions h(y, f) ≥ 0 (gap closures and openings, velocity reversals,
the friction band of the stuck state), all affine in y and f, so h(t) and its derivatives are
closed-form sums of exponentials. A step checks them at both ends (and a sign change of ḣ for a
crossing and return inside the step); a crossing is located by bracketed regula falsi
(Illinois) on the analytic h(t) to a bracket of a few ulp in t, the state is advanced exactly to
it, the switched quantity is set exactly (x = g, ẋ = 0), the new region is decided and the rest
of the step is advanced the same way.

This module builds the plant (:func:`build_plant`: the per-region arrays whose layout
:mod:`recepfl.plantstep` describes) and runs it open loop (:func:`simulate_open_loop`); the
compiled step itself, :func:`plant_step` (re-exported here) and the event-free
:func:`fixed_step` for compiled loops such as the sampled loop of :mod:`recepfl.closedloop`,
lives in :mod:`recepfl.plantstep`. The slow, independent reference the tests and the
benchmarks compare against (scipy ``solve_ivp`` with event detection) is
``tests/reference_ivp.py``.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numba
import numpy as np
import scipy.linalg

from .errors import ConfigError, DataError
from .nonlinear import sliding_regions
from .plantstep import (  # noqa: F401  (the step's names, re-exported: recepfl.simulation is the face)
    LEFT_NEG, LEFT_POS, MAX_EVENTS_PER_STEP, MAX_PHASE_PER_STEP, N_REGIONS, OPEN, REGION_NAMES, RIGHT_NEG,
    RIGHT_POS, STUCK_LEFT, STUCK_RIGHT, fixed_step, forced_dofs, plant_step, plant_step_called,
    region_of_compiled, size_tokens, stepper_arrays,
)
from .plantstep import _region_of, fill_step_constants


Plant = namedtuple("Plant", [
    "n",          # int, number of DOFs
    "dof",        # int, 0-based nonlinear DOF
    "nonlinear",  # int, 1 when a gap nonlinearity is present
    "dt",         # float, the step the plant was built for (s)
    "h",          # float, step of the precomputed transition matrices, dt / substeps (s)
    "substeps",   # int, fixed steps per dt (1 unless dt is long against the fastest mode)
    "gap_left",   # float, g1 (m)
    "gap_right",  # float, g2 (m)
    "k2",         # float, N/m
    "eps",        # float, friction coefficient of eq (7)
    "aff",        # (R, N + n + 1, 2N + 10) float, affine maps per region, transposed
    "modal",      # (R, 2N + 3, N) complex, eigendecomposition per region
    "work",       # (threads, 2, 2N + 8) float scratch, one row per numba thread (no allocation per step)
    "cwork",      # (threads, 4, N) complex scratch
])
"""The rig prepared for exact stepping; built by :func:`build_plant`, read by the compiled kernel.

It holds four arrays only (numba reference-counts every array passed around, so fewer arrays
mean a cheaper step); :func:`plant_matrices` unpacks them by name.
"""


# ---------------------------------------------------------------------------------------------
# building the regions


def _region_matrices(M, C, K, dof, k2, eps, g1, g2, Gx, Gv):
    """A (R, N, N), B (R, N, n), c (R, N) of the seven regions, feedback folded in."""
    n = M.shape[0]
    N = 2 * n
    Minv = np.linalg.inv(M)
    e = np.zeros(n)
    e[dof] = 1.0
    Kf = K - Gx          # effective stiffness with u = Gx q + Gv q̇ moved to the left
    Cf = C - Gv
    A = np.zeros((N_REGIONS, N, N))
    B = np.zeros((N_REGIONS, N, n))
    c = np.zeros((N_REGIONS, N))
    # sliding regions: f_nl = kk (x − x0)
    law = sliding_regions(k2, eps, g1, g2)  # the one force law, eqs (7)–(8), in region form
    sliding = {OPEN: law[0, 1.0], RIGHT_POS: law[1, 1.0], RIGHT_NEG: law[1, -1.0],
               LEFT_POS: law[-1, 1.0], LEFT_NEG: law[-1, -1.0]}
    for r, (kk, x0) in sliding.items():
        Kr = Kf + kk * np.outer(e, e)
        A[r, :n, n:] = np.eye(n)
        A[r, n:, :n] = -Minv @ Kr
        A[r, n:, n:] = -Minv @ Cf
        B[r, n:, :] = Minv
        c[r, n:] = Minv @ e * (kk * x0)
    # stuck regions: DOF d clamped, M q̈ = (I − e wᵀ)(f − Kf q − Cf q̇); f_K drops out
    w = Minv @ e / (e @ Minv @ e)
    P = Minv @ (np.eye(n) - np.outer(e, w))
    for r in (STUCK_RIGHT, STUCK_LEFT):
        A[r, :n, n:] = np.eye(n)
        A[r, dof, n + dof] = 0.0
        A[r, n:, :n] = -P @ Kf
        A[r, n:, n:] = -P @ Cf
        A[r, n + dof, :] = 0.0
        B[r, n:, :] = P
        B[r, n + dof, :] = 0.0
    return A, B, c, w, Kf, Cf


def _event_rows(n, dof, k2, eps, g1, g2, w, Kf, Cf):
    """Event functions h = ev_c·y + ev_cf·f + ev_c0 (valid while h ≥ 0), two per region."""
    N = 2 * n
    ev_c = np.zeros((N_REGIONS, 2, N))
    ev_cf = np.zeros((N_REGIONS, 2, n))
    ev_c0 = np.zeros((N_REGIONS, 2))
    x, v = dof, n + dof

    def put(r, k, cx=0.0, cv=0.0, c0=0.0):
        ev_c[r, k, x] = cx
        ev_c[r, k, v] = cv
        ev_c0[r, k] = c0

    put(OPEN, 0, cx=-1.0, c0=g2)          # g2 − x: right gap closes
    put(OPEN, 1, cx=1.0, c0=g1)           # x + g1: left gap closes
    put(RIGHT_POS, 0, cv=1.0)             # ẋ: reversal
    put(RIGHT_POS, 1, cx=1.0, c0=-g2)     # x − g2 (cannot happen while ẋ > 0; kept as a guard)
    put(RIGHT_NEG, 0, cv=-1.0)            # −ẋ
    put(RIGHT_NEG, 1, cx=1.0, c0=-g2)     # x − g2: gap opens
    put(LEFT_POS, 0, cv=1.0)
    put(LEFT_POS, 1, cx=-1.0, c0=-g1)     # −g1 − x: gap opens
    put(LEFT_NEG, 0, cv=-1.0)
    put(LEFT_NEG, 1, cx=-1.0, c0=-g1)     # guard
    # friction needed to hold DOF d: λ = wᵀ(f − Kf q − Cf q̇) − f_K
    lam_q = -(w @ Kf)
    lam_v = -(w @ Cf)
    for r, sign_fk, x0 in ((STUCK_RIGHT, 1.0, g2), (STUCK_LEFT, -1.0, -g1)):
        lam = np.concatenate([lam_q, lam_v])
        lam[x] -= k2
        lam0 = k2 * x0
        # |f_K| = sign_fk k2 (x − x0):   h0 = ε|f_K| − λ (exit moving +),  h1 = λ + ε|f_K| (exit moving −)
        fk_abs = np.zeros(N)
        fk_abs[x] = sign_fk * eps * k2
        fk0 = -sign_fk * eps * k2 * x0
        ev_c[r, 0] = fk_abs - lam
        ev_cf[r, 0] = -w
        ev_c0[r, 0] = fk0 - lam0
        ev_c[r, 1] = lam + fk_abs
        ev_cf[r, 1] = w
        ev_c0[r, 1] = lam0 + fk0
    return ev_c, ev_cf, ev_c0


def build_plant(rig, dt, feedback=None) -> Plant:
    """Precompute the exact per-region propagators of the rig for steps of ``dt``.

    Parameters
    ----------
    rig : :class:`recepfl.rig.Rig` (M, C, K and the gap nonlinearity of eqs 7–8, any DOF)
    dt : float, s, the zero-order-hold step (the controller period)
    feedback : optional (Gx (n, n), Gv (n, n)): a continuous linear state feedback
        u = Gx q + Gv q̇ folded into every region (the ``--continuous`` controller).

    Returns
    -------
    Plant : a namedtuple of numbers and numpy arrays, accepted by numba functions.
    """
    dt = float(dt)
    if not dt > 0 or not math.isfinite(dt):
        raise ConfigError(f"the plant step must be positive, got dt = {dt}")
    M = np.asarray(rig.M, dtype=float)
    C = np.asarray(rig.C, dtype=float)
    K = np.asarray(rig.K, dtype=float)
    n = M.shape[0]
    N = 2 * n
    if feedback is None:
        Gx = np.zeros((n, n))
        Gv = np.zeros((n, n))
    else:
        Gx, Gv = (np.asarray(G, dtype=float) for G in feedback)
        if Gx.shape != (n, n) or Gv.shape != (n, n):
            raise ConfigError(f"feedback gains must be ({n}, {n}) matrices, got {Gx.shape} and {Gv.shape}")
    nl = rig.nonlinearity
    if nl is None:
        dof, k2, eps, g1, g2, nonlinear = 0, 0.0, 0.0, math.inf, math.inf, 0
    else:
        dof, k2, eps, g1, g2, nonlinear = nl.dof - 1, nl.k2, nl.eps, nl.gap_left, nl.gap_right, 1
    g1f = g1 if math.isfinite(g1) else 0.0
    g2f = g2 if math.isfinite(g2) else 0.0
    A, B, c, w, Kf, Cf = _region_matrices(M, C, K, dof, k2, eps, g1f, g2f, Gx, Gv)
    ev_c, ev_cf, ev_c0 = _event_rows(n, dof, k2, eps, g1f, g2f, w, Kf, Cf)
    if not nonlinear:
        ev_c[:] = 0.0
        ev_cf[:] = 0.0
        ev_c0[:] = 1.0          # always valid: no events

    # a step sees at most one extremum of each event function when it spans a small part of
    # the fastest period: longer steps are split into equal fixed substeps
    omega_max = max(np.abs(np.linalg.eigvals(A[r])).max() for r in range(N_REGIONS))
    substeps = max(1, int(math.ceil(dt * omega_max / MAX_PHASE_PER_STEP)))
    h = dt / substeps
    Phi = np.empty_like(A)
    GB = np.empty_like(B)
    Gc = np.empty_like(c)
    lam = np.empty((N_REGIONS, N), dtype=complex)
    V = np.empty((N_REGIONS, N, N), dtype=complex)
    W = np.empty((N_REGIONS, N, N), dtype=complex)
    for r in range(N_REGIONS):
        # e^{[[A, B, c], [0, 0, 0]] dt} = [[Φ, Γ B, Γ c], [0, I, 0], [0, 0, 1]]
        aug = np.zeros((N + n + 1, N + n + 1))
        aug[:N, :N] = A[r]
        aug[:N, N:N + n] = B[r]
        aug[:N, N + n] = c[r]
        E = scipy.linalg.expm(aug * h)
        Phi[r] = E[:N, :N]
        GB[r] = E[:N, N:N + n]
        Gc[r] = E[:N, N + n]
        if r in (STUCK_RIGHT, STUCK_LEFT):     # DOF d frozen exactly
            for i in (dof, n + dof):
                Phi[r, i, :] = 0.0
                Phi[r, i, i] = 1.0
                GB[r, i, :] = 0.0
                Gc[r, i] = 0.0
        lam_r, V_r = np.linalg.eig(A[r])
        cond = np.linalg.cond(V_r)
        if not np.isfinite(cond) or cond > 1e10:
            if nonlinear or r == OPEN:
                raise ConfigError(
                    f"region {REGION_NAMES[r]!r} of the plant has a defective system matrix "
                    f"(eigenvector condition {cond:.2g}); a free-floating or critically damped rig "
                    "cannot be advanced by eigendecomposition"
                )
        lam[r] = lam_r
        V[r] = V_r
        W[r] = np.linalg.inv(V_r)
    width = N + n + 1
    step = np.zeros((N_REGIONS, N, width))
    step[:, :, :N] = Phi
    step[:, :, N:N + n] = GB
    step[:, :, N + n] = Gc
    rate = np.zeros((N_REGIONS, N, width))
    rate[:, :, :N] = A
    rate[:, :, N:N + n] = B
    rate[:, :, N + n] = c
    ev = np.zeros((N_REGIONS, 2, width))
    ev[:, :, :N] = ev_c
    ev[:, :, N:N + n] = ev_cf
    ev[:, :, N + n] = ev_c0
    step_hom = np.zeros((N_REGIONS, width, width))     # z → [y(dt), f, 1]
    step_hom[:, :N, :] = step
    step_hom[:, N:, N:] = np.eye(n + 1)
    rate_hom = np.zeros((N_REGIONS, width, width))     # z → [ẏ, 0, 0]
    rate_hom[:, :N, :] = rate
    ev_rate = ev @ rate_hom                            # ḣ = ev_c (A y + B f + c)
    far = far_bounds(A, B, c, lam, V, W, ev_c, h) if nonlinear else np.zeros((N_REGIONS, 2, width))
    rows = np.concatenate([step, ev, ev @ step_hom, ev_rate, ev_rate @ step_hom, rate, far], axis=1)
    aff = np.ascontiguousarray(rows.transpose(0, 2, 1))
    modal = np.zeros((N_REGIONS, 2 * N + 6, N), dtype=complex)
    modal[:, :N] = V
    modal[:, N:2 * N] = W
    modal[:, 2 * N] = lam
    modal[:, 2 * N + 1:2 * N + 3] = np.einsum("rkj,rji->rki", ev_c.astype(complex), V)
    fill_step_constants(modal, h)
    threads = max(int(numba.config.NUMBA_NUM_THREADS), 1)
    work = np.zeros((threads, 2, 2 * N + 8))
    cwork = np.zeros((threads, 4, N), dtype=complex)
    return Plant(int(n), int(dof), int(nonlinear), dt, h, int(substeps), float(g1f), float(g2f),
                 float(k2), float(eps), aff, modal, work, cwork)


FAR_MARGIN = 1.001
"""Factor on the bounds of :func:`far_bounds`, for the rounding of their evaluation in a step."""


def far_bounds(A, B, c, lam, V, W, ev_c, h) -> np.ndarray:
    """Coefficients (R, 2, N + n + 1) of [|y|, |f|, 1] whose sum bounds |h_k(t) − h_k(0)| over a
    step t ∈ [0, h] of each region, for :func:`recepfl.plantstep.fixed_step`.

    With the force held, h_k(t) − h_k(0) = c_k (y(t) − y(0)) (c_k = ``ev_c[r, k]``, the event
    row's state part), and with A = V Λ W (W = V⁻¹)

        y(t) − y(0) = V (e^{Λt} − I) W y(0) + V φ(t) W (B f + c),   φ_j(t) = (e^{λ_j t} − 1)/λ_j,

    where |e^{λt} − 1| ≤ |λ| t max(1, e^{Re λ t}) and |φ_j(t)| ≤ t max(1, e^{Re λ t}) (both
    from e^z − 1 = z ∫₀¹ e^{sz} ds). So, with g_j = h max(1, e^{Re λ_j h}) and u = c_k V,

        |h_k(t) − h_k(0)| ≤ Σ_i |y_i| Σ_j |u_j W_ji| |λ_j| g_j + Σ_m |f_m| Σ_j |u_j (WB)_jm| g_j
                            + Σ_j |u_j (Wc)_j| g_j,

    times :data:`FAR_MARGIN`. The stuck regions (their step clamps DOF d instead of following A)
    and any region with an ill-conditioned V get an infinite bound: never far.
    """
    R, N = A.shape[0], A.shape[1]
    n = B.shape[2]
    out = np.full((R, 2, N + n + 1), np.inf)
    for r in range(R):
        if r in (STUCK_RIGHT, STUCK_LEFT) or not np.linalg.cond(V[r]) < 1e8:
            continue
        g = h * np.maximum(1.0, np.exp(lam[r].real * h))
        u = ev_c[r] @ V[r]                                          # (2, N)
        out[r, :, :N] = np.einsum("kj,ji,j->ki", np.abs(u), np.abs(W[r]), np.abs(lam[r]) * g)
        out[r, :, N:N + n] = np.einsum("kj,jm,j->km", np.abs(u), np.abs(W[r] @ B[r]), g)
        out[r, :, N + n] = np.einsum("kj,j,j->k", np.abs(u), np.abs(W[r] @ c[r]), g)
    return out * FAR_MARGIN


def plant_matrices(plant) -> dict:
    """The packed arrays of a :class:`Plant` by name: ``A, B, c, Phi, GB, Gc`` (R, …), ``lam, V, W``,
    the event rows ``ev`` (R, 2, N + n + 1) (coefficients of [y, f, 1]) and their bounds ``far``
    (R, 2, N + n + 1) (:func:`far_bounds`, coefficients of [|y|, |f|, 1])."""
    n = plant.n
    N = 2 * n
    aff, modal = plant.aff.transpose(0, 2, 1), plant.modal
    return {"Phi": aff[:, :N, :N], "GB": aff[:, :N, N:N + n], "Gc": aff[:, :N, N + n],
            "A": aff[:, N + 8:2 * N + 8, :N], "B": aff[:, N + 8:2 * N + 8, N:N + n],
            "c": aff[:, N + 8:2 * N + 8, N + n], "far": aff[:, 2 * N + 8:],
            "ev": aff[:, N:N + 2], "V": modal[:, :N], "W": modal[:, N:2 * N],
            "lam": modal[:, 2 * N]}



def region_of(plant, y, force=None) -> int:
    """Region code of the state ``y`` (2n,) (``force`` (n,), default 0, decides sticking at ẋ = 0)."""
    y = np.ascontiguousarray(y, dtype=float)
    f = np.zeros(plant.n) if force is None else np.ascontiguousarray(force, dtype=float)
    return int(_region_of(plant, y, f))




@numba.njit(cache=True)
def _run(p, y0, r0, F, dt, ytok, ftok):
    T = F.shape[0]
    Y = np.empty((T + 1, y0.shape[0]))
    R = np.empty(T + 1, dtype=np.int64)
    y = y0.copy()
    r = r0
    Y[0] = y
    R[0] = r
    aff, nonlinear, fast, out = stepper_arrays(p, dt)
    N, n = len(ytok), len(ftok)
    f = np.empty(n)
    for k in range(T):
        for i in range(n):  # a copy, not a view F[k]: a view is reference-counted every step
            f[i] = F[k, i]
        if not (fast and fixed_step(aff, nonlinear, r, y, f, out, N, n, range(n))):
            r = plant_step_called(p, y, r, f, dt)
        Y[k + 1] = y
        R[k + 1] = r
    return Y, R


def _force_samples(force, t, n):
    """The force held over each step, (T, n), from an array or a callable of time."""
    T = t.size
    if force is None:
        return np.zeros((T, n))
    if callable(force):
        try:
            F = np.asarray(force(t), dtype=float)
        except Exception:  # a scalar-only callable: evaluate per sample
            F = None
        if F is None or F.shape != (T, n):
            F = np.array([np.broadcast_to(np.asarray(force(tk), dtype=float), (n,)) for tk in t])
    else:
        F = np.asarray(force, dtype=float)
    if F.shape != (T, n):
        raise DataError(f"the force must be (T, n) = ({T}, {n}) or a callable of t, got shape {F.shape}")
    if not np.all(np.isfinite(F)):
        raise DataError("the force holds NaN or infinite values")
    return np.ascontiguousarray(F)


def simulate_open_loop(rig, t_end, dt, force=None, y0=None, plant=None) -> dict:
    """Controller-off run of the rig from ``y0`` over [0, t_end] in steps of ``dt``.

    Parameters
    ----------
    rig : :class:`recepfl.rig.Rig`
    t_end, dt : float, s; T = round(t_end / dt) steps
    force : None, an array (T, n) in N held over each step, or a callable ``force(t)`` returning
        (T, n) for an array of step start times (or (n,) for one time), sampled at the start of
        each step and held (zero-order hold).
    y0 : (2n,) initial [q, q̇], default rest.
    plant : a prebuilt :class:`Plant` for this ``dt`` (optional).

    Returns
    -------
    dict with ``t`` (T+1,) s, ``y`` (T+1, 2n) [q m, q̇ m/s], ``region`` (T+1,) int,
    ``force`` (T, n) N.
    """
    n = rig.M.shape[0]
    steps = int(round(t_end / dt))
    if steps < 1:
        raise DataError(f"t_end = {t_end} s is shorter than one step of {dt} s")
    if plant is None:
        plant = build_plant(rig, dt)
    t = np.arange(steps + 1) * dt
    F = _force_samples(force, t[:-1], n)
    y = np.zeros(2 * n) if y0 is None else np.array(y0, dtype=float)
    if y.shape != (2 * n,):
        raise DataError(f"y0 must have 2n = {2 * n} entries, got shape {y.shape}")
    r0 = region_of(plant, y, F[0])
    Y, R = _run(plant, y, r0, F, float(dt), *size_tokens(n))
    return {"t": t, "y": Y, "region": R, "force": F}
