"""recepfl.study: pipelines/study.toml as the stage options of the Makefile; and make's incrementality."""

import importlib
import shlex
import subprocess
import sys

import pytest

from conftest import PIPELINES, ROOT
from recepfl.cli import COMMANDS
from recepfl.errors import ConfigError, InputFileError
from recepfl.study import load_study, main, stage_arguments, stage_command

STUDY = PIPELINES / "study.toml"


def test_rules_scalars_flags_lists_and_two_value_options():
    study = {"fit": {"band": [3.0, 25.0], "max_order": 12, "refine": False, "residuals": True,
                     "near": [7.6, 11.2], "method": "both"}}
    assert stage_arguments(study, "fit") == ["--band", "3.0", "25.0", "--max-order", "12", "--residuals",
                                             "--near", "7.6,11.2", "--method", "both"]


def test_positional_args_first_and_globs_expanded(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for name in ("b.uff", "a.uff", "c.txt"):
        (tmp_path / name).write_text("")
    study = {"import": {"reciprocity": True, "args": ["*.uff", "literal"]}}
    assert stage_arguments(study, "import") == ["a.uff", "b.uff", "literal", "--reciprocity"]


def test_glob_matching_nothing_is_an_error_naming_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(InputFileError, match=r"\[import\] args: data/\*\.uff matches no file"):
        stage_arguments({"import": {"args": ["data/*.uff"]}}, "import")


def test_unknown_stage_and_nested_values_are_config_errors():
    with pytest.raises(ConfigError, match=r"no \[sweep\] table \(have: fit\)"):
        stage_arguments({"fit": {}}, "sweep")
    with pytest.raises(ConfigError, match=r"\[fit\] band"):
        stage_arguments({"fit": {"band": [[1, 2]]}}, "fit")


def test_command_key_names_the_stage_and_is_no_option(tmp_path, capsys):
    study = {"simulate_loop": {"command": "simulate", "force_limit": 3.0, "no_open_loop": True},
             "fit": {"band": [3.0, 25.0]}}
    assert stage_command(study, "simulate_loop") == "simulate"
    assert stage_command(study, "fit") == "fit"  # default: the table's own name
    assert stage_arguments(study, "simulate_loop") == ["--force-limit", "3.0", "--no-open-loop"]
    with pytest.raises(ConfigError, match=r"\[x\] command = 'simulat' is not a stage"):
        stage_arguments({"x": {"command": "simulat"}}, "x")
    with pytest.raises(ConfigError, match=r"\[extra\] command = 'extra' is not a stage"):
        stage_command({"extra": {}}, "extra")
    path = tmp_path / "s.toml"
    path.write_text('[simulate_loop]\ncommand = "simulate"\nworkers = 2\n')
    assert main([str(path), "simulate_loop", "--command"]) == 0
    assert capsys.readouterr().out == "simulate\n"
    assert main([str(path), "simulate_loop"]) == 0
    assert capsys.readouterr().out == "--workers 2\n"
    assert main([str(path), "simulate_loop", "--bogus"]) == 2


def test_main_prints_shell_quoted_options(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text('[sweep]\nconfig = "my rig.toml"\namplitudes = "1e-5:1e-3:10"\n')
    assert main([str(path), "sweep"]) == 0
    assert shlex.split(capsys.readouterr().out) == ["--config", "my rig.toml", "--amplitudes", "1e-5:1e-3:10"]


def test_main_errors_are_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "recepfl.study", str(tmp_path / "none.toml"), "fit"],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [f"error: {tmp_path / 'none.toml'}: no such study file"]
    (tmp_path / "bad.toml").write_text("[fit\n")
    assert main([str(tmp_path / "bad.toml"), "fit"]) == 1
    assert main([str(tmp_path / "bad.toml")]) == 2


def test_reference_study_holds_the_paper_settings():
    study = load_study(STUDY)
    assert study["zerodyn"]["actuated_dofs"] == [1]
    assert study["simulate"]["rate"] == 10000.0  # dSPACE at 10 kHz (paper, section 2)
    assert (ROOT / study["sweep"]["config"]).is_file()
    # the time-domain check of the describing function runs on the rig the Makefile tracks (RIG)
    assert study["sweep"]["stepped_sine"] == study["sweep"]["config"] == "pipelines/gap_rig.toml"
    low, high = study["fit"]["band"]
    assert low < 7.59 and high > 17.73  # the band holds the three open-loop modes (DESIGN.md)


def test_reference_study_runs_the_loop_as_built_beside_the_ideal_loop():
    study = load_study(STUDY)
    loop, ideal = study["simulate_loop"], study["simulate"]
    assert loop["command"] == "simulate"
    # the experiment's loop (paper section 2): 21 Hz Butterworth and a saturator; same matrix and rate
    assert loop["filter"] == "butter" and loop["filter_cutoff"] == 21.0 and loop["force_limit"] > 0
    assert loop["matrix"] == ideal["matrix"] and loop["rate"] == ideal["rate"] and loop["args"] == ideal["args"]
    assert loop["no_open_loop"] is True  # the controller-off run is in sim.h5 already
    assert "filter" not in ideal and "force_limit" not in ideal


@pytest.mark.parametrize("table", ["fit", "sweep", "zerodyn", "simulate", "simulate_loop"])
def test_reference_study_options_are_accepted_by_the_stage(table):
    """Each table of study.toml parses as options of its click command (stages not merged yet: skipped)."""
    study = load_study(STUDY)
    stage = stage_command(study, table, where=str(STUDY))
    module = importlib.import_module(COMMANDS[stage][0])  # every stage of the study has its command: no skip
    args = stage_arguments(study, table, where=str(STUDY))
    chain = {"fit": ["in.h5"], "sweep": ["in.h5"], "zerodyn": ["in.h5"], "simulate": ["--controller", "m.h5"]}
    ctx = module.command.make_context(stage, args + chain[stage] + ["-o", "out.h5"])
    if table == "simulate_loop":
        assert ctx.params["force_limit"] == study[table]["force_limit"] and ctx.params["open_loop"] is False
        assert ctx.params["filter_kind"] == "butter" and ctx.params["filter_place"] == "velocity"


@pytest.mark.slow
def test_second_make_report_runs_nothing(tmp_path):
    """After one `make report`, make considers index.html up to date and runs no stage.

    Into temporary build and report folders, so the test leaves the work tree as it was.
    """
    where = [f"BUILD={tmp_path / 'build'}", f"REPORT={tmp_path / 'report'}"]
    subprocess.run(["make", "report", *where], cwd=ROOT, check=True, capture_output=True, text=True)
    assert (tmp_path / "report" / "index.html").is_file()  # every stage exists: a missing report is a failure
    assert subprocess.run(["make", "-q", *where, str(tmp_path / "report" / "index.html")], cwd=ROOT).returncode == 0
    dry = subprocess.run(["make", "-n", "report", *where], cwd=ROOT, check=True, capture_output=True,
                         text=True).stdout
    assert "recepfl" not in dry.replace("make report", "")


def _dry_run(tmp_path, *overrides):
    """`make -n report` into empty build and report folders: the commands make would run, in order."""
    args = ["make", "-n", "report", f"BUILD={tmp_path / 'build'}", f"REPORT={tmp_path / 'report'}", *overrides]
    return subprocess.run(args, cwd=ROOT, check=True, capture_output=True, text=True).stdout


def _stages_run(dry: str) -> list[str]:
    found = []
    for line in dry.splitlines():
        for stage in ("import", "fit", "sweep", "zerodyn", "simulate", "report"):
            if f"recepfl {stage} " in line and stage not in found:
                found.append(stage)
    return found


def test_make_runs_the_chain_in_order_from_nothing(tmp_path):
    dry = _dry_run(tmp_path)
    assert _stages_run(dry) == ["import", "fit", "sweep", "zerodyn", "simulate", "report"]
    assert f"--zerodyn {tmp_path / 'build' / 'zerodyn.h5'}" in dry  # simulate gets the verdict file
    # the loop as built: a second simulate run with the [simulate_loop] options, after the ideal one
    ideal = dry.index(f"-o {tmp_path / 'build' / 'sim.h5'}")
    loop = dry.index(f"-o {tmp_path / 'build' / 'sim_loop.h5'}")
    assert ideal < loop < dry.index("recepfl report ")
    assert "study.toml simulate_loop --command)\" = simulate" in dry and "study.toml simulate_loop)" in dry


def test_make_skips_a_stage_the_study_leaves_out(tmp_path):
    text = STUDY.read_text()
    study = tmp_path / "study.toml"
    study.write_text(text[: text.index("[simulate]")])
    dry = _dry_run(tmp_path, f"STUDY={study}")
    assert "simulate" not in _stages_run(dry) and "report" in _stages_run(dry)
    assert f"make report: skipped (no command, no table in {study}, or no input yet): simulate" in dry


def test_make_skips_the_loop_as_built_alone(tmp_path):
    text = STUDY.read_text()
    study = tmp_path / "study.toml"
    study.write_text(text[: text.index("[simulate_loop]")])
    dry = _dry_run(tmp_path, f"STUDY={study}")
    assert "sim_loop.h5" not in dry and f"-o {tmp_path / 'build' / 'sim.h5'}" in dry
    assert f"make report: skipped (no command, no table in {study}, or no input yet): simulate_loop" in dry


def test_make_refuses_a_loop_table_that_runs_another_stage(tmp_path):
    """A [simulate_loop] whose command is not simulate stops make before any recepfl simulate of it."""
    text = STUDY.read_text().replace('command = "simulate"', 'command = "fit"')
    study = tmp_path / "study.toml"
    study.write_text(text)
    (tmp_path / "build").mkdir()
    for name in ("frf.h5", "modal.h5", "sweep.h5", "zerodyn.h5", "sim.h5"):
        (tmp_path / "build" / name).write_text("")  # newer than every dependency: only sim_loop.h5 is made
    proc = subprocess.run(["make", f"BUILD={tmp_path / 'build'}", f"REPORT={tmp_path / 'report'}",
                           f"STUDY={study}", f"{tmp_path / 'build' / 'sim_loop.h5'}"], cwd=ROOT,
                          capture_output=True, text=True)
    assert proc.returncode != 0
    assert f"make report: [simulate_loop] of {study} does not run simulate" in proc.stderr
    assert not (tmp_path / "build" / "sim_loop.h5").exists()
