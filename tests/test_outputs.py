"""Safe outputs (recepfl/outputs.py): no input overwritten, no foreign file removed, no litter."""

import hashlib
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import contract_fixtures as cf
from recepfl import outputs, store
from recepfl.cli import main
from recepfl.errors import InputFileError

ROOT = Path(__file__).resolve().parents[1]


def _digest(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
            for p in sorted(folder.rglob("*"))}


@pytest.fixture
def study(tmp_path, rig, exact_modal):
    folder = tmp_path / "proj" / "build"
    cf.write_study(folder, rig, exact_modal, kinds=("frf", "modal"))
    return folder


def _one_error_line(result, code=1):
    assert result.exit_code == code, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    return lines[0]


@pytest.mark.parametrize("target", ["proj", "proj/build"])
def test_report_refuses_a_folder_it_did_not_write(tmp_path, study, target):
    """`report build -o proj` used to delete proj with build/ inside; `-o build` the stage files."""
    before = _digest(tmp_path)
    result = CliRunner().invoke(main, ["report", str(study), "-o", str(tmp_path / target)])
    line = _one_error_line(result)
    assert "nothing is removed" in line or "holds the input" in line or "names the input" in line
    assert _digest(tmp_path) == before


def test_report_replaces_its_own_earlier_report_but_not_a_foreign_file(tmp_path, study):
    out = tmp_path / "report"
    assert CliRunner().invoke(main, ["report", str(study), "-o", str(out)]).exit_code == 0
    marker = out / outputs.MARKER
    assert marker.is_file()
    assert CliRunner().invoke(main, ["report", str(study), "-o", str(out)]).exit_code == 0
    (out / "notes.txt").write_text("mine")
    before = _digest(tmp_path)
    line = _one_error_line(CliRunner().invoke(main, ["report", str(study), "-o", str(out)]))
    assert "'notes.txt'" in line
    assert _digest(tmp_path) == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_output_naming_an_input_is_refused(tmp_path, study):
    frf = study / "frf.h5"
    link = tmp_path / "hard.h5"
    os.link(frf, link)
    before = _digest(study)
    for target in (frf, link, study / ".." / "build" / "frf.h5"):
        line = _one_error_line(CliRunner().invoke(main, ["fit", str(frf), "-o", str(target)]))
        assert "names the input" in line
    assert _digest(study) == before
    csv = ROOT / "sample_data" / "frf.csv"
    copy = tmp_path / "x.csv"
    copy.write_bytes(csv.read_bytes())
    line = _one_error_line(CliRunner().invoke(main, ["import", str(copy), "-o", str(copy)]))
    assert "names the input" in line and copy.read_bytes() == csv.read_bytes()


@pytest.mark.parametrize("kind", ["symlink", "folder", "device"])
def test_output_that_is_not_a_regular_file_is_refused(tmp_path, study, kind):
    if kind == "symlink":
        target = tmp_path / "elsewhere.h5"
        target.write_text("keep")
        out = tmp_path / "link.h5"
        out.symlink_to(target)
    elif kind == "folder":
        out = tmp_path / "dir.h5"
        out.mkdir()
    else:
        out = Path("/dev/null")
    result = CliRunner().invoke(main, ["fit", str(study / "frf.h5"), "-o", str(out)])
    if kind == "folder":    # click's own Path type: a usage error
        assert result.exit_code == 2 and "is a directory" in result.stderr
    else:
        line = _one_error_line(result)
        assert {"symlink": "symbolic link", "device": "not a regular file"}[kind] in line
    if kind == "symlink":
        assert out.is_symlink() and (tmp_path / "elsewhere.h5").read_text() == "keep"
    if kind == "device":
        assert Path("/dev/null").is_char_device()


def test_stale_temporaries_of_dead_runs_are_removed_live_ones_kept(tmp_path, rig):
    out = tmp_path / "frf.h5"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(dead.stdout)
    stale_file = tmp_path / f".frf.h5.{dead_pid}.abc123.tmp"
    stale_file.write_text("x")
    stale_dir = tmp_path / f".frf.h5.{dead_pid}.def456.tmp"
    stale_dir.mkdir()
    (stale_dir / "a").write_text("x")
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        live_file = tmp_path / f".frf.h5.{live.pid}.ghi789.tmp"
        live_file.write_text("x")
        other = tmp_path / f".other.h5.{dead_pid}.abc123.tmp"
        other.write_text("x")
        store.write(out, "frf", cf.frf_datasets(rig))
        assert not stale_file.exists() and not stale_dir.exists()
        assert live_file.exists() and other.exists()
    finally:
        live.kill()
        live.wait()


def test_sigterm_during_the_write_leaves_no_temporary(tmp_path):
    script = textwrap.dedent(f"""
        import os, signal, sys
        from pathlib import Path
        from recepfl import outputs
        out = Path({str(tmp_path / 'out.h5')!r})
        with outputs.atomic_file(out) as tmp:
            tmp.write_text("partial")
            os.kill(os.getpid(), signal.SIGTERM)
            signal.pause()          # the handler ends the process; nothing after this runs
        sys.exit(0)
    """)
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 143, proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_check_output_library_errors_are_input_file_errors(tmp_path):
    with pytest.raises(InputFileError, match="does not exist"):
        outputs.check_output(tmp_path / "nope" / "x.h5")
    with pytest.raises(InputFileError, match="names the input"):
        outputs.check_output(tmp_path / "a.h5", [tmp_path / "." / "a.h5"])
    np.testing.assert_equal(outputs.check_output(tmp_path / "a.h5", [tmp_path / "b.h5"]), tmp_path / "a.h5")


def test_sigterm_while_a_report_folder_is_rewritten_keeps_the_earlier_one(tmp_path):
    earlier = tmp_path / "report"
    script = textwrap.dedent(f"""
        import os, signal
        from pathlib import Path
        from recepfl import outputs
        out = Path({str(earlier)!r})
        with outputs.atomic_folder(out, "report") as tmp:
            (tmp / "index.html").write_text("first")
        with outputs.atomic_folder(out, "report") as tmp:
            (tmp / "index.html").write_text("second, never finished")
            os.kill(os.getpid(), signal.SIGTERM)
            signal.pause()
    """)
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 143 and proc.stderr.startswith("error: terminated by signal 15"), proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]
    assert (earlier / "index.html").read_text() == "first"
