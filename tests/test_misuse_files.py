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
