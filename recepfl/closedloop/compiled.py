"""The compiled loop kernels: one hit of the sampled loop (generic, filtered and flat), one hit
of a plant with the feedback folded in (numba; a numpy call per step costs ~10 µs, a compiled
step well under a µs).

The kernels repeat their tails (the force of a sample from the hammer and the actuators,
the plant's step, the divergence test; the two sampled ones also the record's statistics,
``stats``, held to ``hits.record_stats`` by ``test_kernel_record_stats_are_those_of_the_records``)
and the flat kernel repeats the generic kernel's
arithmetic, on purpose: a speed specialisation. The shared tail as an inlined numba function
(``inline="always"``, taking the plant, the arrays and the force) made the flat kernel 52 →
159 ns a step (numba reference-counts the array arguments of an inlined function at every
call), and as a called function it costs a call with a dozen arrays per step. Change them
together; ``tests/test_closedloop.py::test_flat_kernel_equals_generic_kernel`` holds the flat
and the generic kernel equal bit for bit. For the same reason the generic kernel writes out its
three state-space steps (pre, post and actuator blocks) in the loop instead of calling one
helper for them (148 → 111 ns a step with a velocity filter). The filtered kernel (a filter
per sensor channel, static post and actuator blocks: the loop as built of ``make report``) runs
the pre block channel by channel with its sizes compile-time constants, the generic kernel's
sums less their exact zeros (111 → 73 ns a step); ``test_filtered_kernel_equals_generic_kernel``
holds the two equal bit for bit.
"""

from __future__ import annotations

import numba
import numpy as np

from ..simulation import fixed_step, plant_step_called, stepper_arrays


@numba.njit(cache=True, inline="always")
def _gap_force(x, v, gap_left, gap_right, k2, eps):
    """f_K + f_C of eqs (7)–(8): the numba copy of :func:`recepfl.nonlinear.gap_stiffness_force` +
    :func:`~recepfl.nonlinear.gap_friction_force` for the sampled loop's kernels (a speed
    specialisation: a numpy call per step costs ~10 µs), held equal to them by
    ``tests/test_nonlinear.py::test_compiled_force_law_is_the_force_law``."""
    if x >= gap_right:
        fk = k2 * (x - gap_right)
    elif x <= -gap_left:
        fk = k2 * (x + gap_left)
    else:
        return 0.0
    sv = 1.0 if v > 0 else (-1.0 if v < 0 else 0.0)
    return fk + eps * abs(fk) * sv

@numba.njit(cache=True)
def _store_stats(stats, xmax, xmin, umax, umin, early, final):
    """``stats`` of a sampled kernel (layout: :func:`_sampled_kernel`) from what its loop kept:
    once a hit, after the loop (the per-step updates stay written out in each kernel)."""
    n = early.shape[0]
    stats[0] = xmax
    stats[1] = xmin
    stats[2] = umax
    stats[3] = umin
    for i in range(n):
        stats[4 + i] = early[i]
        stats[4 + n + i] = final[i]


@numba.njit(cache=True)
def _sampled_kernel(plant, region, f_ext, hammer_dof, actuated, Ap, Bp, Cp, Dp, law, Aq, Bq, Cq, Dq,
                    As, Bs, Cs, Ds, cancel_row, nl, force_limit, noise, dt, bound, x_out, u_out, forced, ytok, ftok,
                    atok, stats):
    """One hit of the sampled loop; returns (steps done, saturated, max |demand|).

    ``stats`` (4 + 2n,) receives what the caller would otherwise reduce the records to (a pass
    over 16 MB of records per case at 10 s, ≈ 1.4 ms CPU in numpy, strided): max and min of
    x at DOF ``nl[0]`` and of u over the samples recorded, then the peak |x_i| of each DOF over
    the first and over the last tenth of the record (:func:`recepfl.closedloop.hits.record_stats`
    computes the same from the records).

    The state-space steps of the pre, post and actuator blocks are written out in the loop
    (out = C state + D inp, state ← A state + B inp), not called: a numba function taking the
    block's arrays costs their reference counting at every call, and inlined (``inline="always"``)
    even more; a loop with a 1st-order velocity filter and a force limit went from 148 to 111 ns
    a step (the same results bit for bit; load 11 on 2 cores).
    """
    # 2n, n and the number of actuators as compile-time constants (as in _static_kernel)
    N = len(ytok)
    n = len(ftok)
    na = len(atok)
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
    aff, nonlinear, fast, out = stepper_arrays(plant, dt)
    # the record's statistics (hits.record_stats): the extremes of x_d and u, the peaks of |x_i|
    # in the first and the last tenth of the record
    dn = int(nl[0])
    tenth = max(steps // 10, 1)
    late = steps - tenth
    xmax = -np.inf
    xmin = np.inf
    umax = -np.inf
    umin = np.inf
    early = np.zeros(n)
    final = np.zeros(n)
    done = steps
    for k in range(steps):
        for i in range(n):
            x_out[k, i] = y[i]
            meas[i] = y[i]
        xd = y[dn]
        xmax = max(xmax, xd)
        xmin = min(xmin, xd)
        if k < tenth:
            for i in range(n):
                early[i] = max(early[i], abs(y[i]))
        if k >= late:
            for i in range(n):
                final[i] = max(final[i], abs(y[i]))
        if noisy:
            for i in range(n):
                meas[i] += noise[k, i]
        for i in range(sig.shape[0]):
            acc = 0.0
            for j in range(p.shape[0]):
                acc += Cp[i, j] * p[j]
            for j in range(meas.shape[0]):
                acc += Dp[i, j] * meas[j]
            sig[i] = acc
        for i in range(p.shape[0]):
            acc = 0.0
            for j in range(p.shape[0]):
                acc += Ap[i, j] * p[j]
            for j in range(meas.shape[0]):
                acc += Bp[i, j] * meas[j]
            sp[i] = acc
        for i in range(p.shape[0]):
            p[i] = sp[i]
        for r in range(na):
            acc = 0.0
            for j in range(2 * n):
                acc += law[r, j] * sig[j]
            w[r] = acc
        if cancel_row >= 0:
            d = int(nl[0])
            w[cancel_row] += _gap_force(sig[d], sig[n + d], nl[1], nl[2], nl[3], nl[4])
        if post_dynamic:
            for i in range(ucmd.shape[0]):
                acc = 0.0
                for j in range(q.shape[0]):
                    acc += Cq[i, j] * q[j]
                for j in range(w.shape[0]):
                    acc += Dq[i, j] * w[j]
                ucmd[i] = acc
            for i in range(q.shape[0]):
                acc = 0.0
                for j in range(q.shape[0]):
                    acc += Aq[i, j] * q[j]
                for j in range(w.shape[0]):
                    acc += Bq[i, j] * w[j]
                sq[i] = acc
            for i in range(q.shape[0]):
                q[i] = sq[i]
        else:  # a static block (no filter, no delay): a plain gain, much cheaper
            for i in range(ucmd.shape[0]):
                acc = 0.0
                for j in range(w.shape[0]):
                    acc += Dq[i, j] * w[j]
                ucmd[i] = acc
        for r in range(na):
            demand = max(demand, abs(ucmd[r]))
            usat[r] = ucmd[r]
            if force_limit > 0 and abs(ucmd[r]) > force_limit:
                saturated = True
                usat[r] = force_limit if ucmd[r] > 0 else -force_limit
        if act_dynamic:
            for i in range(fact.shape[0]):
                acc = 0.0
                for j in range(a.shape[0]):
                    acc += Cs[i, j] * a[j]
                for j in range(usat.shape[0]):
                    acc += Ds[i, j] * usat[j]
                fact[i] = acc
            for i in range(a.shape[0]):
                acc = 0.0
                for j in range(a.shape[0]):
                    acc += As[i, j] * a[j]
                for j in range(usat.shape[0]):
                    acc += Bs[i, j] * usat[j]
                sa[i] = acc
            for i in range(a.shape[0]):
                a[i] = sa[i]
        else:
            for i in range(fact.shape[0]):
                acc = 0.0
                for j in range(usat.shape[0]):
                    acc += Ds[i, j] * usat[j]
                fact[i] = acc
        u_out[k] = fact[0]
        umax = max(umax, fact[0])
        umin = min(umin, fact[0])
        # only the hammer and actuated entries of the force are ever non-zero
        force[hammer_dof] = f_ext[k]
        for r in range(na):
            if actuated[r] == hammer_dof:
                force[hammer_dof] += fact[r]
            else:
                force[actuated[r]] = fact[r]
        if not (fast and fixed_step(aff, nonlinear, region, y, force, out, N, n, forced)):
            region = plant_step_called(plant, y, region, force, dt)
        for i in range(n):
            if not (abs(y[i]) < bound):  # also catches NaN
                done = k + 1
        if done < steps:
            break
    _store_stats(stats, xmax, xmin, umax, umin, early, final)
    return done, saturated, demand

@numba.njit(cache=True)
def _filtered_kernel(plant, region, f_ext, hammer_dof, actuated, pre, law, Dq, Ds, cancel_row, nl,
                     force_limit, noise, dt, bound, x_out, u_out, forced, ytok, ftok, atok, stats, mtok):
    """:func:`_sampled_kernel` for a loop whose pre block filters each sensor channel on its own
    (the filter on the velocities or on the sensor signals) and whose post and actuator blocks
    are static (no command filter, delay or shaker): the loop as built of ``make report``.

    ``pre`` is the pre block split per channel (:func:`_channel_blocks`): for channel i its
    (m + 2, m + 1) matrix [[C_i D_i]; [A_i B_i]] (outputs x̂_i, v̂_i, then its m states; columns
    its states P_i, then its measurement), the n matrices flat one after the other. The sums of
    the generic kernel less its exact zero terms (the coefficients between channels), in the same
    order: a sum that starts at +0 never becomes −0, so an exact zero term (0 times a finite
    number) leaves it unchanged, and the results are the generic kernel's bit for bit. 2n, n,
    the actuators and m are compile-time constants (``ytok``, ``ftok``, ``atok``, ``mtok``:
    tuples of that many zeros), so the per-channel sums are unrolled, and ``pre`` and the states
    are flat arrays whose offsets are constants: 111–113 → 72–73 ns a step on the loop as built,
    against 62 ns for the flat kernel of the ideal loop (79–81 ns with (n, m, m) arrays; load
    2–5). The tail (gains, saturator, force, plant step, ``stats``) is :func:`_static_kernel`'s.
    """
    N = len(ytok)
    n = len(ftok)
    na = len(atok)
    m = len(mtok)
    row = m + 1                  # a row of a channel's matrix
    size = (m + 2) * row         # a channel's matrix
    y = np.zeros(2 * n)
    state = np.zeros(n * m)      # channel i's states at i m … i m + m − 1
    new = np.zeros(m)
    sig = np.zeros(2 * n)
    w = np.zeros(na)
    usat = np.zeros(na)
    fact = np.zeros(na)
    force = np.zeros(n)
    noisy = noise.shape[0] == x_out.shape[0]
    saturated = False
    demand = 0.0
    steps = x_out.shape[0]
    aff, nonlinear, fast, out = stepper_arrays(plant, dt)
    # the record's statistics (hits.record_stats): the extremes of x_d and u, the peaks of |x_i|
    # in the first and the last tenth of the record
    dn = int(nl[0])
    tenth = max(steps // 10, 1)
    late = steps - tenth
    xmax = -np.inf
    xmin = np.inf
    umax = -np.inf
    umin = np.inf
    early = np.zeros(n)
    final = np.zeros(n)
    done = steps
    for k in range(steps):
        for i in range(n):
            xi = y[i]
            x_out[k, i] = xi
            if noisy:
                xi += noise[k, i]
            c = i * size
            e = i * m
            for o in range(2):      # x̂_i, v̂_i = C_i P_i + D_i meas_i
                acc = 0.0
                for s in range(m):
                    acc += pre[c + o * row + s] * state[e + s]
                sig[o * n + i] = acc + pre[c + o * row + m] * xi
            for r in range(m):      # P_i ← A_i P_i + B_i meas_i
                acc = 0.0
                for s in range(m):
                    acc += pre[c + (2 + r) * row + s] * state[e + s]
                new[r] = acc + pre[c + (2 + r) * row + m] * xi
            for r in range(m):
                state[e + r] = new[r]
        xd = y[dn]
        xmax = max(xmax, xd)
        xmin = min(xmin, xd)
        if k < tenth:
            for i in range(n):
                early[i] = max(early[i], abs(y[i]))
        if k >= late:
            for i in range(n):
                final[i] = max(final[i], abs(y[i]))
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
        umax = max(umax, fact[0])
        umin = min(umin, fact[0])
        force[hammer_dof] = f_ext[k]
        for r in range(na):
            if actuated[r] == hammer_dof:
                force[hammer_dof] += fact[r]
            else:
                force[actuated[r]] = fact[r]
        if not (fast and fixed_step(aff, nonlinear, region, y, force, out, N, n, forced)):
            region = plant_step_called(plant, y, region, force, dt)
        for i in range(n):
            if not (abs(y[i]) < bound):  # also catches NaN
                done = k + 1
        if done < steps:
            break
    _store_stats(stats, xmax, xmin, umax, umin, early, final)
    return done, saturated, demand


def _channel_blocks(blocks, n: int):
    """The pre block (Ap, Bp, Cp, Dp) of ``blocks`` split per sensor channel for
    :func:`_filtered_kernel`: (pre, m), ``pre`` (n (m + 2) (m + 1),) the n channels' matrices
    [[C_i D_i]; [A_i B_i]] flat (channel i: input i, outputs i and n + i, its states in their
    order in the block, padded with zero states to the largest count m); None when an output or
    a state of the block mixes channels.

    A state belongs to the channel whose input feeds it or whose outputs read it, and to that of
    every state it is coupled with in Ap; a state of no channel is never non-zero (fed by
    nothing, read by nothing) and is left out.
    """
    Ap, Bp, Cp, Dp = blocks[:4]
    ns = Ap.shape[0]
    if Bp.shape != (ns, n) or Cp.shape != (2 * n, ns) or Dp.shape != (2 * n, n):
        return None
    owner = np.full(ns, -1)
    for i in range(n):
        mine = (Bp[:, i] != 0) | (Cp[i] != 0) | (Cp[n + i] != 0)
        while True:  # and the states coupled with these, in either direction
            grown = mine | np.any(Ap[:, mine] != 0, axis=1) | np.any(Ap[mine] != 0, axis=0)
            if np.array_equal(grown, mine):
                break
            mine = grown
        if np.any(owner[mine] >= 0):
            return None
        owner[mine] = i
    states = [np.flatnonzero(owner == i) for i in range(n)]
    m = max(idx.size for idx in states)
    whole = np.block([[Cp, Dp], [Ap, Bp]])
    pre = np.zeros((n, m + 2, m + 1))
    for i, idx in enumerate(states):
        rows = np.concatenate([[i, n + i], 2 * n + idx])   # channel i's rows and columns of whole
        cols = np.concatenate([idx, [ns + i]])
        if np.any(np.delete(whole[rows], cols, axis=1) != 0):
            return None   # an output or state of channel i reads another channel
        pre[i, np.r_[0:2, 2:2 + idx.size][:, None], np.r_[0:idx.size, m]] = whole[np.ix_(rows, cols)]
    return pre.reshape(-1), m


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
                   force_limit, noise, dt, bound, x_out, u_out, forced, ytok, ftok, atok, stats):
    """:func:`_sampled_kernel` for a loop without filter, delay or actuator dynamics.

    ``stats``: as for :func:`_sampled_kernel`. The pre block is the plain backward difference (:func:`_is_differentiation`): x̂ = x_k,
    v̂ = Cp x_{k−1} + Dp x_k on the diagonals; post and actuator are the gains Dq, Ds. The
    same products and sums as the generic kernel minus its exact zeros (bit-identical
    results), written out flat, without helper calls and loops over the block shapes: about
    140 ns a step against 180 ns for the generic kernel on the same loop (and 260 ns when its
    helpers were inlined), the plant step alone being about 110 ns (RESULTS.md, simulate).
    """
    # 2n, n and the number of actuators as compile-time constants (simulation.size_tokens and
    # ``atok``, a tuple of na zeros): the loops over the actuators unrolled, 74 → 65 ns a step on
    # the reference loop (load 4, bit for bit)
    N = len(ytok)
    n = len(ftok)
    na = len(atok)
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
    aff, nonlinear, fast, out = stepper_arrays(plant, dt)
    # the record's statistics (hits.record_stats): the extremes of x_d and u, the peaks of |x_i|
    # in the first and the last tenth of the record
    dn = int(nl[0])
    tenth = max(steps // 10, 1)
    late = steps - tenth
    xmax = -np.inf
    xmin = np.inf
    umax = -np.inf
    umin = np.inf
    early = np.zeros(n)
    final = np.zeros(n)
    done = steps
    for k in range(steps):
        for i in range(n):
            xi = y[i]
            x_out[k, i] = xi
            if noisy:
                xi += noise[k, i]
            sig[i] = Dp[i, i] * xi
            sig[n + i] = Cp[n + i, i] * prev[i] + Dp[n + i, i] * xi
            prev[i] = xi
        xd = y[dn]
        xmax = max(xmax, xd)
        xmin = min(xmin, xd)
        if k < tenth:
            for i in range(n):
                early[i] = max(early[i], abs(y[i]))
        if k >= late:
            for i in range(n):
                final[i] = max(final[i], abs(y[i]))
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
        umax = max(umax, fact[0])
        umin = min(umin, fact[0])
        force[hammer_dof] = f_ext[k]
        for r in range(na):
            if actuated[r] == hammer_dof:
                force[hammer_dof] += fact[r]
            else:
                force[actuated[r]] = fact[r]
        if not (fast and fixed_step(aff, nonlinear, region, y, force, out, N, n, forced)):
            region = plant_step_called(plant, y, region, force, dt)
        for i in range(n):
            if not (abs(y[i]) < bound):  # also catches NaN
                done = k + 1
        if done < steps:
            break
    _store_stats(stats, xmax, xmin, umax, umin, early, final)
    return done, saturated, demand


@numba.njit(cache=True)
def _continuous_kernel(plant, region, f_ext, hammer_dof, dt, bound, y_out, forced, ytok, ftok):
    """One hit of a plant with the feedback folded in; returns the steps done."""
    N = len(ytok)  # 2n and n as compile-time constants (simulation.size_tokens)
    n = len(ftok)
    y = np.zeros(2 * n)
    force = np.zeros(n)
    steps = y_out.shape[0]
    aff, nonlinear, fast, out = stepper_arrays(plant, dt)
    for k in range(steps):
        for i in range(2 * n):
            y_out[k, i] = y[i]
        force[hammer_dof] = f_ext[k]
        if not (fast and fixed_step(aff, nonlinear, region, y, force, out, N, n, forced)):
            region = plant_step_called(plant, y, region, force, dt)
        for i in range(n):
            if not (abs(y[i]) < bound):
                return k + 1
    return steps



def kernels():
    """The compiled (cached) loop kernels: (sampled, continuous)."""
    return _sampled_kernel, _continuous_kernel
