"""Closed-loop virtual hammer tests (recepfl.closedloop) and ``recepfl simulate``."""

import json
import math
import os
from dataclasses import replace

import numpy as np
import pytest
import scipy.signal
from click.testing import CliRunner

from recepfl import closedloop as cl
from recepfl import control, store
from recepfl.cli import main
from recepfl.modal import fit_dynamic_stiffness, modal_from_mck, natural_frequency_damping, synthesise, to_datasets

from conftest import PIPELINES, SAMPLE_DATA
from reference_ivp import reference_loop

FREQ = np.linspace(0.5, 40.0, 400)
MATRIX_ZETA = [0.025, 0.035, 0.05, 0.075, 0.10, 0.15, 0.20, 0.25, 0.30, 0.35, 0.40, 0.45, 0.50]
MATRIX = [(fn, z) for fn in (13.5, 16.0, 19.0) for z in MATRIX_ZETA]


@pytest.fixture(scope="module")
def exact_dyn(rig):
    return fit_dynamic_stiffness(FREQ, rig.receptance(FREQ))


def _setup(rig, dyn, **loop):
    return cl.prepare(cl.SimSetup(rig, dyn, control.LoopConfig(**loop)))


# ---------------------------------------------------------------------------------------------
# building blocks against closed forms
# ---------------------------------------------------------------------------------------------
def test_half_sine_impulse_is_exact():
    # ∫ F sin(πt/τ) dt over the pulse = 2Fτ/π
    f = cl.half_sine_force(12.0, 2.05e-3, 1e-4, 40)
    assert f.sum() * 1e-4 == pytest.approx(2 * 12.0 * 2.05e-3 / math.pi, rel=1e-12)
    assert f.max() <= 12.0 and np.all(f[21:] == 0)


def test_h1_of_a_known_discrete_system():
    # x = lfilter(b, a, f): the discrete transfer function is freqz(b, a) exactly; H1 applies
    # the half-sample advance e^{iπ f dt}, divided out here
    dt = 1e-3
    b, a = scipy.signal.cheby1(4, 1.0, 60.0, fs=1 / dt)
    rng = np.random.default_rng(1)
    T = 4000
    f = np.zeros((3, T))
    f[:, :50] = rng.normal(size=(3, 50))
    x = scipy.signal.lfilter(b, a, f, axis=1)[:, :, None]
    freq, H, coh = cl.h1_estimate(x, f, dt, fmax=100.0)
    _, ref = scipy.signal.freqz(b, a, worN=freq, fs=1 / dt)
    np.testing.assert_allclose(H[:, 0] * np.exp(-1j * np.pi * freq * dt), ref, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(coh[1:, 0], 1.0, atol=1e-9)


def test_rational_fit_recovers_three_modes(exact_modal):
    freq = np.linspace(2, 40, 300)
    H = exact_modal.receptance(freq)[:, 0, 0]
    poles = cl.fit_common_poles(freq, H[:, None], 6)
    poles = np.sort_complex(poles[poles.imag > 0])
    # the fit's round-off floor on these exact data is 0.5–2e-7 for the 17.7 Hz pole (20, 40 or
    # 100 iterations give 1.1e-7, 0.6e-7, 1.8e-7 on an AMD EPYC; below 1e-7 on an Intel core)
    np.testing.assert_allclose(poles, np.sort_complex(exact_modal.poles), rtol=5e-7)


def test_leak_aware_fit_against_one_mode_fit():
    # a strong assigned mode at 16 Hz and a weak leaked pole–zero pair near 15.3 Hz (the
    # sampled loop's H11): the plain one-mode fit is biased, the fit with the leak is not
    freq = np.linspace(2, 40, 400)
    lam = np.array([complex(*p) for p in [(-0.0286 * 2 * np.pi * 16, 2 * np.pi * 16 * 0.99959),
                                           (-0.003 * 2 * np.pi * 15.3, 2 * np.pi * 15.3),
                                           (-0.006 * 2 * np.pi * 10.45, 2 * np.pi * 10.45)]])
    res = np.array([-0.5j / (1.4 * lam[0].imag), 3e-5 + 2e-4j, 1e-5j]).reshape(3, 1, 1)
    H11 = synthesise(lam, res, freq=freq)[:, 0, 0]
    fn0, zeta0 = natural_frequency_damping(lam[0])
    got = cl.identify_assigned_mode(freq, H11, 16.0, 0.025, 2, (2.0, 40.0))
    assert got["fn"] == pytest.approx(fn0, rel=1e-6) and got["zeta"] == pytest.approx(zeta0, rel=1e-5)
    assert abs(got["fn_onemode"] / fn0 - 1) > 10 * abs(got["fn"] / fn0 - 1)


@pytest.mark.parametrize("zeta", [0.01, 0.05, 0.2])
def test_log_decrement_of_a_damped_cosine(zeta):
    dt = 1e-4
    t = np.arange(0, 5, dt)
    w = 2 * np.pi * 16
    x = np.exp(-zeta * w * t) * np.cos(w * np.sqrt(1 - zeta**2) * t - 1.2)
    assert cl.log_decrement_damping(x, dt) == pytest.approx(zeta, rel=2e-3)


# ---------------------------------------------------------------------------------------------
# the closed loop
# ---------------------------------------------------------------------------------------------
def test_compiled_loop_against_solve_ivp_loop(rig, exact_dyn):
    # reference: the same loop stepped in Python, the plant advanced by solve_ivp with event
    # detection restarted at every sample (rtol 1e-12); 0.1 s after a 20 N hit, gaps closing
    setup = cl.prepare(cl.SimSetup(rig, exact_dyn, control.LoopConfig(), hammer=cl.HammerConfig(peak_forces=(20.0,))))
    ctl = control.design_controller(*exact_dyn, [0], 16.0, 0.025, rig.nonlinearity)
    x = cl.simulate_hits(setup, ctl)["x"][0, :1000]
    ref = reference_loop(setup, ctl, 20.0, 1000)
    assert np.abs(x[:, 2]).max() > 2 * rig.nonlinearity.gap_right
    assert np.abs(x - ref["x"]).max() < 1e-9 * np.abs(x).max()


def _check_continuous(result, rig):
    fn, zeta = result["fn_assigned"], result["zeta_assigned"]
    assert not result["diverged"] and not result["saturated"]
    assert result["fn_identified"] == pytest.approx(fn, rel=2e-3)
    assert result["zeta_identified"] == pytest.approx(zeta, rel=2e-2)
    # H11 of the closed loop is the single assigned mode 1/(m(s² + 2ζωs + ω²))
    s = 2j * np.pi * result["freq"]
    w = 2 * np.pi * fn
    single = 1.0 / (rig.M[0, 0] * (s**2 + 2 * zeta * w * s + w**2))
    band = (result["freq"] > 2) & (result["freq"] < 40)
    err = np.abs(result["H11"][band] - single[band]).max() / np.abs(single[band]).max()
    assert err < 0.01, err
    # z2, z3 decay (the zero dynamics are stable): the last second is far below the peak
    x = result["x"]
    last = x[-10_000:, 1:]
    assert np.all(np.abs(last).max(axis=0) < 0.15 * np.abs(x[:, 1:]).max(axis=0))


def test_continuous_controller_meets_assignment(rig, exact_dyn):
    setup = _setup(rig, exact_dyn, continuous=True)
    for fn, zeta in [(13.5, 0.025), (16.0, 0.1), (19.0, 0.4)]:
        result = cl.run_case(setup, fn, zeta)
        _check_continuous(result, rig)
        # the hits close the gaps (the paper: nonlinearity induced in every test)
        assert np.abs(result["x"][:, 2]).max() > rig.nonlinearity.gap_right


@pytest.mark.slow
def test_continuous_matrix_meets_assignment_every_case(rig, exact_dyn):
    setup = _setup(rig, exact_dyn, continuous=True)
    for result in cl.run_matrix(setup, MATRIX, workers=2):
        _check_continuous(result, rig)


def _check_sampled(result, f_tol=5e-3, z_tol=5e-2):
    assert not result["diverged"] and result["stable_predicted"]
    assert result["fn_identified"] == pytest.approx(result["fn_predicted"], rel=f_tol)
    assert result["zeta_identified"] == pytest.approx(result["zeta_predicted"], rel=z_tol)


def test_sampled_loop_agrees_with_prediction(rig, exact_dyn):
    setup = _setup(rig, exact_dyn)
    r16 = cl.run_case(setup, 16.0, 0.025)
    _check_sampled(r16)
    # the assignment itself is missed (ζ +15 % at 16 Hz) and the plain one-mode fit is biased
    # by the leaked 15.3 Hz internal mode more than the leak-aware fit
    assert r16["zeta_identified"] / 0.025 - 1 > 0.08
    assert abs(r16["fn_onemode"] / r16["fn_predicted"] - 1) > 2 * abs(r16["fn_identified"] / r16["fn_predicted"] - 1)
    for fn, zeta in [(13.5, 0.025), (19.0, 0.3)]:
        _check_sampled(cl.run_case(setup, fn, zeta))


@pytest.mark.parametrize("fn, zeta", [(13.5, 0.025), (16.0, 0.025), (16.0, 0.1), (19.0, 0.035), (19.0, 0.5)])
def test_leak_aware_fit_stops_when_the_assigned_mode_settles(rig, exact_dyn, monkeypatch, fn, zeta):
    # reference: the closed-form pole of the sampled loop, gaps open (control.predict: the
    # discrete closed-loop eigenvalues, held to python-control's by tests/test_control.py).
    # Hits at 1 % of the force keep the gaps open: the loop is that linear loop, and the
    # identified pole must be its pole; the gap-closing hits within the thresholds of
    # _check_sampled. The leak-aware fit never reaches its 1e-10 tolerance on these data: on
    # the linear hits' H1 it must stop on the settled assigned mode (identify.SETTLED) well
    # before the 20-solve cap (the gap-closing hits' mode may wander at 1e-5 up to the cap)
    from recepfl.closedloop import identify

    solves = []
    real = identify.common_denominators

    def counting(*args, **kwargs):
        until = kwargs.get("until")

        def counted(k, basis, previous, d):
            solves[-1] += k == 0
            return bool(until and until(k, basis, previous, d))

        solves.append(1)
        return real(*args, **{**kwargs, "until": counted})

    monkeypatch.setattr(identify, "common_denominators", counting)
    setup = cl.prepare(cl.SimSetup(rig, exact_dyn, control.LoopConfig(), below_gap=0.01))
    result = cl.run_case(setup, fn, zeta)
    assert not result["below_gap_closed"]
    assert result["fn_below_gap"] == pytest.approx(result["fn_predicted"], rel=2e-5)
    assert result["zeta_below_gap"] == pytest.approx(result["zeta_predicted"], rel=5e-5)
    _check_sampled(result)
    assert len(solves) == 2 and solves[1] < 10 and solves[0] <= 20, solves


@pytest.mark.slow
def test_sampled_matrix_agrees_with_prediction(rig, exact_dyn):
    setup = _setup(rig, exact_dyn)
    for result in cl.run_matrix(setup, MATRIX, workers=2):
        _check_sampled(result)


def _noisy_dynamic_stiffness(rig, level=0.02, seed=3):
    """A modal model fitted to noisy FRFs — stand-in for the fit of sample_data/: the exact
    receptances with 2 % complex noise, through the dynamic-stiffness fit."""
    rng = np.random.default_rng(seed)
    H = rig.receptance(FREQ)
    noise = level * np.abs(H) * (rng.normal(size=H.shape) + 1j * rng.normal(size=H.shape)) / np.sqrt(2)
    return fit_dynamic_stiffness(FREQ, H + noise)


@pytest.mark.slow
def _check_matrix(results):
    """Every case of the matrix checked: the ideal loop has no force limit, so a saturated or
    diverged case is a failure, not a case to skip."""
    assert len(results) == len(MATRIX)
    for result in results:
        case = (result["fn_assigned"], result["zeta_assigned"])
        assert not result["saturated"] and not result["diverged"], case
        _check_sampled(result, f_tol=1e-2, z_tol=1e-1)


def test_controller_from_noisy_receptances(rig):
    dyn = _noisy_dynamic_stiffness(rig)
    setup = _setup(rig, dyn)
    _check_matrix(cl.run_matrix(setup, MATRIX, workers=2))


@pytest.fixture(scope="module")
def sample_data_dyn(tmp_path_factory, rig):
    """Dynamic stiffness of the modal model fitted to the noisy sample_data/ (recepfl import + fit)."""
    folder = tmp_path_factory.mktemp("sample")
    runner = CliRunner()
    frf, modal = folder / "frf.h5", folder / "modal.h5"
    res = runner.invoke(main, ["import", str(SAMPLE_DATA / "frf_bin.uff"), "-o", str(frf)])
    assert res.exit_code == 0, res.output
    res = runner.invoke(main, ["fit", str(frf), "-o", str(modal), "--band", "2", "30"])
    assert res.exit_code == 0, res.output
    return control.dynamic_stiffness_from_stored(store.read(modal, "modal"), rig.n)


def test_controller_from_sample_data_fit(rig, sample_data_dyn):
    setup = _setup(rig, sample_data_dyn)
    for fn, zeta in [(13.5, 0.025), (16.0, 0.05), (19.0, 0.3)]:
        _check_sampled(cl.run_case(setup, fn, zeta), f_tol=1e-2, z_tol=1e-1)


@pytest.mark.slow
def test_controller_from_sample_data_fit_matrix(rig, sample_data_dyn):
    setup = _setup(rig, sample_data_dyn)
    _check_matrix(cl.run_matrix(setup, MATRIX, workers=2))


def test_force_limit_saturates_and_is_flagged(rig, exact_dyn):
    setup = _setup(rig, exact_dyn, force_limit=1.5)
    result = cl.run_case(setup, 16.0, 0.025)
    assert result["saturated"] and result["max_demand"] > 1.5
    assert np.abs(result["u"]).max() <= 1.5 + 1e-12
    free = cl.run_case(_setup(rig, exact_dyn, force_limit=100.0), 16.0, 0.025)
    assert not free["saturated"] and free["max_demand"] == pytest.approx(free["max_abs_u"])


def test_unstable_loop_is_flagged_not_nan(rig, exact_dyn):
    # a second-order 21 Hz filter on every sensor signal destabilises the loop (prediction)
    setup = _setup(rig, exact_dyn, filter="butter", filter_order=2, filter_place="sensors")
    result = cl.run_case(setup, 16.0, 0.1)
    assert not result["stable_predicted"]
    assert result["diverged"]
    assert np.all(np.isfinite(result["x"])) and np.all(np.isfinite(result["u"]))
    assert math.isnan(result["fn_identified"])


def test_nonlinearity_at_actuated_dof_is_cancelled_in_the_sampled_loop(rig, exact_dyn):
    moved = replace(rig, nonlinearity=replace(rig.nonlinearity, dof=1))
    setup = _setup(moved, exact_dyn)
    result = cl.run_case(setup, 16.0, 0.1)
    assert np.abs(result["x"][:, 0]).max() > moved.nonlinearity.gap_right  # gaps close at DOF 1
    _check_sampled(result)
    # without the cancellation the same hits give a different (amplitude-dependent) mode
    m, c, k = exact_dyn
    ctl = control.design_controller(m, c, k, [0], 16.0, 0.1, nonlinearity=None)
    run = cl.simulate_hits(setup, ctl)
    freq, H, _ = cl.h1_estimate(run["x"], run["f_ext"], setup.loop.dt, 50.0)
    other = cl.identify_assigned_mode(freq, H[:, 0], 16.0, 0.1, 2, (2.0, 40.0))
    assert abs(other["fn"] / result["fn_predicted"] - 1) > 5e-3 or abs(other["zeta"] / result["zeta_predicted"] - 1) > 5e-2


def test_open_loop_run(rig, exact_dyn):
    result = cl.run_open_loop(_setup(rig, exact_dyn))
    assert not result["diverged"]
    peak = result["freq"][np.argmax(np.abs(result["H11"]))]
    assert peak == pytest.approx(7.6, abs=0.3)  # first open-loop mode (DESIGN.md table: 7.59 Hz)


def test_shaker_actuator_runs(rig, exact_dyn):
    setup = _setup(rig, exact_dyn, actuator="shaker")
    _check_sampled(cl.run_case(setup, 13.5, 0.2))


# ---------------------------------------------------------------------------------------------
# recepfl simulate
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def files(tmp_path_factory, rig):
    folder = tmp_path_factory.mktemp("sim")
    text = (PIPELINES / "gap_rig.toml").read_text().replace("record = 10.0", "record = 2.0")
    rig_path = folder / "rig.toml"
    rig_path.write_text(text)
    dyn = fit_dynamic_stiffness(FREQ, rig.receptance(FREQ))
    model = modal_from_mck(rig.M, rig.C, rig.K)
    good = folder / "modal.h5"
    store.write(good, "modal", to_datasets(model, FREQ, dyn))
    bare = folder / "bare.h5"
    store.write(bare, "modal", to_datasets(model, FREQ))
    matrix = folder / "matrix.toml"
    matrix.write_text("[matrix]\nfn = [16.0]\nzeta = [0.05, 0.3]\n")
    return {"rig": rig_path, "modal": good, "bare": bare, "matrix": matrix, "dir": folder}


def _run(args):
    return CliRunner().invoke(main, ["simulate", *map(str, args)])


def test_cli_matrix_writes_contract_file(files):
    out = files["dir"] / "sim.h5"
    res = _run([files["rig"], "--controller", files["modal"], "-o", out, "--matrix", files["matrix"],
                "--workers", 1, "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["cases"] == 2 and len(summary["summary"]) == 2
    assert "simulate: 1/2 cases" in res.stderr and "simulate: 2/2 cases" in res.stderr   # progress, not a tty
    data = store.read(out, "sim")
    np.testing.assert_allclose(data["sim/summary/zeta_assigned"], [0.05, 0.3])
    for name in ("fn_predicted", "zeta_predicted", "zeta_logdec", "diverged"):
        assert data[f"sim/summary/{name}"].shape == (2,)
    assert data["sim/cases/0/x"].shape == (20_000, 3)
    assert data["sim/cases/1/H11"].shape == data["sim/cases/1/freq"].shape
    assert "sim/open_loop/H13" in data
    assert data.group_attrs("sim")["rate"] == 10_000.0
    assert abs(data["sim/summary/fn_identified"][0] / 16.0 - 1) < 0.01


@pytest.mark.parametrize("extra, code, message", [
    (["--fn", "0", "--zeta", "0.1"], 2, "--fn"),
    (["--fn", "16", "--zeta", "-0.1"], 2, "--zeta"),
    (["--fn", "16", "--zeta", "0.1", "--rate", "30"], 1, "Nyquist"),
    (["--fn", "16", "--zeta", "0.1", "--force-limit", "-2"], 2, "--force-limit"),
])
def test_cli_bad_input(files, extra, code, message):
    out = files["dir"] / "bad.h5"
    res = _run([files["rig"], "--controller", files["modal"], "-o", out, *extra])
    assert res.exit_code == code, res.output
    lines = res.stderr.strip().splitlines()
    assert message in res.stderr, res.stderr
    if code == 1:
        assert len(lines) == 1 and lines[0].startswith("error:"), res.stderr
    assert not out.exists()


def test_cli_controller_without_dynamic_stiffness(files):
    out = files["dir"] / "bad.h5"
    res = _run([files["rig"], "--controller", files["bare"], "-o", out, "--fn", "16", "--zeta", "0.1"])
    assert res.exit_code == 1
    assert res.stderr.startswith("error:") and "dynamic-stiffness" in res.stderr
    assert not out.exists()


def test_cli_usage_errors(files):
    res = _run([files["rig"], "--controller", files["modal"], "-o", files["dir"] / "x.h5"])
    assert res.exit_code == 2
    res = _run([files["rig"], "--controller", files["modal"], "-o", files["dir"] / "x.h5", "--fn", "16"])
    assert res.exit_code == 2


def _zerodyn_file(path, modal_path, actuated=(1,), stable=True, fingerprint=None):
    attrs = {"stable": stable, "max_real_part": -1.0, "worst_amplitude": 1e-4, "actuated_dofs": list(actuated),
             "model_fingerprint": fingerprint or store.model_fingerprint(store.read(modal_path, "modal"))}
    return store.write(path, "zerodyn", {"zerodyn/amplitude": np.array([1e-5, 1e-4]),
                                         "zerodyn/poles": np.full((2, 2), -1 + 60j),
                                         "zerodyn/freq": np.array([1.0, 2.0]),
                                         "zerodyn/H": np.zeros((2, 2, 2, 2), complex)},
                       group_attrs={"zerodyn": attrs}, validate=not isinstance(stable, str))


@pytest.mark.parametrize("kind, message", [
    ("actuated", "made for actuated DOFs [2], the simulation actuates [1]"),
    ("model", "made from another modal model"),
    ("text", "attribute stable = 'no' is not a boolean"),
])
def test_cli_zerodyn_of_another_model_or_dofs_is_refused(files, kind, message):
    zd = files["dir"] / f"zerodyn_{kind}.h5"
    _zerodyn_file(zd, files["modal"], actuated=(2,) if kind == "actuated" else (1,),
                  stable="no" if kind == "text" else True, fingerprint="0" * 64 if kind == "model" else None)
    out = files["dir"] / "sim_bad.h5"
    res = _run([files["rig"], "--controller", files["modal"], "-o", out, "--fn", "19", "--zeta", "0.1",
                "--zerodyn", zd, "--no-open-loop", "--continuous"])
    assert res.exit_code == 1, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], lines
    assert not out.exists()


def test_cli_zerodyn_verdict_is_stored(files):
    zd = _zerodyn_file(files["dir"] / "zerodyn.h5", files["modal"])
    out = files["dir"] / "sim_zd.h5"
    res = _run([files["rig"], "--controller", files["modal"], "-o", out, "--fn", "19", "--zeta", "0.1",
                "--zerodyn", zd, "--no-open-loop", "--continuous", "--actuated-dofs", "1"])
    assert res.exit_code == 0, res.output
    assert "zero dynamics stable" in res.stdout
    data = store.read(out, "sim")
    assert data.group_attrs("sim")["zerodyn_stable"] is True
    assert data.group_attrs("sim")["continuous"] is True
    assert "sim/open_loop/x" not in data
    # continuous: exact assignment
    assert data["sim/summary/fn_identified"][0] == pytest.approx(19.0, rel=1e-4)


def test_sensor_noise_is_seeded_and_small(rig, exact_dyn):
    noisy = cl.prepare(cl.SimSetup(rig, exact_dyn, control.LoopConfig(), sensors=cl.SensorConfig(noise_rms=1e-8)))
    a = cl.run_case(noisy, 16.0, 0.1)
    b = cl.run_case(noisy, 16.0, 0.1)
    np.testing.assert_array_equal(a["x"], b["x"])
    _check_sampled(a, f_tol=1e-2, z_tol=1e-1)


def test_parallel_matrix_equals_serial(rig, exact_dyn):
    setup = _setup(rig, exact_dyn)
    cases = [(13.5, 0.1), (19.0, 0.05)]
    serial = cl.run_matrix(setup, cases, workers=1)
    parallel = cl.run_matrix(setup, cases, workers=2)
    for a, b in zip(serial, parallel):
        np.testing.assert_array_equal(a["x"], b["x"])
        assert a["zeta_identified"] == b["zeta_identified"]


@pytest.mark.parametrize("failing", [0, 3])
def test_a_failing_case_fails_the_parallel_matrix(rig, exact_dyn, monkeypatch, failing):
    # the calling process runs cases too (the first claimed, 0.025 → case 0) and the forked
    # worker the others: an exception in either is raised by run_matrix, the worker stopped
    from recepfl.closedloop import matrix

    setup = cl.prepare(cl.SimSetup(rig, exact_dyn, control.LoopConfig(), hammer=cl.HammerConfig(record=1.0)))
    cases = [(16.0, 0.025), (16.0, 0.05), (16.0, 0.1), (16.0, 0.2)]
    real = matrix.run_case

    def run_case(s, fn, zeta, ctl):
        if (fn, zeta) == cases[failing]:
            raise ValueError(f"case {failing} fails")
        return real(s, fn, zeta, ctl)

    monkeypatch.setattr(matrix, "run_case", run_case)
    with pytest.raises(ValueError, match=f"case {failing} fails"):
        cl.run_matrix(setup, cases, workers=2)


def test_a_stuck_or_killed_worker_is_one_error_not_an_endless_wait(rig, exact_dyn, monkeypatch):
    # deterministic triggers in the forked worker (the calling process holds its first case until the worker has one):
    # a case blocked for good on an Event (as on a lock held at the fork: no CPU from then on),
    # then a worker killed by SIGKILL (the OOM killer); before, the first waited for ever
    import multiprocessing
    import os
    import signal
    import threading

    from recepfl.closedloop import matrix
    from recepfl.forking import WorkerError

    setup = cl.prepare(cl.SimSetup(rig, exact_dyn, control.LoopConfig(), hammer=cl.HammerConfig(record=0.2)))
    cases = [(16.0, 0.025), (16.0, 0.05), (16.0, 0.1)]
    real, never, parent = matrix.run_case, threading.Event(), os.getpid()
    monkeypatch.setenv("RECEPFL_WORKER_STALL", "0.5")
    from recepfl import forking

    monkeypatch.setattr(forking, "fork_hazard", lambda *args, **kwargs: [])   # forked whatever threads earlier tests left
    for fault, message in ((never.wait, r"has used no CPU for \d+ s while running the cases: it is stuck"),
                           (lambda: os.kill(os.getpid(), signal.SIGKILL), r"died \(killed by signal 9 \(SIGKILL\)\)")):
        claimed = multiprocessing.get_context("fork").Event()

        def run_case(s, fn, zeta, ctl, fault=fault, claimed=claimed):
            if os.getpid() != parent:
                claimed.set()
                fault()
            claimed.wait(120)   # the calling process holds its first case until the worker has one: never all three
            return real(s, fn, zeta, ctl)

        monkeypatch.setattr(matrix, "run_case", run_case)
        with pytest.raises(WorkerError, match=rf"^simulate: a worker process \(pid \d+\) {message}.*--workers 1"):
            cl.run_matrix(setup, cases, workers=2)
        assert not multiprocessing.active_children()   # stopped and reaped


def test_a_running_thread_means_the_cases_run_here_with_a_warning(rig, exact_dyn):
    from conftest import thread_running
    from recepfl.errors import RecepflWarning

    setup = cl.prepare(cl.SimSetup(rig, exact_dyn, control.LoopConfig(), hammer=cl.HammerConfig(record=0.2)))
    cases = [(16.0, 0.05), (16.0, 0.1)]
    serial = cl.run_matrix(setup, cases, workers=1)
    with thread_running("dask-like"), \
            pytest.warns(RecepflWarning, match=r"simulate: 1 other thread\(s\) running in this process \(dask-like;.*"
                                               r"the cases run in this process, one at a time"):
        kept = cl.run_matrix(setup, cases, workers=2)
    for a, b in zip(serial, kept):
        np.testing.assert_array_equal(a["x"], b["x"])


@pytest.mark.parametrize("workers", [1, 2])
def test_matrix_hands_each_case_to_on_case(rig, exact_dyn, workers):
    # on_case sees every case once with its full result; what it returns is what the list keeps
    setup = _setup(rig, exact_dyn)
    cases = [(13.5, 0.1), (19.0, 0.05), (16.0, 0.3)]
    seen = {}

    def take(index, result):
        seen[index] = result
        return index * 10

    kept = cl.run_matrix(setup, cases, workers=workers, on_case=take)
    assert kept == [0, 10, 20] and sorted(seen) == [0, 1, 2]
    for i, (fn, zeta) in enumerate(cases):
        assert seen[i]["fn_assigned"] == fn and seen[i]["zeta_assigned"] == zeta
        assert set(cl.CASE_DATASETS) <= set(seen[i])


@pytest.mark.parametrize("text, message", [
    ("[matrix]\nfn = [16.0]\n", "needs a [matrix] table"),
    ("[matrix]\nfn = [16.0, -1]\nzeta = [0.1]\n", "natural frequency"),
    ("[matrix\n", "not valid TOML"),
])
def test_cli_bad_matrix_file(files, text, message):
    bad = files["dir"] / "bad_matrix.toml"
    bad.write_text(text)
    out = files["dir"] / "bad.h5"
    res = _run([files["rig"], "--controller", files["modal"], "-o", out, "--matrix", bad])
    assert res.exit_code == 1 and message in res.stderr and res.stderr.count("\n") == 1, res.stderr
    assert not out.exists()


def test_mimo_loop_actuated_dofs_1_and_3(rig, exact_dyn):
    # DOFs 1 and 3 actuated (the gap at DOF 3 is then cancelled by u): both rows linearised;
    # a hit at DOF 1 leaves DOF 3 at rest (continuous: exactly)
    cont = cl.prepare(cl.SimSetup(rig, exact_dyn, control.LoopConfig(continuous=True), actuated=np.array([0, 2])))
    r = cl.run_case(cont, 16.0, 0.1)
    assert r["fn_identified"] == pytest.approx(16.0, rel=1e-6) and r["zeta_identified"] == pytest.approx(0.1, rel=1e-5)
    assert np.abs(r["x"][:, 2]).max() < 1e-12
    sampled = cl.prepare(cl.SimSetup(rig, exact_dyn, control.LoopConfig(), actuated=np.array([0, 2])))
    _check_sampled(cl.run_case(sampled, 16.0, 0.1))



def test_parallel_matrix_returns_the_histories_of_run_case(rig, exact_dyn):
    # the workers leave t and f_ext out of what they send back (the parent restores them) and
    # H1 uses a force spectrum cached per process: every stored dataset must still be what
    # run_case gives in this process, bit for bit, and H1 that of a fresh rfft of the force
    setup = _setup(rig, exact_dyn)
    cases = [(16.0, 0.025), (19.0, 0.5)]
    for (fn, zeta), got in zip(cases, cl.run_matrix(setup, cases, workers=2)):
        direct = cl.run_case(setup, fn, zeta)
        for name in cl.CASE_DATASETS:
            np.testing.assert_array_equal(got[name], direct[name], err_msg=name)
    ctl = control.design_controller(*exact_dyn, [0], 19.0, 0.5, rig.nonlinearity)
    run = cl.simulate_hits(setup, ctl)
    fresh = cl.h1_estimate(run["x"], run["f_ext"], setup.loop.dt, setup.hammer.fmax)
    np.testing.assert_array_equal(fresh[1][:, 0], got["H11"])


def test_shared_record_slots_round_trip_and_stay_bounded():
    # the forked workers hand x and u to the parent through a ring of shared slots: every record
    # comes back as it went in (a diverged case's shorter one too), a slot is reused only after
    # the parent took it, and a worker whose parent has gone stops waiting for a slot
    import multiprocessing as mp

    from recepfl.closedloop.matrix import _Slots

    rng = np.random.default_rng(4)
    slots = _Slots(mp.get_context("fork"), 2, 50, 3)
    records = [(rng.normal(size=(T, 3)), rng.normal(size=T)) for T in (50, 50, 17)]
    sent = [{"x": x, "u": u, "fn_assigned": k} for k, (x, u) in enumerate(records)]
    first, second = (slots.put(r, os.getppid()) for r in sent[:2])
    assert {first, second} == {0, 1} and "x" not in sent[0]
    assert slots.put({"x": records[0][0], "u": records[0][1]}, parent=-1) is None  # none free, no parent
    slots.take(sent[0], first)
    assert slots.put(sent[2], os.getppid()) == first               # the freed slot, reused
    slots.take(sent[1], second)
    slots.take(sent[2], first)
    for got, (x, u) in zip(sent, records):
        np.testing.assert_array_equal(got["x"], x)
        np.testing.assert_array_equal(got["u"], u)
    slots.close()


@pytest.mark.parametrize("loop, sensors, actuated", [
    ({}, cl.SensorConfig(1e-7, 3), [0]),          # sensor noise
    ({"force_limit": 2.5}, cl.SensorConfig(), [0]),  # saturating
    ({}, cl.SensorConfig(), [0, 2]),              # MIMO, the nonlinearity cancelled at DOF 3
])
def test_flat_kernel_equals_generic_kernel(rig, exact_dyn, monkeypatch, loop, sensors, actuated):
    # the loop without filter, delay or shaker runs in the flat _static_kernel; the generic
    # kernel on the same blocks is the reference: the same arithmetic, so equal bit for bit
    hammer = cl.HammerConfig(peak_forces=(12.0, 20.0), record=2.0)
    setup = cl.prepare(cl.SimSetup(rig, exact_dyn, control.LoopConfig(**loop), hammer=hammer,
                                   sensors=sensors, actuated=np.array(actuated)))
    ctl = control.design_controller(*exact_dyn, actuated, 16.0, 0.025, rig.nonlinearity)
    assert cl.compiled._is_differentiation(control.loop_blocks(ctl, setup.loop), rig.n)
    flat = cl.simulate_hits(setup, ctl)
    monkeypatch.setattr(cl.hits, "_is_differentiation", lambda blocks, n: False)
    generic = cl.simulate_hits(setup, ctl)
    for key in ("x", "u", "steps"):
        np.testing.assert_array_equal(flat[key], generic[key], err_msg=key)
    assert (flat["saturated"], flat["max_demand"]) == (generic["saturated"], generic["max_demand"])
    assert flat["saturated"] == ("force_limit" in loop)


@pytest.mark.parametrize("loop, sensors, diverges", [
    ({}, cl.SensorConfig(), False), ({"force_limit": 3.0}, cl.SensorConfig(1e-7, 4), False),
    ({"filter": "butter", "filter_order": 2, "filter_place": "sensors"}, cl.SensorConfig(), True),
    ({"delay_samples": 1}, cl.SensorConfig(), False)])
def test_kernel_record_stats_are_those_of_the_records(rig, exact_dyn, monkeypatch, loop, sensors, diverges):
    # the statistics the sampled kernels keep while they run (flat kernel; filtered kernel, a
    # loop that diverges; generic kernel with a delay) against hits.record_stats of the records
    hammer = cl.HammerConfig(peak_forces=(12.0, 20.0), record=2.0)
    setup = cl.prepare(cl.SimSetup(rig, exact_dyn, control.LoopConfig(**loop), hammer=hammer, sensors=sensors))
    seen = []
    for name in ("_static_kernel", "_filtered_kernel", "_sampled_kernel"):
        real = getattr(cl.compiled, name)
        stats_at = -2 if name == "_filtered_kernel" else -1   # its last argument is mtok

        def spy(*args, real=real, stats_at=stats_at):
            out = real(*args)
            x, u = args[stats_at - 6][: out[0]].copy(), args[stats_at - 5][: out[0]].copy()
            seen.append((args[stats_at].copy(), x, u))
            return out

        monkeypatch.setattr(cl.compiled if name == "_sampled_kernel" else cl.hits, name, spy)
    run = cl.simulate_hits(setup, control.design_controller(*exact_dyn, [0], 16.0, 0.1, rig.nonlinearity))
    assert len(seen) == 2
    assert run["diverged"] == diverges
    for stats, x, u in seen:
        ref = cl.hits.record_stats(x, u, rig.nonlinearity.dof - 1)
        if x.shape[0] < setup.samples:       # diverged: the tenths of the full record are not all there
            ref, stats = ref[:4], stats[:4]
        np.testing.assert_array_equal(stats, ref)
    assert run["gap_closed"] == bool(np.max(run["x"][:, :, 2]) > rig.nonlinearity.gap_right
                                     or np.min(run["x"][:, :, 2]) < -rig.nonlinearity.gap_left)
    assert run["max_abs_u"] == float(np.max(np.abs(run["u"])))


@pytest.mark.parametrize("loop, sensors, actuated", [
    ({"filter": "butter", "force_limit": 1.0}, cl.SensorConfig(), [0]),   # make report's loop as built, saturating
    ({"filter": "butter", "filter_order": 2, "filter_place": "sensors"}, cl.SensorConfig(1e-7, 3), [0]),  # diverges
    ({"filter": "butter", "filter_order": 2}, cl.SensorConfig(), [0, 2]),  # MIMO, the nonlinearity cancelled at DOF 3
])
def test_filtered_kernel_equals_generic_kernel(rig, exact_dyn, monkeypatch, loop, sensors, actuated):
    # a loop with a filter per sensor channel and static post and actuator blocks runs in
    # _filtered_kernel (the pre block split per channel); the generic kernel on the same blocks
    # is the reference: its sums less their exact zero terms, so equal bit for bit
    hammer = cl.HammerConfig(peak_forces=(12.0, 20.0), record=2.0)
    setup = cl.prepare(cl.SimSetup(rig, exact_dyn, control.LoopConfig(**loop), hammer=hammer,
                                   sensors=sensors, actuated=np.array(actuated)))
    ctl = control.design_controller(*exact_dyn, actuated, 16.0, 0.1, rig.nonlinearity)
    ran = []
    real = cl.hits._filtered_kernel
    monkeypatch.setattr(cl.hits, "_filtered_kernel", lambda *args: ran.append(args[-1]) or real(*args))
    filtered = cl.simulate_hits(setup, ctl)
    assert len(ran) == 2
    monkeypatch.setattr(cl.hits, "_channel_blocks", lambda blocks, n: None)
    generic = cl.simulate_hits(setup, ctl)
    assert len(ran) == 2
    for key in ("x", "u", "steps"):
        np.testing.assert_array_equal(filtered[key].view(np.int64), generic[key].view(np.int64), err_msg=key)
    for key in ("saturated", "max_demand", "max_abs_u", "diverged", "gap_closed"):
        assert filtered[key] == generic[key], key
    assert filtered["saturated"] == ("force_limit" in loop)
    assert filtered["diverged"] == (loop.get("filter_place") == "sensors")


def test_channel_blocks_are_the_pre_block(rig, exact_dyn):
    # the per-channel matrices of _channel_blocks, stepped channel by channel, give the dense pre
    # block's outputs (every pre block variant of loop_blocks, with and without the unused states
    # dropped); a block that mixes channels is not split
    from recepfl.closedloop.hits import _pre_without_unused_states

    n = rig.n
    rng = np.random.default_rng(5)
    ctl = control.design_controller(*exact_dyn, [0], 16.0, 0.1)
    for loop in ({}, {"filter": "butter"}, {"filter": "butter", "filter_order": 3},
                 {"filter": "butter", "filter_order": 2, "filter_place": "sensors"}):
        full = control.loop_blocks(ctl, control.LoopConfig(**loop))
        for blocks in (full, _pre_without_unused_states(full)):
            Ap, Bp, Cp, Dp = blocks[:4]
            pre, m = cl.compiled._channel_blocks(blocks, n)
            pre = pre.reshape(n, m + 2, m + 1)      # per channel [[C D]; [A B]]
            p, P = np.zeros(Ap.shape[0]), np.zeros((n, m))
            for _ in range(6):
                meas = rng.normal(size=n)
                dense = Cp @ p + Dp @ meas
                p = Ap @ p + Bp @ meas
                z = np.hstack([P, meas[:, None]])
                split = np.einsum("irk,ik->ir", pre, z)
                P = split[:, 2:]
                np.testing.assert_allclose(split[:, :2].T.reshape(-1), dense, rtol=1e-12, atol=1e-12 * np.abs(dense).max())
    blocks = _pre_without_unused_states(control.loop_blocks(ctl, control.LoopConfig(filter="butter")))
    assert blocks.Ap.shape[0] == 2 * n       # x_{k−1}, then the filter state, of each DOF
    mixed = blocks.Cp.copy()
    mixed[n, n + 1] = 1.0        # v̂ of DOF 1 reads a state of DOF 2
    assert cl.compiled._channel_blocks(blocks._replace(Cp=mixed), n) is None
    coupled = blocks.Ap.copy()
    coupled[n, n + 1] = 0.5      # a filter state of DOF 1 fed by one of DOF 2
    assert cl.compiled._channel_blocks(blocks._replace(Ap=coupled), n) is None


def test_skipping_the_zero_force_entries_changes_nothing(rig, exact_dyn, monkeypatch):
    # the kernels step the plant with only the hammer and actuated force entries (forced_dofs):
    # the others are exact zeros, so every DOF forced must give the same numbers bit for bit
    # (hammer at DOF 1, actuators at DOFs 1 and 3: the forced entries are 0 and 2, not 1)
    hammer = cl.HammerConfig(peak_forces=(20.0,), record=1.0)
    setup = cl.prepare(cl.SimSetup(rig, exact_dyn, control.LoopConfig(), hammer=hammer, actuated=np.array([0, 2])))
    ctl = control.design_controller(*exact_dyn, [0, 2], 16.0, 0.025, rig.nonlinearity)
    sparse = cl.simulate_hits(setup, ctl)
    assert np.abs(sparse["x"][0, :, 1]).max() > 0     # DOF 2 moves: its force entry is a true zero
    monkeypatch.setattr(cl.hits, "forced_dofs", lambda *groups: tuple(range(rig.n)))
    dense = cl.simulate_hits(setup, ctl)
    for key in ("x", "u", "steps"):
        np.testing.assert_array_equal(sparse[key], dense[key], err_msg=key)


@pytest.mark.parametrize("place", ["velocity", "sensors"])
def test_filtered_pre_block_is_not_taken_for_a_difference(exact_dyn, place):
    # a sensor or velocity filter makes the pre block dynamic: the flat kernel must not run it
    ctl = control.design_controller(*exact_dyn, [0], 16.0, 0.025)
    loop = control.LoopConfig(filter="butter", filter_place=place)
    assert not cl.compiled._is_differentiation(control.loop_blocks(ctl, loop), ctl.n)
    assert cl.compiled._is_differentiation(control.loop_blocks(ctl, control.LoopConfig()), ctl.n)


def _fake_case(k, samples, lines=50):
    """A run_case-shaped result (every dataset and summary column) with a record of ``samples``."""
    rng = np.random.default_rng(k)
    r = {name: float(rng.random()) for name in cl.SUMMARY_COLUMNS}
    r.update({name: bool(k % 2) for name in cl.BOOL_COLUMNS})
    r.update(fn_assigned=16.0, zeta_assigned=0.05 * (k + 1), t=np.arange(samples) * 1e-4,
             x=rng.normal(size=(samples, 3)), u=rng.normal(size=samples), f_ext=np.exp(-np.arange(samples) / 50.0),
             freq=np.linspace(0, 40, lines), H11=rng.normal(size=lines) + 1j, H13=rng.normal(size=lines) - 1j,
             coherence11=np.full(lines, 0.9), Kx=rng.normal(size=(1, 3)), Kv=rng.normal(size=(1, 3)),
             poles_model=np.array([-1 + 90j]))
    return r


def test_sim_file_streamed_case_by_case_equals_the_one_written_at_once(tmp_path):
    """SimFileWriter (recepfl simulate: cases stored as they finish, in any order) against
    sim_datasets + store.write: the same datasets and values; t, f_ext, freq stored once per
    length (a diverged, shorter case keeps its own) and hard-linked by the other cases."""
    import h5py

    from recepfl.closedloop.simfile import SimFileWriter

    cases = [_fake_case(0, 300), _fake_case(1, 1000), _fake_case(2, 1000), _fake_case(3, 1000)]
    cases[0]["freq"] = np.zeros(0)   # diverged: no H1
    cases[0]["H11"] = cases[0]["H13"] = np.zeros(0, complex)
    cases[0]["coherence11"] = np.zeros(0)
    open_run = {name: cases[1][name] for name in ("t", "x", "f_ext", "freq", "H11", "H13", "coherence11")}
    attrs = {"sim": {"rate": 10_000.0}}
    datasets, case_attrs = cl.sim_datasets(cases, open_run)
    store.write(tmp_path / "whole.h5", "sim", datasets, group_attrs={**case_attrs, **attrs})
    with store.writing(tmp_path / "streamed.h5", "sim") as out:
        sim = SimFileWriter(out)
        for k in (2, 0, 3, 1):   # as forked workers finish
            sim.add_case(k, cases[k])
        sim.add_open_loop(open_run)
        table = sim.finish(len(cases), attrs)
    whole, streamed = store.read(tmp_path / "whole.h5", "sim"), store.read(tmp_path / "streamed.h5", "sim")
    assert sorted(whole.keys()) == sorted(streamed.keys())
    for name in whole.keys():
        np.testing.assert_array_equal(streamed[name], whole[name], err_msg=name)
    for name, column in table.items():
        np.testing.assert_array_equal(column, whole[f"sim/summary/{name}"])
    assert streamed.group_attrs("sim/cases/3") == {"fn_assigned": 16.0, "zeta_assigned": 0.2}
    with h5py.File(tmp_path / "streamed.h5") as h5:
        address = {name: h5py.h5o.get_info(h5[name].id).addr for name in
                   ("sim/cases/0/t", "sim/cases/1/t", "sim/cases/2/t", "sim/cases/3/t", "sim/open_loop/t",
                    "sim/cases/2/freq", "sim/cases/3/freq", "sim/open_loop/f_ext", "sim/cases/1/f_ext")}
    assert address["sim/cases/1/t"] == address["sim/cases/2/t"] == address["sim/cases/3/t"] == address["sim/open_loop/t"]
    assert address["sim/cases/0/t"] != address["sim/cases/2/t"]
    assert address["sim/cases/2/freq"] == address["sim/cases/3/freq"]
    assert address["sim/open_loop/f_ext"] == address["sim/cases/1/f_ext"]


def test_sim_file_missing_a_case_is_not_written(tmp_path):
    from recepfl.closedloop.simfile import SimFileWriter

    with pytest.raises(RuntimeError, match="1 of 2 cases were not stored"):
        with store.writing(tmp_path / "sim.h5", "sim") as out:
            sim = SimFileWriter(out)
            sim.add_case(1, _fake_case(1, 100))
            sim.finish(2, {})
    assert list(tmp_path.iterdir()) == []


def test_write_simulation_streams_what_simulate_holds(files, tmp_path):
    """recepfl simulate's path (write_simulation, 2 forked workers, cases stored as they finish)
    writes the file that recepfl.simulate(...).to_h5 writes from memory."""
    from recepfl import api
    from recepfl.api.simulate import write_simulation

    controller = api.design(api.ModalFit.from_h5(files["modal"]), fn=16.0, zeta=0.1)
    cases = [(16.0, 0.05), (13.5, 0.3)]
    api.simulate(files["rig"], controller, matrix=cases, workers=1).to_h5(tmp_path / "memory.h5")
    run = write_simulation(tmp_path / "streamed.h5", files["rig"], controller, matrix=cases, workers=2)
    memory, streamed = store.read(tmp_path / "memory.h5", "sim"), store.read(tmp_path / "streamed.h5", "sim")
    assert sorted(memory.keys()) == sorted(streamed.keys())
    for name in memory.keys():
        np.testing.assert_array_equal(streamed[name], memory[name], err_msg=name)
    got, want = streamed.group_attrs("sim"), memory.group_attrs("sim")
    assert sorted(got) == sorted(want)
    for key in want:
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)
    np.testing.assert_array_equal(run["summary"]["zeta_identified"], memory["sim/summary/zeta_identified"])


def test_a_matrix_listing_a_value_twice_is_warned_of(tmp_path):
    from recepfl.errors import RecepflWarning

    path = tmp_path / "m.toml"
    path.write_text("[matrix]\nfn = [16.0, 16.0]\nzeta = [0.1, 0.2]\n")
    with pytest.warns(RecepflWarning, match="16 more than once"):
        assert len(cl.load_matrix(path)) == 4


def test_unused_filter_states_are_dropped_bit_for_bit(rig, exact_dyn, monkeypatch):
    # the 1st-order velocity filter's pre block carries states nothing reads: the kernel runs
    # without them (fewer products a step) and must give the very same doubles
    from recepfl.closedloop import hits

    loop = control.LoopConfig(filter="butter", filter_order=1, filter_cutoff=21.0, filter_place="velocity",
                              force_limit=3.0)
    setup = cl.prepare(cl.SimSetup(rig, exact_dyn, loop, hammer=cl.HammerConfig(record=1.0)))
    ctl = setup.controller(16.0, 0.05)
    full = control.loop_blocks(ctl, loop)
    reduced = hits._pre_without_unused_states(full)
    assert reduced.Ap.shape[0] < full.Ap.shape[0]
    dropped = np.setdiff1d(np.arange(full.Ap.shape[0]), hits._used_states(full.Ap, full.Cp))
    assert np.all(full.Cp[:, dropped] == 0) and np.all(np.delete(full.Ap, dropped, axis=0)[:, dropped] == 0)
    fast = cl.simulate_hits(setup, ctl)
    monkeypatch.setattr(hits, "_pre_without_unused_states", lambda blocks: blocks)
    dense = cl.simulate_hits(setup, ctl)
    assert fast["saturated"] == dense["saturated"] and fast["max_demand"] == dense["max_demand"]
    np.testing.assert_array_equal(fast["x"], dense["x"])
    np.testing.assert_array_equal(fast["u"], dense["u"])
