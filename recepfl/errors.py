"""Errors meant for users.

Every error a user can cause by their input is a :class:`RecepflError` subclass whose
message names the file and the problem. The CLI prints it as one line ``error: …`` and
exits with status 1; anything else is a bug.
"""


class RecepflError(Exception):
    """Base class of the errors that the CLI reports as ``error: …`` (exit 1)."""


class InputFileError(RecepflError):
    """A file is missing, unreadable, or not of the expected format."""


class DataError(RecepflError):
    """The data are readable but unusable (NaN, wrong shape, inconsistent axes …)."""


class ContractError(InputFileError):
    """An HDF5 file does not follow the ``recepfl/1`` contract (schema, dataset, shape)."""


class ConfigError(RecepflError):
    """A TOML configuration file is missing a key or holds an invalid value."""


class FitError(DataError):
    """A fit cannot be carried out on these data (band, order, no stable pole …)."""


class UnstableError(RecepflError):
    """A simulation diverged or a closed loop is unstable."""


class RecepflWarning(UserWarning):
    """A result that is valid but doubtful (the library's one-line warnings; the CLI prints them
    as ``warning: …`` without a category)."""
