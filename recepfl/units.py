"""Unit labels of measured channels and FRFs → SI factors: recepfl's one table.

Every label a file (UFF58 records 8–10, CSV header) or the user (``recepfl import --units``)
gives is looked up here; nothing else in recepfl converts units. A label is normalised first
(case, blanks, ``²``/``^2``/``**2`` → ``2``, ``µ``/``μ`` → ``u``, ``sec`` → ``s``, a ``·`` or
``.`` or ``*`` between symbols dropped), so ``m/s^2``, ``m/s²``, ``M/S**2``, ``m·s-2``,
``ms-2`` and ``m/s/s`` are the same entry.

=============  ========================================================================
quantity       labels (factor to SI)
=============  ========================================================================
displacement   m, mm, cm, um (µm, micron), in (inch), ft, mil
velocity       m/s, mm/s, cm/s, um/s, in/s (ips), ft/s
acceleration   m/s², mm/s², cm/s², um/s², in/s², ft/s², g (standard gravity 9.80665 m/s²)
force          N, kN, mN, lbf (lb), kgf
voltage        V, mV — not a physical unit: needs a sensitivity (N/V or SI unit/V)
=============  ========================================================================

An FRF label is a ratio RESPONSE/FORCE (``g/N``, ``in/s^2/lbf``, ``(m/s2)/N``): both halves
are converted. Records with no label follow the length and force factors of the file's
dataset 164 by their unit exponents (:func:`recepfl.io.record.unlabelled_units`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from .errors import DataError

G0 = 9.80665                    #: standard gravity, m/s²
LBF = 4.4482216152605           #: pound-force, N
INCH, FOOT = 0.0254, 0.3048     #: m

DISPLACEMENT, VELOCITY, ACCELERATION, FORCE, VOLTAGE = ("displacement", "velocity", "acceleration", "force",
                                                        "voltage")
RESPONSES = (DISPLACEMENT, VELOCITY, ACCELERATION)

_LENGTHS = {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "um": 1e-6, "micron": 1e-6, "in": INCH, "inch": INCH, "ft": FOOT,
            "mil": 1e-3 * INCH}


def _table() -> dict[str, tuple[str, float]]:
    table = {}
    for name, factor in _LENGTHS.items():
        table[name] = (DISPLACEMENT, factor)
        for label in (f"{name}/s", f"{name}s-1"):
            table[label] = (VELOCITY, factor)
        for label in (f"{name}/s2", f"{name}/s/s", f"{name}s-2"):
            table[label] = (ACCELERATION, factor)
    table.update({"ips": (VELOCITY, INCH), "g": (ACCELERATION, G0), "gn": (ACCELERATION, G0),
                  "g0": (ACCELERATION, G0), "g's": (ACCELERATION, G0),
                  "n": (FORCE, 1.0), "kn": (FORCE, 1e3), "mn": (FORCE, 1e-3), "lbf": (FORCE, LBF),
                  "lb": (FORCE, LBF), "lbs": (FORCE, LBF), "kgf": (FORCE, G0),
                  "v": (VOLTAGE, 1.0), "mv": (VOLTAGE, 1e-3)})
    return table


#: normalised label → (quantity, factor to SI)
TABLE = _table()

#: labels that say "no unit given" (taken as SI)
ABSENT = {"", "none", "no_units", "nounits", "-"}


def normalise(label: str) -> str:
    """The table key of a label (see the module docstring)."""
    text = str(label).strip().lower()
    for old, new in (("µ", "u"), ("μ", "u"), ("²", "2"), ("**", "^"), ("^", ""), ("sec", "s"), (" ", ""),
                     ("·", ""), ("*", "")):
        text = text.replace(old, new)
    text = re.sub(r"(?<=[a-z])\.(?=[a-z])", "", text)        # m.s-2 → ms-2
    text = re.sub(r"^\((.*)\)$", r"\1", text)
    return text


@dataclass(frozen=True)
class Unit:
    """A looked-up label: its quantity and the factor that turns values into SI."""

    label: str
    quantity: str
    factor: float


def lookup(label: str) -> Unit | None:
    """The :class:`Unit` of one label, or None when the table does not hold it."""
    hit = TABLE.get(normalise(label))
    return None if hit is None else Unit(str(label), *hit)


def is_absent(label: str) -> bool:
    """True for an empty or ``NONE`` label (no unit recorded)."""
    return normalise(label) in ABSENT


@dataclass(frozen=True)
class Ratio:
    """An FRF label RESPONSE/FORCE; ``force`` None when the label names the response alone."""

    response: Unit
    force: Unit | None


def parse_ratio(label: str) -> Ratio | None:
    """Split an FRF label into response and force units (both looked up), or None if unknown.

    A label the table holds as a response (``m/s2``) is a response alone; otherwise the label
    is cut at each ``/`` from the right until the left part is a response and the right part a
    force or voltage (``in/s^2/lbf`` → ``in/s2`` over ``lbf``).
    """
    whole = lookup(label)
    if whole is not None and whole.quantity in RESPONSES + (VOLTAGE,):
        return Ratio(whole, None)
    text = normalise(label)
    cuts = [m.start() for m in re.finditer("/", text)]
    for cut in reversed(cuts):
        top, bottom = lookup(text[:cut].strip("()")), lookup(text[cut + 1:].strip("()"))
        if top is not None and bottom is not None and top.quantity in RESPONSES + (VOLTAGE,) \
                and bottom.quantity in (FORCE, VOLTAGE):
            return Ratio(Unit(text[:cut], top.quantity, top.factor), Unit(text[cut + 1:], bottom.quantity,
                                                                         bottom.factor))
    return None


def known_labels() -> str:
    """A short list of accepted labels for messages."""
    return "m, mm, um, in, m/s, in/s, m/s2, g, cm/s2, mm/s2, in/s2, ft/s2, N, kN, lbf, V, mV (and ratios like g/N)"


#: abscissa labels of frequency functions (FRF, coherence) → factor to Hz
FREQUENCY_AXIS_UNITS = {"hz": 1.0, "1/s": 1.0, "s-1": 1.0, "cps": 1.0, "khz": 1e3, "rad/s": 1.0 / (2.0 * math.pi),
                        "rads-1": 1.0 / (2.0 * math.pi), "rpm": 1.0 / 60.0, "cpm": 1.0 / 60.0, "rev/min": 1.0 / 60.0}
#: abscissa labels of time records → factor to s
TIME_AXIS_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "min": 60.0}


def axis_factor(label: str, time: bool, where: str) -> float:
    """Factor that turns an abscissa labelled ``label`` into Hz (``time`` False) or s (``time`` True).

    An absent label counts as Hz or s. A time label on a frequency axis (or the reverse) and an
    unknown label are a :class:`DataError`: read as Hz, ``rad/s`` would put every mode 2π too
    high and ``kHz`` 1000× too low.
    """
    if is_absent(label):
        return 1.0
    key = normalise(label)
    wanted, other = (TIME_AXIS_UNITS, FREQUENCY_AXIS_UNITS) if time else (FREQUENCY_AXIS_UNITS, TIME_AXIS_UNITS)
    if key in wanted:
        return wanted[key]
    kind, expected = ("a time record", "s, ms") if time else ("a frequency function", "Hz, kHz, rad/s, rpm")
    if key in other:
        raise DataError(f"{where}: the abscissa of {kind} is labelled {label!r}, a {'frequency' if time else 'time'}"
                        f" unit: the file is inconsistent (expected {expected})")
    raise DataError(f"{where}: abscissa unit {label!r} is not known (expected {expected})")


def channel_factor(unit: Unit, quantity: str, sensitivity: float | None, where: str, option: str) -> float:
    """SI factor of one channel (or FRF half) of the physical ``quantity`` measured in ``unit``.

    A voltage needs a ``sensitivity`` (SI unit of ``quantity`` per volt, given by ``option``);
    a unit of another quantity (a force label on a response) is a :class:`DataError`.
    """
    if unit.quantity == VOLTAGE:
        if sensitivity is None:
            raise DataError(f"{where}: the {quantity} channel is in {unit.label!r} (volts): give its sensitivity "
                            f"with {option} (SI {quantity} unit per volt)")
        return unit.factor * float(sensitivity)
    if unit.quantity != quantity:
        article = "an" if unit.quantity[0] in "aeiou" else "a"
        raise DataError(f"{where}: unit {unit.label!r} is {article} {unit.quantity} unit, but the channel holds "
                        f"{quantity}: give the right unit with --units")
    return unit.factor
