"""The public API (recepfl.read_frf … recepfl.simulate): objects in and out, their files and figures.

References are independent of the API code: the stage files the CLI writes (the same numbers,
array for array), the sample data's reference rig (DESIGN.md modes), closed forms.
"""

import doctest
import importlib
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, SHARED



def _public():
    import recepfl

    return {name: getattr(recepfl, name) for name in recepfl.PUBLIC}


#: every module that defines a public name (so a new API name is doctested too), and two more
API_MODULES = sorted({obj.__module__ for obj in _public().values()} | {"recepfl.tomlfile", "recepfl.spectra"})


@pytest.mark.parametrize("name", API_MODULES)
def test_docstring_examples(name, monkeypatch):
    """Every Examples section runs as a doctest (from the repository root, where sample_data/ is)."""
    monkeypatch.chdir(ROOT)
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0


def test_every_public_function_has_parameters_returns_and_examples():
    """numpydoc sections on every public function (its Examples run above); result classes say where
    theirs is."""
    import inspect

    for name, obj in _public().items():
        doc = inspect.getdoc(obj) or ""
        if inspect.isfunction(obj):
            for section in ("Parameters\n----------", "Returns\n-------", "Examples\n--------"):
                assert section in doc, (name, section.split()[0])
            assert ">>> " in doc.split("Examples")[1], name


def test_every_public_result_is_a_stage_file_with_repr_and_plot():
    """Every public result type: its stage file (to_h5 / from_h5), its own short repr and plot."""
    import inspect

    from recepfl.api.base import StageResult

    results = [obj for obj in _public().values() if inspect.isclass(obj) and issubclass(obj, StageResult)]
    assert {r.__name__ for r in results} >= {"FRFMatrix", "ModalFit", "Sweep", "ZeroDynamics", "ClosedLoopResult",
                                             "IdentifiedNonlinearity", "Robustness"}
    for cls in results:
        assert cls.KIND and "__repr__" in vars(cls) and "plot" in vars(cls), cls.__name__
        assert "ax" in inspect.signature(cls.plot).parameters, cls.__name__


# ---- one pass through the API on the sample data (shared by the tests below)


@pytest.fixture(scope="module")
def chain():
    import recepfl

    frf = recepfl.read_frf(ROOT / "sample_data" / "frf_bin.uff")
    modal = recepfl.fit(frf, band=(3, 25), modes=3)
    nl = recepfl.GapFriction(dof=3, gap=35e-6, k2=1722.6, eps=0.3954)
    sw = recepfl.sweep(modal, nl, amplitudes=[10e-6, 40e-6, 70e-6, 2e-4, 1e-3])
    zd = recepfl.zero_dynamics(sw, actuated=[1])
    ctl = recepfl.design(modal, fn=16, zeta=0.1)
    res = recepfl.simulate(ROOT / "pipelines" / "gap_rig.toml", ctl, open_loop=True)
    rb = recepfl.robust(frf, nl, samples=3, band=(3, 25), modes=3, max_order=8, amplitudes=[2e-5, 7e-5, 1e-3],
                        serial=True, seed=2)
    return {"frf": frf, "modal": modal, "nl": nl, "sweep": sw, "zerodyn": zd, "controller": ctl, "sim": res,
            "robust": rb, "nl_identified": _identified(modal, nl)}


def _identified(modal, reference):
    """recepfl.identify on stepped sines of the exact plant (a short test: 9 steps up at 4 force levels)."""
    import recepfl
    from recepfl.rig import load_rig
    from recepfl.steppedsynth import SteppedSineConfig, run_stepped_sine

    stepped = run_stepped_sine(load_rig(ROOT / "pipelines" / "gap_rig.toml"), SteppedSineConfig(steps=9, directions=["up"]))
    return recepfl.identify(modal, stepped, nl_dof=3, bootstrap=20, reference=reference)


@pytest.fixture(scope="module")
def rig():
    from recepfl.rig import load_rig

    return load_rig(ROOT / "pipelines" / "gap_rig.toml")


def test_import_is_light_and_names_are_the_api():
    code = ("import sys, recepfl; assert not {'numpy', 'h5py', 'matplotlib'} & set(sys.modules), sys.modules.keys(); "
            "import recepfl.fit; from recepfl.fit import fit_frf; assert callable(recepfl.fit) and "
            "recepfl.fit.__module__ == 'recepfl.api.modal'; assert set(recepfl.PUBLIC) <= set(dir(recepfl)); "
            "print(sorted(recepfl.PUBLIC))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "simulate" in proc.stdout and "GapFriction" in proc.stdout


def test_unknown_attribute_is_an_attribute_error():
    import recepfl

    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        recepfl.nope


def test_window_travels_with_the_frf(chain, rig):
    """The fit corrects σ_w without being told: ζ equals the rig's exact modal damping (eigenvalues of
    M, C, K); the same data fitted without the window are up to 41 % too damped (issue 11)."""
    from recepfl.fit import fit_frf
    from recepfl.modal import modal_from_mck

    exact = modal_from_mck(rig.M, rig.C, rig.K)
    frf, modal = chain["frf"], chain["modal"]
    assert frf.window_decay > 0 and frf.quantity == "accelerance"
    np.testing.assert_allclose(modal.fn, exact.fn, rtol=1e-5)
    np.testing.assert_allclose(modal.zeta, exact.zeta, rtol=1e-3)
    forgotten = fit_frf(frf.freq, frf.H, frf.out_dofs, frf.in_dofs, band=(3, 25), modes=3)
    assert forgotten.zeta[0] > 1.3 * exact.zeta[0]
    np.testing.assert_allclose(modal.dynamic_stiffness[0][0, 0], rig.M[0, 0], rtol=1e-3)  # m11


def test_every_result_round_trips_through_its_stage_file(chain, tmp_path):
    from recepfl import store

    for name, kind in (("frf", "frf"), ("modal", "modal"), ("sweep", "sweep"), ("zerodyn", "zerodyn"), ("sim", "sim"),
                       ("robust", "robust"), ("nl_identified", "nl")):
        obj = chain[name]
        path = obj.to_h5(tmp_path / f"{name}.h5")
        back = type(obj).from_h5(path)
        assert store.read(path, kind).kind == kind  # the contract's file, validated on read
        assert set(back.file.datasets) == set(obj.file.datasets)
        for key, value in obj.file.datasets.items():
            np.testing.assert_array_equal(back.file[key], value, err_msg=key)
        assert repr(back) == repr(obj)
    ctl = chain["controller"]
    back = type(ctl).from_h5(ctl.to_h5(tmp_path / "controller.h5"))
    np.testing.assert_array_equal(back.gains.Kx, ctl.gains.Kx)
    np.testing.assert_array_equal(back.gains.Kv, ctl.gains.Kv)
    assert repr(back) == repr(ctl)


def test_reprs_are_short(chain):
    for obj in chain.values():
        text = repr(obj)
        assert len(text) < 300 and text.count("\n") < 3, text


def test_closed_loop_is_the_assigned_single_mode(chain):
    """Identified f_n, ζ of the closed-loop H11 within 1 % and 3 % of the assignment (paper section 6)."""
    s = chain["sim"].summary
    assert chain["sim"].cases == 1 and not s["saturated"][0] and not s["diverged"][0]
    assert abs(s["fn_identified"][0] / 16 - 1) < 0.01
    assert abs(s["zeta_identified"][0] / 0.1 - 1) < 0.03


def test_controller_assigns_the_single_mode_receptance(chain):
    """1/(m(s² + 2ζω s + ω²)) peaks at ω√(1 − 2ζ²) with height 1/(2 m ω² ζ √(1 − ζ²)) (closed form)."""
    ctl = chain["controller"]
    freq = np.linspace(10, 22, 120001)
    H = np.abs(ctl.receptance(freq)[:, 0])
    m, w, z = ctl.gains.mass[0, 0], 2 * np.pi * 16, 0.1
    assert abs(freq[np.argmax(H)] - 16 * np.sqrt(1 - 2 * z**2)) < 2e-4
    np.testing.assert_allclose(H.max(), 1 / (2 * m * w**2 * z * np.sqrt(1 - z**2)), rtol=1e-6)


def test_plots_draw_the_objects_numbers(chain):
    from matplotlib.figure import Figure

    ax = Figure().subplots()
    frf, modal = chain["frf"], chain["modal"]
    lines = {line.get_gid(): line for line in modal.plot(ax)}
    assert set(lines) == {"measured_1_1", "synthesised_1_1"} and lines["measured_1_1"].axes is ax
    x = lines["measured_1_1"].get_xdata()
    np.testing.assert_allclose(lines["measured_1_1"].get_ydata(), np.abs(frf.entry(1, 1)[np.isin(frf.freq, x)]))
    zd = chain["zerodyn"]
    re = {line.get_gid(): line for line in zd.plot(Figure().subplots())}
    np.testing.assert_allclose(re["re_exact_0"].get_ydata(), zd.poles[:, 0].real)
    np.testing.assert_allclose(re["re_exact_0"].get_xdata(), 1e3 * zd.amplitude)
    sw = chain["sweep"]
    curves = {line.get_gid(): line for line in sw.plot(Figure().subplots())}
    np.testing.assert_allclose(curves["H_33_X4"].get_ydata(), np.abs(sw.entry(3, 3)[4]))
    res = chain["sim"]
    drawn = {line.get_gid(): line for line in res.plot(Figure().subplots())}
    np.testing.assert_allclose(drawn["case_0"].get_ydata(), np.abs(res.case(0)["H11"]))
    assert "open_loop_16" in drawn
    ctl_lines = chain["controller"].plot(Figure().subplots())
    assert [line.get_gid() for line in ctl_lines] == ["open_loop_11", "assigned_11"]
    assert len(frf.plot(Figure().subplots())) == 3  # the three driving points
    rb = chain["robust"]
    margin = {line.get_gid(): line for line in rb.plot(Figure().subplots())}
    np.testing.assert_allclose(margin["margin_nominal"].get_ydata(), rb.file["robust/zerodyn/nominal_margin"])
    nlid = chain["nl_identified"]
    points = {line.get_gid(): line for line in nlid.plot(Figure().subplots(), part="imag")}
    np.testing.assert_allclose(points["points_Im"].get_ydata(),
                               (nlid.file["nl/N_step"] - nlid.file["nl/correction"]).imag)
    ref = points["reference_Im"]   # the reference law: (2 ε k2 / π)(1 − g/X)² beyond the gap (eqs 9–10, dissipative sign)
    X = ref.get_xdata() * nlid.attrs["gap"]
    nl = chain["nl"]
    np.testing.assert_allclose(ref.get_ydata(), 2 * nl.eps * nl.k2 / np.pi * np.clip(1 - nl.gap / X, 0, None) ** 2,
                               rtol=1e-9, atol=1e-9)


def test_identified_and_robust_results_carry_the_rig(chain):
    """The identified law is the rig file's within the bar of issue 14 (gap, k2 2 %, ε 5 %) and feeds
    recepfl.sweep; the population of the sample test agrees with its measured FRF: zero dynamics stable."""
    import recepfl

    nlid, nl = chain["nl_identified"], chain["nl"]
    got = nlid.nonlinearity
    assert isinstance(got, recepfl.GapFriction) and got.dof == 3
    assert abs(got.gap / nl.gap - 1) < 0.02 and abs(got.k2 / nl.k2 - 1) < 0.02 and abs(got.eps / nl.eps - 1) < 0.05
    rb = chain["robust"]
    assert rb.samples == 3 and rb.nominal_stable and rb.p_unstable == 0.0
    assert rb.margin.shape == (3, 3) and np.all(rb.margin > 0)


def test_dof_labels_at_the_boundary(chain):
    import recepfl
    from recepfl.errors import DataError

    with pytest.raises(DataError, match=r"the nonlinear DOF 4 is not one of the DOFs \[1, 2, 3\]"):
        recepfl.sweep(chain["modal"], recepfl.GapFriction(dof=4, gap=35e-6, k2=1722.6))
    with pytest.raises(DataError, match=r"actuated DOF 5 is not one of the DOFs"):
        recepfl.design(chain["modal"], fn=16, zeta=0.1, actuated=[5])
    np.testing.assert_array_equal(chain["sweep"].entry(1, 3), chain["sweep"].H[:, :, 0, 2])


def test_swapped_amplitude_and_frequency_axes_are_refused(chain):
    """H_nl in (F, A, n, n) order instead of (A, F, n, n): refused by shape, not trusted (issue 11)."""
    from recepfl.errors import DataError
    from recepfl.zerodyn import analyse_zero_dynamics

    sw = chain["sweep"]
    law = sw.nonlinearity.law(sw.dofs)
    with pytest.raises(DataError, match=r"H_nl has shape \(705, 5, 3, 3\); expected \(amplitudes, lines, n, n\)"):
        analyse_zero_dynamics(sw.modal.model, law, sw.freq, np.swapaxes(sw.H, 0, 1), sw.amplitude, [1])


def test_wrong_objects_are_type_errors(chain):
    import recepfl

    with pytest.raises(TypeError, match="fit\\(\\) takes an FRFMatrix"):
        recepfl.fit(chain["frf"].H)
    with pytest.raises(TypeError, match="zero_dynamics\\(\\) takes a Sweep"):
        recepfl.zero_dynamics(chain["modal"])
    with pytest.raises(TypeError, match="simulate\\(\\) takes a Controller"):
        recepfl.simulate(ROOT / "pipelines" / "gap_rig.toml", chain["modal"])


def test_sweep_carries_its_stepped_sine_check(tmp_path, rig, chain):
    """Sweep.stepped_sine is the file's /sweep/stepped_sine group as the one stepped-sine type; the
    fixture's invented deviations of |H33| come back (tests/contract_fixtures.py)."""
    import contract_fixtures as cf
    import recepfl
    from recepfl.modal import modal_from_mck
    from recepfl.steppedsine import SteppedSineResult

    cf.write_study(tmp_path, rig, modal_from_mck(rig.M, rig.C, rig.K), kinds=("modal", "sweep"))
    check = recepfl.Sweep.from_h5(tmp_path / "sweep.h5").stepped_sine
    assert isinstance(check, SteppedSineResult) and check.force_label == 3 and check.column == 2
    np.testing.assert_allclose(check.amplitude, cf.STEPPED_SINE_AMPLITUDES)
    np.testing.assert_allclose(np.abs(check.H[:, 2]) / np.abs(check.H_df[:, 2]) - 1, cf.STEPPED_SINE_DEVIATION,
                               rtol=1e-9)
    assert chain["sweep"].stepped_sine is None


def test_sweep_refuses_a_fit_without_controller_data():
    # the real beam: one output row, a driving point with a negative modal mass at 142 Hz — the fit
    # gives modes but no dynamic stiffness; the library refuses as `recepfl sweep` does (it used to
    # return a Sweep built on the unmeasured rows)
    import recepfl
    from recepfl.errors import DataError, RecepflWarning

    frf = recepfl.read_frf(SHARED / "real_frf" / "beam_accelerance.uff")
    # and says so when it fits, as `recepfl fit` does (the library's fit said nothing)
    with pytest.warns(RecepflWarning, match=r"negative modal mass \(Im H > 0\) at H1,1 at 142\.2"):
        modal = recepfl.fit(frf)
    with pytest.raises(DataError, match="no controller data"):
        recepfl.sweep(modal, recepfl.GapFriction(dof=3, gap=1e-4, k2=1e4, eps=1e-3), amplitudes=[1e-5])


@pytest.mark.parametrize("settings, needle", [
    ({"gap": 0.035, "k2": 1722.6}, "no amplitude reaches the gap"),        # 35 mm written for 35 µm
    ({"gap": 35e-6, "k2": 1722.6e6}, "check its unit"),                    # N/mm × 1e6
    ({"gap": 35e-6, "k2": 1.7226}, "check its unit"),                      # N/mm given as N/m
])
def test_sweep_warns_on_settings_that_are_valid_but_unmeant(chain, settings, needle):
    import recepfl
    from recepfl.errors import RecepflWarning

    nl = recepfl.GapFriction(dof=3, eps=0.3954, **settings)
    with pytest.warns(RecepflWarning, match=needle):
        recepfl.sweep(chain["modal"], nl, amplitudes=[10e-6, 1e-3])


@pytest.mark.parametrize("gap", [35.0, 0.35])        # 35 µm or 35 mm written as 35 (or 0.35) m
def test_sweep_warns_on_a_gap_in_mm_or_um_with_the_default_amplitudes(chain, gap):
    """The default amplitudes scale with the gap (0.2 … 20 gap), so "no amplitude reaches the gap"
    never fired for a gap of 35 m: the sweep of 7–700 m amplitudes was written without a word."""
    import recepfl
    from recepfl.errors import RecepflWarning

    with pytest.warns(RecepflWarning, match=f"gap {gap:g} m is more than 0.1 m.*mm or µm"):
        recepfl.sweep(chain["modal"], recepfl.GapFriction(dof=3, gap=gap, k2=1722.6, eps=0.3954))


def test_sweep_of_the_rig_settings_warns_nothing(chain):
    import warnings

    import recepfl

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        recepfl.sweep(chain["modal"], chain["nl"], amplitudes=[10e-6, 1e-3])


def test_design_warns_when_the_assigned_frequency_is_outside_the_fitted_band(chain):
    import warnings

    import recepfl
    from recepfl.errors import RecepflWarning

    with pytest.warns(RecepflWarning, match="outside the fitted band 3–25 Hz"):
        recepfl.design(chain["modal"], fn=30, zeta=0.1)
    with pytest.warns(RecepflWarning, match="ζ = 5 ≥ 1: two real poles"):     # 5 % given as 5
        recepfl.design(chain["modal"], fn=16, zeta=5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        recepfl.design(chain["modal"], fn=16, zeta=0.1)
