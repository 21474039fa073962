"""The compensated design (recepfl.compensated) against independent solutions of the sampled loop."""

import numpy as np
import pytest
import scipy.signal

from recepfl import compensated as design
from recepfl import control
from recepfl.errors import ConfigError
from recepfl.modal import natural_frequency_damping

RATE = 10_000.0
VELOCITY_FILTER = control.LoopConfig(filter="butter", filter_order=1, filter_cutoff=21.0, filter_place="velocity")


def python_control_poles(rig, ctl, loop):
    """Reference: python-control, built from transfer functions, not from recepfl's blocks.

    Plant: the rig's M, C, K, ZOH-discretised by ``control.c2d``. Controller per DOF j:
    Kx_j + Kv_j F(z) (z − 1)/(dt z), with F the first-order Butterworth of scipy.signal
    (or 1); closed with positive feedback (u adds to the structure's force).
    """
    import control as ct

    dt = loop.dt
    n = rig.n
    A, Bf = control.plant_state_space(rig.M, rig.C, rig.K)
    B = Bf @ ctl.input_matrix()
    plant = ct.c2d(ct.ss(A, B, np.hstack([np.eye(n), np.zeros((n, n))]), np.zeros((n, 1))), dt, method="zoh")
    if loop.filter == "butter":
        b, a = scipy.signal.butter(loop.filter_order, loop.filter_cutoff, fs=loop.rate)
    else:
        b, a = np.array([1.0]), np.array([1.0])
    K = None
    for j in range(n):
        # Kx + Kv F(z) (z − 1)/(dt z) = [Kx dt z a(z) + Kv b(z)(z − 1)] / (dt z a(z)), fed by x_j
        zden = np.polymul([dt, 0.0], a)
        num = np.polyadd(ctl.Kx[0, j] * zden, ctl.Kv[0, j] * np.polymul(b, [1.0, -1.0]))
        pick = np.zeros((1, n))
        pick[0, j] = 1.0
        channel = ct.series(ct.ss([], [], [], pick, dt), ct.ss(ct.tf(num, zden, dt)))
        K = channel if K is None else ct.parallel(K, channel)
    return ct.poles(ct.feedback(plant, K, sign=+1))


@pytest.fixture(scope="module")
def stiffness(rig):
    return rig.M, rig.C, rig.K


@pytest.mark.parametrize("loop", [control.LoopConfig(), VELOCITY_FILTER], ids=["no-filter", "butter1-velocity"])
@pytest.mark.parametrize("fn, zeta", [(13.5, 0.025), (16.0, 0.1), (19.0, 0.5)])
def test_assigned_pole_is_a_root_of_the_sampled_loop(rig, exact_modal, stiffness, loop, fn, zeta):
    # the gains come from the modal model (realified, design.plant_model); the reference loop
    # is python-control's from the rig's M, C, K: e^{μ dt} must be one of its poles
    ctl = design.design_compensated(exact_modal, [0], fn, zeta, loop, stiffness=stiffness)
    z = python_control_poles(rig, ctl, loop)
    mu = control.assigned_poles(fn, zeta)[0]
    zmu = np.exp(mu * loop.dt)
    assert np.min(np.abs(z - zmu)) < 1e-10
    # the coupling terms of the measured dynamic stiffness are kept
    np.testing.assert_array_equal(ctl.Kx[0, 1:], rig.K[0, 1:])
    np.testing.assert_array_equal(ctl.Kv[0, 1:], rig.C[0, 1:])
    # the controller's own prediction says the same, and the other poles are python-control's
    fnp, zp = natural_frequency_damping(ctl.predicted_poles[np.argmin(np.abs(ctl.predicted_poles - mu))])
    assert abs(fnp / fn - 1) < 1e-9 and abs(zp / zeta - 1) < 1e-9
    s_ref = np.log(z[np.abs(z) > 1e-12].astype(complex)) / loop.dt
    assert ctl.margin == pytest.approx(-np.max(s_ref.real), rel=1e-6, abs=1e-6)
    assert ctl.design == "compensated" and ctl.rate == RATE and ctl.loop == loop


def test_paper_design_misses_where_the_compensated_design_hits(rig, exact_modal, stiffness):
    # the reason for the design: the paper's gains, sampled and filtered, put the pole elsewhere
    paper = control.design_controller(*stiffness, [0], 13.5, 0.05)
    comp = design.design_compensated(exact_modal, [0], 13.5, 0.05, VELOCITY_FILTER, stiffness=stiffness)
    p_paper = control.predict(rig.M, rig.C, rig.K, paper, VELOCITY_FILTER)
    p_comp = control.predict(rig.M, rig.C, rig.K, comp, VELOCITY_FILTER)
    assert abs(p_paper.zeta[0] / 0.05 - 1) > 0.05
    assert abs(p_comp.zeta[0] / 0.05 - 1) < 1e-9 and abs(p_comp.fn[0] / 13.5 - 1) < 1e-10


def test_models_agree_and_continuous_gives_the_paper(rig, exact_modal, stiffness):
    # modal model and dynamic stiffness are two realisations of the same plant: equal gains
    a = design.design_compensated(exact_modal, [0], 16.0, 0.2, VELOCITY_FILTER, stiffness=stiffness)
    b = design.design_compensated(stiffness, [0], 16.0, 0.2, VELOCITY_FILTER)
    np.testing.assert_allclose(a.Kx, b.Kx, rtol=1e-8)
    np.testing.assert_allclose(a.Kv, b.Kv, rtol=1e-8)
    # a continuous loop has nothing to compensate: the paper's gains (eqs 22–25)
    cont = design.design_compensated(stiffness, [0], 16.0, 0.2, control.LoopConfig(continuous=True))
    paper = control.design_controller(*stiffness, [0], 16.0, 0.2)
    np.testing.assert_allclose(cont.Kx, paper.Kx, rtol=1e-9)
    np.testing.assert_allclose(cont.Kv, paper.Kv, rtol=1e-9)


@pytest.mark.parametrize("loop", [
    control.LoopConfig(delay_samples=1),
    control.LoopConfig(actuator="shaker"),
    control.LoopConfig(filter="butter", filter_order=2, filter_place="sensors"),
], ids=["delay", "shaker", "butter2-sensors"])
def test_delay_shaker_and_sensor_filter_are_compensated(rig, exact_modal, stiffness, loop):
    # brute force on the rig's own plant (control.closed_loop_matrix, exact ZOH of M, C, K):
    # det(z* I − A_cl) = 0, i.e. z* is an eigenvalue
    ctl = design.design_compensated(exact_modal, [0], 19.0, 0.1, loop, stiffness=stiffness)
    z = np.linalg.eigvals(control.closed_loop_matrix(rig.M, rig.C, rig.K, ctl, loop))
    zmu = np.exp(control.assigned_poles(19.0, 0.1)[0] * loop.dt)
    assert np.min(np.abs(z - zmu)) < 1e-10


def test_overdamped_assignment_places_both_real_poles(rig, stiffness):
    ctl = design.design_compensated(stiffness, [0], 16.0, 1.5, VELOCITY_FILTER)
    z = np.linalg.eigvals(control.closed_loop_matrix(rig.M, rig.C, rig.K, ctl, VELOCITY_FILTER))
    w = 2 * np.pi * 16.0
    for s in (-1.5 * w + w * np.sqrt(1.25), -1.5 * w - w * np.sqrt(1.25)):
        assert np.min(np.abs(z - np.exp(s * VELOCITY_FILTER.dt))) < 1e-9


def test_unstable_case_is_named_by_the_design(rig, exact_modal, stiffness):
    # with the 21 Hz filter the lagged coupling cancellation destabilises the 15.3 Hz internal
    # mode at 16 Hz, ζ = 2.5 %: the design's margin says so, python-control agrees
    ctl = design.design_compensated(exact_modal, [0], 16.0, 0.025, VELOCITY_FILTER, stiffness=stiffness)
    assert ctl.stable_predicted is False and ctl.margin < 0
    assert np.max(np.abs(python_control_poles(rig, ctl, VELOCITY_FILTER))) > 1


def test_refusals(exact_modal, stiffness):
    with pytest.raises(ConfigError, match="one actuated DOF"):
        design.design_compensated(stiffness, [0, 1], 16.0, 0.1, control.LoopConfig())
    with pytest.raises(ConfigError, match="dynamic-stiffness"):
        design.design_compensated(exact_modal, [0], 16.0, 0.1, control.LoopConfig())
    with pytest.raises(ConfigError):
        design.design_for_loop("optimal", stiffness, stiffness, [0], 16.0, 0.1, control.LoopConfig())
    with pytest.raises(ConfigError):
        design.design_compensated(stiffness, [0], -1.0, 0.1, control.LoopConfig())


# ---------------------------------------------------------------------------------------------
# recepfl simulate --design compensated: sim.h5 stores the gains of every case
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sim_files(tmp_path_factory, rig, exact_modal):
    from recepfl import store
    from recepfl.modal import fit_dynamic_stiffness, to_datasets

    from conftest import PIPELINES

    folder = tmp_path_factory.mktemp("design")
    rig_path = folder / "rig.toml"
    rig_path.write_text((PIPELINES / "gap_rig.toml").read_text().replace("record = 10.0", "record = 2.0"))
    freq = np.linspace(0.5, 40.0, 400)
    modal = folder / "modal.h5"
    store.write(modal, "modal", to_datasets(exact_modal, freq, fit_dynamic_stiffness(freq, rig.receptance(freq))))
    matrix = folder / "matrix.toml"
    matrix.write_text("[matrix]\nfn = [16.0, 19.0]\nzeta = [0.025, 0.2]\n")
    return {"rig": rig_path, "modal": modal, "matrix": matrix, "dir": folder}


def test_cli_compensated_design_stores_gains_that_solve_the_sampled_loop(rig, sim_files):
    from click.testing import CliRunner

    from recepfl import store
    from recepfl.cli import main

    out = sim_files["dir"] / "sim.h5"
    res = CliRunner().invoke(main, ["simulate", str(sim_files["rig"]), "--controller", str(sim_files["modal"]),
                                    "--matrix", str(sim_files["matrix"]), "--design", "compensated",
                                    "--filter", "butter", "--below-gap", "0.01", "--no-open-loop",
                                    "--workers", "1", "-o", str(out)])
    assert res.exit_code == 0, res.output
    # 16 Hz, ζ 2.5 % is named before any simulation (the internal 15.3 Hz mode goes unstable)
    assert "cannot stabilise 1 case" in res.stderr and "16 Hz / ζ 0.025" in res.stderr
    data = store.read(out, "sim")
    assert data.group_attrs("sim")["design"] == "compensated"
    S = {k: np.asarray(data[f"sim/summary/{k}"]) for k in
         ("fn_assigned", "zeta_assigned", "design_stable", "stable_predicted", "zeta_identified",
          "fn_below_gap", "zeta_below_gap", "below_gap_closed", "gap_closed")}
    np.testing.assert_array_equal(S["design_stable"], [False, True, True, True])
    np.testing.assert_array_equal(S["stable_predicted"], S["design_stable"])
    assert np.isnan(S["zeta_identified"][0])            # no ζ claimed for a loop predicted unstable
    for k in range(4):
        Kx = np.asarray(data[f"sim/cases/{k}/Kx"])
        Kv = np.asarray(data[f"sim/cases/{k}/Kv"])
        ctl = control.Controller(np.array([0]), Kx, Kv, rig.M[:1, :1], np.array([S["fn_assigned"][k]]),
                                 np.array([S["zeta_assigned"][k]]))
        z = python_control_poles(rig, ctl, VELOCITY_FILTER)
        zmu = np.exp(control.assigned_poles(S["fn_assigned"][k], S["zeta_assigned"][k])[0] / RATE)
        assert np.min(np.abs(z - zmu)) < 1e-9, k
        if S["design_stable"][k]:
            # the hits below the gap see the linear loop: f_n within 0.3 %, ζ within 3 %
            assert not S["below_gap_closed"][k] and S["gap_closed"][k]
            assert abs(S["fn_below_gap"][k] / S["fn_assigned"][k] - 1) < 3e-3
            assert abs(S["zeta_below_gap"][k] / S["zeta_assigned"][k] - 1) < 3e-2
