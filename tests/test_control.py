"""Controller of eqs (22)–(25) and the sampled-data prediction (recepfl.control)."""

import numpy as np
import pytest
import scipy.signal

from recepfl import control
from recepfl.errors import ConfigError, ContractError, DataError
from recepfl.modal import fit_dynamic_stiffness, modal_from_mck, natural_frequency_damping, poles_from_fn_zeta

FREQ = np.linspace(0.5, 40.0, 400)


@pytest.fixture(scope="module")
def exact_dyn(rig):
    """Dynamic-stiffness fit of the exact receptances (returns M, C, K of the rig)."""
    return fit_dynamic_stiffness(FREQ, rig.receptance(FREQ))


def test_gains_eq25_assign_fn_and_zeta():
    """Eq (25): the actuated DOF's closed loop m(s² + f̄ s + ḡ) has the assigned f_n and ζ. The
    reference is python-control's damp() of 1/(s² + f̄ s + ḡ) (natural frequency and damping of its
    poles), not a pole formula of recepfl."""
    import control as ct

    fn, zeta = np.array([13.5, 16.0, 19.0]), np.array([0.025, 0.2, 0.5])
    fbar, gbar = control.pole_assignment_gains(fn, zeta)
    for k in range(fn.size):
        wn, z, poles = ct.damp(ct.tf([1.0], [1.0, fbar[k], gbar[k]]), doprint=False)
        np.testing.assert_allclose(wn, 2 * np.pi * fn[k], rtol=1e-12)
        np.testing.assert_allclose(z, zeta[k], rtol=1e-12)
        upper = poles[np.argmax(poles.imag)]
        np.testing.assert_allclose(control.assigned_poles(fn[k], zeta[k])[0], upper, rtol=1e-12)
    mu = poles_from_fn_zeta(fn, zeta)  # and eq (25) as printed: f̄ = −(μ + μ*), ḡ = μ μ*
    np.testing.assert_allclose(fbar, -(mu + mu.conj()).real, rtol=1e-12)
    np.testing.assert_allclose(gbar, (mu * mu.conj()).real, rtol=1e-12)


@pytest.mark.parametrize("fn, zeta", [(0.0, 0.1), (-3.0, 0.1), (16.0, -0.01), (float("nan"), 0.1)])
def test_bad_assignment_is_a_config_error(fn, zeta):
    with pytest.raises(ConfigError):
        control.pole_assignment_gains(fn, zeta)


def test_dynamic_stiffness_fit_recovers_mck(rig, exact_dyn):
    m, c, k = exact_dyn
    np.testing.assert_allclose(m, rig.M, atol=1e-9)
    np.testing.assert_allclose(k, rig.K, atol=1e-6)
    np.testing.assert_allclose(c, rig.C, atol=1e-9)


@pytest.mark.parametrize("fn, zeta", [(13.5, 0.025), (16.0, 0.2), (19.0, 0.5)])
def test_continuous_law_gives_single_assigned_mode(rig, exact_dyn, fn, zeta):
    # brute force: H_cl(s) = (M s² + C s + K − B (Kx + s Kv))⁻¹ by a dense inverse per point;
    # eq (23)–(25) say H_cl,11 = 1 / (m11 (s² + 2ζω s + ω²)) exactly
    ctl = control.design_controller(*exact_dyn, [0], fn, zeta)
    B = ctl.input_matrix()
    s = 2j * np.pi * np.linspace(1, 40, 50)
    Hcl = np.linalg.inv(rig.M * s[:, None, None] ** 2 + rig.C * s[:, None, None] + rig.K
                        - (B @ ctl.Kx)[None] - s[:, None, None] * (B @ ctl.Kv)[None])
    w = 2 * np.pi * fn
    expected = 1.0 / (rig.M[0, 0] * (s**2 + 2 * zeta * w * s + w**2))
    np.testing.assert_allclose(Hcl[:, 0, 0], expected, rtol=1e-9)


def test_continuous_prediction_is_assigned_pole_plus_zero_dynamics(rig, exact_dyn):
    # the other closed-loop poles are the zero dynamics: the rig with DOF 1 clamped
    # (DESIGN.md table: 10.45 and 15.28 Hz with the gaps open)
    ctl = control.design_controller(*exact_dyn, [0], 16.0, 0.1)
    pred = control.predict(rig.M, rig.C, rig.K, ctl, control.LoopConfig(continuous=True))
    assert pred.stable
    np.testing.assert_allclose(pred.assigned, poles_from_fn_zeta(16.0, 0.1), rtol=1e-9)
    clamped = modal_from_mck(rig.M[1:, 1:], rig.C[1:, 1:], rig.K[1:, 1:]).poles
    others = pred.poles[np.abs(pred.poles - pred.assigned[0]) > 1e-6]
    np.testing.assert_allclose(np.sort_complex(others), np.sort_complex(clamped), rtol=1e-9)
    np.testing.assert_allclose(natural_frequency_damping(clamped)[0], [10.45, 15.28], atol=0.01)


def _python_control_loop_poles(rig, ctl, rate):
    """Reference: python-control — ZOH plant, controller u_k = Kx x_k + Kv (x_k − x_{k−1})/dt."""
    import control as ct

    dt = 1.0 / rate
    n = rig.n
    A, Bf = control.plant_state_space(rig.M, rig.C, rig.K)
    B = Bf @ ctl.input_matrix()
    plant = ct.c2d(ct.ss(A, B, np.hstack([np.eye(n), np.zeros((n, n))]), np.zeros((n, 1))), dt, method="zoh")
    # controller state x_{k−1} (n): x_{k+1}' = x_k ; u = (Kx + Kv/dt) x_k − Kv/dt x_{k−1}
    K = ct.ss(np.zeros((n, n)), np.eye(n), -ctl.Kv / dt, ctl.Kx + ctl.Kv / dt, dt)
    loop = ct.feedback(plant, K, sign=+1)
    return ct.poles(loop)


@pytest.mark.parametrize("fn, zeta", [(13.5, 0.025), (16.0, 0.025), (19.0, 0.3)])
def test_sampled_prediction_matches_python_control(rig, exact_dyn, fn, zeta):
    ctl = control.design_controller(*exact_dyn, [0], fn, zeta)
    loop = control.LoopConfig(rate=10_000.0)
    z_ref = _python_control_loop_poles(rig, ctl, loop.rate)
    z = np.linalg.eigvals(control.closed_loop_matrix(rig.M, rig.C, rig.K, ctl, loop))
    for zk in z_ref:
        assert np.min(np.abs(z - zk)) < 1e-9, zk


def test_sampled_damping_is_off_by_ten_to_fifteen_percent_at_low_zeta(rig, exact_dyn):
    # issue 5, Must show: a 10 kHz loop with differentiated displacements misses ζ = 2.5 %
    # by roughly 10–15 % on the reference rig (measured here: −12 % at 13.5 Hz, +15 % at 16 Hz;
    # 19 Hz, far from the 15.3 Hz internal mode, only −3 %)
    off = {}
    for fn in (13.5, 16.0, 19.0):
        ctl = control.design_controller(*exact_dyn, [0], fn, 0.025)
        pred = control.predict(rig.M, rig.C, rig.K, ctl, control.LoopConfig())
        assert pred.stable
        off[fn] = pred.zeta[0] / 0.025 - 1
        assert abs(pred.fn[0] / fn - 1) < 0.005
    assert 0.08 < -off[13.5] < 0.16
    assert 0.10 < off[16.0] < 0.18
    assert abs(off[19.0]) < 0.05
    # and the error vanishes as the rate grows (the continuous limit)
    ctl = control.design_controller(*exact_dyn, [0], 16.0, 0.025)
    fast = control.predict(rig.M, rig.C, rig.K, ctl, control.LoopConfig(rate=1e6))
    assert abs(fast.zeta[0] / 0.025 - 1) < 0.005


def test_butterworth_block_matches_scipy_freqz():
    loop = control.LoopConfig(filter="butter", filter_order=3, filter_cutoff=21.0)
    A, B, C, D = control.butterworth_block(loop)
    b, a = scipy.signal.butter(3, 21.0, fs=loop.rate)
    f = np.array([1.0, 10.0, 21.0, 40.0, 200.0])
    _, ref = scipy.signal.freqz(b, a, worN=f, fs=loop.rate)
    z = np.exp(2j * np.pi * f / loop.rate)
    got = np.array([(C @ np.linalg.solve(zk * np.eye(A.shape[0]) - A, B) + D)[0, 0] for zk in z])
    np.testing.assert_allclose(got, ref, rtol=1e-8, atol=1e-12)


def test_shaker_block_mean_force_against_fine_integration():
    # reference: the continuous shaker + the same sampled PD law integrated with a fine
    # scipy.signal.lsim grid, the force averaged over each sample
    loop = control.LoopConfig(actuator="shaker", rate=2000.0)
    sh = loop.shaker
    A, B, C, D = control.shaker_block(loop)
    steps = 60
    u = np.sin(2 * np.pi * 40 * np.arange(steps) / loop.rate) + 1.0
    state = np.zeros(A.shape[0])
    mean_f = []
    for uk in u:
        mean_f.append((C @ state + D[:, 0] * uk)[0])
        state = A @ state + B[:, 0] * uk
    wa = 2 * np.pi * sh.fn
    sys = scipy.signal.lti([[0, 1], [-wa**2, -2 * sh.zeta * wa]], [[0], [wa**2 * sh.gain]], [[1, 0]], [[0]])
    sub = 400
    z = np.zeros(2)
    e_prev = 0.0
    ref = []
    for uk in u:
        e = uk - z[0]
        v = uk / sh.gain + sh.kp * e + sh.kd * (e - e_prev) * loop.rate
        e_prev = e
        t = np.linspace(0, loop.dt, sub + 1)
        _, y, xs = scipy.signal.lsim(sys, np.full(t.size, v), t, X0=z)
        ref.append(np.trapezoid(y, t) / loop.dt)
        z = xs[-1]
    np.testing.assert_allclose(mean_f, ref, rtol=1e-5, atol=1e-6)
    # DC: with feed-forward the inner loop applies the commanded force exactly
    dc = (C @ np.linalg.solve(np.eye(A.shape[0]) - A, B) + D)[0, 0]
    assert dc == pytest.approx(1.0, rel=1e-10)


def test_nonlinearity_on_actuated_dof_is_cancelled(rig, exact_dyn):
    from dataclasses import replace

    at_dof3 = control.design_controller(*exact_dyn, [0], 16.0, 0.1, rig.nonlinearity)
    assert at_dof3.cancel_row == -1
    moved = replace(rig.nonlinearity, dof=1)
    at_dof1 = control.design_controller(*exact_dyn, [0], 16.0, 0.1, moved)
    assert at_dof1.cancel_row == 0


def test_mimo_gains_decouple_actuated_rows(rig, exact_dyn):
    # actuated DOFs 1 and 3: both rows become m_ii (s² + f̄_i s + ḡ_i) z_i = f_i
    ctl = control.design_controller(*exact_dyn, [0, 2], [13.5, 19.0], [0.05, 0.3])
    pred = control.predict(rig.M, rig.C, rig.K, ctl, control.LoopConfig(continuous=True))
    np.testing.assert_allclose(pred.assigned, poles_from_fn_zeta([13.5, 19.0], [0.05, 0.3]), rtol=1e-9)


def test_missing_dynamic_stiffness_is_a_contract_error(tmp_path, rig, exact_modal):
    from recepfl import store
    from recepfl.modal import to_datasets

    path = tmp_path / "modal.h5"
    store.write(path, "modal", to_datasets(exact_modal, FREQ))
    with pytest.raises(ContractError, match="dynamic-stiffness"):
        control.dynamic_stiffness_from_stored(store.read(path, "modal"), rig.n)


def test_nan_actuated_row_is_a_data_error(exact_dyn):
    m, c, k = (a.copy() for a in exact_dyn)
    k[0, 1] = np.nan
    with pytest.raises(DataError):
        control.design_controller(m, c, k, [0], 16.0, 0.1)


def test_rate_below_nyquist_is_a_config_error():
    with pytest.raises(ConfigError, match="Nyquist"):
        control.check_rate(control.LoopConfig(rate=30.0), [7.6, 11.2, 17.8], 19.0)
    control.check_rate(control.LoopConfig(rate=40.0), [7.6, 11.2, 17.8], 19.0)


def test_loop_table_validation():
    loop = control.loop_from_table({"rate": 5000, "filter": "butter", "force_limit": 0}, filter_order=2)
    assert loop.rate == 5000 and loop.filter_order == 2 and loop.force_limit is None
    with pytest.raises(ConfigError):
        control.loop_from_table({"rat": 5000})
    with pytest.raises(ConfigError):
        control.loop_from_table({"filter": "cheby"})
    with pytest.raises(ConfigError):
        control.loop_from_table({}, force_limit=-1.0)


def test_zero_dynamics_from_the_fit(rig, exact_dyn):
    # DESIGN.md table: zero dynamics (DOF 1 clamped), gaps open: 10.45, 15.28 Hz
    poles = control.zero_dynamics_poles(*exact_dyn, [0])
    np.testing.assert_allclose(natural_frequency_damping(poles)[0], [10.45, 15.28], atol=0.01)
    m, c, k = (a.copy() for a in exact_dyn)
    k[1:] = np.nan  # only the actuated row fitted: no zero dynamics from the fit
    assert control.zero_dynamics_poles(m, c, k, [0]).size == 0


def test_assigned_mode_sets_internal_modes_aside():
    internal = poles_from_fn_zeta([10.45, 15.28], [0.007, 0.01])
    moved = poles_from_fn_zeta(22.0, 0.2)           # where a filter took the assigned mode
    leaked = internal * (1 + 1e-3)
    target = poles_from_fn_zeta(16.0, 0.5)
    poles = np.concatenate([leaked, [moved]])
    # nearest μ alone would pick the 15.28 Hz internal mode
    assert control.assigned_mode_of(poles, [target])[0] == leaked[1]
    assert control.assigned_mode_of(poles, [target], internal)[0] == moved
    # an internal mode not resolved by the fit does not capture the assigned one nearby
    near = poles_from_fn_zeta(16.0, 0.03)
    assert control.assigned_mode_of(np.array([near]), [near], internal[1:])[0] == near


def test_predictor_gives_predict_of_every_controller_to_the_bit(rig, exact_dyn):
    """Predictor (the plant's discretisation and zero dynamics once for many controllers, as
    robust's test matrix) against each prediction computed from scratch — the closed-loop matrix
    of closed_loop_matrix, its poles, the rig's clamped poles, assigned_mode_of — for sampled loops
    with and without the filter and shaker, and the continuous loop."""
    from recepfl.control.prediction import Predictor

    loops = [control.LoopConfig(), control.LoopConfig(filter="butter", filter_order=1, filter_cutoff=21.0,
                                                      actuator="shaker", force_limit=3.0),
             control.LoopConfig(continuous=True)]
    for loop in loops:
        predictor = Predictor(rig.M, rig.C, rig.K, loop)
        for actuated in ([0], [0, 1]):
            for fn, zeta in ((13.5, 0.025), (16.0, 0.1), (19.0, 0.5)):
                ctl = control.design_controller(*exact_dyn, actuated, fn, zeta)
                s, radius, stable = control.poles_of(control.closed_loop_matrix(rig.M, rig.C, rig.K, ctl, loop), loop)
                nearest = control.assigned_mode_of(s, ctl.poles, control.zero_dynamics_poles(rig.M, rig.C, rig.K, actuated))
                pred = predictor(ctl)
                assert pred.poles.tobytes() == s.tobytes() and pred.assigned.tobytes() == nearest.tobytes()
                assert (pred.spectral_radius, pred.stable) == (radius, stable)
                fn_ref, zeta_ref = natural_frequency_damping(nearest)
                assert pred.fn.tobytes() == np.asarray(fn_ref).tobytes() and pred.zeta.tobytes() == np.asarray(zeta_ref).tobytes()
