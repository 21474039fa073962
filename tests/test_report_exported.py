"""The exported controller in the report (recepfl.report.exported): table, poles, verdict, index."""

import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from recepfl import store
from recepfl.cli import main
from recepfl.errors import DataError
from recepfl.modal import fit_dynamic_stiffness, modal_from_mck
from recepfl.report import build_report, load_study

from conftest import PIPELINES
from contract_fixtures import modal_datasets

FREQ = np.linspace(0.5, 40.0, 400)
LOOP = ["--filter", "butter", "--filter-order", "1", "--filter-cutoff", "21", "--filter-place", "velocity",
        "--force-limit", "3"]


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory, rig):
    """A study folder with modal.h5, a one-case sim_loop.h5 (2 s records) and ctl/ exported from
    the same modal.h5 with --verify-sim against it, all through the commands."""
    folder = tmp_path_factory.mktemp("study")
    rig_path = folder / "rig.toml"
    rig_path.write_text((PIPELINES / "gap_rig.toml").read_text().replace("record = 10.0", "record = 2.0"))
    data, attrs = modal_datasets(rig, modal_from_mck(rig.M, rig.C, rig.K))  # a fit-shaped modal.h5 …
    for name, value in zip("mck", fit_dynamic_stiffness(FREQ, rig.receptance(FREQ))):
        data[f"modal/dynamic_stiffness/{name}"] = value  # … with every row of the dynamic stiffness
    store.write(folder / "modal.h5", "modal", data, group_attrs=attrs)
    runner = CliRunner()
    sim = runner.invoke(main, ["simulate", str(rig_path), "--controller", str(folder / "modal.h5"), "--fn", "16",
                               "--zeta", "0.1", "--no-open-loop", "--workers", "1", "-o", str(folder / "sim_loop.h5"),
                               *LOOP])
    assert sim.exit_code == 0, sim.output
    exp = runner.invoke(main, ["export", str(folder / "modal.h5"), "--fn", "16", "--zeta", "0.1", "--config",
                               str(rig_path), *LOOP, "--verify-sim", str(folder / "sim_loop.h5"),
                               "-o", str(folder / "ctl")])
    assert exp.exit_code == 0, exp.output
    return folder


def test_the_report_reads_and_hashes_the_verified_sim_file_once(study_dir, monkeypatch):
    """The sim.h5 prediction beside the exported poles comes from the sim_loop.h5 the study read, with
    one SHA-256 of it: the 120 MB file of make report was hashed twice and read twice more (≈ 1 s)."""
    from recepfl.report import study as study_module

    reads, hashes = [], []
    real_read, real_hash = store.read, store.sha256_of
    monkeypatch.setattr(store, "read", lambda path, *a, **k: reads.append(path.name) or real_read(path, *a, **k))
    monkeypatch.setattr(store, "sha256_of", lambda path: hashes.append(path.name) or real_hash(path))
    assert study_module.store is store
    built = build_report(load_study(study_dir))
    assert "sim_predicted_fn_Hz" in built.tables["exported_controller_poles"]
    assert reads.count("sim_loop.h5") == 1 and hashes.count("sim_loop.h5") == 1, (reads, hashes)


def test_report_lists_the_exported_controller_and_its_poles(study_dir):
    built = build_report(load_study(study_dir))
    doc = json.loads((study_dir / "ctl" / "controller.json").read_text())
    poles = built.tables["exported_controller_poles"]
    np.testing.assert_array_equal(poles["re_rad_s"], [p["re"] for p in doc["prediction"]["poles"]])
    assigned = poles[poles["assigned"]]
    assert len(assigned) == 1 and assigned["fn_Hz"].iloc[0] == doc["prediction"]["assigned"][0]["fn_hz"]
    # beside simulate's prediction of the same case (around the rig's M, C, K = the exact model here)
    np.testing.assert_allclose(poles["sim_predicted_fn_Hz"], poles["fn_Hz"], rtol=1e-7)
    table = built.tables["exported_controller"].set_index("quantity")["value"]
    assert table["force limit"] == "3.0" and "bit for bit" in table["JSON-driven simulation"]
    assert table["Kx (DOF 1 row)"].split()[0] == f"{doc['gains']['displacement'][0][0]:.6g}"
    verdict = [v for v in built.verdicts if v.topic == "exported controller"]
    # the paper design's loop as built stays stable only for a command < 1 % stronger (gain margin 1.008,
    # checked independently in test_realtime): the report says so and does not mark it ok
    assert len(verdict) == 1 and "exported from this study's modal.h5" in verdict[0].text
    assert verdict[0].ok is False and "THIN MARGIN" in verdict[0].text and "gain margin 1.0" in verdict[0].text
    assert "id='exported_controller'" in built.index and "16.8" in built.index


def test_a_controller_of_another_modal_file_is_flagged(study_dir, tmp_path):
    other = tmp_path / "study"
    shutil.copytree(study_dir, other)
    stored = store.read(other / "modal.h5", "modal")
    attrs = {g: stored.group_attrs(g) for g in ("modal", "modal/dynamic_stiffness")}
    store.write(other / "modal.h5", "modal", dict(stored.datasets), group_attrs=attrs, command="another fit")
    verdict = [v for v in build_report(load_study(other)).verdicts if v.topic == "exported controller"][0]
    assert verdict.ok is False and "NOT exported from this study's modal.h5" in verdict.text


def test_an_edited_controller_stops_the_report(study_dir, tmp_path):
    other = tmp_path / "study"
    shutil.copytree(study_dir, other)
    path = other / "ctl" / "controller.json"
    doc = json.loads(path.read_text())
    doc["gains"]["velocity"][0][0] *= 1.01
    path.write_text(json.dumps(doc))
    with pytest.raises(DataError, match="realisation"):
        load_study(other)


def test_without_an_export_the_report_has_no_export_part(study_dir, tmp_path):
    other = tmp_path / "study"
    shutil.copytree(study_dir, other, ignore=shutil.ignore_patterns("ctl"))
    built = build_report(load_study(other))
    assert "exported_controller" not in built.tables and "exported_controller_poles" not in built.tables
    assert not any("controller.json" in n for n in built.notes), built.notes  # the export is optional: no note
    assert "exported controller" not in [v.topic for v in built.verdicts]
    assert "id='exported_controller'" not in built.index


def test_study_export_table_parses_as_export_options():
    from recepfl.cli.export import command
    from recepfl.study import load_study as load_settings, stage_arguments

    study = load_settings(PIPELINES / "study.toml")
    ctx = command.make_context("export", stage_arguments(study, "export") + ["m.h5", "-o", "ctl"])
    loop, ref = ctx.params, study["simulate_loop"]
    # the exported case runs the loop of [simulate_loop], so --verify-sim can check it
    for key in ("rate", "filter_order", "filter_cutoff", "filter_place", "force_limit", "actuator"):
        assert loop[key] == ref[key], key
    assert loop["filter_kind"] == ref["filter"]
