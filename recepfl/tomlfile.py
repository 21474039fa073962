"""The one TOML reader of recepfl: rig files, studies, test matrices, ``[nonlinearity]`` tables.

``tomllib`` of the standard library from Python 3.11, its backport ``tomli`` on 3.10 (a
conditional dependency in pyproject.toml). Errors are the user's: a missing file is an
:class:`~recepfl.errors.InputFileError`, a malformed one a :class:`~recepfl.errors.ConfigError`,
both naming the file.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from .errors import ConfigError, InputFileError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised by the python3.10 import test when that interpreter exists
    import tomli as tomllib

__all__ = ["dataclass_from_table", "load", "read_table", "tomllib"]


def load(path: str | os.PathLike, what: str = "TOML") -> dict:
    """The whole TOML file ``path`` as a dict.

    Parameters
    ----------
    path : str or path-like
    what : str
        What the file is, for the error message: ``"rig"`` gives ``PATH: no such rig file``.

    Raises
    ------
    InputFileError
        The file does not exist (or is a folder).
    ConfigError
        It is not valid TOML (or not UTF-8).

    Examples
    --------
    >>> from recepfl import tomlfile
    >>> tomlfile.load("pipelines/test_matrix.toml", "test-matrix")["matrix"]["fn"]
    [13.5, 16.0, 19.0]
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: no such {what} file")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None


def read_table(path: str | os.PathLike, name: str, what: str = "config") -> dict:
    """The non-empty table ``[name]`` of a TOML file; ConfigError when it has none."""
    table = load(path, what).get(name)
    if not isinstance(table, dict) or not table:
        raise ConfigError(f"{path}: no [{name}] table")
    return table


def dataclass_from_table(cls, table: dict, where: str):
    """``cls(**table)`` for a settings dataclass, with a ConfigError naming ``where`` for an
    unknown key (and the known ones) or a missing/mistyped argument."""
    known = set(cls.__dataclass_fields__)
    unknown = sorted(set(table) - known)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    try:
        return cls(**table)
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}") from None
