"""The shared click types and message helpers of recepfl/cli/options.py."""

import warnings

import click
import numpy as np
import pytest
from click.testing import CliRunner

from recepfl.cli.options import Band, DofList, FiniteFloat, Grid, stage, warn_all


@pytest.mark.parametrize("text, expected", [("1", [1]), ("1,3,5", [1, 3, 5]), (" 2 , 4", [2, 4])])
def test_dof_list(text, expected):
    assert DofList().convert(text, None, None) == expected


@pytest.mark.parametrize("text", ["0", "x", "1,1", "1.5", "", "1,,2", "-1"])
def test_dof_list_refuses(text):
    with pytest.raises(click.BadParameter):
        DofList().convert(text, None, None)


def test_grid_forms_and_limits():
    np.testing.assert_allclose(Grid().convert("1:2:3", None, None), [1.0, 1.5, 2.0])
    np.testing.assert_allclose(Grid().convert("1e-5,2e-5", None, None), [1e-5, 2e-5])
    np.testing.assert_allclose(Grid().convert("7:7:1", None, None), [7.0])
    for bad in ("1:2", "2:1:5", "1:2:0", "1:2:x", "nan", "1,,2", "", "1:2:3:4", f"0:1:{Grid.MAX_POINTS + 1}"):
        with pytest.raises(click.BadParameter):
            Grid().convert(bad, None, None)
    with pytest.raises(click.BadParameter, match="at least 0"):
        Grid(minimum=0.0).convert("-1,2", None, None)
    with pytest.raises(click.BadParameter, match="increase"):
        Grid(increasing=True).convert("3,2", None, None)


def test_band_and_finite_float():
    assert Band().convert("3:25", None, None) == (3.0, 25.0)
    for bad in ("25:3", "3", "a:b", "-1:3", "nan:3", "3:inf"):
        with pytest.raises(click.BadParameter):
            Band().convert(bad, None, None)
    assert FiniteFloat(min=0).convert("0", None, None) == 0.0
    for bad, kind in (("nan", FiniteFloat()), ("inf", FiniteFloat()), ("0", FiniteFloat(min=0, min_open=True)),
                      ("1", FiniteFloat(max=1, max_open=True)), ("abc", FiniteFloat())):
        with pytest.raises(click.BadParameter):
            kind.convert(bad, None, None)


def _command(body):
    @click.command()
    @stage
    def command():
        body()
    return command


def test_warnings_are_grouped_into_one_line():
    messages = [f"f.uff, set {k} (time response, response node 1 dir +3): response channel 1 has not decayed by "
                f"the end of the record ({k}.5% of its peak): leakage" for k in range(1, 13)] + ["other: once"]
    result = CliRunner().invoke(_command(lambda: warn_all(messages)), [])
    lines = result.stderr.strip().splitlines()
    assert lines[0].startswith("warning: 12 alike: response channel 1 has not decayed") and "(first: f.uff, set 1" in lines[0]
    assert lines[1] == "warning: other: once" and len(lines) == 2


def test_library_warnings_become_one_counted_line_and_errors_stay_one_line():
    def noisy():
        for _ in range(3):
            np.log(np.zeros(1))
        warnings.warn("two\nlines", UserWarning)

    result = CliRunner().invoke(_command(noisy), [])
    assert result.exit_code == 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 2, lines
    assert lines[0] == "warning: RuntimeWarning: divide by zero encountered in log (3×) — the results were checked"
    assert lines[1] == "warning: UserWarning: two lines — the results were checked"

    from recepfl.errors import DataError

    def failing():
        np.log(np.zeros(1))
        raise DataError("f.csv: bad\nvalue")

    result = CliRunner().invoke(_command(failing), [])
    assert result.exit_code == 1 and result.stderr.strip().splitlines() == ["error: f.csv: bad value"]
