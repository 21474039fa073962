"""Options and error handling shared by every stage command (defined once, used everywhere)."""

from __future__ import annotations

import functools
import json
import os
import sys
import traceback

import click
import numpy as np

from ..errors import RecepflError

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
        try:
            return func(*args, **kwargs)
        except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException, SystemExit):
            raise
        except RecepflError as exc:
            if debug:
                traceback.print_exc()
            click.echo(f"error: {exc}", err=True)
            raise SystemExit(1)
        except BrokenPipeError:  # `recepfl inspect f.h5 | head`: the reader left, not an error
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            raise SystemExit(0)
        except OSError as exc:
            if debug:
                traceback.print_exc()
            where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
            click.echo(f"error: {where}{exc.strerror or exc}", err=True)
            raise SystemExit(1)
        except KeyboardInterrupt:
            click.echo("error: interrupted", err=True)
            raise SystemExit(130)
        except Exception as exc:  # a bug: still one line unless --debug
            if debug:
                traceback.print_exc()
            click.echo(
                f"error: internal error {type(exc).__name__}: {exc} (run with --debug for the traceback)", err=True
            )
            raise SystemExit(1)

    return wrapper


def warn(message: str) -> None:
    """A warning for the user on stderr (``warning: …``)."""
    click.echo(f"warning: {message}", err=True)


def progress(message: str) -> None:
    """A progress line on stderr (stdout stays clean for ``--json``)."""
    click.echo(message, err=True)


#: the loop-as-built options of simulate and export: (``recepfl.control.LoopConfig`` field, option);
#: the click parameter names are the field names (``filter_kind`` for ``filter``)
_LOOP_OPTIONS = (
    ("rate", click.option("--rate", "rate", type=float,
                          help="Controller sampling rate, Hz (default [loop] rate, 10 kHz).")),
    ("actuator", click.option("--actuator", "actuator", type=click.Choice(["ideal", "shaker"]),
                              help="Ideal force or PD-controlled shaker.")),
    ("filter", click.option("--filter", "filter_kind", type=click.Choice(["none", "butter"]),
                            help="Low-pass in the loop.")),
    ("filter_order", click.option("--filter-order", "filter_order", type=int,
                                  help="Butterworth order (default [loop], 1).")),
    ("filter_cutoff", click.option("--filter-cutoff", "filter_cutoff", type=float,
                                   help="Butterworth cut-off, Hz (default 21).")),
    ("filter_place", click.option("--filter-place", "filter_place",
                                  type=click.Choice(["velocity", "sensors", "command"]),
                                  help="Where the filter sits: differentiated velocities, all sensor signals, "
                                       "or the command.")),
    ("delay_samples", click.option("--delay", "delay_samples", type=int,
                                   help="Computation delay of the command, samples (default 0).")),
    ("force_limit", click.option("--force-limit", "force_limit", type=float,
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
