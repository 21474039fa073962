"""CLI conventions shared by every command (DESIGN.md, command-line conventions)."""

import subprocess
import sys

import numpy as np
from click.testing import CliRunner

from recepfl import store
from recepfl.cli import COMMANDS, main


def test_help_lists_every_command():
    result = CliRunner().invoke(main, ["--help"])
    assert result.exit_code == 0
    for name in COMMANDS:
        assert name in result.output


def test_every_command_has_help():
    for name in COMMANDS:
        result = CliRunner().invoke(main, [name, "--help"])
        assert result.exit_code == 0, (name, result.output)
        assert "Usage" in result.output


def test_unknown_option_is_usage_error():
    result = CliRunner().invoke(main, ["inspect", "--no-such-option"])
    assert result.exit_code == 2


def test_inspect_missing_file_is_one_line_error(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "recepfl", "inspect", str(tmp_path / "x.h5")],
                          capture_output=True, text=True)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [f"error: {tmp_path / 'x.h5'}: no such file"]
    assert "Traceback" not in proc.stderr


def test_inspect_prints_summary(tmp_path):
    path = store.write(tmp_path / "frf.h5", "frf", {
        "frf/freq": np.linspace(1, 2, 3), "frf/H": np.ones((3, 2, 1), complex),
        "frf/out_dofs": np.array([1, 2]), "frf/in_dofs": np.array([1])})
    result = CliRunner().invoke(main, ["inspect", str(path)])
    assert result.exit_code == 0
    assert "outputs DOF [1, 2] × inputs DOF [1]" in result.output


def test_inspect_into_closed_pipe_is_quiet(tmp_path):
    # enough datasets that the listing overflows the pipe buffer after `head` has gone
    extra = {f"frf/extra/dataset_with_a_long_name_{k:05d}": np.zeros(1) for k in range(3000)}
    path = store.write(tmp_path / "frf.h5", "frf", {
        "frf/freq": np.linspace(1, 2, 3), "frf/H": np.ones((3, 2, 1), complex),
        "frf/out_dofs": np.array([1, 2]), "frf/in_dofs": np.array([1]), **extra})
    proc = subprocess.run(f"'{sys.executable}' -m recepfl inspect '{path}' | head -1", shell=True,
                          capture_output=True, text=True)
    assert proc.stdout.count("\n") == 1
    assert "error" not in proc.stderr
