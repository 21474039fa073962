"""Amplitude-controlled stepped sine on the simulated gap rig against the describing-function receptance."""

import numpy as np
import pytest

from recepfl.nonlinear import GapDescribingFunction, nonlinear_receptance, sherman_morrison_update
from recepfl.steppedsine import GapRigSine, df_receptance, df_resonance, stepped_sine

GAP = 3.5e-5


@pytest.fixture(scope="module")
def nl(rig):
    return GapDescribingFunction.from_rig(rig.nonlinearity)


def test_below_the_gap_the_simulation_is_the_linear_receptance(rig, nl):
    """X < g: the rig is linear and started on its steady state; one period reproduces H exactly."""
    f = 11.0
    omega = 2 * np.pi * f
    H = rig.receptance([f])[0][:, 2]
    force = 0.5 * GAP / abs(H[2])
    phasor = H * force
    sim = GapRigSine(rig.M, rig.C, rig.K, nl, force_dof=2)
    y = np.concatenate([phasor.imag, omega * phasor.real])
    y1, measured = sim.period(y, 0.0, omega, force)
    np.testing.assert_allclose(measured / force, H, rtol=1e-6)
    np.testing.assert_allclose(y1, y, rtol=1e-6, atol=1e-9 * GAP)        # periodic


def test_amplitude_control_reaches_the_target(rig, nl):
    X = 2.0 * GAP
    f = df_resonance(rig.M, rig.C, rig.K, nl, X, (10, 14))
    result = stepped_sine(rig.M, rig.C, rig.K, nl, [X], [f], settle_periods=60, measure_periods=3)
    assert result.achieved[0] == pytest.approx(X, rel=5e-3)
    assert result.sticks[0] == 0


def test_df_resonance_is_the_peak(rig, nl):
    X = 3 * GAP
    f = df_resonance(rig.M, rig.C, rig.K, nl, X, (10, 14))
    mags = np.abs(df_receptance(rig.M, rig.C, rig.K, nl, X, [f - 1e-3, f, f + 1e-3])[:, 2, 2])
    assert mags[1] > mags[0] and mags[1] > mags[2]
    assert 11.16 < f < 12.97                     # between the open and closed mode 2 (DESIGN.md)


@pytest.mark.slow
@pytest.mark.parametrize("ratio", [1.5, 3.0, 8.0])
def test_stepped_sine_agrees_with_the_df_receptance_at_the_nonlinear_resonance(rig, exact_modal, nl, ratio):
    """Issue 4: within 5 % in magnitude at the resonance of the nonlinear mode (mode 2, mass 3)."""
    X = ratio * GAP
    f = df_resonance(rig.M, rig.C, rig.K, nl, X, (10, 14))
    result = stepped_sine(rig.M, rig.C, rig.K, nl, [X], [f], settle_periods=150, measure_periods=5)
    assert result.sticks[0] == 0 and result.settling[0] < 1e-3
    H_sweep = nonlinear_receptance(exact_modal, [f], nl, [X])[0, 0, :, 2]      # what `recepfl sweep` stores
    error = np.abs(np.abs(result.H[0]) / np.abs(H_sweep) - 1)
    assert error.max() < 0.05, error
    # the paper's printed sign (−i, negative damping) misses the measurement by far
    N_paper = np.conj(nl.describing_function(X, 1.0))
    H_paper = sherman_morrison_update(rig.receptance([f]), np.array([[N_paper]]), 2)[0, 0, :, 2]
    assert np.abs(np.abs(result.H[0, 2]) / np.abs(H_paper[2]) - 1) > 0.2


def test_nonlinear_mode_band_is_mode_2(rig, nl):
    from recepfl.steppedsine import nonlinear_mode_band

    lo, hi = nonlinear_mode_band(rig.M, rig.K, nl)
    # DESIGN.md: mode 2 moves from 11.16 Hz (gaps open) to 12.97 Hz (both closed)
    assert 10.5 < lo < 11.16 and 12.97 < hi < 13.5


@pytest.mark.slow
def test_stepped_sine_driven_at_dof_1_agrees_with_the_df_receptance(rig, exact_modal, nl):
    """Driven where the shaker is (DOF 1), amplitude-controlled at DOF 3."""
    X = 3.0 * GAP
    f = df_resonance(rig.M, rig.C, rig.K, nl, X, (10, 14))
    result = stepped_sine(rig.M, rig.C, rig.K, nl, [X], [f], force_dof=0, settle_periods=150, measure_periods=5)
    H_sweep = nonlinear_receptance(exact_modal, [f], nl, [X])[0, 0, :, 0]
    assert np.max(np.abs(np.abs(result.H[0]) / np.abs(H_sweep) - 1)) < 0.05


@pytest.mark.slow
def test_cli_sweep_stores_the_stepped_sine_check(tmp_path, exact_modal):
    from click.testing import CliRunner

    from conftest import PIPELINES
    from recepfl import modal, store
    from recepfl.cli import main

    modal_path = tmp_path / "modal.h5"
    store.write(modal_path, "modal", modal.to_datasets(exact_modal, np.linspace(2, 30, 200)))
    out = tmp_path / "sweep.h5"
    rig_file = str(PIPELINES / "gap_rig.toml")
    result = CliRunner().invoke(main, ["sweep", str(modal_path), "-o", str(out), "--config", rig_file,
                                       "--amplitudes", "1e-5,1e-4", "--stepped-sine", rig_file,
                                       "--stepped-sine-amplitudes", "1.4e-4"])
    assert result.exit_code == 0, result.output
    data = store.read(out, "sweep")
    assert data["sweep/stepped_sine/H"].shape == (1, 3)
    assert data["sweep/stepped_sine/magnitude_error"][0] < 0.05
    assert 11.5 < data["sweep/stepped_sine/freq"][0] < 12.97


def _reference_period(sim, y, t0, omega, force, rtol=1e-12):
    """Independent reference of one period: the non-smooth ODE (eqs 7–8) integrated by solve_ivp
    (DOP853, tight tolerances) region by region with terminal events at x_d = ±g and, in contact,
    ẋ_d = 0; the Fourier integrals ∫x sin ωt, ∫x cos ωt carried as extra states."""
    from scipy.integrate import solve_ivp

    from recepfl.steppedsine import _LEFT, _OPEN, _RIGHT

    n, d, g = sim.n, sim.d, sim.nl.gap
    T = 2 * np.pi / omega
    state, t = np.concatenate([y, np.zeros(2 * n)]), t0
    region = _RIGHT if y[d] > g else _LEFT if y[d] < -g else _OPEN
    sign = np.sign(y[n + d]) or 1.0

    def event(func, direction):
        func.terminal, func.direction = True, direction
        return func

    for _ in range(200):
        stiff, damp, push, load = sim._system(region, sign)

        def rhs(time, s):
            xs, vs = s[:n], s[n:2 * n]
            acc = -stiff @ xs - damp @ vs - push + load * (force * np.sin(omega * time))
            return np.concatenate([vs, acc, xs * np.sin(omega * time), xs * np.cos(omega * time)])

        if region == _OPEN:
            events = [event(lambda _, s: s[d] - g, +1), event(lambda _, s: s[d] + g, -1)]
        elif region == _RIGHT:
            events = [event(lambda _, s: s[d] - g, -1), event(lambda _, s: s[n + d], -sign)]
        else:
            events = [event(lambda _, s: s[d] + g, +1), event(lambda _, s: s[n + d], -sign)]
        atol = np.concatenate([np.full(n, 1e-10 * g), np.full(n, 1e-10 * g * omega), np.full(2 * n, 1e-10 * g * T)])
        sol = solve_ivp(rhs, (t, t0 + T), state, method="DOP853", rtol=rtol, atol=atol, events=events)
        state, t = sol.y[:, -1], sol.t[-1]
        if sol.status == 0:
            break
        fired = next(k for k, times in enumerate(sol.t_events) if times.size)
        if region == _OPEN:
            region = _RIGHT if fired == 0 else _LEFT
            sign = 1.0 if region == _RIGHT else -1.0
        elif fired == 0:
            region = _OPEN
        else:
            sign = sim._next_sign(state[:n], state[n:2 * n], t, omega, force, region)
    return state[:2 * n], (2 / T) * (state[2 * n:3 * n] + 1j * state[3 * n:])


@pytest.mark.parametrize("ratio", [1.5, 3.0, 8.0])
def test_a_period_in_closed_form_equals_the_integrated_one(rig, nl, ratio):
    """GapRigSine.period (each region in closed form, events by Brent's method on it) against the
    ODE integrated by DOP853 at rtol 1e-12, over five periods at the check's amplitudes (the gap
    closes on both sides every period): the states and phasors agree within 1e-8 of their size
    (DOP853 at rtol 1e-9, what the check used before, is off by ≈ 1e-6)."""
    from recepfl.steppedsine import default_check_amplitudes, nonlinear_mode_band

    X = default_check_amplitudes(GAP)[[1.5, 3.0, 8.0].index(ratio)]
    f = df_resonance(rig.M, rig.C, rig.K, nl, X, nonlinear_mode_band(rig.M, rig.K, nl))
    omega = 2 * np.pi * f
    column = df_receptance(rig.M, rig.C, rig.K, nl, X, [f])[0, :, 2]
    force = X / abs(column[2])
    y = np.concatenate([(column * force).imag, omega * (column * force).real])
    sim = GapRigSine(rig.M, rig.C, rig.K, nl, force_dof=2)
    fast, reference, t = y, y, 0.0
    for _ in range(5):
        fast, phasor = sim.period(fast, t, omega, force)
        reference, phasor_ref = _reference_period(sim, reference, t, omega, force)
        t += 2 * np.pi / omega
    assert np.max(np.abs(phasor - phasor_ref)) < 1e-8 * np.max(np.abs(phasor_ref))
    assert np.max(np.abs(fast[:3] - reference[:3])) < 1e-8 * np.max(np.abs(reference[:3]))
    assert np.max(np.abs(fast[3:] - reference[3:])) < 1e-7 * np.max(np.abs(reference[3:]))
    assert sim.sticks == 0


def test_a_response_that_is_not_finite_is_refused(rig, nl, monkeypatch):
    """The closed-form period has no bounded solution for a region driven exactly at its undamped
    natural frequency (measure zero): NaN phasors went into sweep.h5's check as numbers."""
    from recepfl.errors import UnstableError

    real_period = GapRigSine.period

    def period(self, y, t0, omega, force, max_segments=200):
        y, phasor = real_period(self, y, t0, omega, force, max_segments)
        return y, phasor * np.nan

    monkeypatch.setattr(GapRigSine, "period", period)
    with pytest.raises(UnstableError, match="not finite"):
        stepped_sine(rig.M, rig.C, rig.K, nl, [1e-4], [15.0], settle_periods=2, measure_periods=1)
