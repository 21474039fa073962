"""recepfl.report: figures draw the stage files' numbers, tables and verdicts say what they hold.

The study folder is written by tests/contract_fixtures.py from the exact reference rig, so the
references below are independent of the report code: the rig's exact receptance
((K − ω²M + iωC)⁻¹), the DESIGN.md table of open-loop modes, closed forms of a single mode.
"""

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

import contract_fixtures as cf
from conftest import ROOT, SHARED
from recepfl import report
from recepfl.report.figures_zerodyn import _study_gap
from recepfl.cli import main


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory, rig, exact_modal):
    folder = tmp_path_factory.mktemp("study")
    cf.write_study(folder, rig, exact_modal)
    return folder


@pytest.fixture(scope="module")
def study(study_dir):
    return report.load_study(study_dir)


@pytest.fixture(scope="module")
def built(study):
    """The report of the fixture study computed, not drawn: fast, for what the index and verdicts say."""
    return report.build_report(study)


@pytest.fixture(scope="module")
def written(study_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("out") / "report"
    return report.write_report(study_dir, out, pdf=True)


def _lines(fig):
    """gid → Line2D of every line drawn in a figure (twin axes included)."""
    return {line.get_gid(): line for ax in fig.axes for line in ax.get_lines() if line.get_gid()}


def _h5_attr(path, group, name):
    with h5py.File(path, "r") as h5:
        return h5[group].attrs[name]


#: the figures of the contract-fixture study: every one but those of robust.h5, which the fixture
#: study does not hold (they are drawn and checked in tests/test_robust.py)
DRAWN = sorted(name for name, (_, needs) in report.FIGURES.items() if "robust" not in needs)


def _robust_notes_only(notes) -> bool:
    return all("robust.h5 missing" in note for note in notes)


def _assert_index_of_the_full_study(index: str) -> None:
    """index.html of the full study: verdicts, next step, figures, tables in that order; the stable
    verdict's advice; no Python reprs or internal words; every drawn figure linked."""
    assert index.index("Verdicts") < index.index("What to do next") < index.index("<h2>Figures") < index.index("<h2>Tables")
    assert "safe to switch the controller on at DOF 1" in index
    for raw in (">True<", ">False<", "case(s)", "@", "issue 4"):
        assert raw not in index, raw
    for name in DRAWN:
        assert f"src='{name}.png'" in index


def _h5(path, name):
    with h5py.File(path, "r") as h5:
        return h5[name][()]


@pytest.mark.slow
def test_every_figure_and_table_is_written(written):
    out = written.folder
    assert sorted(written.figures) == DRAWN
    for name in DRAWN:
        assert (out / f"{name}.png").stat().st_size > 10_000
        assert (out / f"{name}.pdf").read_bytes()[:4] == b"%PDF"
    for name in report.TABLES:
        assert (out / f"{name}.csv").is_file()
    index = (out / "index.html").read_text()
    _assert_index_of_the_full_study(index)
    assert _robust_notes_only(written.notes)


def test_frf_figure_draws_measured_file_and_exact_synthesis(study, study_dir, rig):
    fig = report.plot(report.figure_frf_fit(study))
    lines = _lines(fig)
    freq = _h5(study_dir / "frf.h5", "frf/freq")
    H = _h5(study_dir / "frf.h5", "frf/H")
    # drawn: the fitted band with a margin of 1.4× on either side
    fmin, fmax = _h5_attr(study_dir / "modal.h5", "modal", "band")
    shown = (freq >= fmin / 1.4) & (freq <= 1.4 * fmax)
    assert freq[shown].min() > freq.min()  # the lowest lines (−A/ω² noise) are left out
    freq, H = freq[shown], H[shown]
    assert set(lines) >= {"measured_3_1", "synthesised_3_1"}
    np.testing.assert_allclose(lines["measured_2_1"].get_xdata(), freq)
    np.testing.assert_allclose(lines["measured_2_1"].get_ydata(), np.abs(H[:, 1, 0]), rtol=1e-12)
    # the fixture's modal model is exact: the synthesis must equal (K − ω²M + iωC)⁻¹
    exact = rig.receptance(freq)
    np.testing.assert_allclose(lines["synthesised_3_1"].get_ydata(), np.abs(exact[:, 2, 0]), rtol=1e-8)
    ax = lines["measured_1_1"].axes
    assert ax.get_yscale() == "log" and "Hz" in ax.get_xlabel() and "m/N" in ax.get_ylabel()


def test_dynamic_stiffness_figure_matches_mck(study, rig):
    spec = report.figure_dynamic_stiffness(study)
    lines = _lines(report.plot(spec))
    # only row 1 was fitted in the fixture; Z = K − ω²M + iωC exactly for the rig
    assert {k for k in lines if k.startswith("re_fit_")} == {"re_fit_1_1", "re_fit_1_2", "re_fit_1_3"}
    f = lines["re_synthesised_1_1"].get_xdata()
    omega = 2 * np.pi * f
    np.testing.assert_allclose(lines["re_synthesised_1_1"].get_ydata(), rig.K[0, 0] - omega**2 * rig.M[0, 0],
                               rtol=1e-6)
    np.testing.assert_allclose(lines["im_synthesised_1_2"].get_ydata(), omega * rig.C[0, 1], rtol=1e-6)
    np.testing.assert_allclose(lines["re_fit_1_1"].get_ydata(), lines["re_synthesised_1_1"].get_ydata(),
                               rtol=1e-6, atol=1e-3)
    assert "one column" not in spec.caption and "part of the matrix" in spec.caption


def test_sweep_figure_draws_the_file_for_the_chosen_amplitudes(study, study_dir):
    spec = report.figure_sweep(study)
    lines = _lines(report.plot(spec))
    H = _h5(study_dir / "sweep.h5", "sweep/H")
    amplitude = _h5(study_dir / "sweep.h5", "sweep/amplitude")
    drawn = sorted(int(k.split("_X")[1]) for k in lines if k.startswith("H_33_"))
    assert drawn[0] == 0 and drawn[-1] == amplitude.size - 1 and len(drawn) <= report.MAX_AMPLITUDE_CURVES
    for a in drawn:
        np.testing.assert_array_equal(lines[f"H_33_X{a}"].get_ydata(), np.abs(H[a, :, 2, 2]))
    assert spec.colorbar["vmax"] == pytest.approx(1e3 * amplitude.max())


def test_zero_dynamics_pole_loci_are_the_file_poles(study, study_dir):
    lines = _lines(report.plot(report.figure_zero_dynamics_poles(study)))
    poles = _h5(study_dir / "zerodyn.h5", "zerodyn/poles")
    X = _h5(study_dir / "zerodyn.h5", "zerodyn/amplitude")
    np.testing.assert_allclose(lines["re_exact_1"].get_xdata(), 1e3 * X)
    np.testing.assert_array_equal(lines["re_exact_1"].get_ydata(), poles[:, 1].real)
    np.testing.assert_allclose(lines["im_exact_0"].get_ydata(), poles[:, 0].imag / (2 * np.pi))
    assert "im_rfp_0" in lines
    # gaps open: DOF 1 clamped gives 10.45 Hz (DESIGN.md reference-rig table)
    assert lines["im_exact_0"].get_ydata()[0] == pytest.approx(10.45, abs=0.01)


def test_zoom_keeps_the_amplitudes_near_the_gap(study):
    spec = report.figure_zero_dynamics_poles(study, zoom=True)
    X = spec.series("re_exact_0").x
    gap_mm = 1e3 * 3.5e-5
    assert X.size >= 2 and X.min() >= 0.8 * gap_mm and X.max() <= 4 * gap_mm


def test_gap_estimated_from_the_poles_without_sweep(tmp_path, rig, exact_modal):
    cf.write_study(tmp_path, rig, exact_modal, kinds=("zerodyn",))
    gap = _study_gap(report.load_study(tmp_path))
    below = cf.AMPLITUDES[cf.AMPLITUDES <= 3.5e-5].max()
    above = cf.AMPLITUDES[cf.AMPLITUDES > 3.5e-5].min()
    assert below < gap < above


def test_stabilisation_diagram_draws_every_stored_pole_in_band(study, study_dir):
    lines = _lines(report.plot(report.figure_stabilisation(study)))
    poles = _h5(study_dir / "modal.h5", "modal/stabilisation/poles")
    status = _h5(study_dir / "modal.h5", "modal/stabilisation/status")
    fn = np.abs(poles) / (2 * np.pi)
    in_band = np.isfinite(poles) & (fn >= cf.BAND[0]) & (fn <= cf.BAND[1])
    for code in range(4):
        expected = np.sort(fn[in_band & (status == code)])
        np.testing.assert_allclose(np.sort(lines[f"status_{code}"].get_xdata()), expected)
    assert lines["mode_indicator"].axes is not lines["status_3"].axes  # right axis


def test_closed_loop_figures_draw_the_case_frfs(study, study_dir):
    lines = _lines(report.plot(report.figure_closed_loop_frf(study)))
    H11 = _h5(study_dir / "sim.h5", "sim/cases/4/H11")
    np.testing.assert_array_equal(lines["case_4"].get_ydata(), np.abs(H11))
    phase = _lines(report.plot(report.figure_closed_loop_phase(study)))
    np.testing.assert_allclose(phase["case_4"].get_ydata(), np.degrees(np.unwrap(np.angle(H11))))
    internal = _lines(report.plot(report.figure_internal_dynamics(study)))
    np.testing.assert_array_equal(internal["case_4"].get_ydata(), np.abs(_h5(study_dir / "sim.h5", "sim/cases/4/H13")))
    assert "open_loop_16" in internal


def test_assigned_frf_peaks_where_a_single_mode_does(study):
    # |H| of 1/(m(s² + 2ζωs + ω²)) peaks at ω√(1 − 2ζ²) with 1/(2 m ζ ω² √(1 − ζ²)) (closed form)
    spec = report.figure_closed_loop_assigned(study)
    s = spec.series("assigned_0")  # 13.5 Hz, ζ = 2.5 %
    m = float(study.modal["modal/dynamic_stiffness/m"][0, 0])
    omega, zeta = 2 * np.pi * 13.5, 0.025
    assert s.x[np.argmax(s.y)] == pytest.approx(13.5 * np.sqrt(1 - 2 * zeta**2), abs=0.1)
    assert s.y.max() == pytest.approx(1 / (2 * m * zeta * omega**2 * np.sqrt(1 - zeta**2)), rel=0.02)
    assert m == pytest.approx(1.4, rel=1e-3)  # m11 of the reference rig


def test_assigned_vs_achieved_markers_and_saturation(study, study_dir):
    lines = _lines(report.plot(report.figure_assigned_vs_achieved(study)))
    path = study_dir / "sim.h5"
    fa, zi = _h5(path, "sim/summary/fn_assigned"), _h5(path, "sim/summary/zeta_identified")
    sel = np.isclose(fa, 19.0)
    np.testing.assert_allclose(lines["zeta_identified_19"].get_ydata(), 100 * zi[sel])
    np.testing.assert_allclose(lines["fn_predicted_16"].get_ydata(), _h5(path, "sim/summary/fn_predicted")[fa == 16])
    saturated = _h5(path, "sim/summary/saturated").astype(bool)
    np.testing.assert_allclose(lines["zeta_saturated"].get_xdata(), 100 * _h5(path, "sim/summary/zeta_assigned")[saturated])


def test_time_responses_are_the_16_hz_cases_decimated(study, study_dir):
    spec = report.figure_time_responses(study)
    assert "16 Hz" in spec.title
    lines = _lines(report.plot(spec))
    t = _h5(study_dir / "sim.h5", "sim/cases/3/t")
    x = _h5(study_dir / "sim.h5", "sim/cases/3/x")
    step = int(np.ceil(t.size / report.MAX_TIME_POINTS))
    np.testing.assert_array_equal(lines["z3_3"].get_xdata(), t[::step])
    np.testing.assert_allclose(lines["z3_3"].get_ydata(), 1e6 * x[::step, 2])
    assert "µm" in lines["z1_3"].axes.get_ylabel()


def test_captions_say_the_study_s_own_dofs_and_zero_dynamics(study, study_dir, tmp_path):
    # the closed-loop captions were written for the reference rig: "H11", "hit at DOF 1", "z2 and z3
    # are larger than z1 here" (a claim about the data, not read off them) and "15.3 Hz", also for a
    # study hit and actuated at another DOF
    import shutil

    from recepfl.report.figures_closedloop import zero_dynamics_hz

    figures = (report.figure_closed_loop_frf, report.figure_closed_loop_assigned, report.figure_closed_loop_phase,
               report.figure_time_responses, report.figure_internal_dynamics)
    # the fixture: DOF 1 hit and actuated, zerodyn.h5 of DOF 1 — its poles' frequencies, read here
    poles = _h5(study_dir / "zerodyn.h5", "zerodyn/poles")
    f = np.sort(np.abs(poles.imag) / (2 * np.pi), axis=1)
    words = zero_dynamics_hz(study)
    assert "zerodyn.h5" in words and f"{f[:, 0].min():.3g}–{f[:, 0].max():.3g} Hz" in words
    x = np.vstack([_h5(study_dir / "sim.h5", f"sim/cases/{c}/x") for c in ("3", "4", "5")])
    larger = [f"z{d + 1}" for d in range(1, x.shape[1]) if np.abs(x[:, d]).max() > np.abs(x[:, 0]).max()]
    caption = report.figure_time_responses(study).caption
    assert (", ".join(larger) + (" is" if len(larger) == 1 else " are") + " larger than z1 here" in caption
            if larger else "stay below z1" in caption)
    # the same files with the loop at DOF 2: every caption says H22 / DOF 2, none the reference rig's DOF 1
    other = tmp_path / "dof2"
    shutil.copytree(study_dir, other)
    with h5py.File(other / "sim.h5", "r+") as h5:
        h5["sim"].attrs["hammer_dof"] = 2
        h5["sim"].attrs["actuated_dofs"] = np.array([2])
    moved = report.load_study(other)
    for figure in figures:
        caption = figure(moved).caption
        assert "H11" not in caption and "DOF 1 " not in caption and "DOF 1," not in caption, (figure.__name__, caption)
    assert "H22" in report.figure_closed_loop_frf(moved).caption
    assert "hit at DOF 2" in report.figure_time_responses(moved).caption
    # zerodyn.h5 is of DOF 1, not of this loop: the reference rig's values, named as such
    assert zero_dynamics_hz(moved).startswith("on the reference rig")


def test_sim_time_histories_are_loaded_only_for_the_drawn_group(study):
    loaded = {k.split("/")[2] for k in study.sim.keys() if k.endswith("/x") and k.startswith("sim/cases/")}
    assert loaded == {"3", "4", "5"}  # the 16 Hz group of the fixture


def test_modal_table_gives_the_reference_modes(study):
    table = report.table_modal(study)
    # open-loop modes of the reference rig, DESIGN.md table: 7.59, 11.16, 17.73 Hz; ζ 0.48, 0.70, 1.11 %
    np.testing.assert_allclose(table["fn_Hz"], [7.59, 11.16, 17.73], atol=0.01)
    np.testing.assert_allclose(table["zeta_percent"], [0.48, 0.70, 1.11], atol=0.01)
    assert (table["stable_orders"] > 0).all()


def test_zero_dynamics_table_per_amplitude(study, study_dir):
    table = report.table_zero_dynamics(study)
    poles = _h5(study_dir / "zerodyn.h5", "zerodyn/poles")
    np.testing.assert_allclose(table["max_real_part_rad_s"], poles.real.max(axis=1))
    assert table["stable"].all()
    assert table["rfp_vs_exact_max_rel_diff"].max() < 1e-3
    # gaps closed (X ≫ g): DOF 1 clamped gives 12.27 and 15.51 Hz (DESIGN.md); the DF tends to k2
    assert table["pole1_fn_Hz"].iloc[-1] == pytest.approx(12.27, abs=0.15)


def test_closed_loop_table_errors_and_flags(study):
    table = report.table_closed_loop(study)
    assert len(table) == 9 and table["saturated"].dtype == bool
    assert table["saturated"].sum() == 1
    row = table.iloc[0]
    assert row["fn_error_percent"] == pytest.approx(100 * (row["fn_identified_Hz"] / 13.5 - 1))


def test_synthesis_error_detects_a_wrong_model(study, tmp_path, rig, exact_modal):
    assert report.synthesis_error(study).max() < 0.02  # 0.5 % noise on the fixture FRFs
    shifted = type(exact_modal)(exact_modal.poles * 1.01, exact_modal.residues, exact_modal.dofs)
    cf.write_study(tmp_path, rig, shifted, kinds=("frf", "modal"))
    bad = report.load_study(tmp_path)
    assert report.synthesis_error(bad).max() > 0.3
    assert report.verdicts(bad)[0].ok is False


def test_verdicts_lead_with_fit_stability_and_assignment(built):
    topics = [v.topic for v in built.verdicts]
    assert topics == ["modal fit", "zero dynamics", "assigned dynamics", "loop as built", "compensated design"]
    # the compensated fixture: predicted = assigned, below the gap within 0.1 % / 1 %, one case predicted unstable
    comp = built.verdicts[4]
    assert comp.ok is True and "16 Hz / ζ 2.5 %" in comp.text and "Closing the gaps shifts" in comp.text
    assert all(v.ok for v in built.verdicts[:2])
    # the fixture's identified values scatter 0.5 % in f_n and 5 % in ζ: beyond the stated thresholds
    assigned = built.verdicts[2]
    assert assigned.ok is False and "(threshold 0.3 %)" in assigned.text and "(threshold 3 %)" in assigned.text
    assert built.verdicts[3].ok is None  # the loop as built is a hypothesis scored against the paper, no pass/fail
    assert "ruled out by" in built.verdicts[3].text or "consistent" in built.verdicts[3].text
    assert "STABLE" in built.verdicts[1].text and "margin" in built.verdicts[1].text
    assert "RFP poles agree with the exact ones" in built.verdicts[1].text
    assert sorted(built.figures) == DRAWN and _robust_notes_only(built.notes)
    index = built.index
    _assert_index_of_the_full_study(index)


def test_unstable_zero_dynamics_verdict(tmp_path, rig, exact_modal):
    cf.write_study(tmp_path, rig, exact_modal, kinds=("zerodyn",))
    with h5py.File(tmp_path / "zerodyn.h5", "a") as h5:
        h5["zerodyn"].attrs["stable"] = False
        h5["zerodyn"].attrs["max_real_part"] = 0.25
    found = report.verdicts(report.load_study(tmp_path))
    assert found[1].ok is False and "UNSTABLE" in found[1].text and "0.25" in found[1].text


def test_missing_files_drop_their_figures_with_notes(tmp_path, rig, exact_modal):
    cf.write_study(tmp_path / "s", rig, exact_modal, kinds=("frf", "modal"))
    result = report.build_report(report.load_study(tmp_path / "s"))
    assert set(result.figures) == {"fig05_frf_measured_vs_synthesised", "fig06_dynamic_stiffness",
                                   "stabilisation_diagram"}
    assert list(result.tables) == ["modal_parameters"]
    for kind in ("sweep", "zerodyn", "sim"):
        assert f"{kind}.h5 missing" in result.index
    assert "fig09_zero_dynamics_poles.png" not in result.index


@pytest.mark.slow
def test_cli_report_json(tmp_path, rig, exact_modal):
    cf.write_study(tmp_path / "s", rig, exact_modal, kinds=("frf", "modal", "zerodyn"))
    result = CliRunner().invoke(main, ["report", str(tmp_path / "s"), "-o", str(tmp_path / "r"), "--json", "--pdf"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert len(summary["figures"]) == 6 and (tmp_path / "r" / "fig10_zero_dynamics_poles_zoom.pdf").is_file()
    assert [v["ok"] for v in summary["verdicts"]] == [True, True, None]
    assert "sim.h5 missing in" in " ".join(summary["notes"])


def test_cli_missing_folder_is_one_line_error(tmp_path):
    result = CliRunner().invoke(main, ["report", str(tmp_path / "nope"), "-o", str(tmp_path / "r")])
    assert result.exit_code == 1
    assert result.stderr.strip().splitlines() == [f"error: {tmp_path / 'nope'}: no such study folder"]
    assert not (tmp_path / "r").exists()


def test_cli_bad_file_leaves_the_old_report_untouched(tmp_path, rig, exact_modal):
    cf.write_study(tmp_path / "s", rig, exact_modal, kinds=("frf", "modal"))
    out = tmp_path / "r"
    out.mkdir()
    old = "<title>recepfl report</title> old"           # an earlier report (before the marker file)
    (out / "index.html").write_text(old)
    (tmp_path / "s" / "sweep.h5").write_bytes(b"not an hdf5 file")
    result = CliRunner().invoke(main, ["report", str(tmp_path / "s"), "-o", str(out)])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1].startswith(f"error: {tmp_path / 's' / 'sweep.h5'}: ")
    assert (out / "index.html").read_text() == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r", "s"]  # no temporary folder left


def test_cli_empty_folder_is_an_error(tmp_path):
    result = CliRunner().invoke(main, ["report", str(tmp_path), "-o", str(tmp_path / "r")])
    assert result.exit_code == 1 and "holds none of" in result.output


def test_windowed_accelerance_is_compared_like_with_like(tmp_path, rig, exact_modal):
    # An exponential window e^{-σt} on a measured accelerance A(s) = s²H(s) gives A(s + σ), i.e. the
    # receptance ((s + σ)/s)² H(s + σ): built here from (M(s+σ)² + C(s+σ) + K)⁻¹, not from eq (2).
    from recepfl import store
    from recepfl.rig import receptance_mck

    sigma = 0.5
    cf.write_study(tmp_path, rig, exact_modal, kinds=("frf", "modal"))
    s = 2j * np.pi * cf.FREQ
    H_win = (((s + sigma) / s) ** 2)[:, None, None] * receptance_mck(rig.M, rig.C, rig.K, s + sigma)[:, :, :1]
    data = cf.frf_datasets(rig)
    data["frf/H"] = H_win
    store.write(tmp_path / "frf.h5", "frf", data)
    modal_data, attrs = cf.modal_datasets(rig, exact_modal)
    attrs["modal"].update(window_decay=sigma, window_quantity="accelerance")
    store.write(tmp_path / "modal.h5", "modal", modal_data, group_attrs=attrs)
    study = report.load_study(tmp_path)
    assert report.synthesis_error(study).max() < 1e-9
    lines = _lines(report.plot(report.figure_frf_fit(study)))
    fmin, fmax = cf.BAND
    shown = (cf.FREQ >= fmin / 1.4) & (cf.FREQ <= 1.4 * fmax)  # the drawn lines: band with a margin
    np.testing.assert_allclose(lines["synthesised_2_1"].get_ydata(), np.abs(H_win[shown, 1, 0]), rtol=1e-9)
    attrs["modal"]["window_quantity"] = "receptance"  # the wrong quantity leaves the factor out
    store.write(tmp_path / "modal.h5", "modal", modal_data, group_attrs=attrs)
    assert report.synthesis_error(report.load_study(tmp_path)).max() > 1e-3


def test_index_quotes_the_file_verdict_and_provenance(built, study_dir):
    with h5py.File(study_dir / "zerodyn.h5", "r") as h5:
        max_re = float(h5["zerodyn"].attrs["max_real_part"])
        worst = float(h5["zerodyn"].attrs["worst_amplitude"])
    index = built.index
    assert f"max Re λ = {max_re:.4g} rad/s at X = {1e3 * worst:.4g} mm" in index
    assert "fixture sim" in index  # the command attribute of sim.h5
    for name in report.TABLES:
        assert f"href='{name}.csv'" in index


# ---- the loop as built (sim_loop.h5 of the fixture: saturated at ζ < 5 % for f_n ≥ 16 Hz, diverged at
# 16 Hz ζ < 5 %, identified ζ = ζ_a (1 − ζ_a/2), f_n = 1.02 f_a; tests/contract_fixtures.py)


def test_loop_as_built_figure_draws_the_sim_loop_file(study, study_dir):
    spec = report.figure_loop_as_built(study)
    assert spec.name == "fig13_loop_as_built" and "force limit 3 N" in spec.caption
    assert "first-order 21 Hz Butterworth on the differentiated velocities" in spec.caption
    lines = _lines(report.plot(spec))
    path = study_dir / "sim_loop.h5"
    fa, za = _h5(path, "sim/summary/fn_assigned"), _h5(path, "sim/summary/zeta_assigned")
    zi, fi = _h5(path, "sim/summary/zeta_identified"), _h5(path, "sim/summary/fn_identified")
    sel = np.isclose(fa, 13.5)
    np.testing.assert_allclose(lines["zeta_identified_13.5"].get_ydata(), 100 * zi[sel])
    np.testing.assert_allclose(lines["fn_identified_19"].get_ydata(), fi[fa == 19])
    # differs from the ideal loop's sim.h5 (the figure reads the other file)
    ideal = _h5(study_dir / "sim.h5", "sim/summary/fn_identified")
    assert not np.allclose(lines["fn_identified_19"].get_ydata(), ideal[fa == 19])
    saturated = _h5(path, "sim/summary/saturated").astype(bool)
    diverged = _h5(path, "sim/summary/diverged").astype(bool)
    np.testing.assert_allclose(lines["zeta_saturated"].get_xdata(), [2.5, 2.5])  # 16 and 19 Hz at 2.5 %
    np.testing.assert_allclose(lines["zeta_saturated"].get_xdata(), 100 * za[saturated])
    # the diverged case has no identified values: marked on the assigned ones
    np.testing.assert_allclose(lines["zeta_diverged"].get_ydata(), 100 * za[diverged])
    np.testing.assert_allclose(lines["fn_diverged"].get_ydata(), [16.0])
    np.testing.assert_allclose(lines["fn_saturated"].get_ydata(), [16.0, 19 * 1.02])  # diverged: on the assigned


def test_loop_as_built_table_is_the_file(study, study_dir):
    table = report.table_loop_as_built(study)
    path = study_dir / "sim_loop.h5"
    np.testing.assert_allclose(table["zeta_identified"], _h5(path, "sim/summary/zeta_identified"))
    assert table["saturated"].sum() == 2 and table["diverged"].sum() == 1
    ok = ~table["saturated"]
    # ζ_a (1 − ζ_a/2) / ζ_a − 1 = −ζ_a / 2
    np.testing.assert_allclose(table["zeta_error_percent"][ok], -50 * table["zeta_assigned"][ok])


def test_loop_as_built_groups_saturation_and_shortfall(study):
    groups = {g["fn"]: g for g in report.loop_as_built(study)}
    assert sorted(groups) == [13.5, 16.0, 19.0]
    assert groups[13.5]["saturated"].size == 0 and groups[13.5]["diverged"].size == 0
    np.testing.assert_allclose(groups[16.0]["saturated"], [0.025])
    np.testing.assert_allclose(groups[16.0]["diverged"], [0.025])
    np.testing.assert_allclose(groups[19.0]["saturated"], [0.025])
    np.testing.assert_allclose(groups[13.5]["zeta_error_low"], [-1.25, -5.0])  # ζ = 2.5, 10 %
    np.testing.assert_allclose(groups[19.0]["zeta_error_low"], [-5.0])  # 2.5 % saturated: left out
    for g in groups.values():
        np.testing.assert_allclose(g["zeta_error_high"], [-15.0])  # ζ = 30 % > 25 %
        np.testing.assert_allclose(g["fn_error"], 2.0)


def test_index_sets_the_loop_as_built_beside_the_paper(built):
    index = built.index
    section = index[index.index("id='loop_as_built'"):index.index("<h2>Provenance")]
    assert "force limit 3 N" in section
    assert "<td>16 Hz</td><td>2.5 %</td><td>2.5 %</td>" in section
    # each run scored against the paper's observations: consistent / ruled out, never "reproduced"
    assert "O3 16 Hz: lowest workable ζ 3.5 %" in section and "reproduced" not in section
    assert "<b>ruled out by O3, O5, O6</b>" in section   # the fixture's loop as built
    assert "lowest workable 2.5 % (paper 7.5 %)" in section
    assert "fixture sim_loop" in index  # provenance
    assert "src='fig13_loop_as_built.png'" in index


def test_paper_quotes_are_the_papers_words():
    """Every quoted fragment of PAPER_FIG13 is in the paper's section 6 (LaTeX math and % spacing normalised)."""
    import re

    paper = SHARED / "paper" / "000_e720040f573aa304.txt"
    assert paper.is_file(), "the paper text ../shared/paper/ is beside every clone"
    text = paper.read_text().replace("$", "").replace("\\zeta", "ζ").replace("\\%", "%")
    text = re.sub(r"(\d)%", r"\1 %", text)
    for quote in report.PAPER_FIG13.values():
        for fragment in re.findall(r"“([^”]+)”", quote):
            for part in fragment.split("…"):
                assert part.strip().lower() in text.lower(), part


def test_no_sim_loop_no_loop_as_built(tmp_path, rig, exact_modal):
    cf.write_study(tmp_path / "s", rig, exact_modal, kinds=("modal", "sim"))
    result = report.build_report(report.load_study(tmp_path / "s"))
    assert "fig13_loop_as_built" not in result.figures and "fig13_assigned_vs_achieved" in result.figures
    assert "fig13_loop_as_built: not drawn, sim_loop.h5 missing" in result.notes
    assert "loop as built" not in [v.topic for v in result.verdicts]
    assert "id='loop_as_built'" not in result.index


# ---- the time-domain check of the describing function (/sweep/stepped_sine)


def test_stepped_sine_figure_draws_the_file_arrays(study, study_dir):
    fig = report.plot(report.figure_stepped_sine(study))
    lines = _lines(fig)
    path = study_dir / "sweep.h5"
    freq, H, H_df = (_h5(path, f"sweep/stepped_sine/{k}") for k in ("freq", "H", "H_df"))
    amplitude = _h5(path, "sweep/stepped_sine/amplitude")
    for s in range(amplitude.size):  # driven entry H33 (force at the gap DOF 3): column index 2
        np.testing.assert_allclose(lines[f"stepped_X{s}"].get_xdata(), [freq[s]])
        np.testing.assert_allclose(lines[f"stepped_X{s}"].get_ydata(), [abs(H[s, 2])], rtol=1e-12)
        np.testing.assert_allclose(lines[f"df_point_X{s}"].get_ydata(), [abs(H_df[s, 2])], rtol=1e-12)
    # the fixture's "measured" deviations, recovered entry by entry (H23 carries half of it)
    for k, factor in ((1, 1.0), (2, 0.5), (3, 1.0)):
        np.testing.assert_allclose(lines[f"rel_diff_{k}3"].get_ydata(), 100 * factor * cf.STEPPED_SINE_DEVIATION,
                                   rtol=1e-9)
        np.testing.assert_allclose(lines[f"rel_diff_{k}3"].get_xdata(), amplitude / 35e-6)  # X / g
    ax = lines["df_X0"].axes
    assert ax.get_yscale() == "log" and "Hz" in ax.get_xlabel() and "m/N" in ax.get_ylabel()
    assert "%" in lines["rel_diff_33"].axes.get_ylabel() and "X / g" in lines["rel_diff_33"].axes.get_xlabel()


def test_stepped_sine_curves_are_the_sweeps_receptance(study, study_dir):
    """The DF curve at a checked amplitude on the sweep's grid is the file's /sweep/H there, line for line;
    off the grid (8 g) it passes through the file's H_df at the checked frequency (its peak)."""
    fig = report.plot(report.figure_stepped_sine(study))
    lines = _lines(fig)
    path = study_dir / "sweep.h5"
    sweep_freq, sweep_H, grid = (_h5(path, f"sweep/{k}") for k in ("freq", "H", "amplitude"))
    for s in (0, 1):  # cf.STEPPED_SINE_AMPLITUDES[:2] are AMPLITUDES[6], AMPLITUDES[9]
        a = int(np.flatnonzero(grid == cf.STEPPED_SINE_AMPLITUDES[s])[0])
        x = lines[f"df_X{s}"].get_xdata()
        sel = np.isin(sweep_freq, x)
        assert sel.sum() == x.size > 20
        np.testing.assert_allclose(lines[f"df_X{s}"].get_ydata(), np.abs(sweep_H[a, sel, 2, 2]), rtol=1e-9)
    freq = _h5(path, "sweep/stepped_sine/freq")
    H_df = _h5(path, "sweep/stepped_sine/H_df")
    x, y = lines["df_X2"].get_xdata(), lines["df_X2"].get_ydata()
    assert x.min() < freq.min() - 1 and x.max() > freq.max() + 1  # the band around the resonances
    near = np.argmin(np.abs(x - freq[2]))
    np.testing.assert_allclose(y[near], abs(H_df[2, 2]), rtol=2e-3)  # 0.05 Hz lines, at the flat peak
    assert np.argmax(y) == near


@pytest.mark.slow
def test_stepped_sine_table_and_index_line(written, study_dir):
    table = __import__("pandas").read_csv(written.folder / "stepped_sine_check.csv")
    path = study_dir / "sweep.h5"
    five = 5e-5  # the CSVs hold 5 significant digits
    assert all(len(v.replace("-", "").replace(".", "").split("e")[0].lstrip("0")) <= 5
               for v in (written.folder / "stepped_sine_check.csv").read_text().split("\n")[1].split(",")
               if v.replace("-", "").replace(".", "").replace("e", "").isdigit())
    np.testing.assert_allclose(table["amplitude_m"], _h5(path, "sweep/stepped_sine/amplitude"), rtol=five)
    np.testing.assert_allclose(table["freq_Hz"], _h5(path, "sweep/stepped_sine/freq"), rtol=five)
    np.testing.assert_allclose(table["H33_magnitude_diff_percent"], 100 * cf.STEPPED_SINE_DEVIATION, rtol=five)
    np.testing.assert_allclose(table["max_magnitude_diff_percent"],
                               100 * _h5(path, "sweep/stepped_sine/magnitude_error"), rtol=five)
    np.testing.assert_allclose(table["H33_phase_diff_deg"], np.degrees(0.01 * cf.STEPPED_SINE_DEVIATION), rtol=five)
    index = (written.folder / "index.html").read_text()
    section = index[index.index("<h2 id='stepped_sine'>"):]
    section = section[: section.index("</p>")]
    assert "class='ok'" in section and "within the 5 % bar" in section
    assert "1.28 %" in section and "1.00 %" in section and "0.41 %" in section  # the file's per-amplitude errors
    assert "X = 8 g" in section


def test_stepped_sine_beyond_the_bar_is_flagged(tmp_path, rig, exact_modal):
    cf.write_study(tmp_path, rig, exact_modal, kinds=("modal", "sweep"))
    with h5py.File(tmp_path / "sweep.h5", "a") as h5:
        h5["sweep/stepped_sine/magnitude_error"][1] = 0.07
    ok, text = report.stepped_sine_text(report.load_study(tmp_path))
    assert ok is False and "NOT within the 5 % bar" in text and "7.00 %" in text


def test_no_stepped_sine_group_no_figure_and_a_note(tmp_path, rig, exact_modal):
    cf.write_study(tmp_path / "s", rig, exact_modal, kinds=("modal", "sweep"), stepped_sine=False)
    result = report.build_report(report.load_study(tmp_path / "s"))
    assert "fig07_frf_matrix_over_amplitude" in result.figures and "stepped_sine_check" not in result.figures
    assert "stepped_sine_check" not in result.tables
    assert any(n.startswith("stepped_sine_check: not drawn (sweep.h5 has no /sweep/stepped_sine") for n in result.notes)
    index = result.index
    assert "No stepped-sine check: sweep.h5 has no /sweep/stepped_sine group" in index


def test_report_selects_no_backend(tmp_path):
    """Importing and drawing leave the user's backend alone (Jupyter inline); only the CLI picks Agg."""
    code = ("import sys, matplotlib; import recepfl.report as r; assert 'matplotlib.pyplot' not in sys.modules; "
            "from recepfl.report import FigureSpec, Panel, Series; import numpy as np; "
            "fig = r.plot(FigureSpec('x', 'Figure 1', 't', 'c', [Panel('p', 'x', 'y', [Series('k', np.arange(3), "
            "np.arange(3))])])); assert fig.axes[0].get_lines()[0].get_gid() == 'k'; "
            "assert 'matplotlib.pyplot' not in sys.modules; print(matplotlib.get_backend())")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                          env={**__import__("os").environ, "MPLBACKEND": "svg"})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "svg"


def test_a_folder_of_stage_files_from_different_runs_is_warned_of(tmp_path, rig, exact_modal):
    """report on a folder whose modal.h5 was fitted from an frf.h5 that has since been replaced (a
    re-import without a refit) drew both as one study with exit 0. Every stage file records its
    inputs' SHA-256: a recorded input that is a stage file of the folder must be that file."""
    import hashlib
    import warnings

    from recepfl import store
    from recepfl.errors import RecepflWarning

    cf.write_study(tmp_path, rig, exact_modal, kinds=("frf",))
    data, attrs = cf.modal_datasets(rig, exact_modal)
    store.write(tmp_path / "modal.h5", "modal", data, group_attrs=attrs, inputs=[tmp_path / "frf.h5"])
    recorded = store.read(tmp_path / "modal.h5", "modal").inputs[0]["sha256"]
    assert recorded == hashlib.sha256((tmp_path / "frf.h5").read_bytes()).hexdigest()   # the reference
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        report.load_study(tmp_path)                                  # one run: no word
    store.write(tmp_path / "frf.h5", "frf", cf.frf_datasets(rig, seed=5), command="a second import")
    with pytest.warns(RecepflWarning, match=r"different runs \(modal\.h5 was made from another frf\.h5\)"):
        report.load_study(tmp_path)


def test_frozen_minor_ticks_are_matplotlibs_marks_in_the_same_pixels():
    """freeze_minor_ticks replaces the minor Tick artists of a log axis spanning > 1 decade by one
    Line2D at matplotlib's own minor locations; the printed image is the one matplotlib draws."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from recepfl.report.plot import freeze_minor_ticks

    def draw(freeze):
        fig = Figure(figsize=(4, 3), dpi=80, layout="constrained")
        ax = fig.subplots()
        ax.loglog([1.0, 400.0], [3e-4, 2.0])
        ax.set_title("t")
        right = ax.twinx()
        right.set_yscale("log")
        right.plot([1.0, 400.0], [1e-6, 1e-1])
        expected = {a: np.asarray(a.yaxis.get_minorticklocs()) for a in (ax, right)}
        if freeze:
            freeze_minor_ticks(fig)
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        return fig, ax, right, expected, np.asarray(canvas.buffer_rgba()).astype(int)

    _, _, _, _, reference = draw(False)
    fig, ax, right, expected, frozen = draw(True)
    marks = [a for a in ax.get_children() if a.get_gid() is None and type(a).__name__ == "Line2D" and not a.get_in_layout()]
    assert len(marks) == 2   # x and y of the left axes
    low, high = sorted(ax.get_ylim())
    inside = expected[ax][(expected[ax] >= low) & (expected[ax] <= high)]
    assert np.array_equal(marks[1].get_ydata(), inside) and len(inside) > 20
    assert len(ax.yaxis.get_minorticklocs()) == 0 and len(right.yaxis.get_minorticklocs()) == 0
    assert np.abs(frozen - reference).max() <= 1


# ---- forked figure workers (recepfl.forking): a stuck worker is one error, threads mean no fork
def test_a_stuck_figure_worker_is_one_error_and_no_report(study_dir, tmp_path, monkeypatch):
    import threading

    from recepfl.forking import WorkerError
    from recepfl.report import write

    monkeypatch.setenv("RECEPFL_WORKER_STALL", "0.5")
    real, never = write._draw_one, threading.Event()

    def draw(spec, folder, pdf):   # inherited by the forked workers
        if spec.name == costliest:
            never.wait()   # blocked for good, as on a lock held at the fork
        return real(spec, folder, pdf)

    costliest = max(report.build_report(report.load_study(study_dir)).specs, key=write.drawing_cost).name
    monkeypatch.setattr(write, "_draw_one", draw)
    with pytest.raises(WorkerError, match=r"^report: a worker process \(pid \d+\) has used no CPU .* rerun with "
                                          r"--workers 1"):
        report.write_report(study_dir, tmp_path / "report", workers=2)
    assert not (tmp_path / "report").exists()


def test_a_running_thread_means_the_figures_are_drawn_here_with_a_warning(study_dir, written, tmp_path):
    from conftest import thread_running
    from recepfl.errors import RecepflWarning

    with thread_running("user-thread"), \
            pytest.warns(RecepflWarning, match=r"report: 1 other thread\(s\) running in this process \(user-thread;"
                                               r".*the figures are drawn in this process"):
        result = report.write_report(study_dir, tmp_path / "report", workers=2)
    assert result.figures == written.figures
    assert sorted(p.name for p in (tmp_path / "report").glob("*.png")) == sorted(f"{f}.png" for f in written.figures)
