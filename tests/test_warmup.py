"""``python -m recepfl.closedloop.warmup``: the kernels it compiles are the ones the stages run.

make report runs the warm-up in a job of its own and the simulate and synth stages after it load
the kernels from numba's cache. A kernel argument of another numba type in a stage (a read-only
array where the warm-up passed a writable one, another tuple length …) is a second compiled copy
of that kernel, compiled again in the stage (≈ 4 s of CPU each): the study's stages, after
``warm(rig)``, must add no signature to any dispatcher of recepfl.
"""

from __future__ import annotations

import sys

import pytest
from click.testing import CliRunner

from conftest import PIPELINES, SAMPLE_DATA
from recepfl.cli import main
from recepfl.closedloop.warmup import warm
from recepfl.study import load_study, stage_arguments


def _signatures() -> dict[str, int]:
    """Each numba dispatcher of the loaded recepfl modules: its number of compiled signatures."""
    from numba.core.dispatcher import Dispatcher

    found = {}
    for name, module in list(sys.modules.items()):
        if name.startswith("recepfl") and module is not None:
            for attr, value in vars(module).items():
                if isinstance(value, Dispatcher):
                    found[f"{value.py_func.__module__}.{value.py_func.__qualname__}"] = len(value.signatures)
    return found


def _one_case(args: list[str]) -> list[str]:
    """The stage's options with one case of the matrix on one worker (no fork: one process)."""
    out, skip = [], False
    for arg in args:
        if skip:
            skip = False
            continue
        if arg in ("--matrix", "--workers"):
            skip = True
            continue
        out.append(arg)
    return out + ["--fn", "16", "--zeta", "0.1", "--workers", "1"]


@pytest.mark.slow
def test_stages_after_the_warm_up_compile_nothing(tmp_path, rig):
    runner = CliRunner()
    frf, modal = tmp_path / "frf.h5", tmp_path / "modal.h5"
    study = load_study(PIPELINES / "study.toml")
    for stage, out in (("import", frf), ("fit", modal)):
        extra = [] if stage == "import" else [str(frf)]
        args = [a.replace("sample_data/", f"{SAMPLE_DATA}/") for a in stage_arguments(study, stage)]
        res = runner.invoke(main, [stage, *args, *extra, "-o", str(out)])
        assert res.exit_code == 0, res.output
    warm(rig)
    before = _signatures()
    assert any("_static_kernel" in k for k in before), before
    for stage in ("simulate", "simulate_loop", "simulate_compensated"):
        args = [a.replace("pipelines/", f"{PIPELINES}/") for a in stage_arguments(study, stage)]
        res = runner.invoke(main, ["simulate", *_one_case(args), "--controller", str(modal),
                                   "-o", str(tmp_path / f"{stage}.h5")])
        assert res.exit_code == 0, res.output
    args = [a.replace("pipelines/", f"{PIPELINES}/") for a in stage_arguments(study, "synth_stepped")]
    res = runner.invoke(main, ["synth", *args, "-o", str(tmp_path / "stepped")])
    assert res.exit_code == 0, res.output
    after = _signatures()
    added = {k: after[k] - before.get(k, 0) for k in after if after[k] != before.get(k, 0)}
    assert not added, f"compiled again after the warm-up: {added}"


_COMPILED = r"""
import json, sys
from numba.core import event
names = set()
class Listener(event.Listener):
    def on_start(self, e):
        names.add(e.data["dispatcher"].py_func.__qualname__)
    def on_end(self, e):
        pass
event.register("numba:compile", Listener())
from recepfl.closedloop.warmup import warm
from recepfl.rig import load_rig
warm(load_rig(sys.argv[1]), (sys.argv[2],))
print(json.dumps(sorted(n for n in names if "<locals>" not in n)))
"""


@pytest.mark.slow
def test_the_parts_in_turn_compile_each_kernel_once(tmp_path):
    # make report's four warm-up jobs, each a process on a cold cache: the plant's step is
    # compiled in the plant part alone (the others load it: a type that differed between the
    # plant part's call from Python and the kernels' calls would compile it again, ≈ 5 s a job)
    import json
    import os
    import subprocess

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    compiled = {}
    for part in ("plant", "ideal", "built", "stepped"):
        out = subprocess.run([sys.executable, "-c", _COMPILED, str(PIPELINES / "gap_rig.toml"), part], env=env,
                             check=True, capture_output=True, text=True).stdout
        compiled[part] = set(json.loads(out.strip().splitlines()[-1]))
    assert {"plant_step_called", "_advance", "stepper_arrays"} <= compiled["plant"]
    assert {"_static_kernel", "_continuous_kernel"} <= compiled["ideal"]
    assert "_filtered_kernel" in compiled["built"] and "_periods" in compiled["stepped"]
    for part in ("ideal", "built", "stepped"):
        assert not compiled[part] & compiled["plant"], (part, compiled[part] & compiled["plant"])
    assert not compiled["built"] & compiled["ideal"] - {"_store_stats"}


@pytest.mark.parametrize("argv, code, words", [
    (["nofile.toml"], 1, "error: nofile.toml: no such rig file"),
    ([str(PIPELINES / "gap_rig.toml"), "bogus"], 2, "error: no warm-up part 'bogus'"),
    ([], 2, "usage: python -m recepfl.closedloop.warmup RIG.toml [plant|ideal|built|stepped|loop]"),
])
def test_the_warm_up_refuses_a_bad_call_in_one_line_before_any_compile(capsys, argv, code, words):
    from recepfl.closedloop.warmup import main as warmup_main

    assert warmup_main(argv) == code
    err = capsys.readouterr().err
    assert err.splitlines()[0] == words and "Traceback" not in err
