"""Kill tests: SIGKILL or SIGTERM at random points in every writing stage, then a rerun succeeds and no
litter remains (recepfl/outputs.py).

After SIGTERM the stage removes its temporary itself; after SIGKILL the temporary of the dead
process may stay, and the next run on the same output removes it. Either way the output is
absent or complete (a valid contract file / report), never half-written. Subprocesses, so slow
(one fast SIGTERM case stays in ``make test``).
"""

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import contract_fixtures as cf
from recepfl import store

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, rig, exact_modal):
    folder = tmp_path_factory.mktemp("kill_inputs")
    paths = {k: Path(v) for k, v in cf.write_study(folder / "build", rig, exact_modal,
                                                    kinds=("frf", "modal", "sweep")).items()}
    rig_text = (ROOT / "pipelines" / "gap_rig.toml").read_text().replace("record = 10.0", "record = 2.0")
    paths["rig"] = folder / "rig.toml"
    paths["rig"].write_text(rig_text)
    paths["build"] = folder / "build"
    return paths


def _commands(inputs, out: Path):
    sample = ROOT / "sample_data"
    return {
        "import": (["import", str(sample / "frf_bin.uff"), "-o", str(out / "frf.h5")], out / "frf.h5"),
        "fit": (["fit", str(inputs["frf"]), "-o", str(out / "modal.h5"), "--band", "2", "28"], out / "modal.h5"),
        "sweep": (["sweep", str(inputs["modal"]), "-o", str(out / "sweep.h5"), "--config", str(inputs["rig"]),
                   "--amplitudes", "1e-5:1e-3:40"], out / "sweep.h5"),
        "zerodyn": (["zerodyn", str(inputs["sweep"]), "-o", str(out / "zerodyn.h5")], out / "zerodyn.h5"),
        "simulate": (["simulate", str(inputs["rig"]), "--controller", str(inputs["modal"]), "-o", str(out / "sim.h5"),
                      "--fn", "16", "--zeta", "0.1", "--workers", "1", "--no-open-loop"], out / "sim.h5"),
        "report": (["report", str(inputs["build"]), "-o", str(out / "report")], out / "report"),
        "synth": (["synth", str(inputs["rig"]), "-o", str(out / "synth"), "--hits", "1"], out / "synth"),
    }


def _litter(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith(".") and p.name.endswith(".tmp"))


def _complete(stage: str, target: Path) -> bool:
    if not target.exists():
        return True
    if stage == "report":
        return (target / "index.html").is_file()
    if stage == "synth":
        return (target / "synth.json").is_file()
    kind = {"import": "frf", "fit": "modal", "simulate": "sim"}.get(stage, stage)
    store.read(target, kind)          # raises on a half-written file
    return True


def _run(argv, **kwargs):
    env = dict(os.environ, RECEPFL_DEBUG="0")
    return subprocess.Popen([sys.executable, "-m", "recepfl", *argv], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, **kwargs)


def _kill_then_rerun(inputs, tmp_path, stage, sig, delay):
    argv, target = _commands(inputs, tmp_path)[stage]
    proc = _run(argv)
    time.sleep(delay)
    proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=120)
    assert "Traceback" not in stderr, stderr
    assert _complete(stage, target)
    if sig == signal.SIGTERM and proc.returncode not in (0,):
        assert _litter(tmp_path) == [], (stage, proc.returncode, stderr)
    rerun = _run(argv)
    _, stderr = rerun.communicate(timeout=600)
    assert rerun.returncode == 0, stderr
    assert _complete(stage, target)
    assert _litter(tmp_path) == [], (stage, _litter(tmp_path))


STAGES = ("import", "fit", "sweep", "zerodyn", "simulate", "report", "synth")
_rng = random.Random(10)
KILLS = [(stage, sig, round(_rng.uniform(0.3, 4.0), 2)) for stage in STAGES
         for sig in (signal.SIGKILL, signal.SIGTERM) for _ in range(2)]


@pytest.mark.slow
@pytest.mark.parametrize("stage, sig, delay", KILLS, ids=[f"{s}-{g.name}-{d}" for s, g, d in KILLS])
def test_kill_at_a_random_point_then_rerun(inputs, tmp_path, stage, sig, delay):
    _kill_then_rerun(inputs, tmp_path, stage, sig, delay)


def test_sigterm_during_import_leaves_nothing_and_a_rerun_succeeds(inputs, tmp_path):
    _kill_then_rerun(inputs, tmp_path, "import", signal.SIGTERM, 1.5)


@pytest.mark.slow
def test_sigterm_while_simulate_streams_cases_from_forked_workers(inputs, tmp_path):
    """simulate stores each case in its temporary sim.h5 as the forked workers finish them: a
    SIGTERM in the middle of the matrix leaves no file and no temporary (a worker that inherited
    the handler must not remove the parent's temporary) and ends the workers with the command
    (they would otherwise work through the queued cases for seconds)."""
    matrix = tmp_path / "matrix.toml"
    matrix.write_text("[matrix]\nfn = [13.5, 16.0, 19.0]\nzeta = [0.05, 0.075, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, "
                      "0.45, 0.5, 0.55, 0.6, 0.65, 0.7]\n")
    out = tmp_path / "sim.h5"
    argv = ["simulate", str(inputs["rig"]), "--controller", str(inputs["modal"]), "-o", str(out),
            "--matrix", str(matrix), "--workers", "2"]
    proc = _run(argv, start_new_session=True)
    # the temporary sim.h5 is open and both workers run the cases: the calling process is one of
    # them (run_matrix forks workers − 1), so the group is the command and one forked worker
    for _ in range(1200):
        if (_litter(tmp_path) and len(_group(proc.pid)) >= 2) or proc.poll() is not None:
            break
        time.sleep(0.05)
    time.sleep(0.3)
    assert proc.poll() is None, "simulate finished before the signal: the test matrix is too small to kill in"
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=120)
    assert "Traceback" not in stderr, stderr
    assert proc.returncode == 128 + signal.SIGTERM, (proc.returncode, stderr)
    for _ in range(10):
        if not _group(proc.pid):
            break
        time.sleep(0.1)
    else:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail("a simulate worker outlived the terminated command")
    assert not out.exists()
    assert _litter(tmp_path) == []


def _group(pgid: int) -> list[int]:
    """The live (not zombie) processes of process group ``pgid`` (Linux /proc)."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            fields = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z" and int(fields[2]) == pgid:
            found.append(int(entry))
    return found
