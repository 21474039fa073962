"""The settings of a study (``pipelines/study.toml``) as command-line options, for the Makefile.

``python -m recepfl.study STUDY.toml TABLE`` prints the options of ``recepfl STAGE`` on one line,
shell-quoted, e.g. ``--band 3.0 25.0 --max-order 12 --modes 3`` for ``fit``. Rules (also at the
top of ``pipelines/study.toml``):

- ``key = value`` → ``--key value`` (underscores become dashes);
- ``key = true`` → ``--key``; ``false`` leaves the option out;
- ``key = [a, b]`` → ``--key a,b``, except the two-value options in :data:`MULTI_VALUE`
  (``--band FMIN FMAX``) → ``--key a b``;
- ``args = [...]`` → positional arguments first; glob patterns are expanded (sorted), and a
  pattern that matches nothing is an error naming it;
- ``command = "STAGE"`` names the stage a table runs when the table is not named after it, so one
  stage can run twice with different settings (``[simulate_loop]``, ``command = "simulate"``:
  the loop as built beside the ideal loop of ``[simulate]``); it is not an option.
  ``python -m recepfl.study STUDY.toml TABLE --command`` prints that stage.

Exit 1 with ``error: …`` on a missing file, invalid TOML or an unknown stage table.
"""

from __future__ import annotations

import glob
import shlex
import sys
from pathlib import Path

from . import tomlfile
from .cli import COMMANDS
from .errors import ConfigError, InputFileError, RecepflError


#: options that take several separate values (click ``nargs``)
MULTI_VALUE = frozenset({"band", "dynamic_stiffness_band"})

#: the commands a study table can run: every command of recepfl.cli.COMMANDS but inspect
#: (synth, import, fit, sweep, zerodyn, simulate, robust, export, report, …)
STAGES = tuple(name for name in COMMANDS if name != "inspect")


def load_study(path: str | Path) -> dict:
    path = Path(path)
    return tomlfile.load(path, "study")


def _word(value, where: str) -> str:
    if isinstance(value, bool) or isinstance(value, (dict, list)):
        raise ConfigError(f"{where}: expected a number or a string, got {value!r}")
    return repr(value) if isinstance(value, float) else str(value)


def _table(study: dict, stage: str, where: str) -> dict:
    if stage not in study:
        known = ", ".join(k for k in study if isinstance(study[k], dict))
        raise ConfigError(f"{where}: no [{stage}] table (have: {known or 'none'})")
    table = study[stage]
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: [{stage}] must be a table")
    return table


def stage_command(study: dict, stage: str, where: str = "study") -> str:
    """The ``recepfl`` command the study's ``[STAGE]`` table runs: its ``command`` key, else its name."""
    command = _table(study, stage, where).get("command", stage)
    if command not in STAGES:
        raise ConfigError(f"{where}: [{stage}] command = {command!r} is not a stage ({', '.join(STAGES)})")
    return command


def stage_arguments(study: dict, stage: str, where: str = "study") -> list[str]:
    """The argument list of ``recepfl STAGE`` from the study's ``[STAGE]`` table (see module doc)."""
    table = _table(study, stage, where)
    stage_command(study, stage, where)
    words: list[str] = []
    for pattern in table.get("args", []):
        pattern = _word(pattern, f"{where}: [{stage}] args")
        if glob.has_magic(pattern):
            matches = sorted(glob.glob(pattern))
            if not matches:
                raise InputFileError(f"{where}: [{stage}] args: {pattern} matches no file")
            words += matches
        else:
            words.append(pattern)
    for key, value in table.items():
        if key in ("args", "command"):
            continue
        option = "--" + key.replace("_", "-")
        here = f"{where}: [{stage}] {key}"
        if isinstance(value, bool):
            if value:
                words.append(option)
        elif isinstance(value, list):
            items = [_word(v, here) for v in value]
            if key in MULTI_VALUE:
                words += [option, *items]
            else:
                words += [option, ",".join(items)]
        else:
            words += [option, _word(value, here)]
    return words


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    want_command = argv[2:] == ["--command"]
    if want_command:
        argv = argv[:2]
    if len(argv) != 2 or argv[0] in ("-h", "--help"):
        print("usage: python -m recepfl.study STUDY.toml TABLE [--command]", file=sys.stderr)
        return 2
    try:
        study = load_study(argv[0])
        if want_command:
            print(stage_command(study, argv[1], where=argv[0]))
        else:
            print(shlex.join(stage_arguments(study, argv[1], where=argv[0])))
    except RecepflError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
