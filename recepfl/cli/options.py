"""Options and error handling shared by every stage command (defined once, used everywhere)."""

from __future__ import annotations

import contextlib
import functools
import json
import os
import re
import sys
import traceback
import warnings

import click
import numpy as np

from ..errors import RecepflError

# ---------------------------------------------------------------------------------------------
# parameter types: one syntax for every command (a malformed value exits 2 with click's message)
# ---------------------------------------------------------------------------------------------
def _number(text: str, param_type: click.ParamType, param, ctx, what: str = "a number") -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        param_type.fail(f"{text!r} is not {what}", param, ctx)
    if not np.isfinite(value):
        param_type.fail(f"{text!r} is not a finite number", param, ctx)
    return value


class FiniteFloat(click.ParamType):
    """A finite float (no nan, inf), optionally bounded: ``FiniteFloat(min=0, min_open=True)``."""

    name = "number"

    def __init__(self, min: float | None = None, max: float | None = None, min_open: bool = False,
                 max_open: bool = False):
        self.min, self.max, self.min_open, self.max_open = min, max, min_open, max_open

    def convert(self, value, param, ctx):
        if isinstance(value, float) and np.isfinite(value):
            number = value
        else:
            number = _number(str(value).strip(), self, param, ctx)
        low_bad = self.min is not None and (number <= self.min if self.min_open else number < self.min)
        high_bad = self.max is not None and (number >= self.max if self.max_open else number > self.max)
        if low_bad or high_bad:
            self.fail(f"{value!r} is not in {self._range()}", param, ctx)
        return number

    def _range(self) -> str:
        low = "(-inf" if self.min is None else f"{'(' if self.min_open else '['}{self.min:g}"
        high = "inf)" if self.max is None else f"{self.max:g}{')' if self.max_open else ']'}"
        return f"{low}, {high}"


class DofList(click.ParamType):
    """DOF numbers as the user knows them (the labels of /frf/out_dofs): ``1`` or ``1,3,5``.

    Distinct positive integers; whether each is in the model is checked by the command
    against the file's DOF labels.
    """

    name = "DOFS"

    def convert(self, value, param, ctx):
        if isinstance(value, (list, tuple)):
            items = [str(v) for v in value]
        else:
            items = [v.strip() for v in str(value).split(",")]
        dofs = []
        for item in items:
            if not re.fullmatch(r"\+?\d+", item or ""):
                self.fail(f"{value!r}: {item!r} is not a DOF number (give labels like 1 or 1,3,5)", param, ctx)
            dof = int(item)
            if dof < 1:
                self.fail(f"{value!r}: DOF numbers start at 1", param, ctx)
            if dof in dofs:
                self.fail(f"{value!r}: DOF {dof} is given twice", param, ctx)
            dofs.append(dof)
        if not dofs:
            self.fail("give at least one DOF number", param, ctx)
        return dofs


class DofMapText(click.ParamType):
    """``NODE:DIR=DOF,...`` (``--dof-map`` of import and robust): checked by the one parser,
    :meth:`recepfl.io.DofMap.parse`, and kept as text for the library that reads it."""

    name = "NODE:DIR=DOF,..."

    def convert(self, value, param, ctx):
        from ..errors import RecepflError
        from ..io.options import DofMap

        try:
            DofMap.parse(str(value))
        except RecepflError as exc:
            self.fail(str(exc).removeprefix("--dof-map: "), param, ctx)
        return str(value)


def dof_map_option(help: str):
    return click.option("--dof-map", "dof_map", type=DofMapText(), metavar="NODE:DIR=DOF,...", help=help)


class Grid(click.ParamType):
    """``X1,X2,...`` or ``START:STOP:N`` (N points, linear, N ≥ 1) of finite numbers → (N,) float array.

    ``minimum`` (inclusive) bounds every value; ``increasing`` asks for strictly increasing
    values; ``min_points`` for at least that many points.
    """

    name = "GRID"

    #: a grid of more points than this is a typing error, not a request (refused before allocating)
    MAX_POINTS = 1_000_000

    def __init__(self, unit: str = "", minimum: float | None = None, increasing: bool = False, min_points: int = 1):
        self.unit, self.minimum, self.increasing, self.min_points = unit, minimum, increasing, min_points

    def convert(self, value, param, ctx):
        if isinstance(value, np.ndarray):
            return value
        text = str(value).strip()
        if ":" in text:
            parts = text.split(":")
            if len(parts) != 3:
                self.fail(f"{text!r}: give START:STOP:N or X1,X2,...", param, ctx)
            start = _number(parts[0], self, param, ctx)
            stop = _number(parts[1], self, param, ctx)
            if not re.fullmatch(r"\+?\d+", parts[2].strip()):
                self.fail(f"{text!r}: N = {parts[2]!r} is not a whole number of points", param, ctx)
            count = int(parts[2])
            if count < 1:
                self.fail(f"{text!r}: N must be at least 1", param, ctx)
            if count > self.MAX_POINTS:
                self.fail(f"{text!r}: N = {count} is above the limit of {self.MAX_POINTS} points", param, ctx)
            if count > 1 and not stop > start:
                self.fail(f"{text!r}: STOP must be above START", param, ctx)
            grid = np.linspace(start, stop, count) if count > 1 else np.array([start])
            grid_size = count
        else:
            items = [v for v in text.split(",")]
            if not text or any(not v.strip() for v in items):
                self.fail(f"{text!r}: give START:STOP:N or X1,X2,... (no empty items)", param, ctx)
            grid = np.array([_number(v.strip(), self, param, ctx) for v in items])
            grid_size = grid.size
        if grid_size < self.min_points:
            self.fail(f"{text!r}: give at least {self.min_points} points", param, ctx)
        if self.minimum is not None and np.any(grid < self.minimum):
            self.fail(f"{text!r}: values must be at least {self.minimum:g}{self.unit and ' ' + self.unit}", param, ctx)
        if self.increasing and np.any(np.diff(grid) <= 0):
            self.fail(f"{text!r}: values must increase strictly", param, ctx)
        return grid


class Band(click.types.CompositeParamType):
    """``--band FMIN FMAX``: two values in Hz, finite, 0 ≤ FMIN < FMAX → (fmin, fmax).

    The one band syntax of every command (DESIGN.md: ``fit --band FMIN FMAX``); the old
    ``FMIN:FMAX`` form of zerodyn is refused with a message that gives the new one.
    """

    name = "band"
    arity = 2
    _value = FiniteFloat(min=0)

    def convert(self, value, param, ctx):
        if isinstance(value, str) or len(value) != 2:
            self.fail(f"{value!r}: give two values FMIN FMAX in Hz, e.g. --band 3 25", param, ctx)
        colon = next((str(v) for v in value if ":" in str(v)), None)
        if colon is not None:
            self.fail(f"{colon!r}: give FMIN FMAX as two values, e.g. --band 3 25 (not FMIN:FMAX)", param, ctx)
        fmin, fmax = (self._value.convert(v, param, ctx) for v in value)
        if not fmin < fmax:
            self.fail(f"{fmin:g} {fmax:g}: need FMIN < FMAX (Hz)", param, ctx)
        return fmin, fmax


class FrequencyList(click.ParamType):
    """``F1,F2,...``: positive finite frequencies in Hz → list of float."""

    name = "F1,F2,..."

    def convert(self, value, param, ctx):
        if isinstance(value, list):
            return value
        items = [v.strip() for v in str(value).split(",")]
        if not items or any(not v for v in items):
            self.fail(f"{value!r}: give positive frequencies in Hz, comma-separated (no empty items)", param, ctx)
        freqs = [_number(v, self, param, ctx, "a frequency in Hz") for v in items]
        if any(f <= 0 for f in freqs):
            self.fail(f"{value!r}: give positive frequencies in Hz, comma-separated", param, ctx)
        return freqs


class StageCommand(click.Command):
    """A stage command whose usage errors say the option's syntax: ``--band 3:25`` (one value where
    ``--band`` takes two) gets "--band takes two values, FMIN FMAX …", not only click's count."""

    def parse_args(self, ctx, args):
        try:
            return super().parse_args(ctx, args)
        except click.BadOptionUsage as exc:
            option = next((p for p in self.params if exc.option_name in getattr(p, "opts", ())), None)
            if option is not None and isinstance(option.type, Band):
                exc.message = (f"{exc.option_name} takes two values, FMIN FMAX in Hz (e.g. {exc.option_name} 3 25; "
                               "not FMIN:FMAX)")
            raise


def band_option(name: str = "--band", help: str = "Band in Hz."):
    """The one ``--band FMIN FMAX`` declaration (fit, zerodyn, robust; ``--dynamic-stiffness-band``)."""
    return click.option(name, type=Band(), default=None, metavar="FMIN FMAX", help=help)


def input_argument(name: str, metavar: str):
    """The stage's input file (``recepfl <stage> INPUT -o OUTPUT``)."""
    return click.argument(name, metavar=metavar, type=click.Path(dir_okay=False))


def config_option(help: str, dest: str = "config"):
    """``--config RIG.toml``: the rig file a command reads tables of."""
    return click.option("--config", dest, type=click.Path(dir_okay=False), metavar="RIG.toml", help=help)


#: the modal-fit choices of ``fit`` that ``robust`` repeats for its nominal fit
near_option = click.option("--near", type=FrequencyList(), metavar="F1,F2,...",
                           help="Pick the stable poles nearest to these frequencies (Hz); overrides the automatic "
                                "choice.")
modes_option = click.option("--modes", type=click.IntRange(min=1), metavar="N", help="Keep the N most stable modes.")


def max_order_option(help: str = "Highest model order, in modes (denominator degree 2N)."):
    return click.option("--max-order", type=click.IntRange(min=1), metavar="N", help=help)


def amplitudes_option(help: str):
    """``--amplitudes X1,X2,... | START:STOP:N`` in m (sweep, robust)."""
    return click.option("--amplitudes", type=Grid("m", minimum=0.0), metavar="X1,X2,...|START:STOP:N", help=help)


def actuated_dofs_option(help: str = "Actuated (= measured, collocated) DOFs: 1 or 1,2.", default: str | None = "1"):
    """``--actuated-dofs D1,D2,...``: DOF labels (zerodyn, robust, simulate, export)."""
    return click.option("--actuated-dofs", type=DofList(), default=default, show_default=default is not None,
                        metavar="D1,D2,...", help=help)


def rig_actuated_dofs(actuated_dofs, loop_table: dict, rig_path, dofs) -> list[int]:
    """``--actuated-dofs``, else the rig file's ``[loop] actuated_dofs`` (``loop_table``, from
    ``rig_path``), else DOF 1 — checked against the model's DOF labels ``dofs`` by
    :func:`check_actuated_dofs`, which names where they came from (simulate, export, robust)."""
    from_rig = actuated_dofs is None and "actuated_dofs" in loop_table
    actuated = list(actuated_dofs) if actuated_dofs is not None else list(loop_table.get("actuated_dofs", [1]))
    check_actuated_dofs(actuated, dofs, f"{rig_path} [loop] actuated_dofs" if from_rig else "")
    return actuated


def check_actuated_dofs(actuated_dofs, dofs, fallback: str = "") -> None:
    """The actuated DOFs against the model's DOF labels ``dofs``, before any work: a label that is
    not one of them is a :class:`~recepfl.errors.ConfigError` that names ``--actuated-dofs``, and
    says where the DOFs came from when the user did not give them (the option's default, or
    ``fallback``, e.g. "RIG.toml [loop] actuated_dofs")."""
    from ..errors import ConfigError

    labels = [int(d) for d in np.atleast_1d(dofs)]
    missing = [int(d) for d in np.atleast_1d(actuated_dofs) if int(d) not in labels]
    if not missing:
        return
    ctx = click.get_current_context(silent=True)
    given = ctx is not None and ctx.get_parameter_source("actuated_dofs") not in (
        None, click.core.ParameterSource.DEFAULT)
    named = f"actuated DOF{'s' if len(missing) > 1 else ''} {', '.join(str(d) for d in missing)}"
    if given:
        raise ConfigError(f"{named} {'are' if len(missing) > 1 else 'is'} not one of the model's DOFs {labels}: "
                          "check --actuated-dofs (DOFs are numbered as in /frf/out_dofs)")
    raise ConfigError(f"{named} ({fallback or 'the default of --actuated-dofs'}) {'are' if len(missing) > 1 else 'is'} "
                      f"not one of the model's DOFs {labels}: give --actuated-dofs, the DOF(s) the actuator drives "
                      "and the controller measures (numbered as in /frf/out_dofs)")


def case_options(zero_damping: bool = False):
    """``--fn HZ --zeta Z`` (one assigned case) or ``--matrix FILE`` (a test matrix): simulate, robust.

    The callback receives ``fn``, ``zeta``, ``matrix_path``; :func:`check_cases_given` checks them.
    ``zero_damping``: ζ = 0 is allowed (a prediction; a simulated hammer test needs ζ > 0).
    """
    options = (
        click.option("--fn", type=FiniteFloat(min=0, min_open=True),
                     help="Assigned natural frequency of the actuated DOF, Hz (one case; with --zeta)."),
        click.option("--zeta", type=FiniteFloat(min=0, min_open=not zero_damping),
                     help="Assigned damping ratio (one case; with --fn)."),
        click.option("--matrix", "matrix_path", type=click.Path(dir_okay=False), metavar="FILE",
                     help="Test-matrix TOML of the assigned cases ([matrix] fn, zeta lists; "
                          "pipelines/test_matrix.toml)."))

    def decorate(func):
        for option in reversed(options):
            func = option(func)
        return func

    return decorate


def check_cases_given(fn, zeta, matrix_path, required: bool) -> None:
    """--fn and --zeta together, not with --matrix; one of them when ``required`` (usage errors, exit 2)."""
    if (fn is None) != (zeta is None):
        raise click.UsageError("--fn and --zeta go together")
    if fn is not None and matrix_path is not None:
        raise click.UsageError("give one case (--fn HZ --zeta Z) or a test matrix (--matrix FILE), not both")
    if required and fn is None and matrix_path is None:
        raise click.UsageError("give one case (--fn HZ --zeta Z) or a test matrix (--matrix FILE)")


output_option = click.option(
    "-o", "--output", "output", required=True, type=click.Path(dir_okay=False, writable=True),
    help="Output file (written atomically: nothing is left behind on failure).",
)
json_option = click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary on stdout.")
debug_option = click.option("--debug", is_flag=True, help="Show the traceback of an error.")


def command_line() -> str:
    """The command line as typed, for the ``command`` provenance attribute."""
    return " ".join(["recepfl", *sys.argv[1:]])


def _to_jsonable(value):
    if isinstance(value, dict):
        return {str(k): _to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _to_jsonable(value.tolist())
    if isinstance(value, complex):
        return {"re": value.real, "im": value.imag}
    if isinstance(value, (np.floating, float)):
        value = float(value)
        return value if np.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.complexfloating):
        return {"re": float(value.real), "im": float(value.imag)}
    return value


def emit_json(summary) -> None:
    """Print ``summary`` as JSON on stdout (NaN becomes null, complex {re, im})."""
    click.echo(json.dumps(_to_jsonable(summary), indent=2))


def stage(func):
    """Decorate a click callback: adds ``--debug`` and turns user errors into ``error: …``, exit 1.

    :class:`RecepflError` and OS errors (missing, unreadable files) print one line on stderr;
    with ``--debug`` (or ``RECEPFL_DEBUG=1``) the traceback is shown instead. Any other
    exception is reported as an internal error, still exit 1, never a raw traceback.
    """

    @debug_option
    @functools.wraps(func)
    def wrapper(*args, debug=False, **kwargs):
        debug = debug or os.environ.get("RECEPFL_DEBUG") == "1"
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")        # numerical warnings counted, not deduplicated
            for quiet in (ResourceWarning, DeprecationWarning, PendingDeprecationWarning, ImportWarning):
                warnings.simplefilter("ignore", quiet)   # for developers, not users (Python hides them too)
            try:
                result = func(*args, **kwargs)
            except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException, SystemExit):
                raise
            except RecepflError as exc:
                if debug:
                    traceback.print_exc()
                click.echo(f"error: {one_line(exc)}", err=True)
                raise SystemExit(1)
            except BrokenPipeError:  # `recepfl inspect f.h5 | head`: the reader left, not an error
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, sys.stdout.fileno())
                raise SystemExit(0)
            except OSError as exc:
                if debug:
                    traceback.print_exc()
                where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
                click.echo(f"error: {where}{one_line(exc.strerror or exc)}", err=True)
                raise SystemExit(1)
            except KeyboardInterrupt:
                click.echo("error: interrupted (nothing was written)", err=True)
                raise SystemExit(130)
            except Exception as exc:  # a bug: still one line unless --debug
                if _interrupted(exc):     # Ctrl-C inside h5py's lock: "internal error SystemError … FastRLock"
                    click.echo("error: interrupted (nothing was written)", err=True)
                    raise SystemExit(130) from None
                if debug:
                    traceback.print_exc()
                click.echo(f"error: internal error {type(exc).__name__}: {one_line(exc)} "
                           "(run with --debug for the traceback)", err=True)
                raise SystemExit(1)
        for line in library_warnings(caught):
            warn(line)
        return result

    return wrapper


def _interrupted(exc: BaseException) -> bool:
    """Whether ``exc`` was raised while a KeyboardInterrupt was being handled (its cause or context):
    a C extension (h5py's lock) turns a Ctrl-C into a SystemError."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def one_line(text) -> str:
    """A message on one line (a library's multi-line text joined with single spaces)."""
    return " ".join(str(text).split())


def library_warnings(caught) -> list[str]:
    """Python warnings raised by numpy, scipy, pyuff … during a command: one line per kind, counted.

    They come after the command's own checks passed (every stored number is validated), so
    they are reported, not fatal.
    """
    from ..errors import RecepflWarning

    counts: dict[tuple, int] = {}
    for w in caught:
        ours = issubclass(w.category, RecepflWarning)     # recepfl's own doubt: said as it is
        key = (None if ours else w.category.__name__, one_line(w.message))
        counts[key] = counts.get(key, 0) + 1
    return [(message if category is None else f"{category}: {message}") + (f" ({count}×)" if count > 1 else "")
            + ("" if category is None else " — the results were checked")
            for (category, message), count in counts.items()]


def warn(message: str) -> None:
    """A warning for the user on stderr (``warning: …``), on one line."""
    _to_stderr(f"warning: {one_line(message)}")


def _to_stderr(line: str) -> None:
    """``line`` on stderr; a reader that left (``recepfl zerodyn … 2>&1 | head -1``) does not stop the
    run: its broken pipe ended it with exit 0 before the output was written. stderr goes to
    /dev/null from then on and the stage carries on."""
    try:
        click.echo(line, err=True)
    except BrokenPipeError:
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stderr.fileno())
            os.close(devnull)
        except (OSError, ValueError, AttributeError):   # no file descriptor (a test runner's stream)
            pass


_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?%?")


def warn_all(messages, limit: int = 1) -> None:
    """Warnings grouped: messages alike but for their location and numbers print once, counted.

    ``"f.uff, set 3 (…): response channel 1 has not decayed …"`` ×15 becomes one line
    ``15 alike: response channel 1 has not decayed … (first: f.uff, set 3 (…)); see --json``.
    """
    groups: dict[str, list[str]] = {}
    for message in messages:
        text = one_line(message)
        where, sep, rest = text.partition(": ")
        key = _NUMBER.sub("#", rest if sep and len(where) < 200 else text)
        groups.setdefault(key, []).append(text)
    for items in groups.values():
        if len(items) <= limit:
            for text in items:
                warn(text)
            continue
        where, sep, rest = items[0].partition(": ")
        warn(f"{len(items)} alike: {rest if sep else items[0]} (first: {where if sep else 'see --json'}); "
             "all in --json")


def progress(message: str) -> None:
    """A progress line on stderr (stdout stays clean for ``--json``; a broken pipe: :func:`_to_stderr`)."""
    _to_stderr(message)


@contextlib.contextmanager
def progress_bar(label: str, unit: str):
    """Progress of counted work on stderr, as ``on_done(done, total)`` callbacks report it.

    On a terminal: click's progress bar (``click.progressbar``), redrawn in place. Else (a log
    file, a pipe, ``make``): a line ``label: done/total unit`` at every tenth and at the end, as
    ``recepfl robust`` does, not a bar redrawn into the log. The bar is made at the first call
    (the total is known then) and finished when the block ends.

    Yields
    ------
    callable(done, total)
    """
    stream = sys.stderr
    state: dict = {}

    def on_done(done: int, total: int) -> None:
        if not stream.isatty():
            if done == total or done % max(total // 10, 1) == 0:
                progress(f"{label}: {done}/{total} {unit}")
            return
        if "bar" not in state:
            state["bar"] = click.progressbar(length=total, label=f"{label}: {total} {unit}", file=stream,
                                             show_pos=True, show_percent=False)
            state["bar"].__enter__()
        bar = state["bar"]
        bar.update(done - bar.pos)

    try:
        yield on_done
    finally:
        if "bar" in state:
            state["bar"].__exit__(None, None, None)


#: the loop-as-built options of simulate and export: (``recepfl.control.LoopConfig`` field, option);
#: the click parameter names are the field names (``filter_kind`` for ``filter``)
_LOOP_OPTIONS = (
    ("rate", click.option("--rate", "rate", type=FiniteFloat(min=0, min_open=True),
                          help="Controller sampling rate, Hz (default [loop] rate, 10 kHz).")),
    ("actuator", click.option("--actuator", "actuator", type=click.Choice(["ideal", "shaker"]),
                              help="Ideal force or PD-controlled shaker.")),
    ("filter", click.option("--filter", "filter_kind", type=click.Choice(["none", "butter"]),
                            help="Low-pass in the loop.")),
    ("filter_order", click.option("--filter-order", "filter_order", type=click.IntRange(min=1),
                                  help="Butterworth order (default [loop], 1).")),
    ("filter_cutoff", click.option("--filter-cutoff", "filter_cutoff", type=FiniteFloat(min=0, min_open=True),
                                   help="Butterworth cut-off, Hz (default 21).")),
    ("filter_place", click.option("--filter-place", "filter_place",
                                  type=click.Choice(["velocity", "sensors", "command"]),
                                  help="Where the filter sits: differentiated velocities, all sensor signals, "
                                       "or the command.")),
    ("delay_samples", click.option("--delay", "delay_samples", type=click.IntRange(min=0),
                                   help="Computation delay of the command, samples (default 0).")),
    ("force_limit", click.option("--force-limit", "force_limit", type=FiniteFloat(min=0),
                                 help="Actuator force limit, N (saturation; 0 = none).")),
)


def loop_options(func):
    """Add the loop-as-built options (--rate, --actuator, --filter, --filter-order, --filter-cutoff,
    --filter-place, --delay, --force-limit); the callback receives them as one dict ``loop``
    of :class:`recepfl.control.LoopConfig` field names (None: not given, keep the default)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        kwargs["loop"] = {name: kwargs.pop("filter_kind" if name == "filter" else name) for name, _ in _LOOP_OPTIONS}
        return func(*args, **kwargs)

    for _, option in reversed(_LOOP_OPTIONS):
        wrapper = option(wrapper)
    return wrapper
