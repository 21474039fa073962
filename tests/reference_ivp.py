"""Slow, independent references for the tests and the benchmarks (not part of the library).

:func:`simulate_solve_ivp` integrates the gap rig, written directly from eqs (7)–(8), with
scipy ``solve_ivp`` and event detection (the reference of
:func:`recepfl.simulation.simulate_open_loop`); :func:`reference_loop` steps one sampled
closed-loop hit in Python with numpy (the reference of the kernels of
:mod:`recepfl.closedloop`). The benchmarks import this module from ``tests/``.
"""

from __future__ import annotations

import numpy as np

from recepfl import control
from recepfl.closedloop import half_sine_force
from recepfl.errors import DataError
from recepfl.simulation import _force_samples, plant_step, region_of



def _state_event(index, level, direction, t0, y0, rate0):
    """Terminal solve_ivp event y[index] = level, crossed in ``direction``.

    When the segment starts on the level (just after a switch: x = g, ẋ = 0) the event is the
    divided difference (y[index] − level)/(t − t0), which starts at the rate ẏ[index](t0) instead
    of 0, so that solve_ivp neither reports the start as a root nor misses a quick return.
    """
    if y0[index] == level and rate0[index] != 0:
        def event(t, y):
            return (y[index] - level) / (t - t0) if t > t0 else rate0[index]
    else:
        def event(t, y):
            return y[index] - level
    event.direction = direction
    event.terminal = True
    return event


class _Reference:
    """The same rig written directly from eqs (7)–(8), integrated by ``solve_ivp`` (slow).

    Kept independent of the kernel above: the force law comes from
    :class:`recepfl.rig.GapNonlinearity`, the stuck state from the KKT system
    [[M, e], [eᵀ, 0]] [q̈; λ] = [f − C q̇ − K q − f_K e; 0], the events from solve_ivp.
    """

    def __init__(self, rig, rtol, atol, method):
        self.M, self.C, self.K = (np.asarray(a, dtype=float) for a in (rig.M, rig.C, rig.K))
        self.n = self.M.shape[0]
        self.nl = rig.nonlinearity
        self.rtol, self.atol, self.method = rtol, atol, method
        n = self.n
        if self.nl is not None:
            self.d = self.nl.dof - 1
            e = np.zeros(n)
            e[self.d] = 1.0
            kkt = np.zeros((n + 1, n + 1))
            kkt[:n, :n] = self.M
            kkt[:n, n] = e
            kkt[n, :n] = e
            self.kkt = kkt
            self.e = e

    def _fk(self, x):
        return float(self.nl.stiffness_force(x)) if self.nl is not None else 0.0

    def _constrained(self, y, f):
        """(q̈ (n,), λ) with DOF d held: λ is the friction force the stuck state needs."""
        n = self.n
        q, v = y[:n], y[n:]
        rhs = np.zeros(n + 1)
        rhs[:n] = f - self.C @ v - self.K @ q - self._fk(q[self.d]) * self.e
        sol = np.linalg.solve(self.kkt, rhs)
        return sol[:n], sol[n]

    def _rhs_moving(self, s, f):
        Minv_solve = np.linalg.inv(self.M)

        def rhs(t, y):
            n = self.n
            q, v = y[:n], y[n:]
            force = f - self.C @ v - self.K @ q
            if self.nl is not None:
                fk = self._fk(q[self.d])
                force[self.d] -= fk + self.nl.eps * abs(fk) * s        # eqs (7), (8)
            return np.concatenate([v, Minv_solve @ force])
        return rhs

    def _rhs_stuck(self, f):
        def rhs(t, y):
            a, _ = self._constrained(y, f)
            a[self.d] = 0.0
            out = np.concatenate([y[self.n:], a])
            out[self.d] = 0.0
            return out
        return rhs

    def _decide(self, y, f):
        """Mode at ẋ = 0: ('stuck', 0) while |λ| ≤ ε|f_K|, else ('move', sign λ)."""
        _, lam = self._constrained(y, f)
        bound = self.nl.eps * abs(self._fk(y[self.d]))
        if abs(lam) <= bound and bound > 0:
            return "stuck", 0.0
        return "move", float(np.sign(lam)) if lam != 0 else 1.0

    def run(self, t0, t1, y, mode, f, t_out):
        """Integrate from (t0, y) to t1 with force f; values at t_out (within [t0, t1])."""
        from scipy.integrate import solve_ivp

        n = self.n
        out = np.empty((t_out.size, 2 * n))
        filled = np.zeros(t_out.size, dtype=bool)
        t = t0
        events_seen = 0
        if mode[0] == "stuck":          # the force has changed: does the friction still hold?
            mode = self._decide(y, f)
        while True:
            kind, s = mode
            if self.nl is None:
                events = []
                fun = self._rhs_moving(0.0, f)
            elif kind == "open":
                d = self.d
                fun = self._rhs_moving(0.0, f)
                rate = fun(t, y)
                events = [_state_event(d, self.nl.gap_right, 1.0, t, y, rate),     # right gap closes
                          _state_event(d, -self.nl.gap_left, -1.0, t, y, rate)]    # left gap closes
            elif kind == "move":
                d = self.d
                right = y[d] >= self.nl.gap_right
                edge = self.nl.gap_right if right else -self.nl.gap_left
                fun = self._rhs_moving(s, f)
                rate = fun(t, y)
                events = [_state_event(d, edge, -1.0 if right else 1.0, t, y, rate),   # gap opens
                          _state_event(n + d, 0.0, -s, t, y, rate)]                   # ẋ reverses
            else:
                d = self.d

                def ev_hi(t, yy):
                    _, lam = self._constrained(yy, f)
                    return lam - self.nl.eps * abs(self._fk(yy[d]))

                def ev_lo(t, yy):
                    _, lam = self._constrained(yy, f)
                    return lam + self.nl.eps * abs(self._fk(yy[d]))

                ev_hi.direction, ev_hi.terminal = 1.0, True
                ev_lo.direction, ev_lo.terminal = -1.0, True
                events = [ev_hi, ev_lo]
                fun = self._rhs_stuck(f)
            sol = solve_ivp(fun, (t, t1), y, method=self.method, rtol=self.rtol, atol=self.atol,
                            events=events or None, dense_output=True)
            if sol.status < 0:
                raise DataError(f"solve_ivp failed: {sol.message}")
            t_end = sol.t[-1]
            sel = (~filled) & (t_out <= t_end)
            if np.any(sel):
                out[sel] = sol.sol(t_out[sel]).T
                filled |= sel
            y = sol.y[:, -1].copy()
            if sol.status == 0:
                return out, y, mode
            # an event: find which, set the switched quantity exactly, decide the new mode
            which = next(i for i, te in enumerate(sol.t_events) if te.size)
            t = t_end
            events_seen += 1
            if events_seen > 10000:
                raise DataError("solve_ivp reference: too many events")
            d = self.d
            if kind == "open":
                y[d] = self.nl.gap_right if which == 0 else -self.nl.gap_left
                v = y[n + d]
                mode = ("move", float(np.sign(v))) if v != 0 else self._decide(y, f)
            elif kind == "move":
                if which == 0:
                    y[d] = self.nl.gap_right if y[d] > 0 else -self.nl.gap_left
                    mode = ("open", 0.0)
                else:
                    y[n + d] = 0.0
                    mode = self._decide(y, f)
            else:
                mode = ("move", 1.0 if which == 0 else -1.0)

    def initial_mode(self, y, f):
        if self.nl is None:
            return ("move", 0.0)
        d, n = self.d, self.n
        x, v = y[d], y[n + d]
        if -self.nl.gap_left < x < self.nl.gap_right:
            return ("open", 0.0)
        if v != 0:
            return ("move", float(np.sign(v)))
        return self._decide(y, f)


def simulate_solve_ivp(rig, t_end, dt, force=None, y0=None, rtol=1e-12, atol=1e-15,
                       method="DOP853") -> dict:
    """Reference for :func:`simulate_open_loop`: scipy ``solve_ivp`` with event detection.

    Same arguments and result as :func:`simulate_open_loop` (the force held over each step);
    the integration is restarted at every change of the force and at every event (gap closure
    or opening, velocity reversal, sticking, release). Slow: tests and benchmarks only.
    """
    n = rig.M.shape[0]
    steps = int(round(t_end / dt))
    t = np.arange(steps + 1) * dt
    F = _force_samples(force, t[:-1], n)
    y = np.zeros(2 * n) if y0 is None else np.array(y0, dtype=float)
    ref = _Reference(rig, rtol, atol, method)
    Y = np.empty((steps + 1, 2 * n))
    Y[0] = y
    mode = ref.initial_mode(y, F[0])
    # runs of equal force: one integration each
    change = np.flatnonzero(np.any(np.diff(F, axis=0) != 0, axis=1)) + 1
    bounds = np.concatenate([[0], change, [steps]])
    for a, b in zip(bounds[:-1], bounds[1:]):
        vals, y, mode = ref.run(t[a], t[b], y, mode, F[a], t[a + 1:b + 1])
        Y[a + 1:b + 1] = vals
        Y[b] = y
    return {"t": t, "y": Y, "force": F}


def reference_loop(setup, controller, peak: float, samples: int,
                   plant_advance: str = "solve_ivp") -> dict:
    """Slow reference of one sampled hit: the loop stepped in Python with numpy.

    The controller blocks are applied with numpy matrix products; the plant is advanced over
    each sample either by scipy ``solve_ivp`` with event detection, restarted at every sample
    (``plant_advance="solve_ivp"``, :func:`simulate_solve_ivp`) or by the
    compiled ``plant_step`` called from Python (``"numpy"``). Tests and benchmarks only.

    Returns
    -------
    dict with x (samples, n), u (samples,)
    """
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
    region = region_of(setup.plant, y)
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
