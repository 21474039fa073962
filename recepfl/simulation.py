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
crossing and return inside the step); a crossing is located by bracketed, safeguarded Newton
iteration on the analytic h(t) to a bracket of a few ulp in t, the state is advanced exactly to
it, the switched quantity is set exactly (x = g, ẋ = 0), the new region is decided and the rest
of the step is advanced the same way.

:func:`plant_step` is a numba function meant to be called from other compiled loops (the
sampled loop of :mod:`recepfl.closedloop`); :func:`simulate_open_loop` is a compiled loop for
the controller-off runs. The slow, independent reference the tests and the benchmarks compare
against (scipy ``solve_ivp`` with event detection) is ``tests/reference_ivp.py``.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numba
import numpy as np
import scipy.linalg

from .errors import ConfigError, DataError
from .nonlinear import sliding_regions

# The kernel reads numba.get_thread_id() (one scratch row per thread); a function loaded from
# the on-disk cache needs the threading layer's symbols to be registered first.
numba.np.ufunc.parallel._launch_threads()

OPEN, RIGHT_POS, RIGHT_NEG, LEFT_POS, LEFT_NEG, STUCK_RIGHT, STUCK_LEFT = range(7)
REGION_NAMES = ("open", "right, moving +", "right, moving −", "left, moving +", "left, moving −",
                "stuck right", "stuck left")
N_REGIONS = 7
MAX_EVENTS_PER_STEP = 64
MAX_PHASE_PER_STEP = 0.5      # rad: the fastest mode turns at most this far in one fixed step
# reassociation lets LLVM vectorise the short dot products; no NaN/inf assumptions
FAST = {"reassoc", "contract", "nsz", "arcp"}

# Layout of the packed arrays of a Plant (N = 2n states, n forces). Every affine map of
# z = [y (N), f (n), 1] is a column m of ``aff`` (stored transposed, aff[r, :, m], so that the
# fixed step evaluates all its outputs in one vectorisable pass):
#   m = 0..N−1      y(dt) = Φ y + Γ B f + Γ c      (the fixed step)
#   m = N+k         h_k(0)   event functions, valid while ≥ 0, k = 0, 1
#   m = N+2+k       h_k(dt)
#   m = N+4+k       ḣ_k(0)
#   m = N+6+k       ḣ_k(dt)
#   m = N+8..2N+7   ẏ = A y + B f + c                (the rate)
# modal rows 0..N−1: V (eigenvectors as columns), N..2N−1: V⁻¹, 2N: eigenvalues λ,
#                   2N+1+k: ev_c_k V (the event functions in modal coordinates)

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
    "aff",        # (R, N + n + 1, 2N + 8) float, affine maps per region, transposed
    "modal",      # (R, 2N + 3, N) complex, eigendecomposition per region
    "work",       # (threads, 2, 2N + 8) float scratch, one row per numba thread (no allocation per step)
    "cwork",      # (threads, 2, N) complex scratch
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
    rows = np.concatenate([step, ev, ev @ step_hom, ev_rate, ev_rate @ step_hom, rate], axis=1)
    aff = np.ascontiguousarray(rows.transpose(0, 2, 1))
    modal = np.zeros((N_REGIONS, 2 * N + 3, N), dtype=complex)
    modal[:, :N] = V
    modal[:, N:2 * N] = W
    modal[:, 2 * N] = lam
    modal[:, 2 * N + 1:] = np.einsum("rkj,rji->rki", ev_c.astype(complex), V)
    threads = max(int(numba.config.NUMBA_NUM_THREADS), 1)
    work = np.zeros((threads, 2, 2 * N + 8))
    cwork = np.zeros((threads, 2, N), dtype=complex)
    return Plant(int(n), int(dof), int(nonlinear), dt, h, int(substeps), float(g1f), float(g2f),
                 float(k2), float(eps), aff, modal, work, cwork)


def plant_matrices(plant) -> dict:
    """The packed arrays of a :class:`Plant` by name: ``A, B, c, Phi, GB, Gc`` (R, …), ``lam, V, W``,
    and the event rows ``ev`` (R, 2, N + n + 1) (coefficients of [y, f, 1])."""
    n = plant.n
    N = 2 * n
    aff, modal = plant.aff.transpose(0, 2, 1), plant.modal
    return {"Phi": aff[:, :N, :N], "GB": aff[:, :N, N:N + n], "Gc": aff[:, :N, N + n],
            "A": aff[:, N + 8:, :N], "B": aff[:, N + 8:, N:N + n], "c": aff[:, N + 8:, N + n],
            "ev": aff[:, N:N + 2], "V": modal[:, :N], "W": modal[:, N:2 * N],
            "lam": modal[:, 2 * N]}


# ---------------------------------------------------------------------------------------------
# compiled kernel


@numba.njit(cache=True)
def _phi(lam, t):
    """(e^{λt} − 1)/λ, accurate for small |λt| (t when λ = 0)."""
    if lam == 0:
        return complex(t)
    x = lam.real * t
    y = lam.imag * t
    s = math.sin(0.5 * y)
    em1 = complex(math.expm1(x) * math.cos(y) - 2.0 * s * s, math.exp(x) * math.sin(y))
    return em1 / lam


@numba.njit(cache=True, inline="always")
def _affine(p, r, m, y, f):
    """Affine map m of region r (see the layout above) applied to [y, f, 1]."""
    N = y.shape[0]
    n = f.shape[0]
    s = p.aff[r, N + n, m]
    for i in range(N):
        s += p.aff[r, i, m] * y[i]
    for i in range(n):
        s += p.aff[r, N + i, m] * f[i]
    return s


@numba.njit(cache=True)
def _h_analytic(lam, beta, h0, t, order):
    """h(t) (order 0), ḣ(t) (1) or ḧ(t) (2) of h(t) = h0 + Re Σ β_j φ_j(t)."""
    s = 0.0
    if order == 0:
        for j in range(lam.shape[0]):
            s += (beta[j] * _phi(lam[j], t)).real
        return h0 + s
    for j in range(lam.shape[0]):
        term = beta[j] * np.exp(lam[j] * t)
        if order == 2:
            term = term * lam[j]
        s += term.real
    return s


@numba.njit(cache=True)
def _stays_positive(lam, beta, h0, d0, T):
    """True when h(t) = h0 + Re Σ β_j φ_j(t) certainly stays > 0 on [0, T] (a cheap proof).

    |ḧ(t)| ≤ B = Σ |β_j λ_j| max(1, e^{Re λ_j T}), so h(t) ≥ h0 + ḣ(0) t − B t²/2, a concave
    bound whose minimum on [0, T] is at an end. Most dips of an event function inside a step
    (a velocity reversal far from a gap) are settled by it without locating the minimum of h
    (the root of ḣ, :func:`_root`): the decision and the step are the same as with the root,
    only cheaper.
    """
    bound = 0.0
    for j in range(lam.shape[0]):
        bound += abs(beta[j] * lam[j]) * max(1.0, math.exp(lam[j].real * T))
    return h0 > 0 and h0 + d0 * T - 0.5 * bound * T * T > 0


@numba.njit(cache=True)
def _root(lam, beta, h0, a, b, order, sign):
    """Bracketed root of g = sign·h^(order)(t), g(a) ≥ 0 > g(b) (Illinois regula falsi).

    Returns the end of the final bracket on the g < 0 side (the event has happened there),
    the bracket being a few ulp of t wide.
    """
    ga = sign * _h_analytic(lam, beta, h0, a, order)
    gb = sign * _h_analytic(lam, beta, h0, b, order)
    if ga < 0:
        return a
    tol_abs = 1e-8 * (b - a)
    side = 0
    for _ in range(300):
        t = (a * gb - b * ga) / (gb - ga)
        if not (a < t < b):
            t = 0.5 * (a + b)
        g = sign * _h_analytic(lam, beta, h0, t, order)
        if g >= 0:
            if g == 0:
                return t
            if side == 1:
                gb *= 0.5
            a = t
            ga = g
            side = 1
        else:
            if side == -1:
                ga *= 0.5
            b = t
            gb = g
            side = -1
        if b - a <= 4e-16 * max(abs(b), tol_abs):
            break
    return b


@numba.njit(cache=True)
def _decide(p, y, f, stuck, pos, neg):
    """At ẋ = 0 with the gap closed: stuck while the friction band holds, else slide off."""
    N = y.shape[0]
    h0 = _affine(p, stuck, N, y, f)       # ε|f_K| − λ
    h1 = _affine(p, stuck, N + 1, y, f)   # λ + ε|f_K|
    if h0 >= 0 and h1 >= 0:
        return stuck
    if h0 < 0:
        return pos
    return neg


@numba.njit(cache=True)
def _switch(p, y, r, k, f):
    """New region after event k of region r; sets the switched quantity exactly."""
    xi = p.dof
    vi = p.n + p.dof
    if r == OPEN:
        if k == 0:
            y[xi] = p.gap_right
            if y[vi] > 0:
                return RIGHT_POS
            y[vi] = 0.0
            return _decide(p, y, f, STUCK_RIGHT, RIGHT_POS, RIGHT_NEG)
        y[xi] = -p.gap_left
        if y[vi] < 0:
            return LEFT_NEG
        y[vi] = 0.0
        return _decide(p, y, f, STUCK_LEFT, LEFT_POS, LEFT_NEG)
    if r == RIGHT_POS or r == RIGHT_NEG:
        if k == 0:
            y[vi] = 0.0
            return _decide(p, y, f, STUCK_RIGHT, RIGHT_POS, RIGHT_NEG)
        y[xi] = p.gap_right
        return OPEN
    if r == LEFT_POS or r == LEFT_NEG:
        if k == 0:
            y[vi] = 0.0
            return _decide(p, y, f, STUCK_LEFT, LEFT_POS, LEFT_NEG)
        y[xi] = -p.gap_left
        return OPEN
    if r == STUCK_RIGHT:
        return RIGHT_POS if k == 0 else RIGHT_NEG
    return LEFT_POS if k == 0 else LEFT_NEG


@numba.njit(cache=True)
def _region_of(p, y, f):
    if p.nonlinear == 0:
        return OPEN
    x = y[p.dof]
    v = y[p.n + p.dof]
    if x > p.gap_right or (x == p.gap_right and v > 0):
        if v > 0:
            return RIGHT_POS
        if v < 0:
            return RIGHT_NEG
        return _decide(p, y, f, STUCK_RIGHT, RIGHT_POS, RIGHT_NEG)
    if x < -p.gap_left or (x == -p.gap_left and v < 0):
        if v > 0:
            return LEFT_POS
        if v < 0:
            return LEFT_NEG
        return _decide(p, y, f, STUCK_LEFT, LEFT_POS, LEFT_NEG)
    return OPEN


@numba.njit(cache=True)
def _advance(p, y, r, f, T):
    """Advance y in place over T with constant f, locating every event; returns the region."""
    N = y.shape[0]
    n = p.n
    tid = numba.get_thread_id()
    ydot = p.work[tid, 0]
    gamma = p.cwork[tid, 0]
    beta = p.cwork[tid, 1]
    t_left = T
    for count in range(MAX_EVENTS_PER_STEP + 1):
        lam = p.modal[r, 2 * N]
        for i in range(N):
            ydot[i] = _affine(p, r, N + 8 + i, y, f)
        for i in range(N):
            g = 0j
            for j in range(N):
                g += p.modal[r, N + i, j] * ydot[j]
            gamma[i] = g
        t_ev = math.inf
        k_ev = -1
        if p.nonlinear and count < MAX_EVENTS_PER_STEP:
            for k in range(2):
                h0 = _affine(p, r, N + k, y, f)
                d0 = _affine(p, r, N + 4 + k, y, f)
                for j in range(N):
                    beta[j] = p.modal[r, 2 * N + 1 + k, j] * gamma[j]
                t_hit = math.inf
                if h0 < 0:
                    # invalid at the start: the held force has just changed and the friction
                    # band no longer holds the stuck mass (or the caller's region was wrong)
                    t_hit = 0.0
                else:
                    h1 = _h_analytic(lam, beta, h0, t_left, 0)
                    if h1 < 0:
                        t_hit = _root(lam, beta, h0, 0.0, t_left, 0, 1.0)
                    elif d0 < 0:
                        d1 = _h_analytic(lam, beta, h0, t_left, 1)
                        if d1 > 0 and not _stays_positive(lam, beta, h0, d0, t_left):
                            # h dips and recovers: find its minimum, see whether it crosses
                            tm = _root(lam, beta, h0, 0.0, t_left, 1, -1.0)
                            hm = _h_analytic(lam, beta, h0, tm, 0)
                            tol = 1e-10 * max(abs(h0), abs(h1), abs(d0) * t_left)
                            if hm < -tol:
                                t_hit = _root(lam, beta, h0, 0.0, tm, 0, 1.0)
                if t_hit < t_ev:
                    t_ev = t_hit
                    k_ev = k
        t_go = t_left if k_ev < 0 else min(t_ev, t_left)
        if t_go > 0:
            xd = y[p.dof]
            vd = y[n + p.dof]
            for i in range(N):
                s = 0.0
                for j in range(N):
                    s += (p.modal[r, i, j] * (_phi(lam[j], t_go) * gamma[j])).real
                y[i] += s
            if r == STUCK_RIGHT or r == STUCK_LEFT:
                y[p.dof] = xd
                y[n + p.dof] = vd
        if k_ev < 0:
            return r
        if t_go > 0:
            r = _switch(p, y, r, k_ev, f)
        else:
            # invalid from the start (a force change released a stuck mass, or the state and the
            # region disagree after an event overflow or a wrong region from the caller):
            # classify the state as it is, without setting anything
            r_new = _region_of(p, y, f)
            r = r_new if r_new != r else _switch(p, y, r, k_ev, f)
        t_left -= t_go
        if t_left <= 0:
            return r
    return r


@numba.njit(cache=True, inline="always")
def fixed_step(aff, nonlinear, r, y, force, out, N, n):
    """One event-free step of the precomputed length ``plant.h``, on the unpacked arrays.

    For compiled loops that step the plant many times. Before the loop::

        aff, nonlinear, fast, out = stepper_arrays(plant, dt)
        N, n = len(ytok), len(ftok)          # ytok, ftok = size_tokens(n), passed from Python

    and each step::

        if not (fast and fixed_step(aff, nonlinear, region, y, force, out, N, n)):
            region = plant_step_called(plant, y, region, force, dt)

    No :class:`Plant` tuple is bound in the step: numba reference-counts every array of a
    tuple it binds, and of an inlined function's array arguments when the function is more
    than one level deep (~14 atomic operations a step); the sizes as compile-time constants
    let LLVM unroll the loops. A 10 s closed-loop hit, loaded machine: 100–120 ns a step
    through :func:`plant_step`, 70–78 ns this way. All outputs of the step are evaluated at
    once, y(h) and the event values h(0), h(h), ḣ(0), ḣ(h) (``aff`` layout above), the same
    products in the same order as :func:`plant_step` (bit-identical results).

    Returns
    -------
    True when y was advanced (no event can happen inside the step), False when the step has a
    crossing, an invalid start or a dip and return of an event function: y is left as it
    was, for :func:`plant_step` to advance it locating the events.
    """
    M = N + 8      # for a linear plant the event columns are constants, computed but not read
    for m in range(M):
        out[m] = aff[r, N + n, m]
    for i in range(N):
        yi = y[i]
        for m in range(M):
            out[m] += aff[r, i, m] * yi
    for i in range(n):
        fi = force[i]
        for m in range(M):
            out[m] += aff[r, N + i, m] * fi
    if nonlinear:
        for k in range(2):
            # a crossing, an invalid start, or a dip and return inside the step
            if out[N + 2 + k] < 0 or out[N + k] < 0 or (out[N + 4 + k] < 0 and out[N + 6 + k] > 0):
                return False
    for i in range(N):
        y[i] = out[i]
    return True


@numba.njit(cache=True, inline="always")
def _fixed_step(p, y, r, force):
    """One step of the precomputed length p.h (see :func:`plant_step`)."""
    if fixed_step(p.aff, p.nonlinear, r, y, force, p.work[numba.get_thread_id(), 0], y.shape[0], force.shape[0]):
        return r
    return _advance(p, y, r, force, p.h)


@numba.njit(cache=True, inline="always")
def plant_step(plant, y, region, force, dt):
    """Advance the rig exactly over ``dt`` with a constant force (zero-order hold).

    Every gap closure or opening, velocity reversal, sticking and release inside the step is
    located and handled. Compiled callers get it inlined; it allocates nothing (it uses the
    plant's scratch rows, one per numba thread, so one plant may serve a ``prange`` loop but not
    several Python threads at once — give each its own :func:`build_plant`).

    Parameters
    ----------
    plant : :class:`Plant` from :func:`build_plant`
    y : (2n,) float, [q (m), q̇ (m/s)], advanced in place
    region : int, the region code of ``y`` (``REGION_NAMES``; :func:`region_of` for a new state)
    force : (n,) float, N, everything on the right-hand side, f_ext + u, held over the step
    dt : float, s. ``plant.dt`` uses the precomputed transition matrices; any other value the
        eigendecomposition (the same solution, a little slower).

    Returns
    -------
    region : int, the region code at the end of the step.
    """
    p = plant
    r = region
    if dt != p.dt:
        m = max(1, int(math.ceil(dt / p.h * (1.0 - 1e-12))))
        for _ in range(m):
            r = _advance(p, y, r, force, dt / m)
        return r
    if p.substeps == 1:
        return _fixed_step(p, y, r, force)
    for _ in range(p.substeps):
        r = _fixed_step(p, y, r, force)
    return r


@numba.njit(cache=True)
def plant_step_called(plant, y, region, force, dt):
    """:func:`plant_step` as a call, not inlined (the slow path beside :func:`fixed_step`)."""
    return plant_step(plant, y, region, force, dt)


@numba.njit(cache=True)
def stepper_arrays(plant, dt):
    """(aff, nonlinear, fast, out) of :func:`fixed_step`, unpacked once before a loop: ``fast`` is
    True when steps of ``dt`` are the precomputed step without substeps, ``out`` the scratch."""
    return plant.aff, plant.nonlinear, dt == plant.dt and plant.substeps == 1, np.empty(plant.aff.shape[2])


def size_tokens(n: int) -> tuple[tuple, tuple]:
    """(ytok, ftok) for a rig of ``n`` DOFs: tuples of 2n and n zeros passed to a compiled loop,
    whose lengths numba compiles in as constants (``N, n = len(ytok), len(ftok)``: one
    specialisation of the loop per rig size, the loops of :func:`fixed_step` unrolled)."""
    return (0,) * (2 * n), (0,) * n


def region_of(plant, y, force=None) -> int:
    """Region code of the state ``y`` (2n,) (``force`` (n,), default 0, decides sticking at ẋ = 0)."""
    y = np.ascontiguousarray(y, dtype=float)
    f = np.zeros(plant.n) if force is None else np.ascontiguousarray(force, dtype=float)
    return int(_region_of(plant, y, f))


region_of_compiled = _region_of
"""``region_of`` for compiled callers: ``region_of_compiled(plant, y, force)``."""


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
        if not (fast and fixed_step(aff, nonlinear, r, y, f, out, N, n)):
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
