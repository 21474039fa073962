"""docs/tutorial.md runs: every ```python block in order, in one namespace, from the repository root."""

import re

from conftest import ROOT

TUTORIAL = ROOT / "docs" / "tutorial.md"


def _blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", TUTORIAL.read_text(), flags=re.S)


def _code_lines(block: str) -> int:
    return sum(1 for line in block.splitlines() if line.strip() and not line.strip().startswith("#"))


def test_tutorial_goes_from_the_file_to_a_closed_loop_in_under_15_lines():
    first = _blocks()[0]
    assert 'read_frf("sample_data/frf_bin.uff")' in first and "recepfl.simulate(" in first
    assert _code_lines(first) < 15


def test_tutorial_runs(monkeypatch, capsys, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for name in ("sample_data", "pipelines"):  # the repository root as the tutorial sees it, files written here
        (tmp_path / name).symlink_to(ROOT / name)
    monkeypatch.chdir(tmp_path)
    namespace = {}
    try:
        for block in _blocks():
            exec(compile(block, str(TUTORIAL), "exec"), namespace)
    finally:
        plt.close("all")
    printed = capsys.readouterr().out
    assert "ClosedLoopResult: 1 case(s)" in printed and "0 diverged" in printed
    res = namespace["res"]
    assert abs(res.summary["fn_identified"][0] / 16 - 1) < 0.01
    assert (tmp_path / "modal.h5").is_file()
    for name in ("frf", "modal", "zd", "res"):  # the reprs the page shows are the objects' own
        assert repr(namespace[name]) in TUTORIAL.read_text(), name
    assert "ClosedLoopResult: 2 case(s)" in printed and "first-order 21 Hz Butterworth" in printed
