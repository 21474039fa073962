"""Bounded resources: estimate before allocating, refuse above a limit (docs/errors.md).

A stage that is about to allocate arrays whose size follows from the user's options
(``sweep``: A × F × n² complex; ``simulate``: rate × record × channels per case) estimates the
memory first with :func:`check_memory` and refuses above the limit with one line that gives the
size, the limit and how to raise it. The limits come from the environment:

``RECEPFL_MAX_MEMORY``
    bytes one stage may allocate for its main arrays (suffixes K, M, G, T; default 4G, or half
    the physical memory when that is less).
``RECEPFL_MAX_RFP_MODES``
    the most pole pairs ``zerodyn --rfp-modes`` may ask for (default 24): the RFP fit's time
    grows steeply with its order and a higher order finds no more zero-dynamics poles.
"""

from __future__ import annotations

import os
import re

from .errors import ConfigError, DataError

DEFAULT_MEMORY = 4 << 30
DEFAULT_RFP_MODES = 24
_SUFFIX = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}


def available_cores() -> int:
    """The CPUs this process may run on (at least 1): the default number of worker processes of
    ``simulate``, ``robust`` and ``report``."""
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def one_blas_thread():
    """A context in which BLAS runs on one thread (threadpoolctl): the fits solve many small
    least-squares problems, which a multi-threaded BLAS on a busy machine makes many times slower
    (its threads only wait on each other), and one thread gives the same numbers on every machine."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


class LimitError(DataError):
    """An option asks for more memory or work than the limit allows."""


def parse_size(text: str, name: str = "RECEPFL_MAX_MEMORY") -> int:
    """``4G``, ``512M``, ``1000000`` → bytes; a ConfigError naming ``name`` otherwise."""
    match = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([KMGT]?)i?B?\s*", str(text), flags=re.IGNORECASE)
    if not match:
        raise ConfigError(f"{name} = {text!r} is not a size (e.g. 8G, 512M or a number of bytes)")
    return int(float(match[1]) * _SUFFIX[match[2].upper()])


def _physical_memory() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def memory_limit() -> int:
    """The memory limit in bytes (``RECEPFL_MAX_MEMORY``, else min(4 GiB, half the RAM))."""
    text = os.environ.get("RECEPFL_MAX_MEMORY")
    if text:
        return parse_size(text)
    physical = _physical_memory()
    return min(DEFAULT_MEMORY, physical // 2) if physical else DEFAULT_MEMORY


def format_size(nbytes: float) -> str:
    for unit, factor in (("TiB", 1 << 40), ("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if nbytes >= factor:
            return f"{nbytes / factor:.3g} {unit}"
    return f"{nbytes:.0f} B"


def check_memory(what: str, nbytes: float, options: str) -> None:
    """Refuse when ``nbytes`` (the estimate for ``what``) exceeds the memory limit.

    ``options`` names what to change to need less (``--freq N, --amplitudes N``).
    """
    limit = memory_limit()
    if nbytes > limit:
        raise LimitError(f"{what} would need about {format_size(nbytes)}, above the limit {format_size(limit)}: "
                         f"lower {options}, or raise the limit with RECEPFL_MAX_MEMORY (e.g. "
                         f"RECEPFL_MAX_MEMORY={max(1, int(-(-nbytes // (1 << 30))) + 1)}G)")


def rfp_modes_limit() -> int:
    text = os.environ.get("RECEPFL_MAX_RFP_MODES")
    if not text:
        return DEFAULT_RFP_MODES
    if not re.fullmatch(r"\s*\d+\s*", text) or int(text) < 1:
        raise ConfigError(f"RECEPFL_MAX_RFP_MODES = {text!r} is not a positive whole number")
    return int(text)


def check_rfp_modes(n_modes: int | None) -> None:
    """Refuse a zero-dynamics RFP order above :func:`rfp_modes_limit`."""
    limit = rfp_modes_limit()
    if n_modes is not None and n_modes > limit:
        raise LimitError(f"--rfp-modes {n_modes} is above the limit {limit} pole pairs (the fit's time grows steeply "
                         "with its order, and the zero dynamics have fewer poles than the model has modes): "
                         "lower --rfp-modes, or raise the limit with RECEPFL_MAX_RFP_MODES")
