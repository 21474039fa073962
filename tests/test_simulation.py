"""The time-domain plant (recepfl.simulation) against independent references.

References: scipy ``solve_ivp`` (DOP853, rtol 1e-12, event detection on the gaps, the velocity
sign and the friction band, restarted at every event and force change; the force law from
``rig.nonlinearity`` and sticking from a KKT system — ``simulate_solve_ivp`` of tests/reference_ivp.py), the matrix
exponential of scipy, the exact receptance of the rig, energy balance, and mirror symmetry.
"""

import dataclasses

import numpy as np
import pytest
import scipy.linalg

from recepfl import simulation as sim
from recepfl.errors import ConfigError, DataError
from recepfl.rig import GapNonlinearity, Rig

from reference_ivp import simulate_solve_ivp

DT = 1e-4
GAP = 3.5e-5          # m, the reference rig's g1 = g2 (DESIGN.md)


def max_rel_error(y, y_ref):
    """max |y − y_ref| per state over time, relative to that state's response amplitude."""
    amplitude = np.abs(y_ref).max(axis=0)
    return float((np.abs(y - y_ref).max(axis=0) / amplitude).max())


def hammer(peak=30.0, duration=2e-3, dof=0, n=3):
    """Half-sine hammer pulse at ``dof``, sampled at the step starts (held per step)."""
    def force(t):
        f = np.zeros((np.size(t), n))
        on = t < duration
        f[on, dof] = peak * np.sin(np.pi * t[on] / duration)
        return f
    return force


def state_matrix(M, C, K):
    n = M.shape[0]
    Minv = np.linalg.inv(M)
    return np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ C]])


def energy(rig, y):
    """Kinetic + elastic energy incl. the engaged setting spring, (T,) J."""
    n = rig.n
    q, v = y[:, :n], y[:, n:]
    nl = rig.nonlinearity
    x = q[:, nl.dof - 1]
    gap_spring = 0.5 * nl.k2 * (np.maximum(x - nl.gap_right, 0) ** 2 + np.minimum(x + nl.gap_left, 0) ** 2)
    return (0.5 * np.einsum("ti,ij,tj->t", v, rig.M, v) + 0.5 * np.einsum("ti,ij,tj->t", q, rig.K, q)
            + gap_spring)


@pytest.fixture(scope="module")
def plant(rig):
    return sim.build_plant(rig, DT)


def test_free_response_with_gaps_closing_matches_solve_ivp(rig, plant):
    y0 = np.zeros(6)
    y0[2] = 5 * GAP                       # mass 3 displaced five gaps: both gaps close repeatedly
    out = sim.simulate_open_loop(rig, 0.6, DT, y0=y0, plant=plant)
    ref = simulate_solve_ivp(rig, 0.6, DT, y0=y0)
    switches = np.count_nonzero(np.diff(out["region"]))
    assert switches > 30                  # the test exercises the events
    assert {sim.OPEN, sim.RIGHT_POS, sim.RIGHT_NEG, sim.LEFT_POS, sim.LEFT_NEG} <= set(out["region"])
    assert max_rel_error(out["y"], ref["y"]) < 1e-8


def test_hammer_response_matches_solve_ivp(rig, plant):
    force = hammer(peak=30.0)
    out = sim.simulate_open_loop(rig, 0.6, DT, force=force, plant=plant)
    ref = simulate_solve_ivp(rig, 0.6, DT, force=force)
    assert np.abs(out["y"][:, 2]).max() > 2 * GAP
    assert max_rel_error(out["y"], ref["y"]) < 1e-8


def test_sticking_is_entered_held_and_left_as_solve_ivp(rig, plant):
    # a constant push on mass 3 whose equilibrium lies 3 gaps deep: the friction band catches
    # it (Coulomb friction with a spring always ends stuck), then the other masses move on
    push = np.array([0.0, 0.0, (2800 + 1500) * 3 * GAP + 1722.6 * 2 * GAP])
    force = np.tile(push, (int(round(1.5 / DT)), 1))
    out = sim.simulate_open_loop(rig, 1.5, DT, force=force, plant=plant)
    ref = simulate_solve_ivp(rig, 1.5, DT, force=force)
    stuck = out["region"] == sim.STUCK_RIGHT
    assert stuck.sum() > 1000
    x3 = out["y"][stuck, 2]
    assert np.ptp(x3) == 0.0                              # frozen exactly while stuck…
    assert np.ptp(out["y"][stuck, 0]) > 1e-3 * np.abs(out["y"][:, 0]).max()   # …the others move
    assert np.all(out["y"][stuck, 5] == 0.0)
    assert max_rel_error(out["y"], ref["y"]) < 1e-8


def test_starting_stuck_and_release(rig, plant):
    # mass 2 displaced so that spring k23 nearly balances the setting spring on mass 3:
    # −(K q)_3 − f_K = 1500·10.9g − 4300·3g − 1722.6·2g ≈ 0 → |λ| ≤ ε|f_K|: stuck at t = 0
    y0 = np.zeros(6)
    y0[1], y0[2] = 10.9 * GAP, 3 * GAP
    assert sim.region_of(plant, y0) == sim.STUCK_RIGHT
    y0[1] = 6.3 * GAP                                      # the band no longer holds
    assert sim.region_of(plant, y0) == sim.RIGHT_NEG
    y0[1] = 10.9 * GAP
    out = sim.simulate_open_loop(rig, 0.5, DT, y0=y0, plant=plant)
    ref = simulate_solve_ivp(rig, 0.5, DT, y0=y0)
    released = np.argmax(out["region"] != sim.STUCK_RIGHT)
    assert released > 5
    assert np.all(out["y"][:released, 2] == 3 * GAP)
    assert max_rel_error(out["y"], ref["y"]) < 1e-8


def test_mirror_symmetry_left_gap(rig, plant):
    # symmetric gaps: the response to −f is exactly −(response to f), left regions for right
    push = np.array([0.0, 0.0, 0.57])              # N, equilibrium about 3 gaps deep
    f = np.tile(push, (8000, 1))
    right = sim.simulate_open_loop(rig, 0.8, DT, force=f, plant=plant)
    left = sim.simulate_open_loop(rig, 0.8, DT, force=-f, plant=plant)
    np.testing.assert_allclose(left["y"], -right["y"], rtol=0, atol=1e-12 * np.abs(right["y"]).max())
    mirror = np.array([0, 4, 3, 2, 1, 6, 5])        # (right, +) ↔ (left, −), …
    assert np.array_equal(left["region"], mirror[right["region"]])
    assert sim.STUCK_LEFT in left["region"]


def test_friction_removes_energy(rig):
    # undamped rig (C = 0): only the friction of eq (7) can change the energy, and it must
    # remove it: dE/dt = −ε|f_K||ẋ3| ≤ 0. With ε = 0 the energy is conserved.
    y0 = np.zeros(6)
    y0[2] = 6 * GAP
    undamped = dataclasses.replace(rig, C=np.zeros((3, 3)))
    out = sim.simulate_open_loop(undamped, 1.0, DT, y0=y0)
    E = energy(undamped, out["y"])
    assert np.all(np.diff(E) <= 1e-12 * E[0])
    assert E[-1] < 0.8 * E[0]
    frictionless = dataclasses.replace(undamped, nonlinearity=dataclasses.replace(rig.nonlinearity, eps=0.0))
    out0 = sim.simulate_open_loop(frictionless, 1.0, DT, y0=y0)
    E0 = energy(frictionless, out0["y"])
    assert np.ptp(E0) < 1e-10 * E0[0]
    assert np.count_nonzero(np.diff(out0["region"])) > 20


def test_energy_lost_equals_friction_work(rig):
    # E(0) − E(T) = ∫ ε |f_K| |ẋ3| dt (C = 0), the integral by the trapezoid rule on a fine step
    y0 = np.zeros(6)
    y0[2] = 6 * GAP
    undamped = dataclasses.replace(rig, C=np.zeros((3, 3)))
    dt = 2e-6
    out = sim.simulate_open_loop(undamped, 0.2, dt, y0=y0)
    E = energy(undamped, out["y"])
    nl = rig.nonlinearity
    power = nl.eps * np.abs(nl.stiffness_force(out["y"][:, 2])) * np.abs(out["y"][:, 5])
    work = np.sum(0.5 * (power[1:] + power[:-1])) * dt
    assert E[0] - E[-1] == pytest.approx(work, rel=1e-4)


def test_linear_free_and_step_response_against_matrix_exponential(rig):
    linear = dataclasses.replace(rig, nonlinearity=None)
    A = state_matrix(rig.M, rig.C, rig.K)
    y0 = np.array([1e-3, -2e-3, 0.5e-3, 0.01, 0.0, -0.02])
    out = sim.simulate_open_loop(linear, 2.0, DT, y0=y0)
    for k in (1, 777, 5000, 20000):
        exact = scipy.linalg.expm(A * out["t"][k]) @ y0
        np.testing.assert_allclose(out["y"][k], exact, rtol=0, atol=1e-11 * np.abs(y0).max())
    # constant force: y(t) = y_s + e^{At}(y0 − y_s), y_s = [K⁻¹ f, 0]
    f = np.array([3.0, 0.0, -1.0])
    ys = np.concatenate([np.linalg.solve(rig.K, f), np.zeros(3)])
    out = sim.simulate_open_loop(linear, 1.0, DT, force=np.tile(f, (10000, 1)), y0=y0)
    exact = ys + scipy.linalg.expm(A * 1.0) @ (y0 - ys)
    np.testing.assert_allclose(out["y"][-1], exact, rtol=0, atol=1e-11 * np.abs(y0).max())


def test_small_motion_follows_the_receptance(rig):
    # gaps never close: start on the exact harmonic steady state x = Re(H(iω) F e^{iωt})
    # (rig.receptance) and drive with the zero-order-held sine; the hold delays the force
    # by dt/2, so the response stays within O(ω dt) of the continuous one.
    f_hz, F = 9.0, np.array([0.0, 0.0, 0.05])
    omega = 2 * np.pi * f_hz
    dt = 1e-5
    X = rig.receptance([f_hz])[0] @ F
    shift = np.exp(-1j * omega * dt / 2)                  # ZOH: the held force lags by dt/2
    y0 = np.concatenate([(X * shift).real, (1j * omega * X * shift).real])
    out = sim.simulate_open_loop(rig, 0.5, dt, force=lambda t: np.outer(np.sin(omega * t + np.pi / 2), F), y0=y0)
    assert np.abs(out["y"][:, 2]).max() < GAP
    t = out["t"]
    expected = (np.outer(np.exp(1j * omega * t), X * shift)).real
    err = np.abs(out["y"][:, :3] - expected).max() / np.abs(X).max()
    assert err < 2e-3


def test_substeps_and_fixed_step_agree(rig, plant):
    # the eigendecomposition path (any dt) against the matrix-exponential path (the plant's dt),
    # through events: three thirds of a step equal one step
    y_a = np.zeros(6)
    y_a[2] = 5 * GAP
    y_b = y_a.copy()
    r_a = r_b = sim.region_of(plant, y_a)
    f = np.zeros(3)
    switches = 0
    for _ in range(3000):
        r_new = sim.plant_step(plant, y_a, r_a, f, DT)
        switches += r_new != r_a
        r_a = r_new
        for _ in range(3):
            r_b = sim.plant_step(plant, y_b, r_b, f, DT / 3)
        assert r_a == r_b
    assert switches > 10
    np.testing.assert_allclose(y_a, y_b, rtol=0, atol=1e-11 * 5 * GAP * 100)


def test_whole_step_constants_are_the_closed_forms(rig, plant):
    # the plant's φ_j(h), e^{λ_j h} and growth bound (plantstep.fill_step_constants, used by a
    # flagged whole step) against numpy's closed forms, and a run through events whose plant
    # carries numpy's values instead lands on the same states
    N = 2 * rig.n
    lam, h = plant.modal[:, 2 * N], plant.h
    with np.errstate(invalid="ignore", divide="ignore"):
        phi = np.where(lam == 0, h, np.expm1(lam * h) / lam)     # a stuck region's λ = 0: φ = t
    ref = np.stack([phi, np.exp(lam * h), np.maximum(1.0, np.exp(lam.real * h)) + 0j], axis=1)
    np.testing.assert_allclose(plant.modal[:, 2 * N + 3:], ref, rtol=1e-13, atol=0)
    modal = plant.modal.copy()
    modal[:, 2 * N + 3:] = ref
    other = plant._replace(modal=modal, work=plant.work.copy(), cwork=plant.cwork.copy())
    y_a = np.zeros(N)
    y_a[2] = 5 * GAP
    y_b = y_a.copy()
    r_a = r_b = sim.region_of(plant, y_a)
    f = np.zeros(rig.n)
    switches = 0
    for _ in range(3000):
        r_new = sim.plant_step(plant, y_a, r_a, f, DT)
        switches += r_new != r_a
        r_a, r_b = r_new, sim.plant_step(other, y_b, r_b, f, DT)
        assert r_a == r_b
    assert switches > 10
    np.testing.assert_allclose(y_a, y_b, rtol=0, atol=1e-12 * 5 * GAP * 100)


@pytest.mark.parametrize("actuated", [0, 2])     # DOF 1 (the paper), DOF 3 = the nonlinear DOF
def test_feedback_folded_into_the_regions(rig, actuated):
    # u = Gx q + Gv q̇ folded in equals a rig whose K and C carry −Gx, −Gv (solve_ivp reference);
    # at DOF 3 the feedback also enters the friction band of the stuck state
    Gx = np.zeros((3, 3))
    Gv = np.zeros((3, 3))
    Gx[actuated] = np.roll([-4000.0, 1500.0, 300.0], actuated)
    Gv[actuated] = np.roll([-8.0, 0.5, 0.0], actuated)
    plant = sim.build_plant(rig, DT, feedback=(Gx, Gv))
    folded = dataclasses.replace(rig, K=rig.K - Gx, C=rig.C - Gv)
    T = int(round(1.0 / DT))
    F = hammer(peak=40.0)(np.arange(T) * DT)
    F[:, 2] += 3.0                                         # N, a push that makes mass 3 stick
    y = np.zeros(6)
    r = sim.region_of(plant, y)
    Y = [y.copy()]
    stuck_steps = 0
    for k in range(T):
        r = sim.plant_step(plant, y, r, F[k], DT)
        Y.append(y.copy())
        stuck_steps += r == sim.STUCK_RIGHT
    ref = simulate_solve_ivp(folded, 1.0, DT, force=F)
    assert np.abs(ref["y"][:, 2]).max() > 2 * GAP
    assert stuck_steps > 100
    assert max_rel_error(np.array(Y), ref["y"]) < 1e-8


def test_nonlinearity_at_another_dof_with_unequal_gaps(rig):
    other = dataclasses.replace(rig, nonlinearity=GapNonlinearity(dof=1, gap_left=2e-5, gap_right=5e-5,
                                                                  k2=3000.0, eps=0.2))
    y0 = np.zeros(6)
    y0[0] = 4e-4
    out = sim.simulate_open_loop(other, 0.4, DT, y0=y0)
    ref = simulate_solve_ivp(other, 0.4, DT, y0=y0)
    assert np.count_nonzero(np.diff(out["region"])) > 10
    assert max_rel_error(out["y"], ref["y"]) < 1e-8


def test_plant_step_is_callable_from_compiled_code(rig, plant):
    import numba

    @numba.njit
    def zoh_loop(p, y, r, steps, gain):
        x1 = np.empty(steps)
        f = np.zeros(3)
        for k in range(steps):
            f[0] = -gain * y[0]              # sampled state feedback, held over the step
            r = sim.plant_step(p, y, r, f, p.dt)
            x1[k] = y[0]
        return x1, r

    y = np.zeros(6)
    y[0] = 1e-4
    x1, r = zoh_loop(plant, y, 0, 2000, 1000.0)
    assert np.all(np.isfinite(x1)) and 0 <= r < sim.N_REGIONS


def test_bad_input_is_reported(rig, plant):
    with pytest.raises(ConfigError, match="step"):
        sim.build_plant(rig, 0.0)
    with pytest.raises(ConfigError, match="feedback"):
        sim.build_plant(rig, DT, feedback=(np.zeros((2, 2)), np.zeros((3, 3))))
    with pytest.raises(DataError, match="force"):
        sim.simulate_open_loop(rig, 0.01, DT, force=np.zeros((5, 3)), plant=plant)
    with pytest.raises(DataError, match="y0"):
        sim.simulate_open_loop(rig, 0.01, DT, y0=np.zeros(4), plant=plant)
    with pytest.raises(DataError, match="NaN"):
        sim.simulate_open_loop(rig, 0.01, DT, force=np.full((100, 3), np.nan), plant=plant)
    with pytest.raises(DataError, match="shorter"):
        sim.simulate_open_loop(rig, 1e-6, DT, plant=plant)


def test_free_floating_rig_is_refused():
    M = np.eye(2)
    K = np.array([[1.0, -1.0], [-1.0, 1.0]])          # no grounding: a rigid-body mode
    rig = Rig(M=M, C=np.zeros((2, 2)), K=K, nonlinearity=None)
    with pytest.raises(ConfigError, match="defective"):
        sim.build_plant(rig, DT)


def test_release_when_the_held_force_changes(rig, plant):
    # stuck under a constant push; the push is switched off at a sample: the band no longer
    # holds and the mass slides off at that very instant (kernel and solve_ivp alike)
    steps = int(round(1.2 / DT))
    force = np.zeros((steps, 3))
    force[:, 2] = 0.57
    off = int(round(1.0 / DT))
    force[off:, 2] = 0.0
    out = sim.simulate_open_loop(rig, 1.2, DT, force=force, plant=plant)
    ref = simulate_solve_ivp(rig, 1.2, DT, force=force)
    assert out["region"][off] == sim.STUCK_RIGHT
    assert out["region"][off + 1] != sim.STUCK_RIGHT
    assert out["y"][off + 1, 2] != out["y"][off, 2]
    assert max_rel_error(out["y"], ref["y"]) < 1e-8


def test_gap_closure_located_to_machine_precision(rig, plant):
    # one step that contains a closure of the right gap, against an independent construction:
    # the closure time t* by brentq (xtol 1e-20) on x3(t) = (e^{A0 t} y0)_3, then the affine
    # solution of the closed, moving-right region, ẏ = A1 y + c1, over the rest of the step
    from scipy.optimize import brentq

    n = 3
    e = np.zeros(n)
    e[2] = 1.0
    nl = rig.nonlinearity
    A0 = state_matrix(rig.M, rig.C, rig.K)
    k_closed = nl.k2 * (1 + nl.eps)                        # region 1: friction adds, eqs (7)–(8)
    A1 = state_matrix(rig.M, rig.C, rig.K + k_closed * np.outer(e, e))
    c1 = np.concatenate([np.zeros(n), np.linalg.solve(rig.M, e * k_closed * nl.gap_right)])
    y0 = np.array([0.0, 0.0, GAP - 0.3 * DT * 0.05, 0.0, 0.0, 0.05])   # closes ~0.3 dt into the step
    t_star = brentq(lambda t: (scipy.linalg.expm(A0 * t) @ y0)[2] - nl.gap_right, 0.0, DT, xtol=1e-20,
                    rtol=1e-15)
    y_star = scipy.linalg.expm(A0 * t_star) @ y0
    y_eq = -np.linalg.solve(A1, c1)
    expected = y_eq + scipy.linalg.expm(A1 * (DT - t_star)) @ (y_star - y_eq)
    y = y0.copy()
    region = sim.plant_step(plant, y, sim.region_of(plant, y0), np.zeros(3), DT)
    assert region == sim.RIGHT_POS
    for q in (slice(0, 3), slice(3, 6)):                 # displacements, velocities
        np.testing.assert_allclose(y[q], expected[q], rtol=0, atol=1e-14 * np.abs(expected[q]).max())   # measured 2e-16


@pytest.mark.slow
def test_random_forcing_with_stick_slip_matches_solve_ivp(rig, plant):
    # property check: random initial states and random piecewise-constant forces at all DOFs
    # (held for 20–300 ms), enough to close the gaps, stick, and be torn loose by force jumps
    rng = np.random.default_rng(1)
    regions_seen = set()
    for _ in range(8):
        steps = int(round(1.0 / DT))
        F = np.zeros((steps, 3))
        k = 0
        while k < steps:
            hold = int(rng.integers(200, 3000))
            F[k:k + hold] = rng.normal(0, 0.6, 3) * (rng.random(3) < 0.6)
            k += hold
        y0 = np.concatenate([rng.normal(0, 3 * GAP, 3), rng.normal(0, 3e-4, 3)])
        out = sim.simulate_open_loop(rig, 1.0, DT, force=F, y0=y0, plant=plant)
        ref = simulate_solve_ivp(rig, 1.0, DT, force=F, y0=y0)
        regions_seen |= set(out["region"].tolist())
        assert max_rel_error(out["y"], ref["y"]) < 1e-7
    assert regions_seen == set(range(sim.N_REGIONS))


def test_a_wrong_region_is_resynchronised_not_snapped(rig, plant):
    # the caller claims "open" for a state deep in the right gap: the step classifies the state
    # afresh (no jump of x to the gap edge) and ends where the correct region would have led
    y0 = np.zeros(6)
    y0[2], y0[5] = 5 * GAP, -0.01
    right = y0.copy()
    r_right = sim.plant_step(plant, right, sim.region_of(plant, y0), np.zeros(3), DT)
    wrong = y0.copy()
    r_wrong = sim.plant_step(plant, wrong, sim.OPEN, np.zeros(3), DT)
    assert r_wrong == r_right == sim.RIGHT_NEG
    np.testing.assert_allclose(wrong, right, rtol=0, atol=1e-13 * np.abs(right).max())


@pytest.mark.parametrize("long_dt", [5e-3, 2e-2])
def test_long_steps_are_split_and_stay_exact(rig, plant, long_dt):
    # a step long against the fastest mode (111 rad/s) is split into fixed substeps, so that
    # no event is skipped: the coarse run lands on the fine run's samples
    y0 = np.zeros(6)
    y0[2] = 5 * GAP
    coarse = sim.simulate_open_loop(rig, 0.4, long_dt, y0=y0)
    fine = sim.simulate_open_loop(rig, 0.4, DT, y0=y0, plant=plant)
    every = int(round(long_dt / DT))
    assert sim.build_plant(rig, long_dt).substeps > 1
    assert max_rel_error(coarse["y"], fine["y"][::every]) < 1e-10


def test_one_dof_gap_oscillator_period_in_closed_form():
    # undamped, frictionless 1-DOF oscillator k1 with the gap spring k2 (eq 8), released from
    # rest at x0 > g. Closed phase about x_eq = k2 g/(k1 + k2) at ω2 = √((k1+k2)/m) until x = g,
    # then the open phase at ω1 = √(k1/m) to x = 0; by symmetry the period is 4 (t_closed + t_open):
    # t_closed = acos((g − x_eq)/(x0 − x_eq))/ω2, v_g = (x0 − x_eq) ω2 sin(ω2 t_closed),
    # t_open = asin(g/A)/ω1 with A = √(g² + (v_g/ω1)²). One call of plant_step over one period
    # must bring the state back to (x0, 0).
    m, k1, k2, g, x0 = 2.0, 800.0, 1200.0, 1e-3, 4e-3
    rig = Rig(M=np.array([[m]]), C=np.zeros((1, 1)), K=np.array([[k1]]),
              nonlinearity=GapNonlinearity(dof=1, gap_left=g, gap_right=g, k2=k2, eps=0.0))
    w1, w2 = np.sqrt(k1 / m), np.sqrt((k1 + k2) / m)
    x_eq = k2 * g / (k1 + k2)
    t_closed = np.arccos((g - x_eq) / (x0 - x_eq)) / w2
    v_g = (x0 - x_eq) * w2 * np.sin(w2 * t_closed)
    t_open = np.arcsin(g / np.hypot(g, v_g / w1)) / w1
    period = 4 * (t_closed + t_open)
    plant = sim.build_plant(rig, 1e-3)
    y = np.array([x0, 0.0])
    half = y.copy()
    region = sim.plant_step(plant, half, sim.region_of(plant, half), np.zeros(1), period / 2)
    np.testing.assert_allclose(half, [-x0, 0.0], rtol=0, atol=1e-12 * x0 * w2)
    region = sim.plant_step(plant, y, sim.region_of(plant, y), np.zeros(1), period)
    np.testing.assert_allclose(y, [x0, 0.0], rtol=0, atol=1e-12 * x0 * w2)
    assert region in (sim.RIGHT_POS, sim.RIGHT_NEG, sim.STUCK_RIGHT, sim.OPEN)
