"""The first rule downstream of the fit: a careless user's inputs and structures unlike the
three-mass gap rig (other DOF counts, labels, nonlinear and actuated DOFs) get a refusal or a
warning, never a silent answer (docs/errors.md)."""

import warnings

import numpy as np
import pytest

from recepfl import store
from recepfl.modal import fit_dynamic_stiffness, modal_from_mck, to_datasets

from conftest import PIPELINES

FREQ = np.linspace(0.5, 40.0, 400)


@pytest.fixture(scope="module")
def short_rig(tmp_path_factory):
    """The gap rig with 2 s hammer records, and its exact modal model with the dynamic stiffness."""
    from recepfl.rig import load_rig

    folder = tmp_path_factory.mktemp("misuse")
    path = folder / "rig.toml"
    path.write_text((PIPELINES / "gap_rig.toml").read_text().replace("record = 10.0", "record = 2.0"))
    rig = load_rig(path)
    modal = folder / "modal.h5"
    store.write(modal, "modal", to_datasets(modal_from_mck(rig.M, rig.C, rig.K), FREQ,
                                            fit_dynamic_stiffness(FREQ, rig.receptance(FREQ))))
    return path, modal


def test_the_library_s_simulate_warns_of_a_design_that_does_not_hold(short_rig):
    # the paper design with the 21 Hz filter misses ζ = 5 % at 16 Hz by far (docs/control.md): the
    # CLI said so, a notebook's recepfl.simulate did not
    import recepfl
    from recepfl.api.simulate import write_simulation
    from recepfl.errors import RecepflWarning

    rig, modal = short_rig
    filtered = {"filter": "butter", "filter_cutoff": 21.0}
    ctl = recepfl.design(recepfl.ModalFit.from_h5(modal), fn=16, zeta=0.2, loop=filtered)
    with pytest.warns(RecepflWarning, match="does not hold in this loop") as caught:
        res = recepfl.simulate(rig, ctl, open_loop=False)
    zp = res.summary["zeta_predicted"][0]
    assert abs(zp / 0.2 - 1) > 0.2 and any(f"{100 * (zp / 0.2 - 1):+.0f} % in ζ" in str(w.message) for w in caught)
    unstable = recepfl.design(recepfl.ModalFit.from_h5(modal), fn=16, zeta=0.05, loop=filtered)
    with pytest.warns(RecepflWarning) as caught:
        run = write_simulation(modal.parent / "sim.h5", rig, unstable, open_loop=False)
    assert not run["summary"]["stable_predicted"][0] and run["summary"]["diverged"][0]
    said = " ".join(str(w.message) for w in caught)
    assert "1 of 1 case(s) diverged" in said and "predicted unstable" in said
    good = recepfl.design(recepfl.ModalFit.from_h5(modal), fn=16, zeta=0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RecepflWarning)        # a design that holds: no word
        recepfl.simulate(rig, good, open_loop=False)


# ---- zero dynamics: the verdict over what the model speaks for, real zeros judged

ZD_FREQ = np.linspace(3.7, 63.7, 600)


def _zero_dynamics(model, dof, actuated=(1,), method="both"):
    import recepfl
    from recepfl.api import ModalFit
    from recepfl.api.base import in_memory

    modal = ModalFit(in_memory("modal", to_datasets(model, ZD_FREQ)))
    sweep = recepfl.sweep(modal, recepfl.GapFriction(dof=dof, gap=35e-6, k2=1722.6, eps=0.3954),
                          amplitudes=[1e-5, 1e-4, 1e-3])
    return recepfl.zero_dynamics(sweep, actuated=list(actuated), method=method)


def test_the_zero_dynamics_verdict_is_not_decided_by_artefact_zeros_outside_the_band():
    # a 2-DOF chain (m 1.4, 0.9 kg; C = 2e-4 K) fitted with a lower residual, as `recepfl fit` does on
    # its synthesised test: the residual's invariant zeros near 0.03 Hz (Re ≈ -3e-6 rad/s) set the
    # margin and the smallest damping ratio (0.002 %) of a zero dynamics whose one mode is DOF 2
    # clamped at DOF 1: m2 s² + c22 s + k22 (closed form: 11.001 Hz, Re = -c22 / 2 m2 = -0.4778 rad/s)
    from recepfl.modal import ModalModel

    M, K = np.diag([1.4, 0.9]), np.array([[4000.0, -1500.0], [-1500.0, 4300.0]])
    exact = modal_from_mck(M, 2e-4 * K, K)
    lower = np.array([[9.74e-6, 6.50e-6], [6.50e-6, -6.45e-6]], complex)   # two/modal.h5's
    zd = _zero_dynamics(ModalModel(exact.poles, exact.residues, np.array([1, 2]), lower=lower), dof=1)
    assert zd.result.zeros_outside_band >= 1
    pole = zd.result.poles[0]
    assert pole.shape == (1,) and abs(pole[0]) / (2 * np.pi) == pytest.approx(np.sqrt(4300 / 0.9) / (2 * np.pi), rel=2e-3)
    assert zd.stable and zd.margin == pytest.approx(2e-4 * 4300 / (2 * 0.9), rel=2e-2)
    assert zd.result.verdict["min_damping_ratio"] == pytest.approx(2e-4 * 4300 / (2 * 0.9) / np.sqrt(4300 / 0.9), rel=2e-2)
    # a sweep grid reaching past the fitted band (`sweep --freq 0.01:100:…`): the band is the fit's
    import recepfl
    from recepfl.api import ModalFit
    from recepfl.api.base import in_memory

    model = ModalModel(exact.poles, exact.residues, np.array([1, 2]), lower=lower)
    fitted = ModalFit(in_memory("modal", to_datasets(model, ZD_FREQ), {"modal": {"band": [3.7, 63.7]}}))
    wide = recepfl.sweep(fitted, recepfl.GapFriction(dof=1, gap=35e-6, k2=1722.6, eps=0.3954),
                         amplitudes=[1e-5, 1e-4], freq=np.linspace(0.01, 100.0, 4000))
    zd = recepfl.zero_dynamics(wide, actuated=[1], method="exact")
    assert zd.result.verdict_band == (pytest.approx(3.7), pytest.approx(63.7)) and zd.result.zeros_outside_band >= 1
    assert zd.margin == pytest.approx(2e-4 * 4300 / (2 * 0.9), rel=2e-2)


def test_a_real_zero_in_the_right_half_plane_makes_the_zero_dynamics_unstable():
    # the actuated DOF measured where it is not driven (rank-one residues u vᵀ with u ≠ v): the
    # driving-point modal constants of the two modes have opposite signs and H11 has a real zero
    # in the band at +75 rad/s: e^{75 t}. It was left out (only zeros with Im > 0 were branches),
    # and the zero dynamics were called STABLE with a margin of 0.75 rad/s.
    from recepfl.modal import ModalModel

    w, z = 2 * np.pi * np.array([7.0, 12.0]), np.array([0.01, 0.01])
    poles = -z * w + 1j * w * np.sqrt(1 - z**2)
    u = [np.array([1.0, 0.8]), np.array([1.2247, -0.6])]
    v = [np.array([1.0, 0.8]), np.array([-1.2247, -0.6])]
    residues = np.array([np.outer(a, b) / (2j * p.imag) for a, b, p in zip(u, v, poles)])
    model = ModalModel(poles, residues, np.array([1, 2]))
    # independent: the zeros of H11(s) = Σ r/(s - p) + r*/(s - p*) from its numerator polynomial
    numerator = np.zeros(1, complex)
    for j in range(2):
        for r, p in ((residues[j, 0, 0], poles[j]), (np.conj(residues[j, 0, 0]), np.conj(poles[j]))):
            others = [q for k in range(2) for q in (poles[k], np.conj(poles[k])) if q != p]
            numerator = np.polyadd(numerator, r * np.poly(others))
    roots = np.roots(numerator)
    rhp = roots[(np.abs(roots.imag) < 1e-6 * np.abs(roots)) & (roots.real > 0)].real
    assert rhp.size == 1 and 2 * np.pi * 3.7 < rhp[0] < 2 * np.pi * 63.7
    from recepfl.errors import RecepflWarning

    with pytest.warns(RecepflWarning, match="only real poles in the band"):   # the RFP fit assumes a mode
        zd = _zero_dynamics(model, dof=1)        # the nonlinearity at the clamped DOF: H11's zeros
    assert not zd.stable
    assert zd.result.real_zero_max == pytest.approx(rhp[0], rel=1e-6)
    assert zd.margin == pytest.approx(-rhp[0], rel=1e-6)
    rfp = _zero_dynamics(model, dof=1, method="rfp")          # the paper's method alone: judged as well
    assert not rfp.stable and rfp.result.real_zero_max == pytest.approx(rhp[0], rel=1e-6)


def test_a_default_fit_s_negligible_upper_residual_does_not_stop_simulate_and_a_large_one_says_what_to_do():
    # `recepfl fit` at its automatic band fits residual terms; the sample test's upper residual is
    # 8e-10 m/N (2e-6 of the static compliance). simulate refused every such fit, even for the paper
    # design, with "the compensated design needs a strictly proper plant"
    from recepfl.compensated import plant_model
    from recepfl.errors import DataError
    from recepfl.modal import ModalModel
    from recepfl.rig import load_rig

    rig = load_rig(PIPELINES / "gap_rig.toml")
    exact = modal_from_mck(rig.M, rig.C, rig.K)
    static = np.abs(np.linalg.inv(rig.K)[:, 0]).max()          # |H(0)| on the actuated column, closed form
    tiny = ModalModel(exact.poles, exact.residues, exact.dofs, upper=np.full((3, 3), 8e-10, complex))
    plain, with_upper = plant_model(exact, [0]), plant_model(tiny, [0])
    for a, b in zip((plain.A, plain.B, plain.C), (with_upper.A, with_upper.B, with_upper.C)):
        np.testing.assert_array_equal(a, b)
    large = ModalModel(exact.poles, exact.residues, exact.dofs, upper=np.full((3, 3), 0.01 * static, complex))
    with pytest.raises(DataError, match=r"0\.01 of the modes' static compliance.*--no-residuals"):
        plant_model(large, [0])


def test_a_hammer_at_a_dof_that_is_not_actuated_is_refused(short_rig):
    # a 5-DOF chain actuated at DOF 3 and hit at DOF 1 ([hammer] dof = 1, the template's) "identified"
    # 34.5 Hz, ζ 3.7 % for the assigned 16 Hz, 10 %, exit 0: H11 of an un-linearised DOF
    import recepfl
    from recepfl.errors import ConfigError

    rig, modal = short_rig
    ctl = recepfl.design(recepfl.ModalFit.from_h5(modal), fn=16, zeta=0.1, actuated=[2])
    with pytest.raises(ConfigError, match=r"\[hammer\] dof = 1 is not an actuated DOF \(2\).*set \[hammer\] dof = 2"):
        recepfl.simulate(rig, ctl, open_loop=False)


def test_an_overdamped_assignment_is_not_identified_as_another_mode():
    # ζ = 1.5 assigned: H11 = 1/(m (s - p1)(s - p2)) with two real poles, and the 15.3 Hz internal mode
    # leaking in; the identification named the internal mode as the assigned one (15.3 Hz, ζ 1 %)
    from recepfl.closedloop.identify import identify_assigned_mode
    from recepfl.control import assigned_poles

    freq = np.linspace(2.0, 40.0, 800)
    s = 2j * np.pi * freq
    w0, wi = 2 * np.pi * 16.0, 2 * np.pi * 15.3
    p1, p2 = -w0 * (1.5 - np.sqrt(1.25)), -w0 * (1.5 + np.sqrt(1.25))
    H11 = 1 / (1.4 * (s - p1) * (s - p2)) + 0.05 / (1.4 * (s**2 + 2 * 0.01 * wi * s + wi**2))
    assert assigned_poles(16.0, 1.5)[0].imag == 0
    got = identify_assigned_mode(freq, H11, 16.0, 1.5, n_internal=2, band=(2.0, 40.0))
    assert np.isnan(got["fn"]) and np.isnan(got["zeta"])
    mode = identify_assigned_mode(freq, 1 / (1.4 * (s**2 + 2 * 0.1 * w0 * s + w0**2)) + H11 * 0, 16.0, 0.1,
                                  n_internal=2, band=(2.0, 40.0))
    assert mode["fn"] == pytest.approx(16.0, rel=1e-6) and mode["zeta"] == pytest.approx(0.1, rel=1e-6)


def test_the_report_does_not_call_a_failed_rfp_cross_check_agreement(tmp_path):
    # a 5-DOF chain actuated at DOF 3: the RFP poles missed the exact ones by 290 % (zerodyn warned),
    # and the report's verdict said they "agree with the exact ones within 2.9e+02 %"
    import recepfl
    from recepfl import report
    from recepfl.api import ModalFit
    from recepfl.api.base import in_memory
    from recepfl.errors import RecepflWarning
    from recepfl.rig import chain_stiffness

    K = chain_stiffness([2500.0, 3000.0, 2800.0, 2000.0, 2600.0], [6000.0, 1500.0, 3000.0, 1200.0])
    M = np.diag([1.4, 1.2, 0.9, 1.1, 0.8])
    modal = ModalFit(in_memory("modal", to_datasets(modal_from_mck(M, 2e-4 * K, K), ZD_FREQ)))
    sweep = recepfl.sweep(modal, recepfl.GapFriction(dof=5, gap=35e-6, k2=1722.6, eps=0.3954), amplitudes=[1e-5, 1e-4])
    with pytest.warns(RecepflWarning, match="differ by"):
        zd = recepfl.zero_dynamics(sweep, actuated=[3])
    zd.to_h5(tmp_path / "zerodyn.h5")
    text = report.verdicts(report.load_study(tmp_path))[1].text
    assert "DIFFER from the exact ones" in text and "agree" not in text


def test_design_refuses_a_loop_typo_and_a_count_of_assignments_unlike_the_actuated_dofs(short_rig):
    # loop={"filtr": ...} was accepted (the rig's loop used without a word until simulate's TypeError);
    # three f_n for two actuated DOFs raised numpy's broadcast ValueError; ζ = 0 was designed silently
    import recepfl
    from recepfl.errors import ConfigError, RecepflWarning

    modal = recepfl.ModalFit.from_h5(short_rig[1])
    with pytest.raises(ConfigError, match=r"'filtr' unknown: the loop's settings are .*filter,"):
        recepfl.design(modal, fn=16, zeta=0.1, loop={"filtr": "butter"})
    with pytest.raises(ConfigError, match="loop rate = 'fast' is not valid"):
        recepfl.design(modal, fn=16, zeta=0.1, loop={"rate": "fast"})
    with pytest.raises(ConfigError, match=r"3 values of fn for 2 actuated DOF\(s\) \[1, 2\]"):
        recepfl.design(modal, fn=[16, 18, 20], zeta=0.1, actuated=[1, 2])
    with pytest.warns(RecepflWarning, match="ζ = 0: an undamped pole"):
        recepfl.design(modal, fn=16, zeta=0.0)
    assert recepfl.design(modal, fn=16, zeta=0.1, loop={"filter": "butter", "rate": 5000}).loop["rate"] == 5000


def test_the_internal_response_is_the_nonlinear_dof_never_the_hit_one():
    # "H13" was the response at array position 2 whatever the rig: on a 5-DOF chain hit and actuated at
    # DOF 3 it was the driving point H33 again, drawn as the internal dynamics
    from recepfl.closedloop.config import HammerConfig, SimSetup
    from recepfl.rig import rig_from_config

    def setup(masses, nl_dof, hit):
        n = len(masses)
        config = {"rig": {"masses": masses, "grounding_springs": [2500.0] * n, "connecting_springs": [1500.0] * (n - 1)}}
        if nl_dof:
            config["nonlinearity"] = {"dof": nl_dof, "gap": 3.5e-5, "k2": 1722.6, "eps": 0.3}
        return SimSetup(rig_from_config(config), None, None, hammer=HammerConfig(dof=hit - 1))

    assert setup([1.4, 1.2, 0.9], 3, 1).internal_index == 2          # the paper's H13
    assert setup([1.0] * 5, 5, 3).internal_index == 4                # the nonlinear DOF 5, not H33
    assert setup([1.0] * 5, 3, 3).internal_index == 4                # nonlinear at the hit DOF: the last other
    assert setup([1.0, 1.0], None, 2).internal_index == 0


def test_an_overdamped_case_is_compared_with_its_own_slower_real_pole():
    # ζ = 1.5 at 16 Hz: the assigned slower real pole is at 16 (1.5 - √1.25) = 6.111 Hz; predicted 6.089 Hz,
    # ζ 1.0 was said "-61.9 % in f_n, -33 % in ζ off the assignment"
    from recepfl.api.simulate import off_assignment

    table = {"zeta_assigned": [1.5, 1.5], "zeta_predicted": [1.0, 1.0], "fn_assigned": [16.0, 16.0],
             "fn_predicted": [16 * (1.5 - np.sqrt(1.25)) * 0.9965, 4.0], "stable_predicted": [True, True]}
    count, dz, df = off_assignment(table)
    assert count == 1 and dz == 0 and df == pytest.approx(100 * (4.0 / (16 * (1.5 - np.sqrt(1.25))) - 1))


@pytest.mark.parametrize("matrix", [[(16, 0.1, 3)], [], [("a", 0.1)], (16, 0.1)])
def test_a_malformed_matrix_of_the_api_is_a_config_error(short_rig, matrix):
    # a triple, a string or a bare pair raised ValueError / TypeError; an empty list simulated nothing, silently
    import recepfl
    from recepfl.errors import ConfigError

    ctl = recepfl.design(recepfl.ModalFit.from_h5(short_rig[1]), fn=16, zeta=0.1)
    with pytest.raises(ConfigError, match="matrix"):
        recepfl.simulate(short_rig[0], ctl, matrix=matrix, open_loop=False)


# ---- the notebook API: the CLI's mistakes through the functions

@pytest.mark.parametrize("dof", [3.5, 0, -1, True, "x"])
def test_a_gap_at_a_dof_that_is_no_dof_label_is_refused(dof):
    # GapFriction(dof=3.5) acted at DOF 3 (int() of the label) and stored nl_dof = 3.5; 0 and -1 were kept
    import recepfl
    from recepfl.errors import ConfigError

    with pytest.raises(ConfigError, match="the nonlinear DOF is a DOF label"):
        recepfl.GapFriction(dof=dof, gap=35e-6, k2=1722.6, eps=0.3)
    whole = recepfl.GapFriction(dof=3.0, gap=35e-6, k2=1722.6, eps=0.3)
    assert whole.dof == 3 and type(whole.dof) is int


def test_design_refuses_a_repeated_or_fractional_actuated_dof(short_rig):
    # actuated=[1, 1] designed DOF 1 twice ("DOF 1, 1 assigned …"); actuated=[1.5] was DOF 1
    import recepfl
    from recepfl.errors import ConfigError, DataError

    modal = recepfl.ModalFit.from_h5(short_rig[1])
    with pytest.raises(ConfigError, match=r"actuated DOFs \[1, 1\] repeat a DOF"):
        recepfl.design(modal, fn=16, zeta=0.1, actuated=[1, 1])
    with pytest.raises(DataError, match="actuated DOF 1.5 is not a DOF number"):
        recepfl.design(modal, fn=16, zeta=0.1, actuated=[1.5])
    assert recepfl.design(modal, fn=16, zeta=0.1, actuated=[2.0]).actuated_dofs.tolist() == [2]


def test_the_api_names_the_object_it_takes_and_reads_a_zerodyn_path(short_rig, tmp_path):
    # simulate(zerodyn="zerodyn.h5") raised AttributeError, zerodyn=<Sweep> KeyError 'actuated_dofs';
    # identify(<FRFMatrix>) AttributeError 'dofs'; robust(<ModalFit>) "expected str, bytes or os.PathLike"
    import recepfl
    from recepfl.api.frf import FRFMatrix

    rig, path = short_rig
    modal = recepfl.ModalFit.from_h5(path)
    sweep = recepfl.sweep(modal, recepfl.GapFriction(dof=3, gap=35e-6, k2=1722.6, eps=0.3954), amplitudes=[1e-5, 1e-4])
    zd = recepfl.zero_dynamics(sweep, actuated=[1], method="exact")
    zd.to_h5(tmp_path / "zerodyn.h5")
    ctl = recepfl.design(modal, fn=16, zeta=0.1)
    with pytest.raises(TypeError, match="zerodyn is a ZeroDynamics .* or the path of a zerodyn.h5, not Sweep"):
        recepfl.simulate(rig, ctl, zerodyn=sweep, open_loop=False)
    run = recepfl.simulate(rig, ctl, zerodyn=tmp_path / "zerodyn.h5", open_loop=False)
    assert run.file.group_attrs("sim")["zerodyn_stable"] == zd.stable
    frf = FRFMatrix(store.read(store.write(tmp_path / "frf.h5", "frf", {
        "frf/freq": FREQ, "frf/H": modal.receptance(FREQ), "frf/out_dofs": [1, 2, 3], "frf/in_dofs": [1, 2, 3]}), "frf"))
    with pytest.raises(TypeError, match=r"identify\(\) takes a ModalFit .* not FRFMatrix"):
        recepfl.identify(frf, "stepped.csv", nl_dof=3)
    with pytest.raises(TypeError, match=r"robust\(\) takes an FRFMatrix .* not ModalFit"):
        recepfl.robust(modal, samples=2)


def test_the_repr_of_a_case_with_nothing_identified_says_so(short_rig):
    # "identified f_n nan Hz / ζ nan % for assigned 16 Hz / 150 %"
    import recepfl

    rig, path = short_rig
    with pytest.warns(Warning):
        res = recepfl.simulate(rig, recepfl.design(recepfl.ModalFit.from_h5(path), fn=16, zeta=1.5), open_loop=False)
    assert np.isnan(res.summary["fn_identified"][0])
    assert "nothing identified (no oscillating mode to identify) for assigned 16 Hz / 150 %" in repr(res)
    assert "nan" not in repr(res)


def test_simulate_warns_of_zero_dynamics_made_for_another_nonlinearity_than_the_rig_s(short_rig):
    # `simulate --zerodyn` of a sweep with --nl-dof 2 --gap 1e-4 on the rig of a 35 µm gap at DOF 3 stored
    # zerodyn_stable beside the results without a word: a verdict for another nonlinearity
    import recepfl
    from recepfl.errors import RecepflWarning

    rig, path = short_rig
    modal = recepfl.ModalFit.from_h5(path)
    ctl = recepfl.design(modal, fn=16, zeta=0.1)

    def zero_dynamics(nl):
        return recepfl.zero_dynamics(recepfl.sweep(modal, nl, amplitudes=[1e-5, 1e-3]), actuated=[1], method="exact")

    other = zero_dynamics(recepfl.GapFriction(dof=2, gap=1e-4, k2=1722.6, eps=0.3954))
    with pytest.warns(RecepflWarning, match=r"its verdict is for a gap of 0\.0001 m at DOF 2 .* the rig's is 3\.5e-05 m "
                                            r"at DOF 3 .* rerun sweep --config"):
        recepfl.simulate(rig, ctl, zerodyn=other, open_loop=False)
    identified = zero_dynamics(recepfl.GapFriction(dof=3, gap=35.1e-6, k2=1730.0, eps=0.39))   # an identified law
    with warnings.catch_warnings():
        warnings.simplefilter("error", RecepflWarning)
        recepfl.simulate(rig, ctl, zerodyn=identified, open_loop=False)


def test_a_sweep_grid_outside_the_fitted_band_is_warned_of():
    # `sweep --freq 100:200:50` on a 3.7–63.7 Hz fit: H_nl of the model extrapolated, written without a word
    import recepfl
    from recepfl.api import ModalFit
    from recepfl.api.base import in_memory
    from recepfl.errors import RecepflWarning
    from recepfl.modal import ModalModel

    M, K = np.diag([1.4, 0.9]), np.array([[4000.0, -1500.0], [-1500.0, 4300.0]])
    exact = modal_from_mck(M, 2e-4 * K, K)
    model = ModalModel(exact.poles, exact.residues, np.array([1, 2]))
    fitted = ModalFit(in_memory("modal", to_datasets(model, ZD_FREQ, fit_dynamic_stiffness(ZD_FREQ, model.receptance(ZD_FREQ))),
                                {"modal": {"band": [3.7, 63.7]}}))
    nl = recepfl.GapFriction(dof=2, gap=35e-6, k2=1722.6, eps=0.3954)
    with pytest.warns(RecepflWarning, match=r"50 of 50 lines of the frequency grid 100–200 Hz lie outside the fitted "
                                            r"band 3\.7–63\.7 Hz"):
        recepfl.sweep(fitted, nl, amplitudes=[1e-4], freq=np.linspace(100.0, 200.0, 50))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RecepflWarning)
        recepfl.sweep(fitted, nl, amplitudes=[1e-4], freq=np.linspace(5.0, 60.0, 50))   # within: no word
        recepfl.sweep(fitted, nl, amplitudes=[1e-4])                                    # the fit's own grid


def test_entries_of_multi_digit_labels_are_named_apart():
    # DOFs 1 and 11: the panels of H1,11 and H11,1 were both titled "H111", and sweep.plot(entry=(11, 1))
    # looked up the first of them
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import recepfl
    from recepfl.api import ModalFit
    from recepfl.api.base import in_memory
    from recepfl.modal import ModalModel
    from recepfl.report.figures_nonlinear import figure_sweep

    M, K = np.diag([1.4, 0.9]), np.array([[4000.0, -1500.0], [-1500.0, 4300.0]])
    exact = modal_from_mck(M, 2e-4 * K, K)
    model = ModalModel(exact.poles, exact.residues, np.array([1, 11]))
    fitted = ModalFit(in_memory("modal", to_datasets(model, ZD_FREQ, fit_dynamic_stiffness(ZD_FREQ, model.receptance(ZD_FREQ)))))
    sweep = recepfl.sweep(fitted, recepfl.GapFriction(dof=11, gap=35e-6, k2=1722.6, eps=0.3954), amplitudes=[1e-4])
    titles = [p.title for p in figure_sweep(sweep._study()).panels]
    assert titles == ["H11", "H1,11", "H11,1", "H11,11"]    # one-digit labels as before (H13 of the paper)
    _, ax = plt.subplots()
    sweep.plot(ax=ax, entry=(11, 1))
    assert ax.get_title() == "H11,1"
    plt.close("all")


def test_a_band_beyond_the_data_is_stored_as_the_lines_fitted():
    # `fit --band 3 2500` on data that end at 64 Hz said "3 modes in 3–2500 Hz" and stored that band:
    # a later sweep up to 2500 Hz then passed as within the fitted band (its extrapolation unwarned)
    import recepfl
    from recepfl.errors import RecepflWarning

    from conftest import SAMPLE_DATA

    frf = recepfl.read_frf(SAMPLE_DATA / "frf_bin.uff")
    top = float(frf.freq[-1])
    with pytest.warns(RecepflWarning, match=rf"--band 3–2500 Hz reaches beyond the data \(.*–{top:g} Hz\): "
                                            rf"fitted, and stored, as 3–{top:g} Hz"):
        modal = recepfl.fit(frf, band=(3, 2500), modes=3)
    assert modal.band == (3.0, top)
    nl = recepfl.GapFriction(dof=3, gap=35e-6, k2=1722.6, eps=0.3954)
    with pytest.warns(RecepflWarning, match=rf"lie outside the fitted band 3–{top:g} Hz"):
        recepfl.sweep(modal, nl, amplitudes=[1e-4], freq=np.linspace(10.0, 2500.0, 50))
    with warnings.catch_warnings():   # a band within a line spacing of the data's ends: no word, kept as given
        warnings.simplefilter("error", RecepflWarning)
        assert recepfl.fit(frf, band=(3, 25), modes=3).band == (3.0, 25.0)
