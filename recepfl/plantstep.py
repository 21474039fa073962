"""The compiled exact step of the gap rig (:mod:`recepfl.simulation` builds what it reads).

Between events the rig is affine in one of seven regions; a step y ← Φ y + Γ (B f + c) is exact
for a held force. This module holds the numba side of it: the event-free fixed step
(:func:`fixed_step`, for compiled loops), the full step locating every gap closure, opening,
velocity reversal, sticking and release inside a step (:func:`plant_step`), the analytic event
functions and their bracketed roots, and the region decisions at an event. docs/simulation.md
describes the method; :func:`recepfl.simulation.build_plant` the arrays.
"""

from __future__ import annotations

import math

import numba
import numpy as np


# The kernel reads numba.get_thread_id() (one scratch row per thread); a function loaded from
# the on-disk cache needs the threading layer's symbols to be registered first.
numba.np.ufunc.parallel._launch_threads()

OPEN, RIGHT_POS, RIGHT_NEG, LEFT_POS, LEFT_NEG, STUCK_RIGHT, STUCK_LEFT = range(7)
REGION_NAMES = ("open", "right, moving +", "right, moving −", "left, moving +", "left, moving −",
                "stuck right", "stuck left")
N_REGIONS = 7
# The region codes and event orders as typed ints for the calls between the compiled functions:
# numba compiles a called function once for every literal constant among its arguments
# (_decide for each side, _root and _h_analytic for each order), np.int64 values are compiled for
# once. The same code, compiled half as often (the cold compile of a fresh clone).
_STUCK_RIGHT, _RIGHT_POS, _RIGHT_NEG = np.int64(STUCK_RIGHT), np.int64(RIGHT_POS), np.int64(RIGHT_NEG)
_STUCK_LEFT, _LEFT_POS, _LEFT_NEG = np.int64(STUCK_LEFT), np.int64(LEFT_POS), np.int64(LEFT_NEG)
_ORDER_H, _ORDER_HDOT = np.int64(0), np.int64(1)
MAX_EVENTS_PER_STEP = 64
MAX_PHASE_PER_STEP = 0.5      # rad: the fastest mode turns at most this far in one fixed step

# Layout of the packed arrays of a Plant (N = 2n states, n forces). Every affine map of
# z = [y (N), f (n), 1] is a column m of ``aff`` (stored transposed, aff[r, :, m], so that the
# fixed step evaluates all its outputs in one vectorisable pass):
#   m = 0..N−1      y(dt) = Φ y + Γ B f + Γ c      (the fixed step)
#   m = N+k         h_k(0)   event functions, valid while ≥ 0, k = 0, 1
#   m = N+2+k       h_k(dt)
#   m = N+4+k       ḣ_k(0)
#   m = N+6+k       ḣ_k(dt)
#   m = N+8..2N+7   ẏ = A y + B f + c                (the rate)
#   m = 2N+8+k      b_k, coefficients of [|y|, |f|, 1]: a bound of |h_k(t) − h_k(0)| over the step
#                   (:func:`recepfl.simulation.far_bounds`, read by :func:`fixed_step`)
# modal rows 0..N−1: V (eigenvectors as columns), N..2N−1: V⁻¹, 2N: eigenvalues λ,
#                   2N+1+k: ev_c_k V (the event functions in modal coordinates),
#                   2N+3: φ_j(h), 2N+4: e^{λ_j h}, 2N+5: max(1, e^{Re λ_j h}) (the whole fixed step
#                   h of a step with an event or a turning point: :func:`fill_step_constants`)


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


@numba.njit(cache=True)
def fill_step_constants(modal, h):
    """Rows 2N+3 … 2N+5 of ``modal`` (layout above): φ_j(h), e^{λ_j h} and the growth bound
    max(1, e^{Re λ_j h}) of every region, the values :func:`_advance` computes at the start of a
    whole step — by the same expressions, so the same numbers bit for bit. A flagged step (an event
    or a turning point, ~0.5 % of the steps of a hit) spent ~1 µs of its ~2 µs on these 18
    exponentials and 30 other calls of libm for its 6 modes."""
    N = modal.shape[2]
    for r in range(modal.shape[0]):
        for j in range(N):
            lam = modal[r, 2 * N, j]
            modal[r, 2 * N + 3, j] = _phi(lam, h)
            modal[r, 2 * N + 4, j] = np.exp(lam * h)
            modal[r, 2 * N + 5, j] = max(1.0, math.exp(lam.real * h))


@numba.njit(cache=True, inline="always")
def _affine(aff, r, m, y, f):
    """Affine map m of region r (see the layout above) applied to [y, f, 1]."""
    N = y.shape[0]
    n = f.shape[0]
    s = aff[r, N + n, m]
    for i in range(N):
        s += aff[r, i, m] * y[i]
    for i in range(n):
        s += aff[r, N + i, m] * f[i]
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
def _root(lam, beta, h0, a, b, order, sign, ga, gb):
    """Bracketed root of g = sign·h^(order)(t), g(a) ≥ 0 > g(b) (Illinois regula falsi).

    ``ga``, ``gb``: g at the ends when the caller has them (the same numbers), else NaN.
    Returns the end of the final bracket on the g < 0 side (the event has happened there),
    the bracket being a few ulp of t wide.
    """
    if math.isnan(ga):
        ga = sign * _h_analytic(lam, beta, h0, a, order)
    if math.isnan(gb):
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
    h0 = _affine(p.aff, stuck, N, y, f)       # ε|f_K| − λ
    h1 = _affine(p.aff, stuck, N + 1, y, f)   # λ + ε|f_K|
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
            return _decide(p, y, f, _STUCK_RIGHT, _RIGHT_POS, _RIGHT_NEG)
        y[xi] = -p.gap_left
        if y[vi] < 0:
            return LEFT_NEG
        y[vi] = 0.0
        return _decide(p, y, f, _STUCK_LEFT, _LEFT_POS, _LEFT_NEG)
    if r == RIGHT_POS or r == RIGHT_NEG:
        if k == 0:
            y[vi] = 0.0
            return _decide(p, y, f, _STUCK_RIGHT, _RIGHT_POS, _RIGHT_NEG)
        y[xi] = p.gap_right
        return OPEN
    if r == LEFT_POS or r == LEFT_NEG:
        if k == 0:
            y[vi] = 0.0
            return _decide(p, y, f, _STUCK_LEFT, _LEFT_POS, _LEFT_NEG)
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
        return _decide(p, y, f, _STUCK_RIGHT, _RIGHT_POS, _RIGHT_NEG)
    if x < -p.gap_left or (x == -p.gap_left and v < 0):
        if v > 0:
            return LEFT_POS
        if v < 0:
            return LEFT_NEG
        return _decide(p, y, f, _STUCK_LEFT, _LEFT_POS, _LEFT_NEG)
    return OPEN


@numba.njit(cache=True, inline="always")
def _h_at(beta, h0, phis):
    """h(t) of :func:`_h_analytic` (order 0) from φ_j(t) computed once for both event functions."""
    s = 0.0
    for j in range(phis.shape[0]):
        s += (beta[j] * phis[j]).real
    return h0 + s


@numba.njit(cache=True)
def _advance(p, y, r, f, T):
    """Advance y in place over T with constant f, locating every event; returns the region.

    φ_j(t), e^{λ_j t} and the growth bound of :func:`_stays_positive` at the end of the
    (remaining) step are computed once for both event functions and the advance (the same
    numbers :func:`_h_analytic` computes, so the same results: 6 instead of 48 evaluations of
    φ on a rig of 3 DOFs, most of the time of a step with a turning point).
    """
    N = y.shape[0]
    n = p.n
    tid = numba.get_thread_id()
    aff = p.aff        # bound once: numba reference-counts the arrays of a tuple at every use
    modal = p.modal
    ydot = p.work[tid, 0]
    grow = p.work[tid, 1]
    gamma = p.cwork[tid, 0]
    beta = p.cwork[tid, 1]
    phis = p.cwork[tid, 2]
    exps = p.cwork[tid, 3]
    t_left = T
    for count in range(MAX_EVENTS_PER_STEP + 1):
        lam = modal[r, 2 * N]
        for i in range(N):
            ydot[i] = _affine(aff, r, N + 8 + i, y, f)
        for i in range(N):
            g = 0j
            for j in range(N):
                g += modal[r, N + i, j] * ydot[j]
            gamma[i] = g
        t_ev = math.inf
        k_ev = -1
        have_phi = False
        have_exp = False
        whole = t_left == p.h       # the constants of a whole step are the plant's (fill_step_constants)
        if p.nonlinear and count < MAX_EVENTS_PER_STEP:
            for j in range(N):
                phis[j] = modal[r, 2 * N + 3, j] if whole else _phi(lam[j], t_left)
            have_phi = True
            for k in range(2):
                h0 = _affine(aff, r, N + k, y, f)
                d0 = _affine(aff, r, N + 4 + k, y, f)
                for j in range(N):
                    beta[j] = modal[r, 2 * N + 1 + k, j] * gamma[j]
                t_hit = math.inf
                if h0 < 0:
                    # invalid at the start: the held force has just changed and the friction
                    # band no longer holds the stuck mass (or the caller's region was wrong)
                    t_hit = 0.0
                else:
                    h1 = _h_at(beta, h0, phis)
                    if h1 < 0:
                        t_hit = _root(lam, beta, h0, 0.0, t_left, _ORDER_H, 1.0, h0, h1)   # h(0) = h0 exactly (φ(0) = 0)
                    elif d0 < 0:
                        if not have_exp:
                            for j in range(N):
                                if whole:
                                    exps[j] = modal[r, 2 * N + 4, j]
                                    grow[j] = modal[r, 2 * N + 5, j].real
                                else:
                                    exps[j] = np.exp(lam[j] * t_left)
                                    grow[j] = max(1.0, math.exp(lam[j].real * t_left))
                            have_exp = True
                        d1 = 0.0                       # ḣ(t_left), :func:`_h_analytic` order 1
                        bound = 0.0                    # :func:`_stays_positive`
                        for j in range(N):
                            d1 += (beta[j] * exps[j]).real
                            bound += abs(beta[j] * lam[j]) * grow[j]
                        stays = h0 > 0 and h0 + d0 * t_left - 0.5 * bound * t_left * t_left > 0
                        if d1 > 0 and not stays:
                            # h dips and recovers: find its minimum, see whether it crosses
                            tm = _root(lam, beta, h0, 0.0, t_left, _ORDER_HDOT, -1.0, math.nan, math.nan)
                            hm = _h_analytic(lam, beta, h0, tm, _ORDER_H)
                            tol = 1e-10 * max(abs(h0), abs(h1), abs(d0) * t_left)
                            if hm < -tol:
                                t_hit = _root(lam, beta, h0, 0.0, tm, _ORDER_H, 1.0, h0, hm)
                if t_hit < t_ev:
                    t_ev = t_hit
                    k_ev = k
        t_go = t_left if k_ev < 0 else min(t_ev, t_left)
        if t_go > 0:
            xd = y[p.dof]
            vd = y[n + p.dof]
            # φ_j(t_go) γ_j once per mode (beta is free again)
            if have_phi and t_go == t_left:
                for j in range(N):
                    beta[j] = phis[j] * gamma[j]
            else:
                for j in range(N):
                    beta[j] = _phi(lam[j], t_go) * gamma[j]
            for i in range(N):
                s = 0.0
                for j in range(N):
                    s += (modal[r, i, j] * beta[j]).real
                y[i] += s
            if r == STUCK_RIGHT or r == STUCK_LEFT:
                y[p.dof] = xd
                y[n + p.dof] = vd
        if k_ev < 0:
            return r
        if t_go > 0:
            r = _switch(p, y, r, np.int64(k_ev), f)
        else:
            # invalid from the start (a force change released a stuck mass, or the state and the
            # region disagree after an event overflow or a wrong region from the caller):
            # classify the state as it is, without setting anything
            r_new = _region_of(p, y, f)
            r = r_new if r_new != r else _switch(p, y, r, np.int64(k_ev), f)
        t_left -= t_go
        if t_left <= 0:
            return r
    return r


@numba.njit(cache=True, inline="always")
def fixed_step(aff, nonlinear, r, y, force, out, N, n, forced):
    """One step of the precomputed length ``plant.h`` on the unpacked arrays, taken when no event
    function can come near zero inside it (the common step far from the gaps).

    For compiled loops that step the plant many times. Before the loop::

        aff, nonlinear, fast, out = stepper_arrays(plant, dt)
        N, n = len(ytok), len(ftok)          # ytok, ftok = size_tokens(n), passed from Python

    and each step::

        if not (fast and fixed_step(aff, nonlinear, region, y, force, out, N, n, forced)):
            region = plant_step_called(plant, y, region, force, dt)

    The step evaluates y(h) and the event values h_k(0) together, and beside them the bound
    b_k ≥ max over the step of |h_k(t) − h_k(0)| of :func:`recepfl.simulation.far_bounds`
    (columns 2N+8, 2N+9 of ``aff``: coefficients of |y|, |f| and 1). When h_k(0) > b_k for both
    events, neither can reach zero inside the step, which is then affine: y ← y(h). Otherwise it
    returns False without touching y, and :func:`plant_step_called` takes the step with every
    event value (:func:`checked_step`) and, where that flags it, locates the events. On the
    3-DOF reference rig ~97 % of a closed-loop hit's steps are far, and such a step evaluates 8
    of the 14 affine outputs (70 → 58 ns a step for the whole loop, load 1; the outputs four at a time in
    local sums gained ~2 ns a step for ~1 s more compile of a fresh clone: left out).

    ``forced``: the indices of the entries of ``force`` that may be non-zero, in increasing
    order (a tuple from Python, e.g. the hammer and the actuated DOFs; ``range(n)`` for any
    force): the others are exact zeros, whose products add nothing (skipping them leaves every
    sum as it was).

    No :class:`Plant` tuple is bound in the step: numba reference-counts every array of a
    tuple it binds, and of an inlined function's array arguments when the function is more
    than one level deep (~14 atomic operations a step); the sizes as compile-time constants
    let LLVM unroll the loops. y(h) is the same products in the same order as
    :func:`checked_step` (the same bits); a step that :func:`checked_step` would hand to the
    event location for a turning point of an event function that stays positive is now taken
    here, the same exact solution by another rounding (the modal form, ~1e-16 apart).

    Returns
    -------
    True when y was advanced, False when an event function may reach zero in the step (y left
    as it was).
    """
    B = 2 * N + 8  # the bounds b_0, b_1
    b0 = aff[r, N + n, B]
    b1 = aff[r, N + n, B + 1]
    for i in range(N):
        ay = abs(y[i])
        b0 += aff[r, i, B] * ay
        b1 += aff[r, i, B + 1] * ay
    for i in forced:
        af = abs(force[i])
        b0 += aff[r, N + i, B] * af
        b1 += aff[r, N + i, B + 1] * af
    M = N + 2      # y(h) and h_0(0), h_1(0)
    for m in range(M):
        out[m] = aff[r, N + n, m]
    for i in range(N):
        yi = y[i]
        for m in range(M):
            out[m] += aff[r, i, m] * yi
    for i in forced:
        fi = force[i]
        for m in range(M):
            out[m] += aff[r, N + i, m] * fi
    if nonlinear:
        if not (out[N] > b0 and out[N + 1] > b1):   # also False for a NaN bound
            return False
    for i in range(N):
        y[i] = out[i]
    return True


@numba.njit(cache=True, inline="always")
def checked_step(aff, nonlinear, r, y, force, out, N, n, forced):
    """One event-free step of the precomputed length ``plant.h`` with every event value: y(h) and
    h(0), h(h), ḣ(0), ḣ(h) of both event functions (``aff`` layout above) evaluated at once.
    Arguments as :func:`fixed_step`.

    Returns
    -------
    True when y was advanced (no event can happen inside the step), False when the step has a
    crossing, an invalid start or a dip and return of an event function: y is left as it
    was, for :func:`_advance` to advance it locating the events.
    """
    # the affine product below is fixed_step's with more outputs, written out again on purpose: as a
    # shared helper it would be inlined two levels deep into the kernels, where numba reference-counts
    # its array arguments on every step (see fixed_step)
    M = N + 8      # for a linear plant the event columns are constants, computed but not read
    for m in range(M):
        out[m] = aff[r, N + n, m]
    for i in range(N):
        yi = y[i]
        for m in range(M):
            out[m] += aff[r, i, m] * yi
    for i in forced:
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
    """One step of the precomputed length p.h (see :func:`plant_step`): :func:`fixed_step`, else
    :func:`checked_step`, else the events located. The same steps as a compiled loop's
    ``fixed_step`` + ``plant_step_called`` (the same bits)."""
    n = force.shape[0]
    N = y.shape[0]
    out = p.work[numba.get_thread_id(), 0]
    if fixed_step(p.aff, p.nonlinear, r, y, force, out, N, n, range(n)):
        return r
    if checked_step(p.aff, p.nonlinear, r, y, force, out, N, n, range(n)):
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
    if dt == plant.dt and plant.substeps == 1:
        return _fixed_step(plant, y, region, force)
    return plant_step_called(plant, y, region, force, dt)


@numba.njit(cache=True)
def plant_step_called(plant, y, region, force, dt):
    """:func:`plant_step` as a call, not inlined (the slow path beside :func:`fixed_step`).

    The one implementation of the step (:func:`plant_step` inlines only its common case, one
    precomputed step); one inlined copy of the fixed step, in the loop over the substeps, so
    that it compiles once (each compiled caller re-optimises the plant code linked into it).
    """
    p = plant
    r = region
    if dt != p.dt:
        m = max(1, int(math.ceil(dt / p.h * (1.0 - 1e-12))))
        for _ in range(m):
            r = _advance(p, y, r, force, dt / m)
        return r
    for _ in range(p.substeps):
        r = _fixed_step(p, y, r, force)
    return r


@numba.njit(cache=True)
def stepper_arrays(plant, dt):
    """(aff, nonlinear, fast, out) of :func:`fixed_step`, unpacked once before a loop: ``fast`` is
    True when steps of ``dt`` are the precomputed step without substeps, ``out`` the scratch."""
    return plant.aff, plant.nonlinear, dt == plant.dt and plant.substeps == 1, np.empty(plant.aff.shape[2])


def forced_dofs(*indices) -> tuple:
    """The ``forced`` argument of :func:`fixed_step`: the sorted distinct 0-based force indices
    (ints or arrays of them) that may be non-zero."""
    return tuple(sorted({int(i) for group in indices for i in np.atleast_1d(group)}))


def size_tokens(n: int) -> tuple[tuple, tuple]:
    """(ytok, ftok) for a rig of ``n`` DOFs: tuples of 2n and n zeros passed to a compiled loop,
    whose lengths numba compiles in as constants (``N, n = len(ytok), len(ftok)``: one
    specialisation of the loop per rig size, the loops of :func:`fixed_step` unrolled)."""
    return (0,) * (2 * n), (0,) * n



region_of_compiled = _region_of
"""The region code of a state for compiled callers: ``region_of_compiled(plant, y, force)``."""
