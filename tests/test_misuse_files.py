"""The first rule at the file boundaries: a stage file of another kind, of a newer contract, still
being written or left by a killed run, and an output that would replace a file that is not an
earlier output of the same stage — one `error:` line that says what to do, nothing lost
(docs/errors.md)."""

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from recepfl import store
from recepfl.cli import main
from recepfl.errors import ContractError, InputFileError

FREQ = np.linspace(1.0, 30.0, 59)


def _frf(path):
    H = (1.0 / (2500.0 - 1.4 * (2 * np.pi * FREQ) ** 2 + 0.7j * 2 * np.pi * FREQ))[:, None, None]
    return store.write(path, "frf", {"frf/freq": FREQ, "frf/H": H, "frf/out_dofs": [1], "frf/in_dofs": [1]})


def _run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_a_file_of_a_newer_contract_says_upgrade(tmp_path):
    # "not a recepfl file (schema 'recepfl/2', …)": it is one, written by a newer recepfl
    path = _frf(tmp_path / "frf.h5")
    with h5py.File(path, "a") as h5:
        h5.attrs["schema"] = "recepfl/2"
    with pytest.raises(ContractError, match=r"written by a newer recepfl \(contract 'recepfl/2'.*upgrade recepfl"):
        store.read(path, "frf")
    with h5py.File(path, "a") as h5:
        h5.attrs["schema"] = "other/9"
    with pytest.raises(ContractError, match="not a recepfl file"):
        store.read(path, "frf")


def test_a_file_of_another_kind_names_the_stage_that_makes_the_expected_one(tmp_path):
    path = _frf(tmp_path / "frf.h5")
    with pytest.raises(ContractError, match=r"is a frf file, expected a modal file \(the output of recepfl fit\)"):
        store.read(path, "modal")


def test_a_temporary_file_is_not_read_as_a_stage_file(tmp_path):
    # the temporary of a run still writing (or of a killed run) was read as the finished stage file:
    # `recepfl fit .frf.h5.<pid>.<x>.tmp` fitted it, exit 0
    done = _frf(tmp_path / "frf.h5")
    with store.writing(tmp_path / "frf2.h5", "frf") as out:     # this process: a run still writing
        (tmp,) = tmp_path.glob(".frf2.h5.*.tmp")
        for name in ("frf/freq", "frf/H", "frf/out_dofs", "frf/in_dofs"):
            out.add(name, store.read(done, "frf")[name])
        with pytest.raises(InputFileError, match=r"still writing it .*read .*frf2\.h5 once that run has finished"):
            store.read(tmp, "frf")
    killed = tmp_path / ".frf.h5.999999999.abc123.tmp"        # no such process
    killed.write_bytes(done.read_bytes())
    result = _run("fit", killed, "-o", tmp_path / "modal.h5")
    assert result.exit_code == 1 and "a recepfl run that was killed" in result.output
    assert "rerun the stage that writes" in result.output and not (tmp_path / "modal.h5").exists()


# ---- outputs: nothing replaced that is not an earlier output of the same stage

def test_an_output_over_a_user_s_file_or_another_stage_s_file_is_refused(tmp_path):
    # `fit frf.h5 -o data.csv` replaced the user's CSV with an HDF5 file, `-o sim.h5` an hour of
    # simulation, exit 0
    import recepfl
    from recepfl.outputs import OutputError

    frf = _frf(tmp_path / "frf.h5")
    notes = tmp_path / "data.csv"
    notes.write_text("freq_hz,re,im\n1,2,3\n")
    for target, said in ((notes, "is not a recepfl file"), (frf, "names the input")):
        before = target.read_bytes()
        result = _run("fit", frf, "-o", target, "--band", 3, 25)
        assert result.exit_code == 1 and said in result.output and result.output.count("error:") == 1
        assert target.read_bytes() == before
    other = _frf(tmp_path / "sim.h5")        # a stage file of another kind than fit writes
    before = other.read_bytes()
    result = _run("fit", frf, "-o", other, "--band", 3, 25)
    assert result.exit_code == 1 and "is a recepfl frf file, not the modal file this stage writes" in result.output
    assert other.read_bytes() == before
    foreign = tmp_path / "foreign.h5"         # an HDF5 file recepfl did not write
    with h5py.File(foreign, "w") as h5:
        h5["x"] = [1.0]
    with pytest.raises(OutputError, match="an HDF5 file that recepfl did not write"):
        store.write(foreign, "frf", store.read(frf, "frf").datasets)
    # the library's to_h5 likewise: a notebook's modal.to_h5("frf.h5") kept the frf.h5
    with pytest.raises(OutputError, match="is a recepfl frf file, not the sweep file"):
        store.write(tmp_path / "sim.h5", "sweep", {}, validate=False)
    # an earlier output of the same stage, or an empty file, is replaced
    (tmp_path / "empty.h5").touch()
    for target in (tmp_path / "empty.h5", frf):
        store.write(target, "frf", recepfl.read_frf(tmp_path / "sim.h5").file.datasets)
        assert store.read(target, "frf").kind == "frf"


def test_identify_refuses_a_toml_snippet_path_it_did_not_write_before_any_work(tmp_path):
    # `identify … --toml pipelines/gap_rig.toml` replaced the rig file with the snippet (after the
    # identification); the default nl.toml beside -o replaced a user's file of that name
    rig = tmp_path / "rig.toml"
    rig.write_text("[rig]\nmasses = [1.0]\n")
    before = rig.read_bytes()
    missing = [tmp_path / "modal.h5", tmp_path / "stepped.csv"]      # refused before they are read
    for extra in (["--toml", rig], ["--toml", rig, "--reference", rig]):
        result = _run("identify", *missing, "--nl-dof", 3, "-o", tmp_path / "nl.h5", *extra)
        assert result.exit_code == 1 and "rig.toml: --toml" in result.output and rig.read_bytes() == before
    (tmp_path / "nl.toml").write_text("mine\n")
    result = _run("identify", *missing, "--nl-dof", 3, "-o", tmp_path / "nl.h5")
    assert result.exit_code == 1 and "nl.toml: --toml exists and was not written by recepfl" in result.output
    assert (tmp_path / "nl.toml").read_text() == "mine\n"


# ---- files of different runs in one study folder

def test_a_report_folder_of_files_written_by_the_library_from_another_model_is_warned_of(tmp_path, rig, exact_modal):
    # a notebook's sweep.h5 / zerodyn.h5 (to_h5 records no inputs) beside a refitted modal.h5 were drawn
    # as one study without a word; a stale zerodyn.h5 whose sweep.h5 was redone named only sweep.h5
    import warnings

    import recepfl
    from recepfl import report
    from recepfl.api import ModalFit
    from recepfl.api.base import in_memory
    from recepfl.errors import RecepflWarning
    from recepfl.modal import ModalModel, fit_dynamic_stiffness, to_datasets

    freq = np.linspace(2.0, 30.0, 300)

    def fitted(model):
        return ModalFit(in_memory("modal", to_datasets(model, freq, fit_dynamic_stiffness(freq, model.receptance(freq)))))

    first = fitted(exact_modal)
    sweep = recepfl.sweep(first, recepfl.GapFriction(dof=3, gap=35e-6, k2=1722.6, eps=0.3954), amplitudes=[1e-5, 1e-4])
    zd = recepfl.zero_dynamics(sweep, actuated=[1], method="exact")
    for result, name in ((first, "modal"), (sweep, "sweep"), (zd, "zerodyn")):
        result.to_h5(tmp_path / f"{name}.h5")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        report.load_study(tmp_path)                                  # one model: no word
    refit = ModalModel(exact_modal.poles * (1 + 1e-3), exact_modal.residues, exact_modal.dofs)
    fitted(refit).to_h5(tmp_path / "modal.h5")
    with pytest.warns(RecepflWarning, match=r"different runs \(sweep\.h5 was made from another modal\.h5; "
                                            r"zerodyn\.h5 was made from another modal\.h5\)"):
        report.load_study(tmp_path)


def test_a_sim_h5_whose_controller_came_from_another_model_is_warned_of(tmp_path, exact_modal):
    # sim.h5 recorded nothing of the controller's model: a notebook's simulate of a controller from
    # one fit, saved beside a refitted modal.h5, was reported as that modal.h5's closed loop
    import warnings

    import recepfl
    from conftest import PIPELINES
    from recepfl import report, store
    from recepfl.api import ModalFit
    from recepfl.api.base import in_memory
    from recepfl.errors import RecepflWarning
    from recepfl.modal import ModalModel, fit_dynamic_stiffness, to_datasets

    freq = np.linspace(2.0, 30.0, 300)

    def fitted(model):
        return ModalFit(in_memory("modal", to_datasets(model, freq, fit_dynamic_stiffness(freq, model.receptance(freq)))))

    first = fitted(exact_modal)
    first.to_h5(tmp_path / "modal.h5")
    recepfl.simulate(PIPELINES / "gap_rig.toml", recepfl.design(first, fn=16, zeta=0.1), open_loop=False).to_h5(
        tmp_path / "sim.h5")
    recorded = store.read(tmp_path / "sim.h5", "sim").group_attrs("sim")["model_fingerprint"]
    assert recorded == store.model_fingerprint(store.read(tmp_path / "modal.h5", "modal"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        report.load_study(tmp_path)                                  # one model: no word
    fitted(ModalModel(exact_modal.poles * (1 + 1e-3), exact_modal.residues, exact_modal.dofs)).to_h5(tmp_path / "modal.h5")
    with pytest.warns(RecepflWarning, match=r"different runs \(sim\.h5 was made with a controller from another modal\.h5\)"):
        report.load_study(tmp_path)


def test_export_warns_when_the_rig_s_nonlinearity_is_at_no_dof_of_the_model(tmp_path, rig, exact_modal):
    # `export modal.h5 --actuated-dofs 101 --config gap_rig.toml` with a model labelled 101/205/309: the
    # rig's [nonlinearity] dof = 3 matched no label, so whether it sits on the actuated DOF went unchecked
    import warnings

    from recepfl import realtime
    from recepfl.errors import ConfigError, RecepflWarning
    from recepfl.modal import ModalModel, fit_dynamic_stiffness, to_datasets

    freq = np.linspace(2.0, 30.0, 300)

    def modal_file(labels):
        model = ModalModel(exact_modal.poles, exact_modal.residues, np.array(labels))
        return store.write(tmp_path / f"modal{labels[0]}.h5", "modal",
                           to_datasets(model, freq, fit_dynamic_stiffness(freq, model.receptance(freq))))

    labelled = modal_file([101, 205, 309])
    with pytest.warns(RecepflWarning, match=r"nonlinearity at DOF 3 is not one of the model's DOFs \[101, 205, 309\]"):
        realtime.design_target(labelled, 16.0, 0.1, actuated_dofs=[101], nonlinearity=rig.nonlinearity)
    own = modal_file([1, 2, 3])
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=".*is not one of the model's DOFs")
        realtime.design_target(own, 16.0, 0.1, actuated_dofs=[1], nonlinearity=rig.nonlinearity)
    with pytest.raises(ConfigError, match="sits on the actuated DOF 3"):
        realtime.design_target(own, 16.0, 0.1, actuated_dofs=[3], nonlinearity=rig.nonlinearity)


def test_ctrl_c_inside_a_c_extension_is_an_interruption_not_an_internal_error():
    # Ctrl-C during `recepfl report`'s reads: "error: internal error SystemError: <cyfunction
    # FastRLock.__exit__ …> returned a result with an exception set", exit 1 (h5py's lock wraps it)
    import click

    from recepfl.cli.options import stage

    @click.command()
    @stage
    def reads():
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise SystemError("<cyfunction FastRLock.__exit__> returned a result with an exception set")

    result = CliRunner().invoke(reads, [])
    assert result.exit_code == 130 and result.output == "error: interrupted (nothing was written)\n"


def test_a_reader_that_leaves_stderr_does_not_stop_the_stage_before_its_output(tmp_path, exact_modal):
    # `recepfl zerodyn sweep.h5 -o zerodyn.h5 2>&1 | head -1`: the progress line after the first hit the
    # closed pipe, the BrokenPipeError ended the run with exit 0 and no zerodyn.h5
    import subprocess
    import sys

    import recepfl
    from recepfl.api import ModalFit
    from recepfl.api.base import in_memory
    from recepfl.modal import fit_dynamic_stiffness, to_datasets

    freq = np.linspace(2.0, 30.0, 300)
    modal = ModalFit(in_memory("modal", to_datasets(exact_modal, freq,
                                                    fit_dynamic_stiffness(freq, exact_modal.receptance(freq)))))
    recepfl.sweep(modal, recepfl.GapFriction(dof=3, gap=35e-6, k2=1722.6, eps=0.3954),
                  amplitudes=[1e-5, 1e-4]).to_h5(tmp_path / "sweep.h5")
    run = subprocess.Popen([sys.executable, "-m", "recepfl", "zerodyn", str(tmp_path / "sweep.h5"), "--method", "exact",
                            "-o", str(tmp_path / "zerodyn.h5")], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    run.stderr.close()                               # the reader left before the first line
    assert run.wait(timeout=120) == 0
    assert store.read(tmp_path / "zerodyn.h5", "zerodyn").kind == "zerodyn"


def test_export_verify_sim_says_which_recorded_input_differs(tmp_path):
    # `export build/modal.h5 --verify-sim old/sim.h5` refused "other gains than the exported ones (another
    # modal.h5 or design?)": the sim.h5 records its inputs' SHA-256, so it can say which file differs
    import json
    from types import SimpleNamespace

    from recepfl.realtime.verify import _which_inputs_differ

    modal, rig_file, other = tmp_path / "modal.h5", tmp_path / "rig.toml", tmp_path / "old.toml"
    modal.write_bytes(b"model"), rig_file.write_text("[rig]\n"), other.write_text("[rig]\n# edited\n")

    def sim(*paths):
        return store.StoredFile(tmp_path / "sim.h5", "sim", {}, {"inputs": json.dumps(
            [{"path": str(p), "sha256": store.sha256_of(p)} for p in paths])}, {}, {})

    target = SimpleNamespace(source={"path": str(modal), "sha256": store.sha256_of(modal)})
    rig = SimpleNamespace(path=rig_file)
    assert _which_inputs_differ(sim(rig_file, modal), target, rig) == ""
    said = _which_inputs_differ(sim(other, rig_file), target, rig)
    assert said.startswith(f"it was simulated with another controller file than {modal}") and "rig file" not in said
    said = _which_inputs_differ(sim(other, modal), target, rig)
    assert said == f"it was simulated on another rig file than {rig_file} (its recorded inputs); rerun simulate with them"


@pytest.mark.parametrize("command", ["simulate", "export", "robust"])
def test_actuated_dofs_of_the_rig_file_are_named_when_the_model_lacks_them(tmp_path, command):
    # one mechanism (cli.options.rig_actuated_dofs) for the three commands that read a rig file's
    # [loop] actuated_dofs: a DOF 4 the 3-DOF model lacks is refused before any work, naming its source
    from conftest import ROOT, SAMPLE_DATA

    rig4 = ROOT / "tests" / "rigs" / "gap_rig_4dof.toml"
    runner = CliRunner()
    frf, modal = tmp_path / "frf.h5", tmp_path / "modal.h5"
    assert runner.invoke(main, ["import", str(SAMPLE_DATA / "frf_bin.uff"), "-o", str(frf)]).exit_code == 0
    assert runner.invoke(main, ["fit", str(frf), "--band", "3", "25", "--modes", "3", "-o", str(modal)]).exit_code == 0
    argv = {"simulate": ["simulate", str(rig4), "--controller", str(modal), "--fn", "16", "--zeta", "0.1"],
            "export": ["export", str(modal), "--fn", "16", "--zeta", "0.1", "--config", str(rig4)],
            "robust": ["robust", str(frf), "--config", str(rig4), "--samples", "4"]}[command]
    out = tmp_path / "out"
    result = runner.invoke(main, argv + ["-o", str(out)])
    assert result.exit_code == 1, result.output
    assert f"error: actuated DOF 4 ({rig4} [loop] actuated_dofs) is not one of the model's DOFs [1, 2, 3]" in result.output
    assert not out.exists()
