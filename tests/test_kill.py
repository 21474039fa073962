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
