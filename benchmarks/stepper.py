"""An independent numba stepper of the closed-loop gap rig: the yardstick of the kernel benchmark.

Written for the benchmark from the model of docs/simulation.md, sharing no code with
recepfl.simulation or recepfl.closedloop (only the rig's M, C, K, gap, k2, ε and the
controller's gains are taken as data). The method differs on purpose:

* per region r the step propagators P_r(τ) = e^{A_r τ} and Q_r(τ) = ∫₀^τ e^{A_r s} ds [B_r | c_r]
  are tabulated for τ = dt/2^j, j = 0 … LEVELS (one ``expm`` of an augmented matrix each);
* a step is y ← P(dt) y + Q(dt) [f; 1]; its end state is tested against the region directly
  (the sign of x ∓ g, of ẋ, the friction band of a stuck mass), for the sliding regions on the
  four scalars x, ẋ of DOF d at both ends (inline, no arrays passed: numba reference-counts the
  arrays passed to a function, which cost ~80 ns a step when the test took the state vectors);
  only when the test fails is the step split into halves, recursively (an explicit stack, in a
  function of its own), down to dt/2^(LEVELS − 4) (≈ 1e-16 s at 10 kHz), where the crossing is
  taken, the switched quantity set exactly (x = ±g or ẋ = 0) and the region decided by the sign
  of the acceleration it would have;
* the time left after a crossing is covered by the untaken halves, in the new region.

A turning point of x near a gap inside a step (the gap touched and left within 0.1 ms) is
caught by a bound on the excursion (|ẋ| dt); a double crossing of another kind inside one
step is not looked for. The control law is the ideal sampled loop of the study: x_k sampled,
ẋ_k by the backward difference, u = Kx x + Kv ẋ + the gap force of eqs (7)–(8) cancelled
at row ``cancel_row``, held over the sample.
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.linalg

LEVELS = 44   # halvings tabulated; a crossing is taken on a piece of dt/2^(LEVELS − 4) or less
OPEN, R_POS, R_NEG, L_POS, L_NEG, S_RIGHT, S_LEFT = range(7)


def tables(M, C, K, d, k2, eps, g1, g2, dt):
    """Propagators (7, LEVELS+1, N, N) and inputs (7, LEVELS+1, N, n+1) of the seven regions."""
    n = M.shape[0]
    N = 2 * n
    Mi = np.linalg.inv(M)
    e = np.zeros(n)
    e[d] = 1.0
    A = np.zeros((7, N, N))
    B = np.zeros((7, N, n + 1))          # [B | c]
    for r, (kk, x0) in {OPEN: (0.0, 0.0), R_POS: (k2 * (1 + eps), g2), R_NEG: (k2 * (1 - eps), g2),
                        L_POS: (k2 * (1 - eps), -g1), L_NEG: (k2 * (1 + eps), -g1)}.items():
        Kr = K + kk * np.outer(e, e)
        A[r, :n, n:] = np.eye(n)
        A[r, n:, :n] = -Mi @ Kr
        A[r, n:, n:] = -Mi @ C
        B[r, n:, :n] = Mi
        B[r, n:, n] = Mi @ e * kk * x0
    # stuck: the acceleration of DOF d is held at zero by the friction force (a projection)
    proj = np.eye(n) - np.outer(Mi @ e, e) / Mi[d, d]
    for r in (S_RIGHT, S_LEFT):
        A[r, :n, n:] = np.eye(n)
        A[r, d, n + d] = 0.0
        A[r, n:, :n] = -proj @ Mi @ K
        A[r, n:, n:] = -proj @ Mi @ C
        B[r, n:, :n] = proj @ Mi
        A[r, n + d] = 0.0
        B[r, n + d] = 0.0
        # the spring force k2 (x − x0) is balanced by the friction: it drops out of the others
    P = np.zeros((7, LEVELS + 1, N, N))
    Q = np.zeros((7, LEVELS + 1, N, n + 1))
    for r in range(7):
        big = np.zeros((N + n + 1, N + n + 1))
        big[:N, :N] = A[r]
        big[:N, N:] = B[r]
        for j in range(LEVELS + 1):
            E = scipy.linalg.expm(big * (dt / 2**j))
            P[r, j] = E[:N, :N]
            Q[r, j] = E[:N, N:]
    return P, Q, Mi


@numba.njit(cache=True, inline="always")
def _gap(x, v, g1, g2, k2, eps):
    # eqs (7)–(8) written again on purpose: the yardstick shares no code with recepfl
    if x >= g2:
        fk = k2 * (x - g2)
    elif x <= -g1:
        fk = k2 * (x + g1)
    else:
        return 0.0
    return fk + eps * abs(fk) * (1.0 if v > 0 else (-1.0 if v < 0 else 0.0))


@numba.njit(cache=True)
def _accel_d(Mi, K, C, y, f, d, fnl):
    """ẍ_d with the gap force fnl at DOF d."""
    n = f.shape[0]
    acc = 0.0
    for i in range(n):
        s = f[i]
        for j in range(n):
            s -= K[i, j] * y[j] + C[i, j] * y[n + j]
        if i == d:
            s -= fnl
        acc += Mi[d, i] * s
    return acc


@numba.njit(cache=True)
def _settle(Mi, K, C, y, f, d, right, g1, g2, k2, eps):
    """Region of a mass at rest (ẋ = 0) on a closed gap: slide + or −, or stick."""
    x = y[d]
    fk = k2 * (x - g2) if right else k2 * (x + g1)
    if _accel_d(Mi, K, C, y, f, d, fk + eps * abs(fk)) > 0:
        return R_POS if right else L_POS
    if _accel_d(Mi, K, C, y, f, d, fk - eps * abs(fk)) < 0:
        return R_NEG if right else L_NEG
    return S_RIGHT if right else S_LEFT


@numba.njit(cache=True, inline="always")
def _slides(r, x0, v0, x, v, g1, g2, span):
    """True when a piece from (x0, v0) to (x, v) of DOF d stayed in the sliding region r.

    Scalars only: it is evaluated every step, and numba reference-counts the arrays passed to a
    function (~80 ns a step when this test took the state vectors).
    """
    if r == OPEN:   # on an edge it just left (x = g, moving away) counts as open
        if not (-g1 < x < g2 or (x == g2 and v <= 0) or (x == -g1 and v >= 0)):
            return False
        if v0 * v < 0:   # a turning point inside: could it have touched a gap?
            reach = max(abs(v0), abs(v)) * span
            return max(x0, x) + reach < g2 and min(x0, x) - reach > -g1
        return True
    if r == R_POS:     # moving into the closed gap: it ends when ẋ reverses
        return v > 0
    if r == L_NEG:
        return v < 0
    if r == R_NEG:
        return v < 0 and x > g2
    return v > 0 and x < -g1     # L_POS


@numba.njit(cache=True)
def _valid(r, y0, y1, f, d, n, g1, g2, k2, eps, Mi, K, C, span):
    """True when the piece from y0 to y1 stayed in region r."""
    if r != S_RIGHT and r != S_LEFT:
        return _slides(r, y0[d], y0[n + d], y1[d], y1[n + d], g1, g2, span)
    return _settle(Mi, K, C, y1, f, d, r == S_RIGHT, g1, g2, k2, eps) == r


@numba.njit(cache=True)
def _switch(r, y, f, d, n, g1, g2, k2, eps, Mi, K, C):
    r_new = _switch_to(r, y, f, d, n, g1, g2, k2, eps, Mi, K, C)
    if r_new == S_RIGHT or r_new == S_LEFT:
        y[n + d] = 0.0
    return r_new


@numba.njit(cache=True)
def _switch_to(r, y, f, d, n, g1, g2, k2, eps, Mi, K, C):
    x, v = y[d], y[n + d]
    if r == OPEN:
        if x >= g2:
            y[d] = g2
            return R_POS if v > 0 else _settle(Mi, K, C, y, f, d, True, g1, g2, k2, eps)
        if x <= -g1:
            y[d] = -g1
            return L_NEG if v < 0 else _settle(Mi, K, C, y, f, d, False, g1, g2, k2, eps)
        return OPEN   # a touch caught by the excursion bound that did not happen
    right = r == R_POS or r == R_NEG or r == S_RIGHT
    edge = g2 if right else -g1
    if (right and x <= g2 and v < 0) or (not right and x >= -g1 and v > 0):
        y[d] = edge      # moving out of the closed gap: it opens
        return OPEN
    if r == S_RIGHT or r == S_LEFT:
        return _settle(Mi, K, C, y, f, d, right, g1, g2, k2, eps)
    y[n + d] = 0.0
    return _settle(Mi, K, C, y, f, d, right, g1, g2, k2, eps)


@numba.njit(cache=True, inline="always")
def _piece(P, Q, r, j, y, f, out):
    N = y.shape[0]
    n = f.shape[0]
    for i in range(N):
        s = Q[r, j, i, n]
        for k in range(N):
            s += P[r, j, i, k] * y[k]
        for k in range(n):
            s += Q[r, j, i, k] * f[k]
        out[i] = s


@numba.njit(cache=True)
def _subdivide(P, Q, Mi, K, C, r, y, y1, f, d, g1, g2, k2, eps, dt, stack):
    """A step whose end state left region r: halves, recursively, until the crossing is taken.

    Returns the region at the end of the step, or −1 when no region accepts the state.
    """
    n = f.shape[0]
    sp = 0
    stack[sp] = 1
    stack[sp + 1] = 1
    sp += 2
    pieces = 0
    while sp > 0:
        sp -= 1
        pieces += 1
        if pieces > 100_000:
            return -1
        j = stack[sp]
        _piece(P, Q, r, j, y, f, y1)
        span = dt / 2.0**j
        if r != S_RIGHT and r != S_LEFT:
            ok = _slides(r, y[d], y[n + d], y1[d], y1[n + d], g1, g2, span)
        else:
            ok = _valid(r, y, y1, f, d, n, g1, g2, k2, eps, Mi, K, C, span)
        if ok:
            for i in range(y.shape[0]):
                y[i] = y1[i]
        elif j >= LEVELS - 4:  # (shorter pieces may not move x by an ulp)
            for i in range(y.shape[0]):
                y[i] = y1[i]
            r = _switch(r, y, f, d, n, g1, g2, k2, eps, Mi, K, C)
        else:
            stack[sp] = j + 1
            stack[sp + 1] = j + 1
            sp += 2
    return r


@numba.njit(cache=True)
def run(P, Q, Mi, K, C, d, g1, g2, k2, eps, dt, Kx, Kv, cancel, f_ext, hammer, x_out):
    """One hit of the sampled closed loop (single actuator at DOF 0); x_out (T, n) filled.

    Returns the final region, or −1 − k when no region accepts the state in step k.
    """
    T, n = x_out.shape
    N = 2 * n
    y = np.zeros(N)
    y1 = np.zeros(N)
    prev = np.zeros(n)
    f = np.zeros(n)
    stack = np.zeros(2 * LEVELS + 2, dtype=np.int64)
    r = OPEN
    inv_dt = 1.0 / dt
    for k in range(T):
        u = 0.0
        for i in range(n):
            xi = y[i]
            x_out[k, i] = xi
            u += Kx[i] * xi + Kv[i] * ((xi - prev[i]) * inv_dt)
        if cancel:
            u += _gap(y[d], (y[d] - prev[d]) * inv_dt, g1, g2, k2, eps)
        for i in range(n):
            prev[i] = y[i]
            f[i] = 0.0
        f[hammer] = f_ext[k]
        f[0] += u
        # the whole step first; only a step that leaves its region is subdivided
        _piece(P, Q, r, 0, y, f, y1)
        if r != S_RIGHT and r != S_LEFT:
            ok = _slides(r, y[d], y[n + d], y1[d], y1[n + d], g1, g2, dt)
        else:
            ok = _valid(r, y, y1, f, d, n, g1, g2, k2, eps, Mi, K, C, dt)
        if ok:
            for i in range(N):
                y[i] = y1[i]
        else:
            r = _subdivide(P, Q, Mi, K, C, r, y, y1, f, d, g1, g2, k2, eps, dt, stack)
            if r < 0:
                return -1 - k
    return r
