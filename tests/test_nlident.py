"""Identification of the nonlinearity from stepped-sine data (recepfl.nlident, recepfl.steppeddata,
recepfl.steppedsynth, ``recepfl identify``, ``recepfl synth --stepped-sine``).

References: closed-form describing functions (eqs 5–10 and the cubic/Coulomb laws) for the fit;
data made by eq (13) from the exact receptance of the rig for the inversion; the exact
piecewise-linear plant in time (recepfl.simulation) for the slow end-to-end tests.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from recepfl import nlident, store
from recepfl.errors import DataError, InputFileError
from recepfl.modal import modal_from_mck, to_datasets
from recepfl.nonlinear import GapDescribingFunction, sherman_morrison_update
from recepfl.rig import load_rig
from recepfl.steppeddata import SteppedSineData, read_stepped, write_stepped_csv, write_stepped_uff

ROOT = Path(__file__).resolve().parents[1]
RIG2 = ROOT / "tests" / "rigs" / "gap_rig_dof2.toml"
RIG4 = ROOT / "tests" / "rigs" / "gap_rig_4dof.toml"
GAP, K2, EPS = 3.5e-5, 1722.6, 0.3954


def df_data(rig, X, freq, dofs=(1, 2, 3), noise=0.0, seed=0, force_dof=None, eps=None):
    """Amplitude-controlled steps made by eq (13) with the analytic DF (no harmonics): |P_d| = X."""
    nl = rig.nonlinearity
    d = nl.dof - 1
    j = (force_dof or nl.dof) - 1
    H = rig.receptance(freq)
    N = GapDescribingFunction(nl.gap, nl.k2, 0.0).describing_function(X) + 1j * (
        2 * (nl.eps if eps is None else eps) * nl.k2 / np.pi) * (1 - np.clip(nl.gap / X, 0, 1)) ** 2
    H_nl = sherman_morrison_update(H, N[None, :], d)[0]
    F = X / np.abs(H_nl[:, d, j]) * np.exp(0.3j)
    P = H_nl[:, np.asarray(dofs) - 1, j] * F[:, None]
    rng = np.random.default_rng(seed)
    P = P + noise * np.abs(P) * (rng.standard_normal(P.shape) + 1j * rng.standard_normal(P.shape))
    return SteppedSineData(freq, F, P, list(dofs), j + 1, np.ones(freq.size, int))


def grid(rig, lo=0.4, hi=10.0, count=30):
    gap = rig.nonlinearity.gap
    X = gap * np.geomspace(lo, hi, count)
    f = np.linspace(9.5, 14.5, 9)
    return np.repeat(X, f.size), np.tile(f, X.size)


@pytest.fixture(scope="module")
def exact(rig):
    return modal_from_mck(rig.M, rig.C, rig.K)


@pytest.mark.parametrize("law, params", [("gap", [GAP, K2, EPS]), ("deadzone", [GAP, K2]),
                                         ("cubic", [3.0e11]), ("friction", [0.02])])
def test_closed_form_points_are_recovered_exactly(law, params):
    X = GAP * np.geomspace(0.3, 20, 60)
    N = nlident.LAWS[law](X, np.array(params))
    fit = nlident.fit_law(law, X, N, bootstrap=20)
    np.testing.assert_allclose(fit.params, params, rtol=1e-8)
    assert np.all(fit.ci_jacobian[:, 0] <= np.array(params) * (1 + 1e-8))
    assert np.all(fit.ci_jacobian[:, 1] >= np.array(params) * (1 - 1e-8))


def test_gap_jacobian_equals_finite_differences():
    X = GAP * np.geomspace(1.05, 20, 40)
    p = np.array([GAP, K2, EPS])
    J = nlident.LAWS["gap"].jacobian(X, p)
    for c in range(3):
        h = 1e-6 * p[c]
        dp = np.zeros(3)
        dp[c] = h
        fd = (nlident.LAWS["gap"](X, p + dp) - nlident.LAWS["gap"](X, p - dp)) / (2 * h)
        np.testing.assert_allclose(J[:, c], fd, rtol=1e-5, atol=1e-9 * np.abs(fd).max())


def test_eq13_inversion_recovers_the_describing_function(rig, exact):
    X, f = grid(rig)
    data = df_data(rig, X, f)
    points = nlident.df_points(exact, data, 3)
    true = GapDescribingFunction(GAP, K2, EPS).describing_function(X)
    # every FRF gives the same N (the cross-check), equal to the analytic DF
    np.testing.assert_allclose(points.N, np.repeat(true[:, None], 3, axis=1), atol=1e-7 * K2)
    np.testing.assert_allclose(points.amplitude, X, rtol=1e-12)
    result = nlident.identify(exact, data, 3, bootstrap=30, harmonics=())
    assert result.identified and not result.warnings
    np.testing.assert_allclose([result.values[k] for k in ("gap", "k2", "eps")], [GAP, K2, EPS], rtol=1e-7)
    assert result.check["max"] < 1e-8


def test_amplitude_is_reconstructed_when_the_nonlinear_dof_is_not_measured(rig, exact):
    X, f = grid(rig, count=12)
    data = df_data(rig, X, f, dofs=(1, 2))
    points = nlident.df_points(exact, data, 3)
    assert points.x_source == "reconstructed"
    np.testing.assert_allclose(points.amplitude, X, rtol=1e-9)
    result = nlident.identify(exact, data, 3, bootstrap=0, harmonics=())
    np.testing.assert_allclose(result.values["k2"], K2, rtol=1e-7)


def test_dof_labels_not_positions(rig):
    """A model on DOFs 10, 20, 30: the nonlinear DOF and the data are named by those labels."""
    model = modal_from_mck(rig.M, rig.C, rig.K, dofs=[10, 20, 30])
    X, f = grid(rig, count=10)
    base = df_data(rig, X, f)
    data = SteppedSineData(base.freq, base.force, base.response, [10, 20, 30], 30, base.sweep)
    result = nlident.identify(model, data, 30, bootstrap=0, harmonics=())
    np.testing.assert_allclose(result.values["gap"], GAP, rtol=1e-7)
    with pytest.raises(DataError, match="is not one of the model.s DOFs"):
        nlident.identify(model, data, 3, bootstrap=0)


def test_data_below_the_gap_refuse_k2_and_eps(rig, exact):
    X, f = grid(rig, lo=0.05, hi=0.9, count=12)
    data = df_data(rig, X, f, noise=1e-3)
    result = nlident.identify(exact, data, 3, bootstrap=0, harmonics=())
    assert not result.identified
    assert any("never reach the gap" in w for w in result.warnings)
    assert math.isnan(result.values["k2"]) and math.isnan(result.values["eps"])
    assert result.values["gap"] == pytest.approx(X.max(), rel=0.01)   # the largest measured amplitude
    with pytest.raises(DataError, match="not identified"):
        result.snippet()


def test_the_library_s_identify_says_its_warnings(rig, exact):
    # recepfl.identify kept what `recepfl identify` prints in result.warnings only: a notebook saw none
    import warnings

    import recepfl
    from recepfl.errors import RecepflWarning

    X, f = grid(rig, lo=0.05, hi=0.9, count=12)
    data = df_data(rig, X, f, noise=1e-3)
    with pytest.warns(RecepflWarning, match="never reach the gap"):
        nlid = recepfl.identify(exact, data, 3, bootstrap=0, harmonics=())
    assert any("never reach the gap" in w for w in nlid.result.warnings)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RecepflWarning)
        recepfl.identify(exact, data, 3, bootstrap=0, harmonics=(), warn=False)   # the CLI prints them itself


def test_negative_friction_is_flagged(rig, exact):
    X, f = grid(rig, count=12)
    result = nlident.identify(exact, df_data(rig, X, f, eps=-0.2), 3, bootstrap=0, harmonics=())
    assert result.values["eps"] == pytest.approx(-0.2, rel=1e-6)
    assert any("not dissipative" in w for w in result.warnings)
    with pytest.raises(DataError, match="not dissipative"):
        result.snippet()


@pytest.mark.parametrize("channel, match", [("force", "opposite sign"), ("mm", "1e\\+03 × as large"),
                                            ("kN", "1e\\+03 × as large"), ("acc", "responses are accelerations")])
def test_steps_unlike_the_linear_model_are_not_said_to_stay_below_the_gap(rig, exact, channel, match):
    """An inverted force channel or responses in mm (forces in kN) made every step disagree with the
    linear model, the gap fit failed and identify answered 'the data never reach the gap — test at
    higher force levels' (exit 0, gap > 0.245 m for mm). Below the gap H_nl = H (N = 0, eq 13), so
    the claim is checked against the model and refused with the cause."""
    X, f = grid(rig, count=12)
    good = df_data(rig, X, f, noise=1e-3)
    omega2 = (2 * np.pi * good.freq[:, None]) ** 2           # accelerations written as displacements
    force, response = {"force": (-good.force, good.response), "mm": (good.force, 1e3 * good.response),
                       "kN": (1e-3 * good.force, good.response), "acc": (good.force, -omega2 * good.response)}[channel]
    bad = SteppedSineData(good.freq, force, response, good.dofs, good.force_dof, good.sweep)
    # the reference: the measured receptance P/F against the rig's exact H at the lowest steps
    low = X < 0.9 * GAP
    H = rig.receptance(good.freq[low])[:, :, 2]
    assert np.median(np.abs(bad.receptance[low] - H) / np.abs(H)) > 1.9 or channel == "acc"
    with pytest.raises(DataError, match=match):
        nlident.identify(exact, bad, 3, bootstrap=0, harmonics=())
    assert nlident.identify(exact, good, 3, bootstrap=0, harmonics=()).identified   # the same steps, right


def test_a_gap_law_at_the_wrong_dof_is_not_passed_on(rig, exact):
    """Identified at DOF 1 while the gap is at DOF 3: 'identified', a nl.toml snippet written, with
    the predicted H_nl off the steps by > 100 % (exit 0). Now no snippet, and the warning names DOF 3."""
    X, f = grid(rig, count=12)
    data = df_data(rig, X, f, noise=1e-3)
    result = nlident.identify(exact, data, 1, bootstrap=0, harmonics=())
    assert result.check["rms"] > 1.0
    warning = next(w for w in result.warnings if "reproduces the measured steps" in w)
    assert "--nl-dof 3" in warning
    with pytest.raises(DataError, match="no \\[nonlinearity\\] table"):
        result.snippet()
    right = nlident.identify(exact, data, 3, bootstrap=0, harmonics=())
    assert right.check["rms"] < 0.01 and "[nonlinearity]" in right.snippet()


@pytest.mark.parametrize("harmonics", [(), (3, 5, 7)])
@pytest.mark.parametrize("wrong", [1, 3, 4])
def test_no_nonlinear_force_at_the_given_dof_names_the_dof_that_has_it(wrong, harmonics):
    """A 4-DOF rig with its gap at DOF 2, identified at DOF 1, 3 or 4: no nonlinear force shows
    there, and identify said 'the data never reach the gap … test at higher force levels' (exit 0:
    the user sent back to the rig for nothing), or at DOF 1 passed on a gap law within 6 % rms of the
    steps (at the wrong DOF, for sweep) or, with the harmonic correction, stopped with an internal
    error (the correction's fixed point overflowed inside least_squares). Now refused, naming DOF 2."""
    rig = load_rig(RIG4)
    model = modal_from_mck(rig.M, rig.C, rig.K, dofs=[1, 2, 3, 4])
    X = rig.nonlinearity.gap * np.repeat(np.geomspace(0.05, 3.0, 8), 12)
    f = np.tile(np.linspace(5.3, 8.0, 12), 8)
    data = df_data(rig, X, f, dofs=(1, 2, 3, 4), noise=1e-3)
    with pytest.raises(DataError, match=r"gap law at DOF %d .*; at DOF 2 it reproduces them within .*\(--nl-dof 2\?\)"
                       % wrong):
        nlident.identify(model, data, wrong, bootstrap=0, harmonics=harmonics)
    assert nlident.identify(model, data, 2, bootstrap=0, harmonics=harmonics).identified


def test_intervals_widen_with_noise(rig, exact):
    X, f = grid(rig, count=20)
    widths = {}
    for noise in (1e-3, 1e-2):
        fit = nlident.identify(exact, df_data(rig, X, f, noise=noise, seed=3), 3, bootstrap=100, harmonics=()).fit
        widths[noise] = fit.ci_jacobian[:, 1] - fit.ci_jacobian[:, 0]
        boot = fit.ci_bootstrap[:, 1] - fit.ci_bootstrap[:, 0]
        assert np.all((boot / widths[noise] > 0.5) & (boot / widths[noise] < 2)), (boot, widths[noise])
    ratio = widths[1e-2] / widths[1e-3]
    assert np.all((ratio > 5) & (ratio < 20)), ratio


def test_95_percent_intervals_cover_the_truth_over_noise_draws(rig, exact):
    """Coverage over 24 noise draws: each parameter's 95 % interval holds the truth in ≥ 80 % of them
    (binomial: a true 95 % interval falls below 80 % in 0.6 % of such runs)."""
    X, f = grid(rig, count=12)
    truth = np.array([GAP, K2, EPS])
    hits = np.zeros(3)
    for seed in range(24):
        ci = nlident.identify(exact, df_data(rig, X, f, noise=1e-2, seed=seed), 3, bootstrap=0,
                              harmonics=()).fit.ci_jacobian
        hits += (ci[:, 0] <= truth) & (truth <= ci[:, 1])
    assert np.all(hits / 24 >= 0.8), hits / 24


def test_stepped_files_round_trip(tmp_path, rig):
    X, f = grid(rig, count=3)
    data = df_data(rig, X, f, noise=1e-3)
    data.sweep = np.repeat([1, 2, 3], X.size // 3)
    for path in (write_stepped_uff(tmp_path / "s.uff", data), write_stepped_csv(tmp_path / "s.csv", data)):
        back = read_stepped(path)
        np.testing.assert_allclose(back.freq, data.freq, rtol=1e-15)
        np.testing.assert_allclose(back.response, data.response, rtol=1e-14)
        np.testing.assert_allclose(back.force, data.force, rtol=1e-14)
        assert back.dofs.tolist() == [1, 2, 3] and back.force_dof == 3
        assert back.sweep.tolist() == data.sweep.tolist()


def test_the_same_test_given_twice_is_refused(tmp_path, rig, exact):
    """`identify modal.h5 stepped.uff stepped.csv` (synth writes both) counted every step twice —
    638 steps of one 319-step test, intervals as if the test had been repeated — exit 0."""
    X, f = grid(rig, count=3)
    data = df_data(rig, X, f, noise=1e-3)
    uff_path, csv_path = write_stepped_uff(tmp_path / "s.uff", data), write_stepped_csv(tmp_path / "s.csv", data)
    with pytest.raises(DataError, match="holds the same steps as .*s.uff"):
        read_stepped([uff_path, csv_path])
    other = df_data(rig, X, f, noise=1e-3, seed=7)          # a repeat of the test: other noise, accepted
    both = read_stepped([uff_path, write_stepped_csv(tmp_path / "t.csv", other)])
    assert both.freq.size == 2 * data.freq.size and sorted(set(both.sweep.tolist())) == [1, 2]


def test_csv_accelerance_and_signed_direction(tmp_path):
    path = tmp_path / "a.csv"
    path.write_text("# recepfl-stepped-csv 1\n# quantity = acceleration\n# force = 3:-3\n"
                    "sweep,freq_hz,re(F),im(F),re(3:+3),im(3:+3)\n1,2.0,1.0,0.0,-4.0,0.0\n")
    data = read_stepped(path)
    omega = 2 * np.pi * 2.0
    assert data.force[0] == -1.0
    assert data.response[0, 0] == pytest.approx(4.0 / omega**2)
    (tmp_path / "b.csv").write_text("freq_hz,re(F)\n1,2\n")
    with pytest.raises(Exception, match="stepped-sine CSV"):
        read_stepped(tmp_path / "b.csv")
    # a NaN sweep number is refused where it is read (it became a huge integer sweep id)
    (tmp_path / "c.csv").write_text(path.read_text().replace("\n1,2.0,", "\nnan,2.0,"))
    with pytest.raises(InputFileError, match=r"c\.csv: holds 1 NaN or Inf value"):
        read_stepped(tmp_path / "c.csv")


# ---- slow: the exact plant in time -----------------------------------------------------------


def synth_test(rig_path):
    from recepfl.steppedsynth import SteppedSineConfig, run_stepped_sine

    rig = load_rig(rig_path)
    config = SteppedSineConfig.from_table(rig.section("stepped_sine"))
    test = run_stepped_sine(rig, config)
    return rig, SteppedSineData(test.freq, test.force, test.response, test.sensor_dofs, test.force_dof, test.sweep)


@pytest.mark.slow
@pytest.mark.parametrize("rig_path", [ROOT / "pipelines" / "gap_rig.toml", RIG2])
def test_synth_stepped_sine_identifies_the_rig(rig_path):
    rig, data = synth_test(rig_path)
    nl = rig.nonlinearity
    model = modal_from_mck(rig.M, rig.C, rig.K)
    result = nlident.identify(model, data, nl.dof, bootstrap=100)
    assert result.identified and not result.warnings, result.warnings
    truth = np.array([nl.gap, nl.k2, nl.eps])
    est = np.array([result.values[k] for k in ("gap", "k2", "eps")])
    assert np.all(np.abs(est / truth - 1) <= [0.02, 0.02, 0.05]), est / truth - 1
    for ci in (result.fit.ci_jacobian, result.fit.ci_bootstrap):
        assert np.all((ci[:, 0] <= truth) & (truth <= ci[:, 1])), ci
    # the plain describing function (no harmonics) is biased beyond its own intervals: the
    # correction is what puts the truth inside them
    plain = nlident.identify(model, data, nl.dof, bootstrap=0, harmonics=())
    assert np.any((plain.fit.ci_jacobian[:, 0] > truth) | (truth > plain.fit.ci_jacobian[:, 1]))
    assert result.check["rms"] < 0.03


@pytest.mark.slow
def test_cli_synth_identify_then_sweep_on_the_snippet(tmp_path):
    from click.testing import CliRunner

    from recepfl.cli import main

    def run_cli(args):
        return CliRunner().invoke(main, args)

    rig_path = ROOT / "pipelines" / "gap_rig.toml"
    rig = load_rig(rig_path)
    modal_path = tmp_path / "modal.h5"
    model = modal_from_mck(rig.M, rig.C, rig.K)
    store.write(modal_path, "modal", to_datasets(model, np.linspace(3, 25, 500)))
    out = tmp_path / "ss"
    result = run_cli(["synth", str(rig_path), "--stepped-sine", "-o", str(out), "--json"])
    assert result.exit_code == 0, result.output
    nl_path = tmp_path / "nl.h5"
    result = run_cli(["identify", str(modal_path), str(out / "stepped.uff"), "--nl-dof", "3", "-o", str(nl_path),
                      "--bootstrap", "50", "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["identified"] and summary["values"]["k2"] == pytest.approx(K2, rel=0.02)
    stored = store.read(nl_path, "nl")
    assert stored.group_attrs("nl")["nl_dof"] == 3
    sweep_path = tmp_path / "sweep.h5"
    result = run_cli(["sweep", str(modal_path), "-o", str(sweep_path), "--config", str(tmp_path / "nl.toml")])
    assert result.exit_code == 0, result.output
    attrs = store.read(sweep_path, "sweep").group_attrs("sweep")
    assert attrs["nl_dof"] == 3
    assert attrs["k2"] == pytest.approx(summary["values"]["k2"], rel=1e-12)
    assert attrs["eps"] == pytest.approx(summary["values"]["eps"], rel=1e-12)


def _nl_file(tmp_path, rig, exact, X, f, **kw):
    result = nlident.identify(exact, df_data(rig, X, f, noise=1e-3, seed=1), 3, bootstrap=20, harmonics=(), **kw)
    datasets, attrs = nlident.to_datasets(result)
    attrs["nl"].update({"reference_gap": GAP, "reference_k2": K2, "reference_eps": EPS})
    path = tmp_path / "nl.h5"
    store.write(path, "nl", datasets, group_attrs=attrs)
    return result, path


def test_report_draws_the_identified_nonlinearity(tmp_path, rig, exact):
    from recepfl.report.figures_identify import figure_identified, identify_section, table_identified
    from recepfl.report.study import load_study

    X, f = grid(rig, count=10)
    result, path = _nl_file(tmp_path, rig, exact, X, f)
    study = load_study(tmp_path)
    spec = figure_identified(study)
    points = next(s for s in spec.panels[0].series if s.key.startswith("points"))
    np.testing.assert_allclose(points.y, result.points.N_step.real)          # the stored points, not a copy
    table = table_identified(study)
    ci = result.fit.ci_bootstrap
    truth = np.array([GAP, K2, EPS])
    assert table["rig_file_inside_bootstrap_ci"].tolist() == ((ci[:, 0] <= truth) & (truth <= ci[:, 1])).tolist()
    np.testing.assert_allclose(table["error_percent"], 100 * (table["identified"] / truth - 1))
    np.testing.assert_allclose(table["identified"], [result.values[k] for k in ("gap", "k2", "eps")])
    assert "✔" in "".join(identify_section(study))          # all within 2 % / 2 % / 5 % of the rig file


def test_report_says_when_nothing_was_identified(tmp_path, rig, exact):
    from recepfl.report.figures_identify import identify_section
    from recepfl.report.study import load_study

    X, f = grid(rig, lo=0.05, hi=0.9, count=8)
    _nl_file(tmp_path, rig, exact, X, f)
    text = "".join(identify_section(load_study(tmp_path)))
    assert "not identified" in text and "never reach the gap" in text


def test_report_does_not_mark_a_law_that_misses_the_steps_ok(tmp_path, rig, exact):
    """identify at the wrong DOF (1; the gap is at 3), no rig file to compare with: the index led
    with ✔ beside a check error of > 100 %."""
    from recepfl.report.figures_identify import identify_section
    from recepfl.report.study import load_study

    X, f = grid(rig, count=8)
    result = nlident.identify(exact, df_data(rig, X, f, noise=1e-3, seed=1), 1, bootstrap=0, harmonics=())
    assert result.identified and result.check["rms"] > 1.0
    datasets, attrs = nlident.to_datasets(result)
    store.write(tmp_path / "nl.h5", "nl", datasets, group_attrs=attrs)
    text = "".join(identify_section(load_study(tmp_path)))
    assert "✔" not in text and "--nl-dof 3" in text


def test_cli_refuses_a_dof_outside_the_model(tmp_path, rig, exact):
    from click.testing import CliRunner

    from recepfl.cli import main

    modal_path = tmp_path / "modal.h5"
    store.write(modal_path, "modal", to_datasets(exact, np.linspace(3, 25, 50)))
    X, f = grid(rig, count=3)
    write_stepped_csv(tmp_path / "s.csv", df_data(rig, X, f))
    result = CliRunner().invoke(main, ["identify", str(modal_path), str(tmp_path / "s.csv"), "--nl-dof", "7",
                                       "-o", str(tmp_path / "nl.h5")])
    assert result.exit_code == 1
    assert "error: the nonlinear DOF 7 is not one of the model's DOFs [1, 2, 3]" in result.output
    assert not (tmp_path / "nl.h5").exists()
    result = CliRunner().invoke(main, ["identify", str(modal_path), str(tmp_path / "s.csv"), "--nl-dof", "3",
                                       "-o", str(tmp_path / "nl.h5"), "--harmonics", "0", "--bootstrap", "20"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "nl.toml").read_text().count("[nonlinearity]") == 2    # the comment line and the table
    # at the wrong DOF: refused, naming the right one (27 steps: no law at DOF 1 fits at all)
    result = CliRunner().invoke(main, ["identify", str(modal_path), str(tmp_path / "s.csv"), "--nl-dof", "1",
                                       "-o", str(tmp_path / "nl.h5"), "--harmonics", "0", "--bootstrap", "0"])
    assert result.exit_code == 1 and "(--nl-dof 3?)" in result.output, result.output
    # a rerun on steps below the gap writes no table: the earlier run's nl.toml stood beside the new nl.h5
    write_stepped_csv(tmp_path / "low.csv", df_data(rig, *grid(rig, lo=0.05, hi=0.9, count=3), noise=1e-3))
    again = ["identify", str(modal_path), str(tmp_path / "low.csv"), "--nl-dof", "3", "-o", str(tmp_path / "nl.h5"),
             "--harmonics", "0", "--bootstrap", "0"]
    result = CliRunner().invoke(main, again)
    assert result.exit_code == 0 and "table of an earlier identify removed" in result.output, result.output
    assert not (tmp_path / "nl.toml").exists() and not store.read(tmp_path / "nl.h5", "nl").group_attrs("nl")["identified"]
    (tmp_path / "nl.toml").write_text("[nonlinearity]\ndof = 3\n")          # the user's own file: kept
    result = CliRunner().invoke(main, again)    # refused before any work (a run that writes a table replaced it)
    assert result.exit_code == 1 and "nl.toml: --toml exists and was not written by recepfl" in result.output
    assert (tmp_path / "nl.toml").read_text() == "[nonlinearity]\ndof = 3\n"


def test_time_records_per_step_give_the_phasors(tmp_path):
    """UFF58 time records (one load case per step, not whole periods, an offset, 1e-4 noise)
    → frequency and phasors of the sines written (least squares: the reference is the input)."""
    from recepfl import uff

    rng = np.random.default_rng(5)
    fs, T = 2000.0, 1.37
    t = np.arange(int(T * fs)) / fs
    freqs = [10.123, 12.5]
    F = [0.3 - 0.1j, 0.05j + 0.2]
    P = [[1e-5 + 2e-6j, -3e-5j], [4e-6 - 1e-6j, 2e-5 + 1e-5j]]
    sets = []
    for step, (f, Fs, Ps) in enumerate(zip(freqs, F, P), start=1):
        w = 2 * np.pi * f
        channels = [(3, uff.FORCE, Fs)] + [(dof, uff.DISPLACEMENT, p) for dof, p in zip((1, 3), Ps)]
        for node, ordinate, phasor in channels:
            x = phasor.real * np.sin(w * t) + phasor.imag * np.cos(w * t) + 1e-7
            x = x + 1e-4 * abs(phasor) * rng.standard_normal(t.size)
            sets.append(uff.dataset_58(func_type=uff.FUNC_TIME, data=x, abscissa_min=0.0, abscissa_inc=1 / fs,
                                       rsp_node=node, rsp_dir=3, ref_node=3, ref_dir=3, ordinate=ordinate,
                                       binary=True, load_case=step, version=1))
    path = uff.write(tmp_path / "time.uff", sets)
    data = read_stepped(path)
    np.testing.assert_allclose(data.freq, freqs, rtol=1e-6)
    np.testing.assert_allclose(data.force, F, rtol=2e-4)
    np.testing.assert_allclose(data.response, P, rtol=2e-4, atol=0)
    assert data.dofs.tolist() == [1, 3] and data.force_dof == 3


def test_cli_reference_values_are_stored_and_a_reference_at_another_dof_is_a_warning(tmp_path, rig, exact):
    from click.testing import CliRunner

    from recepfl.cli import main

    modal_path = tmp_path / "modal.h5"
    store.write(modal_path, "modal", to_datasets(exact, np.linspace(3, 25, 50)))
    X, f = grid(rig, count=3)
    write_stepped_csv(tmp_path / "s.csv", df_data(rig, X, f))
    args = ["identify", str(modal_path), str(tmp_path / "s.csv"), "--nl-dof", "3", "--harmonics", "0",
            "--bootstrap", "0"]
    result = CliRunner().invoke(main, args + ["-o", str(tmp_path / "nl.h5"), "--reference",
                                              str(ROOT / "pipelines" / "gap_rig.toml")])
    assert result.exit_code == 0, result.output
    attrs = store.read(tmp_path / "nl.h5", "nl").group_attrs("nl")
    assert (attrs["reference_gap"], attrs["reference_k2"], attrs["reference_eps"]) == (GAP, K2, EPS)  # gap_rig.toml
    elsewhere = tmp_path / "dof2.toml"
    elsewhere.write_text("[nonlinearity]\ndof = 2\ngap = 3.5e-5\nk2 = 1722.6\neps = 0.3954\n")
    result = CliRunner().invoke(main, args + ["-o", str(tmp_path / "nl2.h5"), "--reference", str(elsewhere)])
    assert result.exit_code == 0, result.output
    assert f"warning: {elsewhere}: its nonlinearity is at DOF 2, identified at DOF 3" in result.stderr


@pytest.mark.parametrize("change, needle", [
    ({"band": [9800.0, 14500.0]}, "misses the nonlinear mode (11.16–12.97 Hz"),    # mHz given as Hz
    ({"levels": [1e-4]}, "no step will reach it"),
    ({"noise": 1.0}, "noise of 100 %"),                                         # 1 % given as 1
])
def test_a_stepped_sine_that_cannot_reach_the_gap_is_warned_of(rig, change, needle):
    """[stepped_sine] band in mHz, levels too low to close the gaps, noise as a percentage: minutes of
    simulation and exit 0 with no word (identify later says 'never reach the gap')."""
    import warnings
    from dataclasses import replace

    from recepfl import steppedsynth
    from recepfl.errors import RecepflWarning

    base = steppedsynth.SteppedSineConfig()
    band = steppedsynth.default_band(rig)
    config = replace(base, **change)
    levels = config.levels or steppedsynth.default_levels(rig, 3, band)
    band = config.band or band
    freq = np.linspace(band[0], band[1], 2001)                  # the reference: the rig's exact H_33
    reach = np.max(np.abs(rig.receptance(freq)[:, 2, 2])) * max(levels)
    assert (reach < GAP) == ("reach" in needle or "misses" in needle)
    with pytest.warns(RecepflWarning) as record:
        steppedsynth.warn_doubts(rig, config, 3, band, levels)
    assert any(needle in str(w.message) for w in record), [str(w.message) for w in record]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        steppedsynth.warn_doubts(rig, base, 3, steppedsynth.default_band(rig),
                                 steppedsynth.default_levels(rig, 3, steppedsynth.default_band(rig)))


def test_a_stored_identification_that_misses_the_steps_is_not_passed_on(tmp_path, rig, exact):
    """nl.h5 read back (recepfl.IdentifiedNonlinearity.from_h5): its warnings came back as one JSON
    string, and .nonlinearity handed a wrong-DOF law on to recepfl.sweep."""
    from recepfl.api.identify import IdentifiedNonlinearity

    X, f = grid(rig, count=8)
    result = nlident.identify(exact, df_data(rig, X, f, noise=1e-3, seed=1), 1, bootstrap=0, harmonics=())
    path = result.to_h5(tmp_path / "nl.h5")
    back = IdentifiedNonlinearity.from_h5(path)
    assert back.warnings == result.warnings and len(back.warnings) >= 2
    assert repr(back).endswith("not passed on")
    with pytest.raises(DataError, match="--nl-dof 3"):
        back.nonlinearity


def test_cli_headline_of_a_law_not_passed_on(tmp_path, rig, exact):
    """Steps of a rig with negative friction (eps = -0.2): the law fits, but its table is refused
    (not dissipative). The headline said "gap law at DOF 3 identified → nl.h5" beside the warning;
    now it says the law was fitted and not passed on, and --json has passed_on false."""
    import json

    from click.testing import CliRunner

    from recepfl.cli import main

    modal_path = tmp_path / "modal.h5"
    store.write(modal_path, "modal", to_datasets(exact, np.linspace(3, 25, 50)))
    X, f = grid(rig, count=12)
    write_stepped_csv(tmp_path / "s.csv", df_data(rig, X, f, eps=-0.2))
    args = ["identify", str(modal_path), str(tmp_path / "s.csv"), "--nl-dof", "3", "--harmonics", "0",
            "--bootstrap", "0"]
    result = CliRunner().invoke(main, [*args, "-o", str(tmp_path / "nl.h5")])
    assert result.exit_code == 0, result.output
    assert "not dissipative" in result.stderr
    headline = next(line for line in result.stdout.splitlines() if line.startswith("identify:"))
    assert "fitted but NOT passed on" in headline and " identified " not in headline, headline
    assert not (tmp_path / "nl.toml").exists()
    summary = json.loads(CliRunner().invoke(main, [*args, "-o", str(tmp_path / "nl2.h5"), "--json"]).stdout)
    assert summary["identified"] and not summary["passed_on"]
