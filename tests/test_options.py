"""The shared click types and message helpers of recepfl/cli/options.py."""

import io
import warnings

import click
import numpy as np
import pytest
from click.testing import CliRunner

from recepfl.cli import options
from recepfl.cli.options import (Band, DofList, FiniteFloat, FrequencyList, Grid, StageCommand, band_option,
                                 progress_bar, stage, warn_all)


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
    assert Band().convert(("3", "25"), None, None) == (3.0, 25.0)
    assert Band().convert((0.0, 25.0), None, None) == (0.0, 25.0)
    for bad in (("25", "3"), ("3", "3"), ("a", "b"), ("-1", "3"), ("nan", "3"), ("3", "inf"), ("3:25", "--x"), "3:25"):
        with pytest.raises(click.BadParameter):
            Band().convert(bad, None, None)
    assert FiniteFloat(min=0).convert("0", None, None) == 0.0
    for bad, kind in (("nan", FiniteFloat()), ("inf", FiniteFloat()), ("0", FiniteFloat(min=0, min_open=True)),
                      ("1", FiniteFloat(max=1, max_open=True)), ("abc", FiniteFloat())):
        with pytest.raises(click.BadParameter):
            kind.convert(bad, None, None)


def test_frequency_list():
    assert FrequencyList().convert("7.6, 11.2,17.7", None, None) == [7.6, 11.2, 17.7]
    for bad in ("abc", "-1", "0", "7,,8", "", "nan", "7:8"):
        with pytest.raises(click.BadParameter):
            FrequencyList().convert(bad, None, None)


@click.command(cls=StageCommand)
@band_option(help="a band")
def _band_command(band):
    click.echo(repr(band))


@pytest.mark.parametrize("args, code, message", [
    (["--band", "3", "25"], 0, "(3.0, 25.0)"),
    (["--band", "3:25"], 2, "--band takes two values, FMIN FMAX in Hz (e.g. --band 3 25; not FMIN:FMAX)"),
    (["--band", "3"], 2, "--band takes two values"),
    (["--band", "3:25", "8"], 2, "'3:25': give FMIN FMAX as two values"),
    (["--band", "25", "3"], 2, "need FMIN < FMAX"),
    (["--band", "nan", "3"], 2, "not a finite number"),
    (["--band", "-1", "3"], 2, "not in [0, inf)"),
])
def test_band_option_one_syntax(args, code, message):
    """--band FMIN FMAX of every command: exit 2 with a message that gives the syntax (the old
    zerodyn FMIN:FMAX form included)."""
    result = CliRunner().invoke(_band_command, args)
    assert result.exit_code == code, result.output
    assert message in result.output


def test_every_band_option_is_the_shared_one():
    """fit, zerodyn, robust: their band options are the one declaration of options.py."""
    from recepfl.cli import main

    ctx = click.Context(main)
    seen = []
    for name in main.list_commands(ctx):
        command = main.get_command(ctx, name)
        for param in command.params:
            if any("band" in opt for opt in getattr(param, "opts", ())):
                assert isinstance(param.type, Band), (name, param.opts)
                assert isinstance(command, StageCommand), name
                seen.append((name, param.opts[0]))
    assert {("fit", "--band"), ("fit", "--dynamic-stiffness-band"), ("zerodyn", "--band"),
            ("robust", "--band")} <= set(seen)


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar_on_a_terminal_is_clicks(monkeypatch):
    terminal = _Terminal()
    monkeypatch.setattr(options.sys, "stderr", terminal)
    with progress_bar("simulate", "cases") as on_done:
        for done in range(1, 4):
            on_done(done, 3)
    text = terminal.getvalue()
    assert "simulate: 3 cases" in text and "3/3" in text and "\r" in text   # redrawn in place
    assert "#" in text                                                      # click's bar characters


def test_progress_bar_in_a_log_is_a_line_per_tenth():
    @click.command()
    def run():
        with progress_bar("simulate", "cases") as on_done:
            for done in range(1, 40):
                on_done(done, 39)

    result = CliRunner().invoke(run, [])
    lines = result.stderr.splitlines()
    assert lines[0] == "simulate: 3/39 cases" and lines[-1] == "simulate: 39/39 cases"
    assert len(lines) == 13 and "\r" not in result.stderr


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


# ---- properties of the parsers (hypothesis): accepted values come back exactly, the rest is a usage error

from hypothesis import given, settings, strategies as st  # noqa: E402

_FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=200, deadline=None)
@given(fmin=_FLOATS, fmax=_FLOATS)
def test_band_accepts_exactly_the_finite_increasing_non_negative_pairs(fmin, fmax):
    good = np.isfinite(fmin) and np.isfinite(fmax) and 0 <= fmin < fmax
    if good:
        assert Band().convert((repr(fmin), repr(fmax)), None, None) == (fmin, fmax)
    else:
        with pytest.raises(click.BadParameter):
            Band().convert((repr(fmin), repr(fmax)), None, None)


@settings(max_examples=200, deadline=None)
@given(freqs=st.lists(_FLOATS, min_size=1, max_size=6))
def test_frequency_list_accepts_exactly_positive_finite_lists(freqs):
    text = ",".join(repr(f) for f in freqs)
    if all(np.isfinite(f) and f > 0 for f in freqs):
        assert FrequencyList().convert(text, None, None) == freqs
    else:
        with pytest.raises(click.BadParameter):
            FrequencyList().convert(text, None, None)


@settings(max_examples=100, deadline=None)
@given(text=st.text(alphabet="0123456789:=+-, x", max_size=20))
def test_dof_map_text_is_a_usage_error_or_the_library_s_map(text):
    from recepfl.cli.options import DofMapText
    from recepfl.errors import RecepflError
    from recepfl.io.options import DofMap

    try:
        DofMap.parse(text)
    except RecepflError:
        with pytest.raises(click.BadParameter):
            DofMapText().convert(text, None, None)
    else:
        assert DofMapText().convert(text, None, None) == text


def test_simulate_names_cases_whose_predicted_pole_misses_the_assignment():
    # the warning's selection: stable cases only, > 20 % in ζ or > 2 % in f_n, worst signed values
    from recepfl.api.simulate import off_assignment as _off_assignment

    table = {"zeta_assigned": [0.1, 0.1, 0.1, 0.1], "zeta_predicted": [0.0697, 0.11, 0.1, 0.01],
             "fn_assigned": [16.0, 16.0, 16.0, 16.0], "fn_predicted": [16.806, 16.1, 16.5, 16.0],
             "stable_predicted": [True, True, True, False]}
    count, dz, df = _off_assignment(table)
    assert count == 2 and dz == pytest.approx(-30.3) and df == pytest.approx(100 * (16.806 / 16 - 1))
    table["zeta_predicted"], table["fn_predicted"] = [0.1] * 4, [16.0] * 4
    assert _off_assignment(table) is None
